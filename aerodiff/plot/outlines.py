"""Regions and the targets that use them, drawn as outlines: disks, boxes, spheres, points,
cylinders, and paths through key points."""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np

from .._numerics import perpendicular_frame
from ..design import AbstractTarget, Avoid, Capture, Keyframe, Path
from ..geometry import AbstractRegion, Box, Cylinder, Disk, Point, Sphere
from ._axes import PROJECTIONS, axes_for, check_projection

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
    check_projection("regions", projection)
    three_d = projection == "3d"
    ax = axes_for("regions", ax, three_d)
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
            _label(ax, _region_anchor(region), projection, text, color=c,
                   gid=f"region:{i}:{kind}")
    return ax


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


def _draw_region(ax, region, projection, gid, color, alpha, hatch=None):
    if projection == "3d":
        for line in _region_outlines(region):
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color=color, lw=1.0, gid=gid)
        return
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Circle, Polygon, Rectangle

    i, j = PROJECTIONS[projection]
    # a translucent fill inside an opaque edge (an edge-on disk is its edge alone)
    style: dict[str, Any] = dict(facecolor=to_rgba(color, alpha), edgecolor=color, lw=1.3,
                                 hatch=hatch, gid=gid, zorder=2)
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
        _disk_rim_and_normal(ax, region, (i, j), gid, color)


def _disk_rim_and_normal(ax, region: Disk, idx, gid, color):
    from matplotlib.patches import FancyArrowPatch

    i, j = idx
    rim = np.asarray(_region_outlines(region)[0])[:, [i, j]]
    ax.plot(rim[:, 0], rim[:, 1], color=color, lw=1.4, gid=gid, zorder=3)
    c, n = np.asarray(region.centre, float), np.asarray(region.normal, float)
    tip = c + 0.8 * float(region.radius) * n
    ax.add_patch(FancyArrowPatch((float(c[i]), float(c[j])), (float(tip[i]), float(tip[j])),
                                 arrowstyle="-|>", mutation_scale=9, color=color, lw=1.0,
                                 gid=gid, zorder=3))


def _draw_path(ax, path: Path, projection, gid, color, labels):
    times = np.asarray(path.times, float)
    points = np.asarray(path.points, float)
    dense_t = np.linspace(times[0], times[-1], 30 * len(times))
    curve = np.asarray(path.at(dense_t))
    idx = list(PROJECTIONS[projection])
    ax.plot(*(curve[:, k] for k in idx), color=color, lw=1.3, ls="--", gid=gid, zorder=3)
    ax.plot(*(points[:, k] for k in idx), "o", color=color, ms=5, gid=gid, zorder=4)
    if labels:
        for p, tk in zip(points, times, strict=True):
            ax.text(*(p[k] for k in idx), f" {tk:.3g} s", fontsize=7, color=color, gid=gid,
                    zorder=6)
