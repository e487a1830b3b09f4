"""A glyph per flow primitive (the paper's figure 1): what kind it is and how it turns, and
the full drawing that :func:`~aerodiff.plot.streamlines` makes of it.

The live preview draws lighter markers of the same kinds and colours
(:func:`glyph_kind`, :data:`GLYPH_COLOURS`, :func:`turns_counter_clockwise`).
"""

from __future__ import annotations

import math

import numpy as np

from ..flow.analysis import Extent, PlaneFrame, PrimitivePoint, inside
from ..flow.field import Flow
from ..flow.primitives import (
    AbstractPrimitive,
    LineDoublet,
    LineSource,
    LineVortex,
    PointDoublet,
    PointSource,
    SpiralVortex,
    Uniform,
)
from ..tracks import evaluate
from ._axes import PROJECTIONS

GLYPH_SIZE = 0.011
"""Glyph size on trajectory plots and the animation, as a fraction of the view."""

GLYPH_COLOURS = {"source": "tab:red", "sink": "tab:blue", "vortex": "indigo",
                 "spiral": "indigo", "doublet": "darkgreen", "uniform": "k", "other": "0.3"}


def glyph_kind(g: AbstractPrimitive, k: int, t: float) -> str:
    """Primitive ``k`` of group ``g`` at time ``t``: ``"source"``, ``"sink"``, ``"vortex"``,
    ``"spiral"``, ``"doublet"`` or ``"other"``, prefixed ``"point-"`` for point primitives."""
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


def turns_counter_clockwise(g: LineVortex | SpiralVortex, k: int, t: float,
                            normal: np.ndarray) -> bool:
    """Whether vortex ``k`` of ``g`` turns counter-clockwise seen from the side ``normal``
    (3,) points to: its circulation times its axis' component along the normal."""
    b = float(np.asarray(evaluate(g.strength, t))[k])
    axis = np.asarray(g.line_geometry(t)[1], float)[k]
    return b * float(axis @ normal) >= 0


def glyph_label(point: PrimitivePoint) -> str:
    """The group's name, with ``[k]`` in groups of several."""
    return point.name if point.group.size == 1 else f"{point.name}[{point.k}]"


def draw_glyphs(ax, flow: Flow, frame: PlaneFrame, points: list[PrimitivePoint],
                extent: Extent, t: float, size: float, labels: bool) -> None:
    """Every primitive inside ``extent`` by its kind (gid ``"glyph:<kind>:<name>:<k>"``),
    and each uniform flow as an arrow in the upper left corner; radius ``size`` times the
    extent's longer side."""
    u0, u1, w0, w1 = extent
    r = size * max(u1 - u0, w1 - w0)
    corner = 0
    for name, g in flow.groups.items():
        if isinstance(g, Uniform):
            velocity = np.asarray(evaluate(g.velocity, t), float)
            placed = getattr(flow, "placed", None)  # a RiggedFlow: a carried fan turns
            if placed is not None:
                velocity = placed(name, velocity, t, vector=True)
            _uniform_glyph(ax, name, velocity, frame, extent, r, corner)
            corner += 1
    for point in points:
        uv = frame.coordinates(point.point)
        if inside(uv, extent):
            colour, gid = _primitive_glyph(ax, point, uv, frame, t, r)
            if labels:
                ax.text(uv[0] + 1.3 * r, uv[1] + 1.3 * r, glyph_label(point), fontsize=7,
                        color=colour, gid=gid, zorder=7, clip_on=True)


