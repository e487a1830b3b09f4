"""aerodiff.plot.trajectories: one line per body through its centroids, markers, the ground."""

import numpy as np
import pytest

import aerodiff as ad
from aerodiff import plot
from tests.plot.pictures import by_gid, gids


@pytest.fixture(scope="module")
def straight():
    """Two bodies on known straight paths: frames at t = 0, 1, 2 s."""
    t = np.array([0.0, 1.0, 2.0])
    c = np.stack([np.stack([t, 0 * t, 1 + t], -1), np.stack([-t, 1 + 0 * t, 2 * t], -1)], 1)
    body = ad.BodyTrajectory(positions=c, velocities=np.zeros_like(c), centroids=c)
    return ad.Trajectory(times=t, bodies={"dust": body}, finite=np.ones(3, bool),
                         result=ad.RESULTS.successful), c


@pytest.mark.parametrize("projection, axes", [("xz", (0, 2)), ("xy", (0, 1)), ("yz", (1, 2))])
def test_trajectories_draws_one_line_per_body_through_the_centroids(straight, projection,
                                                                     axes):
    from matplotlib.figure import Figure

    traj, c = straight
    ax = Figure().add_subplot()
    assert plot.trajectories(traj, "dust", ax=ax, projection=projection, ground=0.0) is ax
    paths = [line for line in ax.lines if line.get_label() != "ground"]
    assert len(paths) == 2
    for b, line in enumerate(paths):
        np.testing.assert_allclose(line.get_xydata(), c[:, b][:, list(axes)])
    grounds = [line for line in ax.lines if line.get_label() == "ground"]
    assert len(grounds) == (1 if 2 in axes else 0)  # the ground line where z is shown
    if grounds:
        np.testing.assert_allclose(grounds[0].get_ydata(), 0.0)
    # start and end markers at the first and last centroids
    start, end = ax.collections[:2]
    np.testing.assert_allclose(start.get_offsets(), c[0][:, list(axes)])
    np.testing.assert_allclose(end.get_offsets(), c[-1][:, list(axes)])


def test_trajectories_3d_and_new_figures(straight):
    from matplotlib.figure import Figure

    traj, c = straight
    ax = Figure().add_subplot(projection="3d")
    plot.trajectories(traj, "dust", ax=ax, projection="3d")
    x, y, z = ax.lines[0].get_data_3d()
    np.testing.assert_allclose(np.stack([x, y, z], -1), c[:, 0])
    import matplotlib.pyplot as plt

    ax = plot.trajectories(traj, "dust")  # no ax: a new pyplot figure
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "z (m)"
    plt.close(ax.figure)


def test_trajectories_refuses_bad_input(straight):
    from matplotlib.figure import Figure

    traj, _ = straight
    with pytest.raises(ValueError, match="projection must be one of"):
        plot.trajectories(traj, "dust", projection="side")
    with pytest.raises(KeyError, match="no body group 'leaves'"):
        plot.trajectories(traj, "leaves", ax=Figure().add_subplot())
    with pytest.raises(ValueError, match="3D Axes"):
        plot.trajectories(traj, "dust", ax=Figure().add_subplot(), projection="3d")


def test_caught_and_missed_paths_in_two_colours_counted_in_the_legend(straight):
    """Body 0 rises through a downward-facing mouth at (1, 0, 2) at t = 1 s; body 1 passes
    2 m from it: caught 1, missed 1. A Keyframe there at t = 1 s marks both bodies."""
    from matplotlib.colors import to_rgba
    from matplotlib.figure import Figure

    from aerodiff.plot._outcomes import MET_COLOUR, UNMET_COLOUR

    traj, c = straight
    mouth = ad.Disk(centre=[1.0, 0.0, 2.0], normal=[0.0, 0.0, -1.0], radius=0.5)
    targets = [ad.Keyframe("dust", time=1.0, region=ad.Sphere([1.0, 0.0, 2.0], 0.3),
                           name="meet"),
               ad.Capture("dust", mouth, by=2.0, name="mouth")]
    ax = Figure().add_subplot()
    plot.trajectories(traj, "dust", ax=ax, targets=targets)
    (caught,) = by_gid(ax, "trajectory:dust:0")
    (missed,) = by_gid(ax, "trajectory:dust:1")
    assert to_rgba(caught.get_color()) == to_rgba(MET_COLOUR)  # the Capture colours them
    assert to_rgba(missed.get_color()) == to_rgba(UNMET_COLOUR)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[:2] == ["caught 1 / 2", "missed 1 / 2"]
    assert "mouth (bin)" in legend and "meet at t = 1 s" in legend
    assert "bodies at t = 1 s (meet: 1 in)" in legend
    # the bodies where they are at the Keyframe's time, filled where they meet it
    (at,) = by_gid(ax, "keyframe:0")
    np.testing.assert_allclose(at.get_offsets(), c[1][:, [0, 2]])
    assert at.get_facecolors()[0][:3] == pytest.approx(to_rgba(MET_COLOUR)[:3])
    assert at.get_facecolors()[1][:3] == pytest.approx((1.0, 1.0, 1.0))
    # a Keyframe alone: met and not met, named
    ax = Figure().add_subplot()
    plot.trajectories(traj, "dust", ax=ax, targets=targets[:1])
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[:2] == ["met (meet) 1 / 2", "not met (meet) 1 / 2"]


def test_trajectories_draw_the_flow_s_primitives(straight):
    from matplotlib.figure import Figure

    traj, _ = straight
    flow = ad.Flow(wind=ad.Uniform([2.0, 0.0, 0.0]),
                   swirl=ad.LineVortex([[0.5, 0.0, 1.0]], strength=1.0, axis=[0.0, 1.0, 0.0]))
    ax = Figure().add_subplot()
    plot.trajectories(traj, "dust", ax=ax, flow=flow)
    assert gids(ax, "glyph:") == {"glyph:uniform:wind:0", "glyph:vortex:swirl:0"}
    assert "wind: 2 m/s" in [t.get_text() for t in ax.texts]
