"""Regions and the targets that use them, drawn as outlines: disks, boxes, spheres, points,
cylinders, and paths through key points; solid obstacles as their cross-sections."""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np

from .._numerics import perpendicular_frame
from ..design import AbstractTarget, Avoid, Capture, Keyframe, Land, Orient, Path, Velocity
from ..geometry import AbstractRegion, Box, Cylinder, Disk, Point, Sphere
from ..obstacles import AbstractObstacle
from ._axes import PROJECTIONS, axes_for, check_projection

_TARGET_COLOURS = {"Keyframe": "tab:green", "Capture": "tab:purple", "Avoid": "tab:red",
                   "Path": "tab:blue", "Land": "tab:brown"}
OBSTACLE_COLOUR = "0.35"
# grid points per side of an obstacle's cross-section (its signed distance's zero contour)
_SECTION_GRID = 160


def regions(items, ax=None, *, projection: str = "xz", color=None, alpha: float = 0.2,
            labels: bool = True, rigs=None):
    """Draw regions and the targets that use them.

    Arguments:
        items: a region (:class:`~aerodiff.Box`, :class:`~aerodiff.Sphere`,
            :class:`~aerodiff.Point`, :class:`~aerodiff.Disk`, :class:`~aerodiff.Cylinder`),
            a target (:class:`~aerodiff.Keyframe`, :class:`~aerodiff.Capture`,
            :class:`~aerodiff.Avoid`, :class:`~aerodiff.Land`: its region;
            :class:`~aerodiff.Path`: a polyline or the spline through its key points, marked
            with their times, each in a circle of the path's tolerance;
            :class:`~aerodiff.Orient` and :class:`~aerodiff.Velocity`, which have no place,
            draw nothing), an obstacle (:class:`~aerodiff.Bin`, ...), a sequence of
            these, or a dict of named ones (``scene.obstacles``).
        ax: the Axes (3D for ``projection="3d"``); default a new figure.
        projection: as for :func:`trajectories`.
        color: one colour for all; default by kind (keyframes green, captures purple,
            avoided regions a light red, paths blue, landing regions brown).
        alpha: fill opacity of the regions (an avoided region's is a third of it).
        labels: write each target's name (or its kind, and a Keyframe's time) beside it.
        rigs: the scene's rigs (``scene.rigs``), where a Capture names one: its mouth is
            drawn where the rig puts it at the deadline.

    What each is drawn as: a :class:`~aerodiff.Capture` through a :class:`~aerodiff.Disk`
    as a bin: its mouth's rim in bold, an arrow along the normal (the side bodies enter
    from) and a dashed sketch of the bin behind the mouth (down to z = 0 for a mouth facing
    up, else one diameter deep). An :class:`~aerodiff.Avoid` region lightly, with a dotted
    edge and no name: a "keep out" zone, not the object itself. Other disks as their
    projected outline (an ellipse, or a line seen edge on) with the normal's arrow; boxes
    as rectangles, spheres and points (their tolerance) as circles, cylinders as their
    projected outline. In 3D: wireframes. An obstacle as a solid grey cross-section: the
    zero contour of its signed distance on the plane of the view through the middle of the
    solid (a bin's wall and floor as a U); in 3D, its three middle sections as lines.

    Each item's first artist carries a legend label (the target's name and what it is, e.g.
    ``"mouth (bin)"``; ``"keep out"`` once for all the Avoid regions), so ``ax.legend()``
    lists them.

    Returns:
        The Axes. Item ``i``'s artists carry the gid ``"region:<i>:<kind>"``; a Capture's
        bin sketch ``"region:<i>:Capture:bin"``, a Path's tolerance circles
        ``"region:<i>:Path:tolerance"``.
    """
    check_projection("regions", projection)
    three_d = projection == "3d"
    ax = axes_for("regions", ax, three_d)
    if isinstance(items, AbstractRegion | AbstractTarget):
        items = [items]
    names: list[str | None] = [None] * len(items)
    if isinstance(items, dict):
        names, items = list(items), list(items.values())
    avoid_labelled = False
    for i, item in enumerate(items):
        if isinstance(item, AbstractObstacle):
            name = names[i] or type(item).__name__
            draw_obstacle(ax, item, projection, f"region:{i}:obstacle", color or OBSTACLE_COLOUR,
                           min(1.0, 3 * alpha), legend=f"{name} (obstacle)")
            extent = item.extent()
            if labels and extent is not None:
                lo, hi = extent
                top = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2]])
                _label(ax, top, projection, name, color=color or OBSTACLE_COLOUR,
                       gid=f"region:{i}:obstacle")
            continue
        if isinstance(item, Path):
            _draw_path(ax, item, projection, f"region:{i}:Path",
                       color or _TARGET_COLOURS["Path"], labels)
            continue
        if isinstance(item, Orient | Velocity):
            continue  # a leaf's facing or a body's speed at a time: no place to draw
        if isinstance(item, Keyframe | Capture | Avoid | Land):
            region, kind = item.region, type(item).__name__
            text = _target_text(item)
        elif isinstance(item, AbstractRegion):
            region, kind, text = item, type(item).__name__, type(item).__name__
        else:
            raise TypeError(f"regions: items[{i}] must be a region or a target, "
                            f"got {type(item).__name__}")
        c = color or _TARGET_COLOURS.get(kind, "tab:green")
        gid = f"region:{i}:{kind}"
        if isinstance(item, Avoid) and item.rig is not None:
            continue  # a zone that moves with a rig has no one place to draw
        if isinstance(item, Avoid):
            legend = "_nolegend_" if avoid_labelled else "keep out"
            avoid_labelled = True
            _draw_region(ax, region, projection, gid, c, alpha / 3, legend=legend,
                         edge=dict(ls=":", lw=0.9))
            continue  # no name in place: the legend says what the light zones are
        mouth = item.mouth(rigs) if isinstance(item, Capture) else None
        bin_mouth = mouth is not None
        legend = f"{text} (bin)" if bin_mouth else text
        # a solid Bin is drawn as the scene's obstacle: its target is the mouth alone
        drawn = region if mouth is None else mouth
        _draw_region(ax, drawn, projection, gid, c, alpha, legend=legend,
                     edge=dict(lw=2.2) if bin_mouth else None)
        if mouth is not None and isinstance(region, Disk):
            _draw_bin(ax, mouth, projection, f"{gid}:bin", c)  # where a rig put the mouth
        region = drawn
        if labels:
            _label(ax, _region_anchor(region), projection, text, color=c, gid=gid)
    return ax


