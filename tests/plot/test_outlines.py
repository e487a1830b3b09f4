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


def test_a_capture_mouth_is_drawn_as_a_bin_and_avoid_regions_as_light_keep_out_zones():
    mouth = ad.Disk(centre=[0.0, 0.0, 0.9], normal=[0.0, 0.0, 1.0], radius=0.3)
    walls = [ad.Box([-0.45, -0.45, -0.2], [-0.3, 0.45, 0.85]),
             ad.Box([0.3, -0.45, -0.2], [0.45, 0.45, 0.85])]
    targets = [ad.Capture("leaves", mouth, by=4.0, name="mouth"),
               *(ad.Avoid("leaves", w, name=f"wall {k}") for k, w in enumerate(walls)),
               ad.Path("leaves", points=[[0, 0, 1], [1, 0, 2]], times=[1.0, 2.0],
                       tolerance=0.25, name="route")]
    ax = Figure().add_subplot()
    plot.regions(targets, ax, projection="xz")
    # the rim in bold at the mouth's height, and the bin behind it down to the ground
    rim = first(ax, "region:0:Capture", "Line2D")
    np.testing.assert_allclose(rim.get_ydata(), 0.9, atol=1e-9)
    assert rim.get_linewidth() >= 2.0
    (sketch,) = by_gid(ax, "region:0:Capture:bin")
    xy = sketch.get_xy()
    np.testing.assert_allclose([xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].min(),
                                xy[:, 1].max()], [-0.3, 0.3, 0.0, 0.9], atol=1e-3)
    assert sketch.get_linestyle() == "--"
    # named where it is; keep-out zones light, dotted, unnamed, once in the legend
    texts = [t.get_text() for t in ax.texts]
    assert "mouth" in texts and not any("wall" in t for t in texts)
    for k in (1, 2):
        zone = first(ax, f"region:{k}:Avoid", "Rectangle")
        assert zone.get_hatch() is None and zone.get_facecolor()[3] < 0.1
        assert zone.get_linestyle() == ":"
    labels = ax.get_legend_handles_labels()[1]
    assert labels == ["mouth (bin)", "keep out", "route: path within 0.25 m"]
    # the path's tolerance about each key point
    rings = by_gid(ax, "region:3:Path:tolerance")
    assert [r.radius for r in rings] == [0.25, 0.25]
    np.testing.assert_allclose([r.center for r in rings], [[0, 1], [1, 2]])


def test_obstacles_are_drawn_as_their_sections(sim):
    """A bin seen from the side is a U: its wall and floor filled, its cavity not."""
    _, traj = sim
    obstacles = {"bin": ad.Bin([1.0, 0.0, 0.0], radius=0.3, height=0.9, thickness=0.04),
                 "slide": ad.MeshObstacle([[0, -1, 0], [1, -1, 0.5], [1, 1, 0.5], [0, 1, 0]],
                                          [[0, 1, 2], [0, 2, 3]])}
    ax = Figure().add_subplot()
    plot.trajectories(traj, "leaves", ax=ax, projection="xz", targets=obstacles)
    patches = [p for p in by_gid(ax, "region:0:obstacle") if hasattr(p, "contains_point")
               and p.__class__.__name__ == "PathPatch"]
    assert patches and by_gid(ax, "region:1:obstacle")
    path = patches[0].get_path()
    inside = [path.contains_point(p) for p in ((1.32, 0.5), (0.68, 0.5), (1.0, 0.02),
                                               (1.0, 0.5), (1.0, 1.0), (1.5, 0.5))]
    assert inside == [True, True, True, False, False, False]
    assert "bin (obstacle)" in [t.get_text() for t in ax.get_legend().get_texts()]
    ax3 = Figure().add_subplot(projection="3d")
    plot.regions(obstacles, ax3, projection="3d")
    assert len(by_gid(ax3, "region:0:obstacle")) >= 3
    # the animation frames them too
    from aerodiff.plot.animation import _target_boxes

    (box, _) = _target_boxes(obstacles)
    np.testing.assert_allclose(np.concatenate(box), [0.66, -0.34, 0.0, 1.34, 0.34, 0.9],
                               atol=1e-6)
