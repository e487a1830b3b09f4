"""aerodiff.plot.trajectories: one line per body through its centroids, markers, the ground."""

import numpy as np
import pytest

import aerodiff as ad
from aerodiff import plot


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
