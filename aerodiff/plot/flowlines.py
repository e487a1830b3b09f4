"""Streamlines of a flow on a plane, coloured by speed, with the stagnation streamlines in
bold (the paper's figures 1-3); the analysis behind them is :mod:`aerodiff.flow.analysis`."""

from __future__ import annotations

import numpy as np

from ..flow.analysis import FlowSlice, as_flow, stagnation_lines
from ..flow.field import Flow
from ..flow.primitives import AbstractField, AbstractPrimitive
from ._axes import axes_for
from .glyphs import draw_glyphs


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
    s = FlowSlice(as_flow(flow), plane, extent, t, resolution)
    return s.frame.world(s.saddles)


def underlying_flow(field) -> Flow:
    """The :class:`~aerodiff.Flow` inside a scene's wind (a deflected or rigged flow)."""
    while not isinstance(field, Flow):
        inner = getattr(field, "base", None) or getattr(field, "flow", None)
        if inner is None:
            raise TypeError(f"streamlines: flow must be an aerodiff.Flow, a primitive or a "
                            f"scene's wind, got {type(field).__name__}")
        field = inner
    return field


def streamlines(flow: Flow | AbstractPrimitive | AbstractField, plane="xy", extent=None,
                t: float = 0.0, ax=None, *, density: float = 1.2, glyphs: bool = True,
                stagnation: bool = True,
                psi_contours: bool = False, n_contours: int = 24, resolution: int = 160,
                cmap: str = "viridis", colorbar: bool = True, linewidth: float = 0.9,
                glyph_size: float = 0.035, labels: bool = True, title: str | None = None):
    """Streamlines of a flow on a plane, coloured by speed, with a glyph per primitive.

    Arguments:
        flow: a :class:`~aerodiff.Flow` (or a single primitive group), or a scene's wind
            (``scene.wind``: deflected by its obstacles, its carried groups where their
            rigs are), whose velocities are drawn with the glyphs of its flow.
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
    field = None
    if isinstance(flow, AbstractField) and not isinstance(flow, Flow | AbstractPrimitive):
        field, flow = flow, underlying_flow(flow)
    flow = as_flow(flow)
    s = FlowSlice(flow, plane, extent, t, resolution, field=field)
    ax = axes_for("streamlines", ax, False, figsize=(7, 6))
    _draw_streamplot(ax, s, density, cmap, colorbar, linewidth, _solid_mask(s, field))
    if psi_contours and s.planar:
        _draw_psi_contours(ax, s, n_contours)
    if stagnation and s.saddles.size:
        _draw_stagnation(ax, s)
    if glyphs:
        draw_glyphs(ax, flow, s.frame, s.points, s.extent, s.t, glyph_size, labels)
    u0, u1, w0, w1 = s.extent
    ax.set_xlim(u0, u1)
    ax.set_ylim(w0, w1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(s.frame.labels[0])
    ax.set_ylabel(s.frame.labels[1])
    if title is None:
        where = plane if isinstance(plane, str) else "plane"
        title = f"streamlines ({where}), t = {s.t:.3g} s"
    ax.set_title(title)
    return ax


def _solid_mask(s: FlowSlice, field) -> np.ndarray:
    """(nw, nu): grid points inside a deflecting obstacle (its panels' field there is not
    air: no streamlines are drawn in it)."""
    inside = np.zeros(s.x.shape[:2], bool)
    for surface in getattr(field, "surfaces", ()):
        inside |= np.asarray(surface.obstacle.signed_distance(s.x.astype(np.float32), s.t)) < 0
    return inside


def _draw_streamplot(ax, s: FlowSlice, density, cmap, colorbar, linewidth, solid=None):
    from matplotlib.colors import Normalize

    solid = np.zeros(s.speed.shape, bool) if solid is None else solid
    vmax = float(np.percentile(s.speed[~solid], 98)) if (~solid).any() else 1.0
    vu, vw = (np.ma.masked_where(solid, c) for c in (s.vu, s.vw))
    stream = ax.streamplot(s.u, s.w, vu, vw, color=s.speed, cmap=cmap,
                           norm=Normalize(vmin=0.0, vmax=vmax or 1.0), density=density,
                           linewidth=linewidth, arrowsize=0.8, zorder=2)
    stream.lines.set_gid("streamlines")
    stream.arrows.set_gid("streamline-arrows")
    if colorbar:
        ax.figure.colorbar(stream.lines, ax=ax, label="speed |v| (m/s)", shrink=0.85)


def _draw_psi_contours(ax, s: FlowSlice, n_contours: int):
    psi, _ = s.psi()
    lo, hi = np.percentile(psi.compressed(), [2, 98]) if psi.count() else (0.0, 1.0)
    if hi > lo:
        cs = ax.contour(s.u, s.w, psi, levels=np.linspace(lo, hi, n_contours), colors="0.45",
                        linewidths=0.6, zorder=3)
        cs.set_gid("psi")


def _draw_stagnation(ax, s: FlowSlice):
    from matplotlib.collections import LineCollection

    ax.add_collection(LineCollection(stagnation_lines(s), colors="k", linewidths=2.4,
                                     zorder=4, gid="stagnation", capstyle="round"))
    ax.plot(s.saddles[:, 0], s.saddles[:, 1], "o", ms=5, mfc="white", mec="k", mew=1.2,
            zorder=6, gid="stagnation-points", label="stagnation point")
