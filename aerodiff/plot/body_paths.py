"""The paths of a body group: one line per body through its centroids."""

from __future__ import annotations

import numpy as np

from ..body.contact import Ground
from ..sim import Trajectory
from ._axes import (
    PROJECTIONS,
    axes_for,
    check_projection,
    check_trajectory,
    draw_ground,
    label_axes,
    last_finite,
)
from .outlines import regions


def trajectories(traj: Trajectory, group: str, ax=None, *, projection: str = "xz",
                 ground: float | Ground | None = 0.0, color=None, cmap: str = "viridis",
                 linewidth: float = 0.8, alpha: float = 0.85, markers: bool = True,
                 legend: bool = True, title: str | None = None, targets=None):
    """Draw the path of every body of ``group``: one line per body through its centroids.

    Arguments:
        traj: a :class:`~aerodiff.Trajectory`.
        group: the body group's name, e.g. ``"leaves"``.
        ax: matplotlib Axes to draw into (a 3D Axes for ``projection="3d"``); default a new
            figure.
        projection: ``"xz"`` (side view, z up), ``"xy"`` (top view), ``"yz"`` or ``"3d"``.
        ground: height (m) of the ground, or a :class:`~aerodiff.Ground`, drawn as a line in
            views that show z (a plane outline in 3D); None draws none.
        color: one colour for all paths; default a colour per body from ``cmap``.
        linewidth, alpha: line style.
        markers: mark each path's start (open circle) and end (filled dot).
        legend: add a legend for the markers and the ground.
        title: the Axes' title; default the group, its size and the time span.
        targets: targets and/or regions to draw as well (see :func:`regions`).

    Returns:
        The matplotlib Axes drawn into (``ax.figure`` is its figure). Path ``b`` is the line
        with gid ``"trajectory:<group>:<b>"``.
    """
    check_projection("trajectories", projection)
    check_trajectory("trajectories", traj)
    centroids = np.asarray(traj[group].centroids, dtype=float)  # (F, B, 3)
    times = np.asarray(traj.times, dtype=float)
    n_bodies = centroids.shape[1]
    axes_idx = PROJECTIONS[projection]
    ax = axes_for("trajectories", ax, projection == "3d")

    if color is None:
        import matplotlib

        colours = matplotlib.colormaps[cmap](np.linspace(0.0, 0.9, max(n_bodies, 1)))
    else:
        colours = [color] * n_bodies
    for b in range(n_bodies):
        coords = [centroids[:, b, i] for i in axes_idx]
        ax.plot(*coords, color=colours[b], lw=linewidth, alpha=alpha,
                gid=f"trajectory:{group}:{b}")
    handles = _end_markers(ax, centroids, axes_idx) if markers and n_bodies else []
    handles += draw_ground(ax, ground, projection, centroids)
    if targets is not None:
        regions(targets, ax, projection=projection)
    label_axes(ax, projection)
    if title is None:
        span = f"{times[0]:.3g}-{times[-1]:.3g} s" if times.size else ""
        title = f"{group}: {n_bodies} bodies, {span}"
    ax.set_title(title)
    if legend and handles:
        ax.legend(handles=handles, loc="best", fontsize="small", framealpha=0.8)
    return ax


def _end_markers(ax, centroids: np.ndarray, axes_idx) -> list:
    """Each path's start (open circle) and last finite point (dot); their legend handles."""
    start = [centroids[0, :, i] for i in axes_idx]
    end = [last_finite(centroids)[:, i] for i in axes_idx]
    return [ax.scatter(*start, s=14, facecolors="none", edgecolors="0.25", linewidths=0.7,
                       label="start", zorder=3),
            ax.scatter(*end, s=10, color="0.15", label="end", zorder=3)]
