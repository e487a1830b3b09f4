"""aerodiff.plot.streamlines and stagnation_points: the stagnation streamlines against closed
forms (the Rankine half-body, the vortex in a uniform stream, the 3D Rankine body), psi
contours on their levels, a glyph per primitive of every kind."""

import math

import numpy as np
import pytest
from matplotlib.figure import Figure

import aerodiff as ad
from aerodiff import plot
from tests.plot.pictures import assert_not_blank, by_gid, first, gids, rendered


def stagnation_vertices(ax) -> np.ndarray:
    (lines,) = by_gid(ax, "stagnation")
    return np.concatenate(lines.get_segments())


U, NOSE = 1.5, 0.6
FLUX = 2 * math.pi * U * NOSE  # a line source of this flux in U x-hat: the nose at x = -0.6


@pytest.fixture(scope="module")
def rankine():
    flow = ad.Flow(wind=ad.Uniform([U, 0.0, 0.0]), src=ad.LineSource([[0.0, 0.0, 0.0]], FLUX))
    fig = Figure(figsize=(7, 5))
    ax = fig.add_subplot()
    assert plot.streamlines(flow, "xy", extent=(-1.5, 3.0, -2.0, 2.0), ax=ax,
                            psi_contours=True) is ax
    return flow, fig, ax


def test_rankine_stagnation_line_is_the_analytic_half_body(rankine):
    """Uniform flow U x-hat plus a line source a: the dividing streamline is the Rankine
    half-body r(theta) = a (pi - theta) / (2 pi U sin theta), plus the x axis upstream of the
    body (from the source to the nose and from the nose upstream). The library's psi has its
    branch cut along -x, through the stagnation point: the plot must turn it away."""
    _, _, ax = rankine
    (point,) = by_gid(ax, "stagnation-points")
    np.testing.assert_allclose(point.get_xydata(), [[-NOSE, 0.0]], atol=1e-5)
    v = stagnation_vertices(ax)
    x, y = v[:, 0], v[:, 1]
    on_axis = (np.abs(y) < 1e-6) & (x < 1e-9)  # the source itself included
    body = v[~on_axis]
    theta = np.mod(np.arctan2(body[:, 1], body[:, 0]), 2 * math.pi)
    r = np.hypot(body[:, 0], body[:, 1])
    r_exact = FLUX * (math.pi - theta) / (2 * math.pi * U * np.sin(theta))
    assert np.max(np.abs(r - r_exact) / r_exact) < 0.02
    # both halves of the body, from the nose to the edge of the picture
    assert (body[:, 1] > 0).sum() > 50 and (body[:, 1] < 0).sum() > 50
    assert theta.min() < 0.8 and theta.max() > 2 * math.pi - 0.8
    assert np.any(np.isclose(theta, math.pi, atol=0.05))
    assert on_axis.sum() > 10 and x[on_axis].min() < -1.4  # upstream to the picture's edge


def test_psi_contours_are_levels_of_the_stream_function(rankine):
    """psi = U y + a theta / (2 pi) with theta in [0, 2 pi) (the cut downstream, inside the
    body): every contour vertex is on its level; none runs along the cut."""
    _, _, ax = rankine
    (cs,) = by_gid(ax, "psi")
    assert len(cs.levels) == 24
    checked = 0
    for level, path in zip(cs.levels, cs.get_paths(), strict=True):
        p = path.vertices
        p = p[np.hypot(p[:, 0], p[:, 1]) > 0.15]  # the angle is poorly resolved at the source
        theta = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * math.pi)
        psi = U * p[:, 1] + FLUX * theta / (2 * math.pi)
        assert np.all(np.abs(psi - level) < 0.01 * FLUX)
        checked += len(p)
    assert checked > 500


def test_streamlines_picture_content(rankine):
    _, fig, ax = rankine
    (lines,) = by_gid(ax, "streamlines")
    assert len(lines.get_segments()) > 200
    speed = lines.get_array()
    assert speed.min() >= 0 and speed.max() > U  # coloured by speed, faster beside the body
    assert gids(ax, "glyph:") == {"glyph:source:src:0", "glyph:uniform:wind:0"}
    assert len(fig.axes) == 2  # the colour bar
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert_not_blank(fig)


def test_vortex_in_a_stream_on_a_plane_given_by_vectors():
    """Uniform U x-hat plus a vortex b (fig 2): the stagnation point is at y = b / (2 pi U)
    above the vortex; the dividing streamlines are psi = U y - b ln(r) / (2 pi) = psi_s."""
    b = 4.0
    flow = ad.Flow(wind=ad.Uniform([U, 0.0, 0.0]), swirl=ad.LineVortex([[0.0, 0.0, 0.0]], b))
    plane = ([0.3, -0.2, 0.7], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0])  # the x-y plane at z = 0.7
    extent = (-2.0, 2.0, -1.5, 2.0)
    y_s = b / (2 * math.pi * U)
    np.testing.assert_allclose(plot.stagnation_points(flow, plane, extent),
                               [[0.0, y_s, 0.7]], atol=1e-6)
    ax = Figure().add_subplot()
    plot.streamlines(flow, plane, extent, ax=ax, colorbar=False)
    v = stagnation_vertices(ax)
    x, y = v[:, 0], v[:, 1]
    r2 = x * x + y * y
    psi = U * y - b * np.log(r2) / (4 * math.pi)
    psi_s = U * y_s - b * math.log(y_s) / (2 * math.pi)
    speed = np.hypot(U - b * y / (2 * math.pi * r2), b * x / (2 * math.pi * r2))
    # away from the saddle (where v -> 0) |psi - psi_s| / |v| is the distance to the exact
    # streamline: within 1 mm (the grid's cells are 2.5 cm)
    away = np.hypot(x, y - y_s) > 0.1
    assert away.sum() > 200
    assert np.max(np.abs(psi - psi_s)[away] / speed[away]) < 1e-3
    # the closed loop round the vortex: its bottom solves psi(0, y) = psi_s for y < 0
    from scipy.optimize import brentq

    bottom = brentq(lambda y: U * y - b * math.log(-y) / (2 * math.pi) - psi_s, -1.0, -0.06)
    assert abs(y.min() - bottom) < 1e-3
    assert gids(ax, "glyph:") == {"glyph:vortex:swirl:0", "glyph:uniform:wind:0"}
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"


