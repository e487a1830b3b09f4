"""Pictures of flows, simulations and solves with matplotlib (imported lazily: ``import aerodiff``
never needs it).

- :func:`streamlines`: streamlines of a :class:`~aerodiff.Flow` on a plane, coloured by speed,
  a glyph per primitive (the paper's figure 1) and the stagnation streamlines in bold (fig 3).
- :func:`trajectories`: one line per body; :func:`regions` draws targets and regions.
- :func:`leaves`: leaves as shaded triangles at chosen frames (figs 5-8).
- :func:`history`, :func:`before_after`: a solve's progress and its effect.
- :func:`animate`: a GIF (pillow) or MP4 (ffmpeg from ``imageio-ffmpeg``) of a trajectory.

Every drawing function draws into ``ax`` when given one (so pictures compose into your own
figures) and otherwise makes a new figure with pyplot (so it shows in a notebook); it returns
the Axes (``ax.figure`` is the Figure), :func:`before_after` the Figure. Nothing here selects a
backend: on a machine without a display matplotlib uses Agg.
"""

from __future__ import annotations

import math
import pathlib
import sys
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .body.contact import Ground
from .body.leaves import Leaves, leaf_template
from .design import AbstractTarget, Avoid, Capture, Keyframe, Path
from .flow.field import Flow
from .flow.primitives import (
    AbstractLinePrimitive,
    AbstractPrimitive,
    LineDoublet,
    LineSource,
    LineVortex,
    PointDoublet,
    PointSource,
    SpiralVortex,
    Uniform,
)
from .geometry import AbstractRegion, Box, Cylinder, Disk, Point, Sphere, perpendicular_frame
from .sim import Trajectory
from .tracks import evaluate

_PROJECTIONS = {"xz": (0, 2), "xy": (0, 1), "yz": (1, 2), "3d": (0, 1, 2)}
_LABELS = ("x (m)", "y (m)", "z (m)")
_PLANES = {"xy": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)), "xz": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
           "yz": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0))}
_LIGHT = (0.3, -0.45, 0.85)


def _check_projection(fn: str, projection: str) -> None:
    if projection not in _PROJECTIONS:
        raise ValueError(
            f"{fn}: projection must be one of {sorted(_PROJECTIONS)}, got {projection!r}"
        )


def _axes(fn: str, ax, three_d: bool, figsize=(8, 4)):
    """``ax`` checked, or a new pyplot Axes (3D when asked)."""
    if ax is None:
        import matplotlib.pyplot as plt

        if three_d:
            fig = plt.figure(figsize=(7, 5))
            return fig.add_subplot(projection="3d")
        return plt.subplots(figsize=figsize)[1]
    if three_d and getattr(ax, "name", "") != "3d":
        raise ValueError(f"{fn}: projection='3d' needs a 3D Axes "
                         "(fig.add_subplot(projection='3d'))")
    return ax


def _check_trajectory(fn: str, traj) -> None:
    if not isinstance(traj, Trajectory):
        raise TypeError(f"{fn}: traj must be an aerodiff.Trajectory, got {type(traj).__name__}")


# --- trajectories and regions --------------------------------------------------------------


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
    _check_projection("trajectories", projection)
    _check_trajectory("trajectories", traj)
    if isinstance(ground, Ground):
        ground = float(ground.height)
    centroids = np.asarray(traj[group].centroids, dtype=float)  # (F, B, 3)
    times = np.asarray(traj.times, dtype=float)
    n_bodies = centroids.shape[1]
    axes_idx = _PROJECTIONS[projection]
    three_d = projection == "3d"
    ax = _axes("trajectories", ax, three_d)

    if color is None:
        import matplotlib

        colours = matplotlib.colormaps[cmap](np.linspace(0.0, 0.9, max(n_bodies, 1)))
    else:
        colours = [color] * n_bodies
    for b in range(n_bodies):
        coords = [centroids[:, b, i] for i in axes_idx]
        ax.plot(*coords, color=colours[b], lw=linewidth, alpha=alpha,
                gid=f"trajectory:{group}:{b}")
    handles = []
    if markers and n_bodies:
        start = [centroids[0, :, i] for i in axes_idx]
        end = [_last_finite(centroids)[:, i] for i in axes_idx]
        handles.append(ax.scatter(*start, s=14, facecolors="none", edgecolors="0.25",
                                  linewidths=0.7, label="start", zorder=3))
        handles.append(ax.scatter(*end, s=10, color="0.15", label="end", zorder=3))

    handles += _draw_ground(ax, ground, projection, centroids)
    if targets is not None:
        regions(targets, ax, projection=projection)
    _label_axes(ax, projection)
    if title is None:
        span = f"{times[0]:.3g}-{times[-1]:.3g} s" if times.size else ""
        title = f"{group}: {n_bodies} bodies, {span}"
    ax.set_title(title)
    if legend and handles:
        ax.legend(handles=handles, loc="best", fontsize="small", framealpha=0.8)
    return ax


def _draw_ground(ax, ground, projection, points) -> list:
    """The ground as a line (views showing z) or a plane outline (3D) under ``points``."""
    if ground is None:
        return []
    if isinstance(ground, Ground):
        ground = float(ground.height)
    if projection == "3d":
        (lo_x, hi_x), (lo_y, hi_y) = _span(points[..., 0]), _span(points[..., 1])
        gx = [lo_x, hi_x, hi_x, lo_x, lo_x]
        gy = [lo_y, lo_y, hi_y, hi_y, lo_y]
        return ax.plot(gx, gy, [ground] * 5, color="0.45", lw=1.0, label="ground")
    if 2 in _PROJECTIONS[projection]:
        return [ax.axhline(ground, color="0.45", lw=1.2, label="ground", zorder=1)]
    return []


def _label_axes(ax, projection):
    axes_idx = _PROJECTIONS[projection]
    ax.set_xlabel(_LABELS[axes_idx[0]])
    ax.set_ylabel(_LABELS[axes_idx[1]])
    if projection == "3d":
        ax.set_zlabel(_LABELS[2])
    else:
        # metres are metres both ways; "datalim" widens the limits to the box, never clips
        ax.set_aspect("equal", adjustable="datalim")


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


_TARGET_COLOURS = {"Keyframe": "tab:green", "Capture": "tab:purple", "Avoid": "tab:red",
                   "Path": "tab:blue"}


def regions(items, ax=None, *, projection: str = "xz", color=None, alpha: float = 0.2,
            labels: bool = True):
    """Draw regions and the targets that use them.

    Arguments:
        items: a region (:class:`~aerodiff.Box`, :class:`~aerodiff.Sphere`,
            :class:`~aerodiff.Point`, :class:`~aerodiff.Disk`, :class:`~aerodiff.Cylinder`),
            a target (:class:`~aerodiff.Keyframe`, :class:`~aerodiff.Capture`,
            :class:`~aerodiff.Avoid`: its region; :class:`~aerodiff.Path`: a polyline or the
            spline through its key points, marked with their times), or a sequence of these.
        ax: the Axes (3D for ``projection="3d"``); default a new figure.
        projection: as for :func:`trajectories`.
        color: one colour for all; default by kind (keyframes green, captures purple,
            avoided regions red and hatched, paths blue).
        alpha: fill opacity of the regions.
        labels: write each target's label (or the region's kind) beside it.

    Disks are drawn as their projected outline (an ellipse, or a line seen edge on) with a
    short arrow along the normal (the front side, for :class:`~aerodiff.Capture`); boxes as
    rectangles, spheres as circles, cylinders as their projected outline. In 3D: wireframes.

    Returns:
        The Axes. Item ``i``'s artists carry the gid ``"region:<i>:<kind>"``.
    """
    _check_projection("regions", projection)
    three_d = projection == "3d"
    ax = _axes("regions", ax, three_d)
    if isinstance(items, AbstractRegion | AbstractTarget):
        items = [items]
    for i, item in enumerate(items):
        if isinstance(item, Path):
            _draw_path(ax, item, projection, f"region:{i}:Path",
                       color or _TARGET_COLOURS["Path"], labels)
            continue
        if isinstance(item, Keyframe | Capture | Avoid):
            region, kind, text = item.region, type(item).__name__, item.label
        elif isinstance(item, AbstractRegion):
            region, kind, text = item, type(item).__name__, type(item).__name__
        else:
            raise TypeError(f"regions: items[{i}] must be a region or a target, "
                            f"got {type(item).__name__}")
        c = color or _TARGET_COLOURS.get(kind, "tab:green")
        _draw_region(ax, region, projection, f"region:{i}:{kind}", c, alpha,
                     hatch="//" if kind == "Avoid" else None)
        if labels:
            anchor = _region_anchor(region)
            pos = anchor if three_d else anchor[list(_PROJECTIONS[projection])]
            ax.text(*pos, text, fontsize=7, color=c, ha="center", va="bottom",
                    gid=f"region:{i}:{kind}", zorder=6)
    return ax


