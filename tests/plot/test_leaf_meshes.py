"""aerodiff.plot.leaves: a polygon per leaf triangle, shaded by the light, at the frames asked
for."""

import matplotlib
import numpy as np
import pytest
from matplotlib.figure import Figure

import aerodiff as ad
from aerodiff import plot
from tests.plot.pictures import assert_not_blank, by_gid, gids, rendered


def flat_and_upright_leaves():
    """Two flat (dome 0) template leaves: one lying flat (normal z), one standing up in the
    x-z plane (normal y), for two frames, the second 1 m further along x."""
    verts, tris = ad.leaf_template(dome=0.0)
    upright = verts[:, [0, 2, 1]]  # (x, y, z) -> (x, 0, y): the leaf in the x-z plane
    frame = np.stack([verts + [0.0, 0.0, 0.5], upright + [0.3, 0.0, 0.5]])  # (L, V, 3)
    pos = np.stack([frame, frame + [1.0, 0.0, 0.0]])  # (F, L, V, 3)
    body = ad.BodyTrajectory(positions=pos, velocities=np.zeros_like(pos),
                             centroids=pos.mean(axis=2))
    traj = ad.Trajectory(times=np.array([0.0, 1.0]), bodies={"leaves": body},
                         finite=np.ones(2, bool), result=ad.RESULTS.successful)
    return traj, np.asarray(tris)


@pytest.mark.parametrize("projection", ["3d", "xz"])
def test_leaves_are_shaded_triangles_one_polygon_per_triangle(projection):
    traj, tris = flat_and_upright_leaves()
    fig = Figure()
    ax = fig.add_subplot(projection="3d") if projection == "3d" else fig.add_subplot()
    plot.leaves(traj, "leaves", ax=ax, projection=projection, light=(0, 0, 1), ambient=0.3,
                color="tab:blue", paths=False)
    rendered(fig)  # 3D collections project their polygons when drawn
    base = np.asarray(matplotlib.colors.to_rgb("tab:blue"))
    for f in (0, 1):
        (coll,) = by_gid(ax, f"leaves:leaves:frame:{f}")
        assert len(coll.get_paths()) == 2 * len(tris)
        # lit from above: the flat leaf at full brightness, the upright one at the ambient
        shades = np.sort(np.unique(np.round(coll.get_facecolor()[:, :3] / base, 6), axis=0)[:, 0])
        np.testing.assert_allclose(shades, [0.3, 1.0], atol=1e-6)
    if projection == "xz":
        (coll,) = by_gid(ax, "leaves:leaves:frame:1")
        xs = np.concatenate([p.vertices[:, 0] for p in coll.get_paths()])
        np.testing.assert_allclose([xs.min(), xs.max()], [1.0 - 0.035, 1.3 + 0.035])


def test_leaves_of_a_simulation_at_chosen_frames(sim):
    scene, traj = sim
    fig = Figure(figsize=(6, 4))
    ax = fig.add_subplot(projection="3d")
    plot.leaves(traj, "leaves", frames=[0, 2, -1], ax=ax, triangles=scene, scale=3.0)
    rendered(fig)
    assert gids(ax, "leaves:") == {f"leaves:leaves:frame:{f}" for f in (0, 2, 5)}
    for coll in (a for a in ax.findobj() if (a.get_gid() or "").startswith("leaves:")):
        assert len(coll.get_paths()) == 3 * 6  # 3 leaves of 6 triangles
    assert len(gids(ax, "path:")) == 3
    assert_not_blank(fig)
    with pytest.raises(ValueError, match="not a group of leaves"):
        plot.leaves(traj, "dust", ax=ax)
    with pytest.raises(ValueError, match="out of range"):
        plot.leaves(traj, "leaves", frames=[6], ax=ax)


def test_the_mesh_from_a_scene_a_group_or_indices_is_the_same(sim):
    """Every way of naming the mesh draws the same triangles; a mesh that does not fit the
    leaves is refused by name."""
    scene, traj = sim
    drawn = []
    for triangles in (None, scene, scene.bodies["leaves"], np.asarray(ad.leaf_template()[1])):
        ax = Figure().add_subplot()
        plot.leaves(traj, "leaves", frames=[1], ax=ax, projection="xy", triangles=triangles,
                    paths=False)
        (coll,) = by_gid(ax, "leaves:leaves:frame:1")
        drawn.append(np.stack([p.vertices[:3] for p in coll.get_paths()]))
    for d in drawn[1:]:
        np.testing.assert_array_equal(d, drawn[0])
    with pytest.raises(ValueError, match=r"leaves: triangles of 'leaves' must be \(T, 3\)"):
        plot.leaves(traj, "leaves", triangles=[[0, 1, 7]], ax=Figure().add_subplot(),
                    projection="xy")
