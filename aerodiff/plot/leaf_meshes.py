"""Leaves drawn as shaded triangles (the paper's figures 5-8), for pictures and animations."""

from __future__ import annotations

import numpy as np

from ..body import leaf_triangles
from ..body.contact import Ground
from ..sim import Trajectory
from ._axes import (
    PROJECTIONS,
    axes_for,
    check_projection,
    check_trajectory,
    draw_ground,
    equal_3d,
    frame_indices,
    label_axes,
)

LIGHT = (0.3, -0.45, 0.85)


def leaf_positions(fn: str, traj: Trajectory, group: str) -> np.ndarray:
    """The vertex positions (F, L, V, 3) of a group of leaves, or a ValueError."""
    pos = np.asarray(traj[group].positions, float)
    if pos.ndim != 4:
        raise ValueError(f"{fn}: {group!r} is not a group of leaves (positions of shape "
                         f"(F, L, V, 3)), got positions of shape {pos.shape}")
    return pos


def leaf_polygons(pos, tris, base_rgb, *, light=LIGHT, ambient=0.35, scale=1.0):
    """Triangles (L*T, 3, 3) of leaves at vertex positions ``pos`` (L, V, 3) and their face
    colours (L*T, 4): ``base_rgb`` times ambient + (1 - ambient) |n . light| (two-sided).
    Leaves with a non-finite vertex are left out; ``scale`` enlarges each about its centre."""
    ok = np.all(np.isfinite(pos), axis=(-1, -2))
    pos = pos[ok]
    centre = pos.mean(axis=1, keepdims=True)
    pos = centre + scale * (pos - centre)
    verts = pos[:, tris].reshape(-1, 3, 3)
    normal = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-30)
    light = np.asarray(light, float) / np.linalg.norm(light)
    shade = ambient + (1.0 - ambient) * np.abs(normal @ light)
    face = np.concatenate([np.asarray(base_rgb)[None, :3] * shade[:, None],
                           np.ones((verts.shape[0], 1))], axis=1)
    return verts, face


def add_leaf_collection(ax, verts, face, projection, gid, edge_rgb):
    """One collection of shaded triangles; 2D views painted back to front."""
    edge = np.concatenate([np.asarray(edge_rgb)[:3], [1.0]])
    if projection == "3d":
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        coll = Poly3DCollection(verts, facecolors=face, edgecolors=edge, linewidths=0.25)
        coll.set_gid(gid)
        ax.add_collection3d(coll)
        return coll
    from matplotlib.collections import PolyCollection

    i, j = PROJECTIONS[projection]
    towards_viewer = np.cross(np.eye(3)[i], np.eye(3)[j])
    order = np.argsort(verts.mean(axis=1) @ towards_viewer)  # far first
    coll = PolyCollection(list(verts[order][:, :, [i, j]]), facecolors=face[order],
                          edgecolors=edge, linewidths=0.25, zorder=4)
    coll.set_gid(gid)
    ax.add_collection(coll)
    return coll


def leaves(traj: Trajectory, group: str = "leaves", frames=None, ax=None, *,
           projection: str = "3d", triangles=None, scale: float = 1.0, light=LIGHT,
           ambient: float = 0.35, cmap: str = "autumn", color=None, paths: bool = True,
           ground: float | Ground | None = 0.0, title: str | None = None):
    """Leaves drawn as shaded triangles at chosen frames (the paper's figures 5-8).

    Arguments:
        traj: a :class:`~aerodiff.Trajectory` with a group of leaves.
        group: the leaves' group name.
        frames: frame indices (a sequence), a number of frames spread evenly over the run, or
            None (up to 6, first and last included).
        ax: the Axes (3D for ``projection="3d"``); default a new figure.
        projection: ``"3d"`` or a side/top view ``"xz"``, ``"xy"``, ``"yz"`` (painted back
            to front).
        triangles: the leaves' mesh: the scene, the :class:`~aerodiff.Leaves` group, or
            (T, 3) vertex indices; default the paper's six-triangle leaf for 7 vertices
            (see :func:`aerodiff.body.leaf_triangles`).
        scale: enlarge each leaf about its centre (leaves are a few cm in a scene of metres).
        light: direction (3,) of the light; each triangle's colour is its frame's colour
            times ``ambient + (1 - ambient) |n . light|`` (two-sided: leaves are thin).
        cmap: colours by frame time (early to late); ``color``: one colour for all.
        paths: draw the leaves' centroid paths as thin lines.
        ground: as for :func:`trajectories`.
        title: the Axes' title.

    Returns:
        The Axes. Frame f's triangles are one collection with gid
        ``"leaves:<group>:frame:<f>"``, one polygon per leaf triangle.
    """
    from matplotlib import colormaps
    from matplotlib.colors import to_rgba

    check_projection("leaves", projection)
    check_trajectory("leaves", traj)
    pos = leaf_positions("leaves", traj, group)
    tris = leaf_triangles(triangles, group, pos.shape[2], "leaves")
    idx = frame_indices("leaves", frames, pos.shape[0], 6)
    ax = axes_for("leaves", ax, projection == "3d", figsize=(8, 4))
    for n, f in enumerate(idx):
        if color is not None:
            rgb = np.asarray(to_rgba(color))
        else:
            rgb = np.asarray(colormaps[cmap](0.1 + 0.8 * n / max(len(idx) - 1, 1)))
        verts, face = leaf_polygons(pos[f], tris, rgb, light=light, ambient=ambient,
                                    scale=scale)
        add_leaf_collection(ax, verts, face, projection, f"leaves:{group}:frame:{f}",
                            0.45 * rgb)
    centroids = np.asarray(traj[group].centroids, float)
    if paths:
        for b in range(centroids.shape[1]):
            ax.plot(*(centroids[:, b, i] for i in PROJECTIONS[projection]), color="0.55",
                    lw=0.5, alpha=0.8, zorder=1, gid=f"path:{group}:{b}")
    draw_ground(ax, ground, projection, centroids)
    label_axes(ax, projection)
    if projection == "3d":
        equal_3d(ax, pos[idx].reshape(-1, 3))
    else:
        ax.autoscale_view()
    if title is None:
        times = np.asarray(traj.times, float)
        shown = ", ".join(f"{times[f]:.2g}" for f in idx)
        title = f"{group}: {pos.shape[1]} leaves at t = {shown} s"
    ax.set_title(title)
    return ax