def _region_anchor(region) -> np.ndarray:
    """A point (3,) at the top of a region, for its label."""
    if isinstance(region, Box):
        lo, hi = np.asarray(region.lo, float), np.asarray(region.hi, float)
        return np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2]])
    c = np.asarray(region.centre, float)
    r = float(_region_radius(region))
    if isinstance(region, Cylinder):
        c = c + 0.5 * np.asarray(region.axis, float)
    return c + np.array([0.0, 0.0, r])


def _region_radius(region) -> float:
    return float(region.tolerance) if isinstance(region, Point) else float(region.radius)


def _circle3(centre, normal, radius, n=64):
    """Points (n, 3) on the circle of ``radius`` about ``centre`` normal to ``normal``."""
    a = np.asarray(normal, float)
    a = a / np.linalg.norm(a)
    e1, e2 = (np.asarray(e, float) for e in perpendicular_frame(jnp.asarray(a)))
    phi = np.linspace(0.0, 2 * math.pi, n)
    return (np.asarray(centre, float)[None, :]
            + radius * (np.cos(phi)[:, None] * e1[None, :] + np.sin(phi)[:, None] * e2[None, :]))


def _hull(points2):
    """Convex hull (counter-clockwise) of points (N, 2): Andrew's monotone chain."""
    pts = sorted(set(map(tuple, np.round(points2, 12))))
    if len(pts) <= 2:
        return np.asarray(pts)

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.asarray(lower[:-1] + upper[:-1])


def _region_outlines(region) -> list[np.ndarray]:
    """Closed 3D polylines (each (n, 3)) that outline a region (its wireframe)."""
    if isinstance(region, Sphere | Point):
        c, r = np.asarray(region.centre, float), _region_radius(region)
        return [_circle3(c, n, r) for n in np.eye(3)]
    if isinstance(region, Box):
        lo, hi = np.asarray(region.lo, float), np.asarray(region.hi, float)
        corner = [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [lo[0], lo[1]]]
        bottom = np.array([[x, y, lo[2]] for x, y in corner])
        top = np.array([[x, y, hi[2]] for x, y in corner])
        sides = [np.array([bottom[k], top[k]]) for k in range(4)]
        return [bottom, top, *sides]
    if isinstance(region, Disk):
        return [_circle3(region.centre, region.normal, float(region.radius))]
    if isinstance(region, Cylinder):
        c, a, r = np.asarray(region.centre, float), np.asarray(region.axis, float), float(
            region.radius)
        ends = [_circle3(c, a, r), _circle3(c + a, a, r)]
        sides = [np.array([ends[0][k], ends[1][k]]) for k in (0, 16, 32, 48)]
        return ends + sides
    raise TypeError(f"regions: cannot draw a {type(region).__name__}")


def _draw_region(ax, region, projection, gid, color, alpha, hatch=None):
    from matplotlib.patches import Circle, FancyArrowPatch, Polygon, Rectangle

    if projection == "3d":
        for line in _region_outlines(region):
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color=color, lw=1.0, gid=gid)
        return
    import matplotlib

    i, j = _PROJECTIONS[projection]
    # a translucent fill inside an opaque edge (an edge-on disk is its edge alone)
    fill = matplotlib.colors.to_rgba(color, alpha)
    style = dict(facecolor=fill, edgecolor=color, lw=1.3, hatch=hatch, gid=gid, zorder=2)
    if isinstance(region, Sphere | Point):
        c = np.asarray(region.centre, float)
        patch = Circle((c[i], c[j]), _region_radius(region), **style)
    elif isinstance(region, Box):
        lo, hi = np.asarray(region.lo, float), np.asarray(region.hi, float)
        patch = Rectangle((lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], **style)
    else:
        outline = np.concatenate(_region_outlines(region))[:, [i, j]]
        patch = Polygon(_hull(outline), closed=True, **style)
    ax.add_patch(patch)
    if isinstance(region, Disk):
        rim = np.asarray(_region_outlines(region)[0])[:, [i, j]]
        ax.plot(rim[:, 0], rim[:, 1], color=color, lw=1.4, gid=gid, zorder=3)
        c, n = np.asarray(region.centre, float), np.asarray(region.normal, float)
        tip = c + 0.8 * float(region.radius) * n
        ax.add_patch(FancyArrowPatch((c[i], c[j]), (tip[i], tip[j]), arrowstyle="-|>",
                                     mutation_scale=9, color=color, lw=1.0, gid=gid, zorder=3))


def _draw_path(ax, path: Path, projection, gid, color, labels):
    times = np.asarray(path.times, float)
    points = np.asarray(path.points, float)
    dense_t = np.linspace(times[0], times[-1], 30 * len(times))
    curve = np.asarray(path.at(dense_t))
    idx = list(_PROJECTIONS[projection])
    ax.plot(*(curve[:, k] for k in idx), color=color, lw=1.3, ls="--", gid=gid, zorder=3)
    ax.plot(*(points[:, k] for k in idx), "o", color=color, ms=5, gid=gid, zorder=4)
    if labels:
        for p, tk in zip(points, times, strict=True):
            ax.text(*(p[k] for k in idx), f" {tk:.3g} s", fontsize=7, color=color, gid=gid,
                    zorder=6)


# --- streamlines -----------------------------------------------------------------------------


def _plane_frame(plane):
    """(base, e1, e2, labels): the plane through ``base`` spanned by orthonormal e1, e2; base
    has no e1, e2 part, so that plane coordinates (u, w) are x . e1, x . e2."""
    if isinstance(plane, str):
        if plane not in _PLANES:
            raise ValueError(f"streamlines: plane must be one of {sorted(_PLANES)} or "
                             f"(origin, e1, e2), got {plane!r}")
        origin = np.zeros(3)
        e1, e2 = (np.asarray(e) for e in _PLANES[plane])
    else:
        try:
            origin, e1, e2 = (np.asarray(v, float) for v in plane)
        except (TypeError, ValueError):
            raise ValueError(f"streamlines: plane must be 'xy', 'xz', 'yz' or (origin, e1, e2) "
                             f"with three 3-vectors, got {plane!r}") from None
        if not origin.shape == e1.shape == e2.shape == (3,):
            raise ValueError("streamlines: plane (origin, e1, e2) needs three vectors of shape "
                             f"(3,), got {origin.shape}, {e1.shape}, {e2.shape}")
        if np.linalg.norm(e1) == 0:
            raise ValueError("streamlines: plane's e1 must not be zero")
        e1 = e1 / np.linalg.norm(e1)
        e2 = e2 - (e2 @ e1) * e1
        if np.linalg.norm(e2) < 1e-9:
            raise ValueError("streamlines: plane's e1 and e2 must not be parallel")
        e2 = e2 / np.linalg.norm(e2)
    base = origin - (origin @ e1) * e1 - (origin @ e2) * e2
    return base, e1, e2, (_direction_label(e1), _direction_label(e2))


