"""Pictures of simulations with matplotlib (imported lazily: ``import aerodiff`` never needs it).

Every function draws into ``ax`` when given one (so pictures compose into your own figures)
and otherwise makes a new figure with pyplot (so it shows in a notebook). Nothing here
selects a backend: on a machine without a display matplotlib uses Agg.
"""

from __future__ import annotations

import numpy as np

from .body.contact import Ground
from .sim import Trajectory

_PROJECTIONS = {"xz": (0, 2), "xy": (0, 1), "yz": (1, 2), "3d": (0, 1, 2)}
_LABELS = ("x (m)", "y (m)", "z (m)")


def trajectories(traj: Trajectory, group: str, ax=None, *, projection: str = "xz",
                 ground: float | Ground | None = 0.0, color=None, cmap: str = "viridis",
                 linewidth: float = 0.8, alpha: float = 0.85, markers: bool = True,
                 legend: bool = True, title: str | None = None):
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

    Returns:
        The matplotlib Axes drawn into (``ax.figure`` is its figure).
    """
    if projection not in _PROJECTIONS:
        raise ValueError(
            f"trajectories: projection must be one of {sorted(_PROJECTIONS)}, got {projection!r}"
        )
    if not isinstance(traj, Trajectory):
        raise TypeError(f"trajectories: traj must be an aerodiff.Trajectory, got "
                        f"{type(traj).__name__}")
    if isinstance(ground, Ground):
        ground = float(ground.height)
    centroids = np.asarray(traj[group].centroids, dtype=float)  # (F, B, 3)
    times = np.asarray(traj.times, dtype=float)
    n_bodies = centroids.shape[1]
    axes_idx = _PROJECTIONS[projection]
    three_d = projection == "3d"

    if ax is None:
        import matplotlib.pyplot as plt

        if three_d:
            fig = plt.figure(figsize=(7, 5))
            ax = fig.add_subplot(projection="3d")
        else:
            _, ax = plt.subplots(figsize=(8, 4))
    elif three_d and getattr(ax, "name", "") != "3d":
        raise ValueError("trajectories: projection='3d' needs a 3D Axes "
                         "(fig.add_subplot(projection='3d'))")

    if color is None:
        import matplotlib

        colours = matplotlib.colormaps[cmap](np.linspace(0.0, 0.9, max(n_bodies, 1)))
    else:
        colours = [color] * n_bodies
    for b in range(n_bodies):
        coords = [centroids[:, b, i] for i in axes_idx]
        ax.plot(*coords, color=colours[b], lw=linewidth, alpha=alpha)
    handles = []
    if markers and n_bodies:
        start = [centroids[0, :, i] for i in axes_idx]
        end = [_last_finite(centroids)[:, i] for i in axes_idx]
        handles.append(ax.scatter(*start, s=14, facecolors="none", edgecolors="0.25",
                                  linewidths=0.7, label="start", zorder=3))
        handles.append(ax.scatter(*end, s=10, color="0.15", label="end", zorder=3))

    if ground is not None:
        if three_d:
            (lo_x, hi_x), (lo_y, hi_y) = _span(centroids[..., 0]), _span(centroids[..., 1])
            gx = [lo_x, hi_x, hi_x, lo_x, lo_x]
            gy = [lo_y, lo_y, hi_y, hi_y, lo_y]
            handles += ax.plot(gx, gy, [ground] * 5, color="0.45", lw=1.0, label="ground")
        elif 2 in axes_idx:
            handles.append(ax.axhline(ground, color="0.45", lw=1.2, label="ground", zorder=1))

    ax.set_xlabel(_LABELS[axes_idx[0]])
    ax.set_ylabel(_LABELS[axes_idx[1]])
    if three_d:
        ax.set_zlabel(_LABELS[2])
    else:
        # metres are metres both ways; "datalim" widens the limits to the box, never clips
        ax.set_aspect("equal", adjustable="datalim")
    if title is None:
        span = f"{times[0]:.3g}-{times[-1]:.3g} s" if times.size else ""
        title = f"{group}: {n_bodies} bodies, {span}"
    ax.set_title(title)
    if legend and handles:
        ax.legend(handles=handles, loc="best", fontsize="small", framealpha=0.8)
    return ax


def _span(values):
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return -1.0, 1.0
    return float(finite.min()), float(finite.max())


def _last_finite(centroids):
    """(B, 3): each body's last finite centroid (its end point even if the run blew up)."""
    ok = np.all(np.isfinite(centroids), axis=-1)  # (F, B)
    last = np.where(ok.any(0), ok.shape[0] - 1 - np.argmax(ok[::-1], axis=0), 0)
    return centroids[last, np.arange(centroids.shape[1])]