def _target_text(item) -> str:
    """A target's name in the picture; a Keyframe's with its time, a Land's with its own."""
    name = item.name or type(item).__name__.lower()
    if isinstance(item, Land):
        return f"{name} by t = {item.by:g} s"
    return f"{name} at t = {item.time:g} s" if isinstance(item, Keyframe) else name


def _bin_depth(region: Disk) -> float:
    """How deep the bin behind a mouth is sketched: down to z = 0 for a mouth facing up
    (its normal within 60 degrees of +z), else one diameter."""
    n, c = np.asarray(region.normal, float), np.asarray(region.centre, float)
    if n[2] > 0.5 and c[2] > 0:
        return float(c[2] / n[2])
    return 2.0 * float(region.radius)


def _draw_bin(ax, region: Disk, projection, gid, color):
    """A dashed sketch of the bin behind the mouth ``region``: the cylinder from the mouth
    back along -normal."""
    n = np.asarray(region.normal, float)
    n = n / np.linalg.norm(n)
    depth = _bin_depth(region)
    bottom = np.asarray(region.centre, float) - depth * n
    outlines = _region_outlines(Cylinder(centre=bottom, axis=depth * n,
                                         radius=float(region.radius)))
    style: dict[str, Any] = dict(color=color, lw=1.0, ls="--", alpha=0.8)
    if projection == "3d":
        for line in outlines:
            ax.plot(line[:, 0], line[:, 1], line[:, 2], gid=gid, **style)
        return
    from matplotlib.patches import Polygon

    i, j = PROJECTIONS[projection]
    hull = _hull(np.concatenate(outlines)[:, [i, j]])
    ax.add_patch(Polygon(hull, closed=True, fill=False, edgecolor=color, lw=1.0, ls="--",
                         alpha=0.8, gid=gid, zorder=2))


def _label(ax, point: np.ndarray, projection: str, text: str, **style) -> None:
    """``text`` centred above ``point`` (3,) in the view."""
    style = dict(fontsize=7, ha="center", va="bottom", zorder=6) | style
    if projection == "3d":
        ax.text(float(point[0]), float(point[1]), float(point[2]), text, **style)
    else:
        i, j = PROJECTIONS[projection]
        ax.text(float(point[i]), float(point[j]), text, **style)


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
        c, a = np.asarray(region.centre, float), np.asarray(region.axis, float)
        r = float(region.radius)
        ends = [_circle3(c, a, r), _circle3(c + a, a, r)]
        sides = [np.array([ends[0][k], ends[1][k]]) for k in (0, 16, 32, 48)]
        return ends + sides
    raise TypeError(f"regions: cannot draw a {type(region).__name__}")