def _direction_label(e) -> str:
    for k, name in enumerate("xyz"):
        if abs(abs(e[k]) - 1.0) < 1e-12:
            return f"{'-' if e[k] < 0 else ''}{name} (m)"
    return f"along ({e[0]:.2g}, {e[1]:.2g}, {e[2]:.2g}) (m)"


def _as_float64(tree):
    """Every inexact array of ``tree`` as float64 (call inside ``jax.enable_x64(True)``)."""
    return jax.tree.map(
        lambda a: jnp.asarray(a, jnp.float64) if eqx.is_inexact_array(a) else a, tree)


def _primitive_points(flow: Flow, base, e1, e2, t):
    """Per primitive (group name, k, group, 3D point where it meets the plane or its centre)."""
    n = np.cross(e1, e2)
    out = []
    for name, g in flow.groups.items():
        if isinstance(g, AbstractLinePrimitive):
            c, a, _ = (np.asarray(v, float) for v in g.line_geometry(t))
            for k in range(c.shape[0]):
                an = a[k] @ n
                p = c[k] + ((base - c[k]) @ n) / an * a[k] if abs(an) > 0.3 else c[k]
                out.append((name, k, g, p))
        elif hasattr(g, "centre"):
            c = np.asarray(evaluate(g.centre, t), float)
            for k in range(c.shape[0]):
                out.append((name, k, g, c[k]))
    return out


def _default_extent(points, e1, e2):
    if not points:
        return (-1.0, 1.0, -1.0, 1.0)
    uv = np.array([[p @ e1, p @ e2] for *_, p in points])
    lo, hi = uv.min(0), uv.max(0)
    pad = max(1.0, 0.6 * float(np.max(hi - lo)))
    return (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad)


def _check_extent(extent):
    try:
        ext = tuple(float(v) for v in extent)
    except (TypeError, ValueError):
        ext = ()
    if len(ext) != 4 or not (ext[0] < ext[1] and ext[2] < ext[3]):
        raise ValueError(f"streamlines: extent must be (u_min, u_max, w_min, w_max) with "
                         f"min < max, got {extent!r}")
    return ext


def _psi_applies(flow: Flow, n, t) -> bool:
    """Whether ``flow.stream_function`` is the plane's stream function: only uniform flow and
    unwindowed line primitives, all lines along the same axis, normal to the plane."""
    axis0 = None
    for g in flow.groups.values():
        if getattr(g, "window", None) is not None:
            return False
        if isinstance(g, Uniform):
            continue
        if not isinstance(g, AbstractLinePrimitive):
            return False
        a = np.asarray(g.line_geometry(t)[1], float)
        axis0 = a[0] if axis0 is None else axis0
        if not (np.all(np.abs(a @ n) > 1 - 1e-6) and np.all(a @ axis0 > 1 - 1e-6)):
            return False
    return True


def _line_sources(flow: Flow, t):
    """(centres (S, 3), unit axes (S, 3), fluxes (S,)) of every line source part: their stream
    functions a theta / (2 pi) are the multivalued ones."""
    cs, axes, fluxes = [], [], []
    for g in flow.groups.values():
        if isinstance(g, LineSource | SpiralVortex):
            c, a, _ = g.line_geometry(t)
            q = g.strength if isinstance(g, LineSource) else g.source_strength
            cs.append(np.asarray(c, float))
            axes.append(np.asarray(a, float))
            fluxes.append(np.asarray(evaluate(q, t), float))
    if not cs:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(cs), np.concatenate(axes), np.concatenate(fluxes)


def _source_angles(x, centres, axes):
    """The library's polar angles (S, N) of points x (N, 3) about each line source, in its
    frame (e1, e2) (cut along -e1), and the frames."""
    e1, e2 = (np.asarray(e, float) for e in _jit_frame(jnp.asarray(axes)))
    d = x[None, :, :] - centres[:, None, :]
    return np.arctan2(np.einsum("snk,sk->sn", d, e2), np.einsum("snk,sk->sn", d, e1)), e1, e2


def _cut_psi(flow64, x, t, sources, phis):
    """Stream function at x (N, 3) with each line source's branch cut turned to point away
    from angle ``phis[s]`` (so that the stagnation point there lies far from the cut).

    Returns (psi (N,), the sources' angles (S, N) on their new branches). Each source's psi
    a theta / (2 pi) changes by a multiple of its flux a: the flow's own stream function is
    used and only the branch is changed.
    """
    psi = np.asarray(_stream_grid(flow64, jnp.asarray(x), jnp.asarray(t)), float)
    centres, axes, fluxes = sources
    if fluxes.size == 0:
        return psi, np.zeros((0, x.shape[0]))
    theta, _, _ = _source_angles(x, centres, axes)
    turned = phis[:, None] + np.mod(theta - phis[:, None] + math.pi, 2 * math.pi) - math.pi
    psi = psi + np.sum(fluxes[:, None] * (turned - theta), axis=0) / (2 * math.pi)
    return psi, turned


@eqx.filter_jit
def _newton(flow64, base, e1, e2, t, p, max_step):
    """Newton steps on the in-plane velocity v(p) = 0 from points p (M, 2) (plane
    coordinates), each step at most ``max_step`` long; returns (p, v(p), dv/dp)."""

    def inplane(q):
        v = flow64.velocity(base + q[0] * e1 + q[1] * e2, t)
        return jnp.stack([jnp.sum(v * e1), jnp.sum(v * e2)])

    f_and_j = jax.vmap(lambda q: (inplane(q), jax.jacfwd(inplane)(q)))

    def body(_, p):
        f, j = f_and_j(p)
        det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
        regular = jnp.abs(det) > 1e-300
        safe = jnp.where(regular, det, 1.0)
        step = -jnp.stack([j[:, 1, 1] * f[:, 0] - j[:, 0, 1] * f[:, 1],
                           j[:, 0, 0] * f[:, 1] - j[:, 1, 0] * f[:, 0]], -1)
        step = jnp.where(regular[:, None], step / safe[:, None], 0.0)
        # far from a root Newton jumps: a step is clipped to a tenth of the picture
        length = jnp.sqrt(jnp.sum(step * step, -1, keepdims=True))
        return p + step * jnp.minimum(1.0, max_step / jnp.maximum(length, 1e-300))

    p = jax.lax.fori_loop(0, 12, body, p)
    f, j = f_and_j(p)
    return p, f, j


# compiled once per flow structure: op by op, the many small ops compile one by one
@eqx.filter_jit
def _velocity_grid(flow64, x, t):
    return flow64.velocity(x, t)


_jit_frame = jax.jit(perpendicular_frame)


@eqx.filter_jit
def _stream_grid(flow64, x, t):
    return flow64.stream_function(x, t)


def _newton_saddles(flow64, base, e1, e2, t, starts, extent, v_scale):
    """Stagnation points of the in-plane velocity from ``starts`` (M, 2) by Newton steps;
    only saddles (det J < 0: where streamlines divide) inside ``extent`` are kept.

    Returns (points (P, 2), Jacobians (P, 2, 2)) in plane coordinates.
    """
    span = max(extent[1] - extent[0], extent[3] - extent[2])
    starts = np.asarray(starts, float).reshape(-1, 2)
    if not starts.size:
        return np.zeros((0, 2)), np.zeros((0, 2, 2))
    # padded to a fixed count so that the compiled Newton is reused
    m = _MAX_CANDIDATES
    padded = np.concatenate([starts, np.repeat(starts[:1], m - len(starts), axis=0)])[:m]
    args = (jnp.asarray(v, jnp.float64) for v in (base, e1, e2, t, padded, 0.1 * span))
    p, f, jac = (np.asarray(v, float) for v in _newton(flow64, *args))
    ok = np.all(np.isfinite(f), -1) & (np.linalg.norm(f, axis=-1) < 1e-7 * v_scale)
    ok &= np.linalg.det(jac) < 0
    ok &= (p[:, 0] >= extent[0]) & (p[:, 0] <= extent[1])
    ok &= (p[:, 1] >= extent[2]) & (p[:, 1] <= extent[3])
    kept, jacs = [], []
    for q, j in zip(p[ok], jac[ok], strict=True):
        if all(np.linalg.norm(q - r) > 1e-5 * span for r in kept):
            kept.append(q)
            jacs.append(j)
    return np.asarray(kept).reshape(-1, 2), np.asarray(jacs).reshape(-1, 2, 2)


