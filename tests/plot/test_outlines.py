"""aerodiff.plot.regions: targets and regions drawn where they are, by kind."""

import numpy as np
from matplotlib.figure import Figure

import aerodiff as ad
from aerodiff import plot
from tests.plot.pictures import assert_not_blank, by_gid, first, gids


def test_trajectories_draw_targets_and_regions(sim):
    _, traj = sim
    mouth = ad.Disk(centre=[1.0, 0.0, 0.2], normal=[0.0, 0.0, 1.0], radius=0.3)
    targets = [ad.Capture("dust", region=mouth, by=0.25),
               ad.Keyframe("leaves", time=0.25, region=ad.Box([0.5, -1, 0], [1.5, 1, 0.4])),
               ad.Avoid("leaves", region=ad.Sphere([0.2, 0.0, 0.8], 0.1)),
               ad.Path("dust", points=[[0, 0, 0.5], [0.5, 0, 0.4], [1, 0, 0.2]],
                       times=[0.05, 0.15, 0.25])]
    fig = Figure()
    ax = fig.add_subplot()
    plot.trajectories(traj, "leaves", ax=ax, projection="xz", targets=targets)
    assert gids(ax, "trajectory:") == {f"trajectory:leaves:{b}" for b in range(3)}
    assert {g.split(":")[2] for g in gids(ax, "region:")} == {"Capture", "Keyframe", "Avoid",
                                                               "Path"}
    # the mouth seen edge on: a line at its height across its diameter
    edge = first(ax, "region:0:Capture", "Line2D")
    np.testing.assert_allclose(edge.get_ydata(), 0.2, atol=1e-9)
    np.testing.assert_allclose([edge.get_xdata().min(), edge.get_xdata().max()], [0.7, 1.3],
                               atol=1e-3)
    box = first(ax, "region:1:Keyframe", "Rectangle")
    np.testing.assert_allclose([box.get_x(), box.get_y(), box.get_width(), box.get_height()],
                               [0.5, 0.0, 1.0, 0.4])
    ball = first(ax, "region:2:Avoid", "Circle")
    np.testing.assert_allclose([*ball.center, ball.radius], [0.2, 0.8, 0.1])
    keys = first(ax, "region:3:Path", "Line2D", marker="o")
    np.testing.assert_allclose(keys.get_xydata(), [[0, 0.5], [0.5, 0.4], [1, 0.2]])
    assert_not_blank(fig)
    # in 3D: wireframes
    ax3 = Figure().add_subplot(projection="3d")
    plot.regions(targets, ax3, projection="3d")
    assert len(by_gid(ax3, "region:1:Keyframe")) == 6 + 1  # 2 rectangles, 4 edges, a label