def _draw_region(ax, region, projection, gid, color, alpha, legend="_nolegend_", edge=None):
    edge = dict(lw=1.3) | (edge or {})
    if projection == "3d":
        for k, line in enumerate(_region_outlines(region)):
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color=color, lw=edge["lw"] * 0.8,
                    ls=edge.get("ls", "-"), gid=gid,
                    label=legend if k == 0 else "_nolegend_")
        return
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Circle, Polygon, Rectangle

    i, j = PROJECTIONS[projection]
    # a translucent fill inside an opaque edge (an edge-on disk is its edge alone)
    style: dict[str, Any] = dict(facecolor=to_rgba(color, alpha), edgecolor=color, gid=gid,
                                 zorder=2, label=legend) | edge
    if isinstance(region, Sphere | Point):
        c = np.asarray(region.centre, float)
        patch = Circle((float(c[i]), float(c[j])), _region_radius(region), **style)
    elif isinstance(region, Box):
        lo, hi = np.asarray(region.lo, float), np.asarray(region.hi, float)
        patch = Rectangle((float(lo[i]), float(lo[j])), float(hi[i] - lo[i]),
                          float(hi[j] - lo[j]), **style)
    else:
        outline = np.concatenate(_region_outlines(region))[:, [i, j]]
        patch = Polygon(_hull(outline), closed=True, **style)
    ax.add_patch(patch)
    if isinstance(region, Disk):
        _disk_rim_and_normal(ax, region, (i, j), gid, color, edge["lw"] + 0.1)


def _disk_rim_and_normal(ax, region: Disk, idx, gid, color, lw=1.4):
    from matplotlib.patches import FancyArrowPatch

    i, j = idx
    rim = np.asarray(_region_outlines(region)[0])[:, [i, j]]
    ax.plot(rim[:, 0], rim[:, 1], color=color, lw=lw, gid=gid, zorder=3)
    c, n = np.asarray(region.centre, float), np.asarray(region.normal, float)
    tip = c + 0.8 * float(region.radius) * n
    ax.add_patch(FancyArrowPatch((float(c[i]), float(c[j])), (float(tip[i]), float(tip[j])),
                                 arrowstyle="-|>", mutation_scale=9, color=color, lw=1.0,
                                 gid=gid, zorder=3))


def _section(obstacle: AbstractObstacle, axes: tuple[int, int], lo, hi, n: int = _SECTION_GRID,
             t: float = 0.0):
    """The grid (U, V, each (n, n)) of the plane spanned by coordinates ``axes`` through the
    middle of the box lo..hi (3,), and the obstacle's signed distance on it (n, n) at time
    ``t`` s."""
    import equinox as eqx

    i, j = axes
    (k,) = {0, 1, 2} - {i, j}
    u, w = np.linspace(lo[i], hi[i], n), np.linspace(lo[j], hi[j], n)
    uu, ww = np.meshgrid(u, w)
    pts = np.empty((n, n, 3))
    pts[..., i], pts[..., j], pts[..., k] = uu, ww, 0.5 * (lo[k] + hi[k])
    d = eqx.filter_jit(obstacle.signed_distance)(jnp.asarray(pts, jnp.float32),
                                                 jnp.asarray(t, jnp.float32))
    return uu, ww, np.asarray(d, float)


def _obstacle_box(ax, obstacle: AbstractObstacle, projection: str):
    """Where to draw the obstacle: its extent, 10% larger (a plane: the Axes' limits)."""
    extent = obstacle.extent()
    if extent is None:
        lo, hi = np.full(3, -1.0), np.full(3, 1.0)
        if projection != "3d":
            i, j = PROJECTIONS[projection]
            lo[[i, j]] = ax.get_xlim()[0], ax.get_ylim()[0]
            hi[[i, j]] = ax.get_xlim()[1], ax.get_ylim()[1]
        return lo, hi
    lo, hi = (np.asarray(e, float) for e in extent)
    pad = 0.05 * np.maximum(hi - lo, 1e-3)
    return lo - pad, hi + pad


def draw_obstacle(ax, obstacle: AbstractObstacle, projection, gid, color, alpha, legend,
                   t: float = 0.0) -> list:
    """The solid's section through its middle at time ``t`` s: filled in 2D, its outline in
    3D; the artists drawn."""
    import contourpy

    lo, hi = _obstacle_box(ax, obstacle, projection)
    artists = []
    if projection == "3d":
        first = True
        for axes in ((0, 2), (1, 2), (0, 1)):
            uu, ww, d = _section(obstacle, axes, lo, hi, n=64, t=t)
            (k,) = {0, 1, 2} - set(axes)
            for line in contourpy.contour_generator(uu, ww, d).lines(0.0):
                line = np.asarray(line, float)
                xyz = np.empty((len(line), 3))
                xyz[:, axes[0]], xyz[:, axes[1]] = line[:, 0], line[:, 1]
                xyz[:, k] = 0.5 * (lo[k] + hi[k])
                artists += ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], color=color, lw=1.0,
                                   gid=gid, label=legend if first else "_nolegend_")
                first = False
        return artists
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    uu, ww, d = _section(obstacle, PROJECTIONS[projection], lo, hi, t=t)
    gen = contourpy.contour_generator(uu, ww, d, fill_type="OuterCode")
    first = True
    for points, codes in zip(*gen.filled(-np.inf, 0.0), strict=True):  # codes keep holes
        artists.append(ax.add_patch(PathPatch(
            MplPath(points, codes), facecolor=color, edgecolor=color, alpha=alpha, lw=0.8,
            gid=gid, zorder=2, label=legend if first else "_nolegend_")))
        first = False
    return artists