_MAX_CANDIDATES = 32


def _grid_minima(speed, max_count=_MAX_CANDIDATES):
    """Indices (i, j) of interior local minima of ``speed`` (nw, nu), lowest first."""
    s = speed
    core = s[1:-1, 1:-1]
    is_min = np.ones_like(core, bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                is_min &= core <= s[1 + di:s.shape[0] - 1 + di, 1 + dj:s.shape[1] - 1 + dj]
    i, j = np.nonzero(is_min)
    order = np.argsort(core[i, j])[:max_count]
    return i[order] + 1, j[order] + 1


class _Slice:
    """A flow sampled on a grid of a plane, in float64, with its saddle stagnation points."""

    def __init__(self, flow: Flow, plane, extent, t: float, resolution: int):
        self.base, self.e1, self.e2, self.labels = _plane_frame(plane)
        self.n = np.cross(self.e1, self.e2)
        self.t = float(t)
        self.points = _primitive_points(flow, self.base, self.e1, self.e2, self.t)
        self.extent = (_default_extent(self.points, self.e1, self.e2) if extent is None
                       else _check_extent(extent))
        u0, u1, w0, w1 = self.extent
        long_side = max(u1 - u0, w1 - w0)
        nu = max(16, round(resolution * (u1 - u0) / long_side))
        nw = max(16, round(resolution * (w1 - w0) / long_side))
        self.u, self.w = np.linspace(u0, u1, nu), np.linspace(w0, w1, nw)
        uu, ww = np.meshgrid(self.u, self.w)  # (nw, nu)
        self.x = (self.base[None, None, :] + uu[..., None] * self.e1[None, None, :]
                  + ww[..., None] * self.e2[None, None, :])
        # float64 so that Newton converges and psi contours are exact to the last digits
        with jax.enable_x64(True):
            self.flow64 = _as_float64(flow)
            v = np.asarray(_velocity_grid(self.flow64, jnp.asarray(self.x.reshape(-1, 3)),
                                          jnp.asarray(self.t)), float).reshape(self.x.shape)
            self.velocity = v
            self.vu, self.vw = v @ self.e1, v @ self.e2
            self.speed = np.linalg.norm(v, axis=-1)
        self.planar = _psi_applies(flow, self.n, self.t)
        self._psi = self._saddles = None

    @property
    def saddles(self) -> np.ndarray:
        """Saddle stagnation points (P, 2) in plane coordinates (found on first use)."""
        if self._saddles is None:
            inplane = np.hypot(self.vu, self.vw)
            i, j = _grid_minima(inplane)
            with jax.enable_x64(True):
                self._saddles = _newton_saddles(
                    self.flow64, self.base, self.e1, self.e2, self.t,
                    np.stack([self.u[j], self.w[i]], -1), self.extent,
                    float(np.percentile(inplane, 95)) or 1.0)
        return self._saddles[0]

    @property
    def saddle_jacobians(self) -> np.ndarray:
        """The in-plane velocity's Jacobians (P, 2, 2) at the saddles."""
        _ = self.saddles
        return self._saddles[1]

    def world(self, uv):
        uv = np.asarray(uv, float).reshape(-1, 2)
        return self.base[None, :] + uv[:, :1] * self.e1[None, :] + uv[:, 1:] * self.e2[None, :]

    def cell(self) -> float:
        return float(max(self.u[1] - self.u[0], self.w[1] - self.w[0]))

    def psi(self):
        """(psi on the grid (nw, nu) masked on branch cuts, psi at the saddles (P,)), with
        each line source's cut turned away from its nearest saddle."""
        if self._psi is None:
            self._psi = self._compute_psi()
        return self._psi

    def _compute_psi(self):
        with jax.enable_x64(True):
            sources = _line_sources(self.flow64, self.t)
            centres, axes, _ = sources
            phis = np.zeros(centres.shape[0])
            if self.saddles.size and centres.size:
                s3 = self.world(self.saddles)
                for k in range(centres.shape[0]):
                    nearest = s3[np.argmin(np.linalg.norm(s3 - centres[k], axis=-1))]
                    phis[k] = _source_angles(nearest[None, :], centres[k:k + 1],
                                             axes[k:k + 1])[0][0, 0]
            pts = np.concatenate([self.x.reshape(-1, 3), self.world(self.saddles)])
            psi, turned = _cut_psi(self.flow64, pts, self.t, sources, phis)
        n_grid = self.x.shape[0] * self.x.shape[1]
        grid = psi[:n_grid].reshape(self.x.shape[:2])
        mask = np.zeros(grid.shape, bool)
        for theta in turned[:, :n_grid].reshape(-1, *grid.shape):
            # where neighbours' angles differ by more than pi the cut lies between them
            jump_u = np.abs(np.diff(theta, axis=1)) > math.pi
            jump_w = np.abs(np.diff(theta, axis=0)) > math.pi
            mask[:, :-1] |= jump_u
            mask[:, 1:] |= jump_u
            mask[:-1, :] |= jump_w
            mask[1:, :] |= jump_w
        return np.ma.masked_array(grid, mask), psi[n_grid:]

    def interpolator(self):
        from scipy.interpolate import RegularGridInterpolator

        field = np.stack([self.vu, self.vw], -1)
        return RegularGridInterpolator((self.w, self.u), field, bounds_error=False,
                                       fill_value=np.nan)


def stagnation_points(flow: Flow | AbstractPrimitive, plane="xy", extent=None, t: float = 0.0,
                      *, resolution: int = 160) -> np.ndarray:
    """Saddle stagnation points of the in-plane velocity on a plane: where streamlines divide.

    Found from the grid's local minima of the in-plane speed by Newton steps on v = 0 in
    float64; only saddles (det of the in-plane Jacobian < 0) are kept, so the regularised
    zero at the centre of a source or a vortex core is not one.

    Arguments: as for :func:`streamlines`.

    Returns:
        Points (P, 3) in m, on the plane.
    """
    s = _Slice(_as_flow(flow), plane, extent, t, resolution)
    return s.world(s.saddles)


def _as_flow(flow):
    if isinstance(flow, Flow):
        return flow
    if isinstance(flow, AbstractPrimitive):
        return Flow(flow=flow)
    raise TypeError(f"streamlines: flow must be an aerodiff.Flow or a primitive, got "
                    f"{type(flow).__name__}")


def _trace(interp, start, direction, extent, ds, max_steps, avoid):
    """An in-plane streamline from ``start`` (2,) by RK4 on the unit tangent (arc length),
    forwards (direction +1) or backwards (-1), until it leaves ``extent``, stalls, or comes
    back to one of the points ``avoid`` (P, 2) (another saddle)."""

    def tangent(p):
        v = interp(p[::-1][None, :])[0]
        norm = np.hypot(*v)
        return None if not np.isfinite(norm) or norm < 1e-12 else direction * v / norm

    pts = [np.asarray(start, float)]
    previous = None
    for k in range(max_steps):
        p = pts[-1]
        k1 = tangent(p)
        k2 = None if k1 is None else tangent(p + 0.5 * ds * k1)
        k3 = None if k2 is None else tangent(p + 0.5 * ds * k2)
        k4 = None if k3 is None else tangent(p + ds * k3)
        if k4 is None or (previous is not None and k1 @ previous < 0):
            break  # stalled, or turned back: a source's or a vortex's centre
        previous = k1
        q = p + ds * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        pts.append(q)
        if not (extent[0] <= q[0] <= extent[1] and extent[2] <= q[1] <= extent[3]):
            break
        if k > 5 and avoid.size and np.min(np.linalg.norm(avoid - q, axis=-1)) < ds:
            break
        # a closed streamline (round a vortex) would be drawn again and again
        if k > 40 and np.min(np.linalg.norm(np.asarray(pts[:-30]) - q, axis=-1)) < 1.5 * ds:
            break
    return np.asarray(pts)


def _stagnation_lines(s: _Slice) -> list[np.ndarray]:
    """Polylines (each (n, 2), plane coordinates) of the streamlines through the saddles."""
    if not s.saddles.size:
        return []
    if s.planar:
        import contourpy

        psi, levels = s.psi()
        gen = contourpy.contour_generator(s.u, s.w, psi)
        near = 3.0 * s.cell()
        lines = []
        for saddle, level in zip(s.saddles, levels, strict=True):
            for seg in gen.lines(level):
                # the psi level also has streamlines elsewhere: keep those through the saddle
                if len(seg) > 1 and np.min(np.linalg.norm(seg - saddle, axis=-1)) < near:
                    lines.append(np.asarray(seg))
        return lines
    # no stream function on this plane: trace the saddles' separatrices, out along the
    # unstable eigenvector and back along the stable one
    interp = s.interpolator()
    span = max(s.extent[1] - s.extent[0], s.extent[3] - s.extent[2])
    ds = span / 500
    lines = []
    for saddle, jac in zip(s.saddles, s.saddle_jacobians, strict=True):
        values, vectors = np.linalg.eig(jac)
        for lam, vec in zip(values.real, vectors.real.T, strict=True):
            for sign in (1.0, -1.0):
                start = saddle + sign * 2 * ds * vec / np.linalg.norm(vec)
                # at most three picture widths long: a spiral would wind on and on
                line = _trace(interp, start, 1.0 if lam > 0 else -1.0, s.extent, ds, 1500,
                              s.saddles)
                lines.append(np.concatenate([saddle[None, :], line]))
    return lines


def streamlines(flow: Flow | AbstractPrimitive, plane="xy", extent=None, t: float = 0.0,
                ax=None, *, density: float = 1.2, glyphs: bool = True, stagnation: bool = True,
                psi_contours: bool = False, n_contours: int = 24, resolution: int = 160,
                cmap: str = "viridis", colorbar: bool = True, linewidth: float = 0.9,
                glyph_size: float = 0.035, labels: bool = True, title: str | None = None):
    """Streamlines of a flow on a plane, coloured by speed, with a glyph per primitive.

    Arguments:
        flow: a :class:`~aerodiff.Flow` (or a single primitive group).
        plane: ``"xy"`` (the plane of vertical line primitives), ``"xz"``, ``"yz"``, or
            ``(origin, e1, e2)``: the plane through ``origin`` spanned by ``e1`` and ``e2``
            (made orthonormal). Plane coordinates are u = x . e1, w = x . e2 (m).
        extent: (u_min, u_max, w_min, w_max) in m; default a box around the primitives.
        t: time in s (for primitives with tracks).
        ax: the Axes; default a new figure.
        density: streamline density (matplotlib's ``streamplot``).
        glyphs: draw each primitive (the paper's figure 1): a source as a circle with ``+``
            and outward arrows, a sink with ``-`` and inward arrows, a vortex as a circular
            arrow in its sense of rotation, a spiral vortex as both, a doublet as a dipole
            (``+`` and ``-`` joined along its moment), a uniform flow as an arrow in the
            upper left corner. Point primitives (3D) have dashed rims; line primitives are
            drawn where their line meets the plane.
        stagnation: draw the streamlines through the flow's saddle stagnation points in bold
            (figure 3) and mark the points. For uniform flow plus line primitives normal to
            the plane, they are the contours psi = psi(stagnation point) of
            :meth:`Flow.stream_function` in float64, with each line source's branch cut
            turned away from its nearest stagnation point (and masked); otherwise they are
            traced from the saddle along its eigenvectors.
        psi_contours: draw stream-function contours too (``n_contours`` levels; only where
            the stream function applies, see ``stagnation``).
        resolution: grid points along the longer side of ``extent``.
        cmap, colorbar, linewidth: streamline style; colour is the speed |v| (m/s).
        glyph_size: glyph radius as a fraction of the extent's longer side.
        labels: name each glyph by its group (``name[k]`` in groups of several).
        title: the Axes' title; default says the plane and the time.

    Returns:
        The Axes. Artists' gids: ``"streamlines"`` (the streamlines' LineCollection),
        ``"stagnation"`` (the bold lines, a LineCollection), ``"stagnation-points"``,
        ``"psi"`` (the contour set), and for the glyph of primitive k of group ``name`` of
        kind ``kind`` (source, sink, vortex, spiral, doublet, point-source, point-sink,
        point-doublet, uniform): ``"glyph:<kind>:<name>:<k>"`` on every part of it.
    """
    import matplotlib
    from matplotlib.collections import LineCollection

    flow = _as_flow(flow)
    s = _Slice(flow, plane, extent, t, resolution)
    ax = _axes("streamlines", ax, False, figsize=(7, 6))
    vmax = float(np.percentile(s.speed, 98)) or 1.0
    norm = matplotlib.colors.Normalize(vmin=0.0, vmax=vmax)
    stream = ax.streamplot(s.u, s.w, s.vu, s.vw, color=s.speed, cmap=cmap, norm=norm,
                           density=density, linewidth=linewidth, arrowsize=0.8, zorder=2)
    stream.lines.set_gid("streamlines")
    stream.arrows.set_gid("streamline-arrows")
    if colorbar:
        ax.figure.colorbar(stream.lines, ax=ax, label="speed |v| (m/s)", shrink=0.85)
    if psi_contours and s.planar:
        psi, _ = s.psi()
        lo, hi = np.percentile(psi.compressed(), [2, 98]) if psi.count() else (0.0, 1.0)
        if hi > lo:
            cs = ax.contour(s.u, s.w, psi, levels=np.linspace(lo, hi, n_contours),
                            colors="0.45", linewidths=0.6, zorder=3)
            cs.set_gid("psi")
    if stagnation and s.saddles.size:
        lines = _stagnation_lines(s)
        ax.add_collection(LineCollection(lines, colors="k", linewidths=2.4, zorder=4,
                                         gid="stagnation", capstyle="round"))
        ax.plot(s.saddles[:, 0], s.saddles[:, 1], "o", ms=5, mfc="white", mec="k", mew=1.2,
                zorder=6, gid="stagnation-points", label="stagnation point")
    if glyphs:
        _draw_glyphs(ax, flow, s, glyph_size, labels)
    u0, u1, w0, w1 = s.extent
    ax.set_xlim(u0, u1)
    ax.set_ylim(w0, w1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(s.labels[0])
    ax.set_ylabel(s.labels[1])
    if title is None:
        where = plane if isinstance(plane, str) else "plane"
        title = f"streamlines ({where}), t = {s.t:.3g} s"
    ax.set_title(title)
    return ax


_GLYPH_COLOURS = {"source": "tab:red", "sink": "tab:blue", "vortex": "indigo",
                  "spiral": "indigo", "doublet": "darkgreen", "uniform": "k", "other": "0.3"}


def _glyph_kind(g, k, t) -> str:
    if isinstance(g, LineSource | PointSource):
        kind = "source" if float(np.asarray(evaluate(g.strength, t))[k]) >= 0 else "sink"
    elif isinstance(g, LineVortex):
        kind = "vortex"
    elif isinstance(g, SpiralVortex):
        kind = "spiral"
    elif isinstance(g, LineDoublet | PointDoublet):
        kind = "doublet"
    else:
        kind = "other"
    return f"point-{kind}" if isinstance(g, PointSource | PointDoublet) else kind


def _draw_glyphs(ax, flow: Flow, s: _Slice, size: float, labels: bool):
    u0, u1, w0, w1 = s.extent
    r = size * max(u1 - u0, w1 - w0)
    corner = 0
    for name, g in flow.groups.items():
        if isinstance(g, Uniform):
            _uniform_glyph(ax, name, np.asarray(evaluate(g.velocity, s.t), float), s, r, corner)
            corner += 1
    for name, k, g, p in s.points:
        uv = np.array([p @ s.e1, p @ s.e2])
        if not (u0 <= uv[0] <= u1 and w0 <= uv[1] <= w1):
            continue
        kind = _glyph_kind(g, k, s.t)
        gid = f"glyph:{kind}:{name}:{k}"
        base_kind = kind.removeprefix("point-")
        colour = _GLYPH_COLOURS[base_kind]
        dashed = kind.startswith("point-")
        if base_kind in ("source", "sink"):
            _source_glyph(ax, uv, r, base_kind == "source", colour, gid, dashed)
        elif base_kind in ("vortex", "spiral"):
            b = float(np.asarray(evaluate(g.strength, s.t))[k])
            axis = np.asarray(g.line_geometry(s.t)[1], float)[k]
            turn = b * (axis @ s.n)  # > 0: counter-clockwise as seen in the picture
            sign = None
            if base_kind == "spiral":
                sign = float(np.asarray(evaluate(g.source_strength, s.t))[k]) >= 0
            _vortex_glyph(ax, uv, r, turn >= 0, colour, gid, sign)
        elif base_kind == "doublet":
            m = np.asarray(evaluate(g.moment, s.t), float)[k]
            _doublet_glyph(ax, uv, r, np.array([m @ s.e1, m @ s.e2]), colour, gid, dashed)
        else:
            ax.plot(*uv, "*", ms=10, color=colour, gid=gid, zorder=6)
        if labels:
            text = name if g.size == 1 else f"{name}[{k}]"
            ax.text(uv[0] + 1.3 * r, uv[1] + 1.3 * r, text, fontsize=7, color=colour, gid=gid,
                    zorder=7, clip_on=True)


def _patch(ax, patch, gid):
    patch.set_gid(gid)
    patch.set_zorder(6)
    ax.add_patch(patch)


def _arrow(ax, a, b, colour, gid, scale=8):
    from matplotlib.patches import FancyArrowPatch

    _patch(ax, FancyArrowPatch(tuple(a), tuple(b), arrowstyle="-|>", mutation_scale=scale,
                               color=colour, lw=1.1, shrinkA=0, shrinkB=0), gid)


def _sign_disk(ax, centre, r, plus, colour, gid, dashed):
    from matplotlib.patches import Circle

    _patch(ax, Circle(tuple(centre), r, facecolor="white", edgecolor=colour, lw=1.4,
                      ls="--" if dashed else "-"), gid)
    ax.text(centre[0], centre[1], "+" if plus else "\u2212", ha="center", va="center",
            color=colour, fontsize=9, fontweight="bold", gid=gid, zorder=7)


def _source_glyph(ax, uv, r, outward, colour, gid, dashed):
    _sign_disk(ax, uv, r, outward, colour, gid, dashed)
    for phi in np.arange(8) * math.pi / 4 + math.pi / 8:
        d = np.array([math.cos(phi), math.sin(phi)])
        near, far = uv + 1.25 * r * d, uv + 2.1 * r * d
        _arrow(ax, near if outward else far, far if outward else near, colour, gid, 6)


def _vortex_glyph(ax, uv, r, counter_clockwise, colour, gid, source_sign=None):
    from matplotlib.patches import FancyArrowPatch
    from matplotlib.path import Path as MplPath

    phi = np.linspace(0.35, 2 * math.pi - 0.35, 40)
    if not counter_clockwise:
        phi = phi[::-1]
    arc = uv[None, :] + 1.4 * r * np.stack([np.cos(phi), np.sin(phi)], -1)
    _patch(ax, FancyArrowPatch(path=MplPath(arc), arrowstyle="-|>", mutation_scale=11,
                               color=colour, lw=1.6), gid)
    if source_sign is None:
        ax.plot(*uv, "o", ms=3, color=colour, gid=gid, zorder=7)
    else:
        ax.text(uv[0], uv[1], "+" if source_sign else "\u2212", ha="center", va="center",
                color=colour, fontsize=9, fontweight="bold", gid=gid, zorder=7)


def _doublet_glyph(ax, uv, r, m, colour, gid, dashed):
    norm = np.hypot(*m)
    d = m / norm if norm > 0 else np.array([1.0, 0.0])
    # a doublet is a source and a sink merged along -m and +m: the flow between them runs
    # along m, from the + side to the - side
    plus, minus = uv - 1.1 * r * d, uv + 1.1 * r * d
    _sign_disk(ax, plus, 0.6 * r, True, colour, gid, dashed)
    _sign_disk(ax, minus, 0.6 * r, False, colour, gid, dashed)
    _arrow(ax, plus + 0.6 * r * d, minus - 0.6 * r * d, colour, gid, 6)


def _uniform_glyph(ax, name, velocity, s: _Slice, r, slot):
    u0, w1 = s.extent[0], s.extent[3]
    gid = f"glyph:uniform:{name}:0"
    vin = np.array([velocity @ s.e1, velocity @ s.e2])
    speed = float(np.hypot(*vin))
    anchor = np.array([u0 + 3.0 * r, w1 - (2.5 + 3.2 * slot) * r])
    if speed > 1e-9 * max(1.0, float(np.linalg.norm(velocity))):
        d = vin / speed
        _arrow(ax, anchor - 1.6 * r * d, anchor + 1.6 * r * d, "k", gid, 12)
    else:
        from matplotlib.patches import Circle

        # across the plane: a dot (towards the viewer) or a cross (away)
        _patch(ax, Circle(tuple(anchor), 0.8 * r, facecolor="white", edgecolor="k", lw=1.3),
               gid)
        ax.plot(*anchor, "." if velocity @ s.n > 0 else "x", color="k", ms=6, gid=gid,
                zorder=7)
    ax.text(anchor[0] + 2.0 * r, anchor[1], f"{name}: {speed:.3g} m/s", fontsize=7,
            va="center", gid=gid, zorder=7,
            bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.7))


# --- leaves ----------------------------------------------------------------------------------


def _triangles(fn: str, traj, group, triangles, n_verts):
    from .scene import Scene

    if isinstance(triangles, Scene):
        triangles = triangles.bodies.get(group)
    if isinstance(triangles, Leaves):
        triangles = triangles.triangles
    if triangles is None:
        if n_verts != 7:
            raise ValueError(f"{fn}: leaves of {n_verts} vertices need their triangles "
                             "(triangles=scene, a Leaves group or a (T, 3) index array)")
        triangles = leaf_template()[1]
    tris = np.asarray(triangles, int)
    if tris.ndim != 2 or tris.shape[1] != 3 or tris.min() < 0 or tris.max() >= n_verts:
        raise ValueError(f"{fn}: triangles must be (T, 3) vertex indices in [0, {n_verts}), "
                         f"got shape {tris.shape}")
    return tris


def _leaf_positions(fn: str, traj, group) -> np.ndarray:
    pos = np.asarray(traj[group].positions, float)
    if pos.ndim != 4:
        raise ValueError(f"{fn}: {group!r} is not a group of leaves (positions of shape "
                         f"(F, L, V, 3)), got positions of shape {pos.shape}")
    return pos


def _leaf_polygons(pos, tris, base_rgb, *, light=_LIGHT, ambient=0.35, scale=1.0):
    """Triangles (L*T, 3, 3) of leaves at vertex positions ``pos`` (L, V, 3) and their face
    colours (L*T, 4): ``base_rgb`` times ambient + (1 - ambient) |n . light| (two-sided)."""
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


def _add_leaf_collection(ax, verts, face, projection, gid, edge_rgb):
    """One collection of shaded triangles; 2D views painted back to front."""
    edge = np.concatenate([np.asarray(edge_rgb)[:3], [1.0]])
    if projection == "3d":
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        coll = Poly3DCollection(verts, facecolors=face, edgecolors=edge, linewidths=0.25)
        coll.set_gid(gid)
        ax.add_collection3d(coll)
        return coll
    from matplotlib.collections import PolyCollection

    i, j = _PROJECTIONS[projection]
    towards_viewer = np.cross(np.eye(3)[i], np.eye(3)[j])
    order = np.argsort(verts.mean(axis=1) @ towards_viewer)  # far first
    coll = PolyCollection(verts[order][:, :, [i, j]], facecolors=face[order],
                          edgecolors=edge, linewidths=0.25, zorder=4)
    coll.set_gid(gid)
    ax.add_collection(coll)
    return coll


def _frame_indices(fn: str, frames, n_frames: int, default: int) -> list[int]:
    if frames is None:
        frames = min(default, n_frames)
    if isinstance(frames, int | np.integer):
        if frames < 1:
            raise ValueError(f"{fn}: frames must be a positive count, got {frames}")
        return sorted(set(np.round(np.linspace(0, n_frames - 1, int(frames))).astype(int)))
    out = []
    for f in frames:
        f = int(f)
        if not -n_frames <= f < n_frames:
            raise ValueError(f"{fn}: frame {f} out of range for {n_frames} frames")
        out.append(f % n_frames)
    return out


def _equal_3d(ax, points):
    """Limits around ``points`` (N, 3) with one scale on all three axes."""
    points = points[np.all(np.isfinite(points), axis=-1)]
    if not points.size:
        return
    lo, hi = points.min(0), points.max(0)
    pad = 0.05 * max(float(np.max(hi - lo)), 0.2)
    lo, hi = lo - pad, hi + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))