def test_point_source_slice_traces_the_3d_rankine_body():
    """Uniform U x-hat plus a point source a seen in the x-z plane: no planar stream function,
    so the dividing streamlines are traced from the saddle at r_s = sqrt(a / (4 pi U)) along
    its eigenvectors. They lie on the 3D half-body r = sqrt(a (1 + cos t) / (2 pi U)) / sin t
    (Stokes stream function U r^2 sin^2 t / 2 - a cos t / (4 pi) = a / (4 pi))."""
    a = 4 * math.pi * 0.25
    flow = ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0]), src=ad.PointSource([[0.0, 0.0, 0.0]], a))
    ax = Figure().add_subplot()
    plot.streamlines(flow, "xz", extent=(-1.5, 3.0, -1.5, 1.5), ax=ax, colorbar=False)
    (point,) = by_gid(ax, "stagnation-points")
    np.testing.assert_allclose(point.get_xydata(), [[-0.5, 0.0]], atol=1e-6)
    v = stagnation_vertices(ax)
    off_axis = v[np.abs(v[:, 1]) > 1e-3]
    t = np.arctan2(np.abs(off_axis[:, 1]), off_axis[:, 0])
    r_exact = np.sqrt(a * (1 + np.cos(t)) / (2 * math.pi)) / np.sin(t)
    assert np.max(np.abs(np.hypot(*off_axis.T) - r_exact) / r_exact) < 0.02
    assert len(off_axis) > 300 and ax.get_ylabel() == "z (m)"
    assert gids(ax, "glyph:") == {"glyph:point-source:src:0", "glyph:uniform:wind:0"}


def test_a_glyph_per_primitive_of_every_kind():
    """Figure 1: each primitive drawn by its kind and sign, named, vortices turning their way."""
    flow = ad.Flow(
        wind=ad.Uniform([0.5, 0.5, 0.0]),
        up=ad.Uniform([0.0, 0.0, 1.0]),  # across the x-y plane: a dot in a circle
        src=ad.LineSource([[-2.0, 1.5, 0.0]], 1.0),
        sink=ad.LineSource([[2.0, 1.5, 0.0]], -1.0),
        swirl=ad.LineVortex([[-2.0, -1.5, 0.0], [2.0, -1.5, 0.0]], [2.0, -2.0]),
        cyclone=ad.SpiralVortex([[0.0, -2.0, 0.0]], 2.0, -1.0),
        cyl=ad.LineDoublet([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]),
        ball=ad.PointSource([[0.0, 2.0, 0.3]], -1.0),
        dip=ad.PointDoublet([[1.0, 0.5, 0.0]], [[0.0, 1.0, 0.0]]),
        far=ad.LineVortex([[10.0, 0.0, 0.0]], 1.0),  # outside the picture: no glyph
    )
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot()
    plot.streamlines(flow, "xy", extent=(-3, 3, -3, 3), ax=ax, stagnation=False, density=0.6)
    assert gids(ax, "glyph:") == {
        "glyph:uniform:wind:0", "glyph:uniform:up:0", "glyph:source:src:0",
        "glyph:sink:sink:0", "glyph:vortex:swirl:0", "glyph:vortex:swirl:1",
        "glyph:spiral:cyclone:0", "glyph:doublet:cyl:0", "glyph:point-sink:ball:0",
        "glyph:point-doublet:dip:0"}
    assert not by_gid(ax, "stagnation")

    def texts(gid):
        return [a.get_text() for a in by_gid(ax, gid) if hasattr(a, "get_text")]

    assert "+" in texts("glyph:source:src:0") and "\u2212" in texts("glyph:sink:sink:0")
    assert "swirl[1]" in texts("glyph:vortex:swirl:1")
    assert {"+", "\u2212"} <= set(texts("glyph:doublet:cyl:0"))
    rendered(fig)  # arrows need a renderer for their paths

    def turning(gid, centre):
        """Signed angle swept by a vortex glyph's arc about its centre (> 0: counter-clockwise)."""
        arc = first(ax, gid, "FancyArrowPatch")
        p = arc.get_path().vertices[:30] - np.asarray(centre)
        return np.sum(p[:-1, 0] * p[1:, 1] - p[:-1, 1] * p[1:, 0])

    assert turning("glyph:vortex:swirl:0", (-2.0, -1.5)) > 0  # positive b: counter-clockwise
    assert turning("glyph:vortex:swirl:1", (2.0, -1.5)) < 0
    assert_not_blank(fig)


def test_streamlines_refuse_bad_planes_and_extents():
    flow = ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="plane must be one of"):
        plot.streamlines(flow, "side")
    with pytest.raises(ValueError, match="must not be parallel"):
        plot.streamlines(flow, ([0, 0, 0], [1, 0, 0], [2, 0, 0]))
    with pytest.raises(ValueError, match="extent must be"):
        plot.streamlines(flow, "xy", extent=(1, 0, 0, 1))
    with pytest.raises(TypeError, match="Flow or a primitive"):
        plot.streamlines("wind")
