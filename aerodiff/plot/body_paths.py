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
from ._outcomes import MET_COLOUR, body_outcome, keyframe_positions, target_name
from .glyphs import glyphs_beneath
from .outlines import regions, rig_paths, rigs_of

"""The primitives' glyphs' radius on a trajectory plot, as a fraction of the paths' longer
extent: small beside the paths and the targets they are drawn over."""


def trajectories(traj: Trajectory, group: str, ax=None, *, projection: str = "xz",
                 ground: float | Ground | None = 0.0, color=None, cmap: str = "viridis",
                 linewidth: float = 0.8, alpha: float = 0.85, markers: bool = True,
                 legend: bool = True, title: str | None = None, targets=None, flow=None):
    """Draw the path of every body of ``group``: one line per body through its centroids.

    Arguments:
        traj: a :class:`~aerodiff.Trajectory`.
        group: the body group's name, e.g. ``"leaves"``.
        ax: matplotlib Axes to draw into (a 3D Axes for ``projection="3d"``); default a new
            figure.
        projection: ``"xz"`` (side view, z up), ``"xy"`` (top view), ``"yz"`` or ``"3d"``.
        ground: height (m) of the ground, or a :class:`~aerodiff.Ground`, drawn as a line in
            views that show z (a plane outline in 3D); None draws none.
        color: one colour for all paths; default: with a target of the group among
            ``targets`` (its first :class:`~aerodiff.Capture`, else its first Keyframe or
            Path), the bodies that meet it in blue and the others in orange, counted in the
            legend ("caught 96 / 100", "missed 4 / 100"); without one, a colour per body
            from ``cmap``.
        linewidth, alpha: line style.
        markers: mark each path's start (open circle) and end (filled dot).
        legend: add a legend: the outcome's counts, the targets, the markers, the ground.
        title: the Axes' title; default the group, its size and the time span.
        targets: targets and/or regions to draw as well (see :func:`regions`); each
            Keyframe of the group also marks where its bodies are at its time (diamonds).
        flow: a :class:`~aerodiff.Flow` whose primitives to draw as glyphs (their kind and
            turn, as in :func:`streamlines`) at the first saved time; 2D views only.

    A scene's rigs (``traj.rigs``) are drawn as their paths (dashed, from an open square to
    a filled one), and a Capture on a rig has its mouth where the rig put it.

    Returns:
        The matplotlib Axes drawn into (``ax.figure`` is its figure). Path ``b`` is the line
        with gid ``"trajectory:<group>:<b>"``; the bodies at Keyframe ``i``'s time the
        scatter ``"keyframe:<i>"``; glyphs ``"glyph:..."`` (see :func:`streamlines`).
    """
    check_projection("trajectories", projection)
    check_trajectory("trajectories", traj)
    centroids = np.asarray(traj[group].centroids, dtype=float)  # (F, B, 3)
    times = np.asarray(traj.times, dtype=float)
    n_bodies = centroids.shape[1]
    axes_idx = PROJECTIONS[projection]
    ax = axes_for("trajectories", ax, projection == "3d")

    outcome = body_outcome(targets, traj, group) if color is None else None
    labels = ["_nolegend_"] * n_bodies
    if outcome is not None:
        colours = outcome.colours()
        for b in _first_of_each(outcome.met & outcome.selected, ~outcome.met & outcome.selected):
            labels[b] = outcome.labels()[0 if outcome.met[b] else 1]
    elif color is None:
        import matplotlib

        colours = matplotlib.colormaps[cmap](np.linspace(0.0, 0.9, max(n_bodies, 1)))
    else:
        colours = [color] * n_bodies
    handles = []
    for b in range(n_bodies):
        coords = [centroids[:, b, i] for i in axes_idx]
        (line,) = ax.plot(*coords, color=colours[b], lw=linewidth, alpha=alpha,
                          gid=f"trajectory:{group}:{b}", label=labels[b])
        if not labels[b].startswith("_"):
            handles.append(line)
    handles.sort(key=lambda h: h.get_label().startswith(outcome.words[1]) if outcome else 0)
    if markers and n_bodies:
        handles += _end_markers(ax, centroids, axes_idx,
                                None if outcome is None else outcome.colours())
    handles += draw_ground(ax, ground, projection, centroids)
    handles += rig_paths(traj, ax, projection)
    if targets is not None:
        n_before = len(ax.get_legend_handles_labels()[0])
        regions(targets, ax, projection=projection, rigs=rigs_of(traj))
        handles += ax.get_legend_handles_labels()[0][n_before:]
        handles += _keyframe_markers(ax, targets, traj, group, axes_idx)
    if flow is not None and projection != "3d":
        glyphs_beneath(ax, flow, projection, centroids, float(times[0]) if times.size else 0.0)
    label_axes(ax, projection)
    if title is None:
        span = f"{times[0]:.3g}-{times[-1]:.3g} s" if times.size else ""
        title = f"{group}: {n_bodies} bodies, {span}"
    ax.set_title(title)
    if legend and handles:
        ax.legend(handles=_unique(handles), loc="best", fontsize="small", framealpha=0.8)
    return ax


def _first_of_each(*masks) -> list[int]:
    """The first index where each mask (B,) is true (masks with none left out)."""
    return [int(np.argmax(m)) for m in masks if m.any()]


def _unique(handles: list) -> list:
    """The handles with their labels once each (the first kept), in order."""
    seen, out = set(), []
    for h in handles:
        label = h.get_label()
        if label not in seen and not label.startswith("_"):
            seen.add(label)
            out.append(h)
    return out


def _end_markers(ax, centroids: np.ndarray, axes_idx, colours=None) -> list:
    """Each path's start (open circle) and last finite point (dot, in the path's outcome
    colour when there is one); their legend handles."""
    start = [centroids[0, :, i] for i in axes_idx]
    end = [last_finite(centroids)[:, i] for i in axes_idx]
    handles = [ax.scatter(*start, s=14, facecolors="none", edgecolors="0.25", linewidths=0.7,
                          label="start", zorder=3),
               ax.scatter(*end, s=12, color="0.15" if colours is None else colours,
                          edgecolors="0.15", linewidths=0.4, label="end", zorder=3)]
    if colours is not None:  # the legend's end marker in neither outcome's colour
        from matplotlib.lines import Line2D

        handles[1] = Line2D([], [], ls="", marker="o", ms=3.5, color="0.15", label="end")
    return handles


def _keyframe_markers(ax, targets, traj: Trajectory, group: str, axes_idx) -> list:
    """The bodies' centroids at each Keyframe's time: diamonds, filled where they meet it."""
    handles = []
    for i, target, at in keyframe_positions(targets, traj, group):
        met = np.zeros(at.shape[0], bool)
        chosen = np.arange(at.shape[0]) if target.indices is None else np.asarray(target.indices)
        met[chosen] = np.asarray(target.met(traj), bool)
        face = [MET_COLOUR if m else "white" for m in met[chosen]]
        handles.append(ax.scatter(*(at[chosen, k] for k in axes_idx), marker="D", s=22,
                                  facecolors=face, edgecolors="tab:green", linewidths=1.0,
                                  zorder=5, gid=f"keyframe:{i}",
                                  label=f"bodies at t = {target.time:g} s "
                                        f"({target_name(target)}: {int(met.sum())} in)"))
    return handles