def leaves(traj: Trajectory, group: str = "leaves", frames=None, ax=None, *,
           projection: str = "3d", triangles=None, scale: float = 1.0, light=_LIGHT,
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
            (T, 3) vertex indices; default the paper's six-triangle leaf for 7 vertices.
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
    import matplotlib

    _check_projection("leaves", projection)
    _check_trajectory("leaves", traj)
    pos = _leaf_positions("leaves", traj, group)
    tris = _triangles("leaves", traj, group, triangles, pos.shape[2])
    idx = _frame_indices("leaves", frames, pos.shape[0], 6)
    ax = _axes("leaves", ax, projection == "3d", figsize=(8, 4))
    times = np.asarray(traj.times, float)
    for n, f in enumerate(idx):
        if color is not None:
            rgb = np.asarray(matplotlib.colors.to_rgba(color))
        else:
            rgb = np.asarray(matplotlib.colormaps[cmap](0.1 + 0.8 * n / max(len(idx) - 1, 1)))
        verts, face = _leaf_polygons(pos[f], tris, rgb, light=light, ambient=ambient,
                                     scale=scale)
        _add_leaf_collection(ax, verts, face, projection, f"leaves:{group}:frame:{f}",
                             0.45 * rgb)
    centroids = np.asarray(traj[group].centroids, float)
    axes_idx = _PROJECTIONS[projection]
    if paths:
        for b in range(centroids.shape[1]):
            ax.plot(*(centroids[:, b, i] for i in axes_idx), color="0.55", lw=0.5,
                    alpha=0.8, zorder=1, gid=f"path:{group}:{b}")
    _draw_ground(ax, ground, projection, centroids)
    _label_axes(ax, projection)
    if projection == "3d":
        _equal_3d(ax, pos[idx].reshape(-1, 3))
    else:
        ax.autoscale_view()
    if title is None:
        shown = ", ".join(f"{times[f]:.2g}" for f in idx)
        title = f"{group}: {pos.shape[1]} leaves at t = {shown} s"
    ax.set_title(title)
    return ax


# --- solves ----------------------------------------------------------------------------------


def history(result, ax=None, *, title: str | None = None):
    """A solve's progress: the loss per iteration (log scale, left) and the fraction of bodies
    meeting each target (right).

    Arguments:
        result: a :class:`~aerodiff.DesignResult` (or its ``history`` list).
        ax: the Axes for the loss; the fractions go on a twin Axes (``ax.twinx()``).
        title: the Axes' title; default the outcome.

    Returns:
        The loss Axes. Lines' gids: ``"loss"``, ``"best_loss"``, and ``"met:<i>"`` for target
        i on the twin Axes.
    """
    rows = list(getattr(result, "history", result))
    report = getattr(result, "report", None)
    ax = _axes("history", ax, False, figsize=(7, 4))
    steps = np.array([h["step"] for h in rows], float)
    loss = np.array([h["loss"] for h in rows], float)
    best = np.array([h.get("best_loss", np.nan) for h in rows], float)
    finite = np.array([h.get("finite", True) for h in rows], bool) & np.isfinite(loss)
    positive = loss[finite & (loss > 0)]
    floor = 0.1 * float(positive.min()) if positive.size else 1e-12
    ax.set_yscale("log")
    handles = ax.plot(steps[finite], np.maximum(loss[finite], floor), "o-", color="k", ms=3,
                      lw=1.2, label="loss", gid="loss")
    if np.isfinite(best).any():
        ok = np.isfinite(best)
        handles += ax.plot(steps[ok], np.maximum(best[ok], floor), "--", color="0.5", lw=1.0,
                           label="best so far", gid="best_loss")
    if (~finite).any():
        top = float(np.max(loss[finite])) if finite.any() else 1.0
        handles += ax.plot(steps[~finite], np.full((~finite).sum(), top), "x", color="tab:red",
                           label="non-finite", gid="nonfinite")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss (0.5 sum of squared residuals)")
    twin = ax.twinx()
    met = [h.get("met", []) for h in rows]
    n_targets = max((len(m) for m in met), default=0)
    colours = [f"C{i % 10}" for i in range(n_targets)]
    for i in range(n_targets):
        total = report[i]["total"] if report else max(max(m[i] for m in met), 1)
        label = report[i]["target"] if report else f"target {i}"
        frac = np.array([m[i] / total if total else 0.0 for m in met])
        handles += twin.step(steps, frac, where="post", color=colours[i], lw=1.4, alpha=0.8,
                             label=f"met: {label}", gid=f"met:{i}")
    twin.set_ylim(-0.03, 1.03)
    twin.set_ylabel("fraction of bodies meeting each target")
    if not rows:
        ax.text(0.5, 0.5, "no iterations", transform=ax.transAxes, ha="center")
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize="small", framealpha=0.8)
    if title is None:
        outcome = getattr(result, "result", None)
        title = f"solve: {len(rows)} iterations" + (f", {outcome.name}" if outcome else "")
    ax.set_title(title)
    return ax