def _draw_path(ax, path: Path, projection, gid, color, labels):
    times = np.asarray(path.times, float)
    points = np.asarray(path.points, float)
    dense_t = np.linspace(times[0], times[-1], 30 * len(times))
    curve = np.asarray(path.at(dense_t))
    idx = list(PROJECTIONS[projection])
    within = f"path within {path.tolerance:g} m"
    ax.plot(*(curve[:, k] for k in idx), color=color, lw=1.3, ls="--", gid=gid, zorder=3,
            label=f"{path.name}: {within}" if path.name else within)
    ax.plot(*(points[:, k] for k in idx), "o", color=color, ms=5, gid=gid, zorder=4)
    for p in points:  # the tolerance: a body must pass each key point within it
        for line in _region_outlines(Sphere(p, path.tolerance)) if projection == "3d" else []:
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color=color, lw=0.6, alpha=0.6,
                    gid=f"{gid}:tolerance")
        if projection != "3d":
            from matplotlib.patches import Circle

            ax.add_patch(Circle((float(p[idx[0]]), float(p[idx[1]])), path.tolerance,
                                fill=False, edgecolor=color, lw=0.8, alpha=0.7,
                                gid=f"{gid}:tolerance", zorder=3))
    if labels:
        for p, tk in zip(points, times, strict=True):
            ax.text(*(p[k] for k in idx), f" {tk:.3g} s", fontsize=7, color=color, gid=gid,
                    zorder=6)


RIG_COLOUR = "0.2"


def rigs_of(traj) -> dict:
    """The rigs of a trajectory's scene rebuilt from its frames (``traj.rigs``): Rigs whose
    position and heading are Tracks through the saved poses, for :func:`regions`."""
    from ..rigs import Rig
    from ..tracks import Track

    times = np.asarray(traj.times, float)
    return {name: Rig(Track(times, np.asarray(p.positions, float)),
                      Track(times, np.asarray(p.headings, float)))
            for name, p in getattr(traj, "rigs", {}).items()}


def rig_paths(traj, ax, projection: str) -> list:
    """Draw each rig's path over the saved frames (``traj.rigs``, see
    :func:`draw_rig_paths`); the legend handles."""
    return draw_rig_paths(ax, {name: (p.positions, p.headings)
                               for name, p in getattr(traj, "rigs", {}).items()}, projection)


def draw_rig_paths(ax, paths: dict, projection: str) -> list:
    """Draw rig paths, ``{name: (positions (F, 3) m, headings (F,) rad)}``: a dashed line
    from an open square at the first pose to a filled one at the last, with the last
    heading as a tick in the top view, labelled ``"rig <name>"``; the legend handles."""
    handles = []
    idx = PROJECTIONS[projection]
    for name, (positions, headings) in paths.items():
        p = np.asarray(positions, float)
        coords = [p[:, i] for i in idx]
        (line,) = ax.plot(*coords, ls="--", lw=1.3, color=RIG_COLOUR, gid=f"rig:{name}",
                          label=f"rig {name}", zorder=4)
        ax.plot(*[c[:1] for c in coords], ls="", marker="s", mfc="none", mec=RIG_COLOUR,
                ms=6, gid=f"rig:{name}:start", zorder=4)
        ax.plot(*[c[-1:] for c in coords], ls="", marker="s", color=RIG_COLOUR, ms=6,
                gid=f"rig:{name}:end", zorder=4)
        if projection == "xy" and len(p):
            psi = float(np.asarray(headings)[-1])
            span = max(float(np.ptp(p[:, :2], axis=0).max()), 0.2)
            tip = p[-1, :2] + 0.15 * span * np.array([np.cos(psi), np.sin(psi)])
            ax.plot([p[-1, 0], tip[0]], [p[-1, 1], tip[1]], color=RIG_COLOUR, lw=1.6,
                    gid=f"rig:{name}:heading", zorder=4)
        handles.append(line)
    return handles