def _primitive_glyph(ax, point: PrimitivePoint, uv, frame: PlaneFrame, t: float,
                     r: float) -> tuple[str, str]:
    """One primitive's glyph at ``uv``; returns its colour and gid."""
    name, k, g, _ = point
    kind = glyph_kind(g, k, t)
    gid = f"glyph:{kind}:{name}:{k}"
    base_kind = kind.removeprefix("point-")
    colour = GLYPH_COLOURS[base_kind]
    dashed = kind.startswith("point-")
    if base_kind in ("source", "sink"):
        _source_glyph(ax, uv, r, base_kind == "source", colour, gid, dashed)
    elif isinstance(g, LineVortex | SpiralVortex):
        sign = None
        if isinstance(g, SpiralVortex):
            sign = float(np.asarray(evaluate(g.source_strength, t))[k]) >= 0
        _vortex_glyph(ax, uv, r, turns_counter_clockwise(g, k, t, frame.normal), colour, gid,
                      sign)
    elif isinstance(g, LineDoublet | PointDoublet):
        m = np.asarray(evaluate(g.moment, t), float)[k]
        _doublet_glyph(ax, uv, r, frame.coordinates(m), colour, gid, dashed)
    else:
        ax.plot(*uv, "*", ms=10, color=colour, gid=gid, zorder=6)
    return colour, gid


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


def _uniform_glyph(ax, name, velocity, frame: PlaneFrame, extent: Extent, r, slot):
    u0, w1 = extent[0], extent[3]
    gid = f"glyph:uniform:{name}:0"
    vin = frame.coordinates(velocity)
    speed = float(np.hypot(*vin))
    full = float(np.linalg.norm(velocity))
    anchor = np.array([u0 + 3.0 * r, w1 - (2.5 + 3.2 * slot) * r])
    # a wind (nearly) across the view is a dot or a cross with its whole speed, not a
    # tiny in-plane arrow with a speed of 1e-7 m/s
    across = speed <= 1e-3 * full or full == 0.0
    if not across:
        d = vin / speed
        _arrow(ax, anchor - 1.6 * r * d, anchor + 1.6 * r * d, "k", gid, 12)
    else:
        from matplotlib.patches import Circle

        # across the plane: a dot (towards the viewer) or a cross (away)
        _patch(ax, Circle(tuple(anchor), 0.8 * r, facecolor="white", edgecolor="k", lw=1.3),
               gid)
        ax.plot(*anchor, "." if velocity @ frame.normal > 0 else "x", color="k", ms=6, gid=gid,
                zorder=7)
    if not across:
        text = f"{name}: {speed:.3g} m/s"
    elif full > 0:
        side = "out of the view" if velocity @ frame.normal > 0 else "into the view"
        text = f"{name}: {full:.3g} m/s {side}"
    else:
        text = f"{name}: 0 m/s"
    ax.text(anchor[0] + 2.0 * r, anchor[1], text, fontsize=7,
            va="center", gid=gid, zorder=7,
            bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.7))


def glyphs_beneath(ax, flow, projection: str, centroids: np.ndarray, t: float,
                   pad: float = 0.0) -> None:
    """The flow's primitives as glyphs (uniform flows' arrows in the upper left corner of
    the extent of ``centroids`` and the primitives, widened by ``pad`` of its longer side),
    lighter than and beneath the bodies: they say what makes the flow, the bodies are the
    subject."""
    from ..flow.analysis import plane_frame, primitive_points

    i, j = PROJECTIONS[projection]
    finite = centroids[np.all(np.isfinite(centroids), axis=-1)]
    frame = plane_frame(projection, "trajectories")
    points = primitive_points(flow, frame, t)
    uv = np.array([frame.coordinates(p.point) for p in points]).reshape(-1, 2)
    both = np.concatenate([finite[:, [i, j]], uv]) if finite.size else uv
    if both.size == 0:
        return
    lo, hi = both.min(0), both.max(0)
    pad = pad * max(float(np.max(hi - lo)), 0.2)
    extent = (float(lo[0] - pad), float(hi[0] + pad), float(lo[1] - pad), float(hi[1] + pad))
    before = set(map(id, ax.get_children()))
    draw_glyphs(ax, flow, frame, points, extent, t, GLYPH_SIZE, True)
    for artist in ax.get_children():
        if id(artist) not in before and (artist.get_gid() or "").startswith("glyph:"):
            artist.set_zorder(2.5)
            artist.set_alpha(0.7)