def _met_text(rows, group) -> str:
    rows = [r for r in rows or [] if r.get("bodies", group) == group]
    return ", ".join(f"{r['met']}/{r['total']}" for r in rows) or "-"


def before_after(result, group: str, *, projection: str = "xz", targets=None, ax=None,
                 ground: float | Ground | None = 0.0, **kwargs):
    """The initial and the solved design's trajectories side by side, on the same scale, with
    the targets (or any regions) drawn.

    Arguments:
        result: a :class:`~aerodiff.DesignResult`.
        group: the body group to draw.
        projection: as for :func:`trajectories`.
        targets: the solve's targets and/or regions to draw (see :func:`regions`).
        ax: two Axes (before, after); default a new figure.
        ground: as for :func:`trajectories`.
        kwargs: further options of :func:`trajectories`.

    Returns:
        The Figure.
    """
    _check_projection("before_after", projection)
    three_d = projection == "3d"
    if ax is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(12, 4.8), layout="constrained")
        if three_d:
            axes = [fig.add_subplot(1, 2, k + 1, projection="3d") for k in range(2)]
        else:
            axes = list(fig.subplots(1, 2))
    else:
        axes = list(ax)
        if len(axes) != 2:
            raise ValueError(f"before_after: ax must be two Axes (before, after), got "
                             f"{len(axes)}")
        fig = axes[0].figure
    pairs = ((result.initial_trajectory, "before", getattr(result, "initial_report", None)),
             (result.trajectory, "after", getattr(result, "report", None)))
    for a, (traj, when, rows) in zip(axes, pairs, strict=True):
        trajectories(traj, group, ax=a, projection=projection, ground=ground, targets=targets,
                     title=f"{when}: targets met {_met_text(rows, group)}",
                     legend=when == "before", **kwargs)
    # one scale for both: the union of their limits
    getters = ["get_xlim", "get_ylim"] + (["get_zlim"] if three_d else [])
    for get in getters:
        lims = np.array([getattr(a, get)() for a in axes])
        lim = (lims[:, 0].min(), lims[:, 1].max())
        for a in axes:
            getattr(a, get.replace("get", "set"))(*lim)
    if not three_d:
        for a in axes:
            a.set_aspect("equal", adjustable="box")  # the limits stay, the boxes fit them
    return fig


# --- animation -------------------------------------------------------------------------------


def _ffmpeg_exe() -> str:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RuntimeError(
            "animate: writing MP4 needs ffmpeg; pip install imageio-ffmpeg (or "
            "pip install 'aerodiff[video]'), or write a .gif instead"
        ) from None
    return imageio_ffmpeg.get_ffmpeg_exe()


class _Progress:
    """A text progress bar on stderr."""

    def __init__(self, label: str, total: int, enabled: bool, width: int = 30):
        self.label, self.total, self.enabled, self.width = label, total, enabled, width

    def update(self, done: int):
        if not self.enabled:
            return
        filled = round(self.width * done / max(self.total, 1))
        bar = "#" * filled + "-" * (self.width - filled)
        end = "\n" if done >= self.total else ""
        sys.stderr.write(f"\r{self.label} [{bar}] {done}/{self.total} frames{end}")
        sys.stderr.flush()


def _resample(times, values, at):
    """values (F, ...) linearly interpolated at times ``at`` (N,) -> (N, ...)."""
    if times.shape[0] == 1:
        return np.repeat(values[:1], len(at), axis=0)
    i = np.clip(np.searchsorted(times, at, side="right") - 1, 0, times.shape[0] - 2)
    u = np.clip((at - times[i]) / (times[i + 1] - times[i]), 0.0, 1.0)
    u = u.reshape(u.shape + (1,) * (values.ndim - 1))
    return values[i] + u * (values[i + 1] - values[i])


def animate(traj: Trajectory, group: str, path, *, fps: float = 24, frames=None,
            size=(6, 4), dpi: int = 100, projection: str = "3d", progress: bool = True,
            triangles=None, scale: float = 1.0, trail: bool = True, targets=None,
            ground: float | Ground | None = 0.0, color="tab:orange",
            light=_LIGHT) -> pathlib.Path:
    """Write an animation of a body group: a GIF (pillow) or an MP4 (ffmpeg).

    Arguments:
        traj: a :class:`~aerodiff.Trajectory`.
        group: the body group; leaves are drawn as shaded triangles, particles as dots.
        path: the file to write, ending in ``.gif`` or ``.mp4``. MP4 needs an ffmpeg: the
            one of the ``imageio-ffmpeg`` package (``pip install imageio-ffmpeg``).
        fps: frames per second of the animation.
        frames: None (every saved frame), a number of frames (the run resampled evenly in
            time, positions interpolated linearly), or a sequence of saved frame indices.
        size: (width, height) in inches; ``dpi``: pixels per inch (MP4 sizes are rounded to
            even pixels).
        projection: ``"3d"`` or a view ``"xz"``, ``"xy"``, ``"yz"``.
        progress: show a progress bar on stderr.
        triangles, scale, light: the leaves' mesh and drawing, as for :func:`leaves`.
        trail: draw each body's path up to the current time.
        targets: targets and/or regions to draw (see :func:`regions`).
        ground: as for :func:`trajectories`.
        color: the bodies' colour.

    Returns:
        The path written (a :class:`pathlib.Path`).
    """
    import matplotlib
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    _check_projection("animate", projection)
    _check_trajectory("animate", traj)
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"animate: path must end in .gif or .mp4, got {str(path)!r}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"animate: fps must be positive, got {fps!r}")
    exe = _ffmpeg_exe() if suffix == ".mp4" else None
    body = traj[group]
    times = np.asarray(traj.times, float)
    pos = np.asarray(body.positions, float)
    cen = np.asarray(body.centroids, float)
    is_leaves = pos.ndim == 4
    tris = _triangles("animate", traj, group, triangles, pos.shape[2]) if is_leaves else None
    if frames is None or isinstance(frames, Sequence | np.ndarray):
        idx = np.arange(times.shape[0]) if frames is None else np.asarray(
            _frame_indices("animate", frames, times.shape[0], 0))
        at, pos_f, cen_f = times[idx], pos[idx], cen[idx]
    else:
        count = int(frames)
        if count < 1:
            raise ValueError(f"animate: frames must be a positive count, got {frames!r}")
        at = np.linspace(times[0], times[-1], count)
        pos_f, cen_f = _resample(times, pos, at), _resample(times, cen, at)

    w_px, h_px = (2 * max(1, round(v * dpi / 2)) for v in size)
    fig = Figure(figsize=(w_px / dpi, h_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    three_d = projection == "3d"
    ax = fig.add_subplot(projection="3d") if three_d else fig.add_subplot()
    idx3 = _PROJECTIONS[projection]
    everything = pos.reshape(-1, 3)
    _draw_ground(ax, ground, projection, everything)
    if targets is not None:
        regions(targets, ax, projection=projection, labels=False)
    _label_axes(ax, projection)
    if three_d:
        _equal_3d(ax, everything)
    else:
        finite = everything[np.all(np.isfinite(everything), axis=-1)]
        lo, hi = finite.min(0), finite.max(0)
        pad = 0.05 * max(float(np.max(hi - lo)), 0.2)
        ax.set_xlim(lo[idx3[0]] - pad, hi[idx3[0]] + pad)
        ax.set_ylim(lo[idx3[1]] - pad, hi[idx3[1]] + pad)
        ax.set_aspect("equal", adjustable="box")  # the limits stay fixed over the frames
    title = ax.set_title(f"{group}: t = {at[-1]:.3f} s  ({len(at)}/{len(at)})")
    fig.tight_layout()  # after the title: room for it
    rgb = np.asarray(matplotlib.colors.to_rgba(color))
    trails = ([ax.plot(*([] for _ in idx3), color="0.5", lw=0.6)[0]
               for _ in range(cen.shape[1])] if trail else [])
    drawn = []

    def draw(n):
        for artist in drawn:
            artist.remove()
        drawn.clear()
        if is_leaves:
            verts, face = _leaf_polygons(pos_f[n], tris, rgb, light=light, scale=scale)
            drawn.append(_add_leaf_collection(ax, verts, face, projection, f"frame:{n}",
                                              0.45 * rgb))
        else:
            drawn.append(ax.scatter(*(pos_f[n][:, i] for i in idx3), s=8, color=color))
        for b, line in enumerate(trails):
            seg = cen_f[: n + 1, b]
            if three_d:
                line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
            else:
                line.set_data(seg[:, idx3[0]], seg[:, idx3[1]])
        # the frame number makes every frame differ: GIF writers merge identical frames
        title.set_text(f"{group}: t = {at[n]:.3f} s  ({n + 1}/{len(at)})")

    if exe is None:
        writer = PillowWriter(fps=fps)
        context = matplotlib.rc_context()
    else:
        writer = FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
        context = matplotlib.rc_context({"animation.ffmpeg_path": exe})
    bar = _Progress(f"animate {path.name}", len(at), progress)
    path.parent.mkdir(parents=True, exist_ok=True)
    with context, writer.saving(fig, str(path), dpi):
        for n in range(len(at)):
            draw(n)
            writer.grab_frame()
            bar.update(n + 1)
    return path
