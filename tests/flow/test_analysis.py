"""aerodiff.flow.analysis: plane frames, streaks and streamlines against closed forms (the
pictures that use them are checked in tests/plot)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.flow import analysis


def test_a_plane_given_by_vectors_is_made_orthonormal_and_its_coordinates_invert():
    frame = analysis.plane_frame(([1.0, 2.0, 3.0], [2.0, 0.0, 0.0], [1.0, 0.0, 1.0]))
    np.testing.assert_allclose(frame.e1, [1, 0, 0])
    np.testing.assert_allclose(frame.e2, [0, 0, 1])
    np.testing.assert_allclose(frame.normal, [0, -1, 0])
    np.testing.assert_allclose(frame.base, [0, 2, 0])  # the origin less its in-plane part
    assert frame.labels == ("x (m)", "z (m)")
    x = np.array([[0.5, 7.0, -1.0], [2.0, -3.0, 4.0]])
    np.testing.assert_allclose(frame.world(frame.coordinates(x)), x * [1, 0, 1] + [0, 2, 0])
    with pytest.raises(ValueError, match="Preview: plane's e1 and e2 must not be parallel"):
        analysis.plane_frame(([0, 0, 0], [1, 0, 0], [3, 0, 0]), "Preview")


def test_streaks_of_a_uniform_flow_are_straight_and_stop_at_the_extent():
    """In U = (1, 0.5, 2) every streak runs along (1, 0.5) in steps of ds both ways, coloured
    by the 3D speed |U|, NaN from the first step outside the extent on."""
    velocity = np.array([1.0, 0.5, 2.0])
    flow = ad.Flow(wind=ad.Uniform(velocity))
    frame = analysis.plane_frame("xy")
    extent = (0.0, 1.0, 0.0, 1.0)
    seeds = analysis.seed_grid(extent, 0.25)
    assert seeds.shape == (16, 2) and seeds.min() == 0.125
    ds, steps = 0.1, 4
    pts, speed = (np.asarray(a) for a in analysis.trace_streaks(
        flow, *frame.arrays(), jnp.asarray(seeds, jnp.float32),
        jnp.asarray(extent, jnp.float32), ds, steps))
    assert pts.shape == (16, 2 * steps + 1, 2)
    direction = velocity[:2] / np.linalg.norm(velocity[:2])
    k = np.arange(-steps, steps + 1)
    want = seeds[:, None, :] + ds * k[None, :, None] * direction
    outside = ~analysis.inside(want, extent)
    # once outside, NaN for the rest of the way (a streak never comes back in a uniform flow)
    np.testing.assert_array_equal(np.isnan(pts[..., 0]), outside)
    np.testing.assert_allclose(pts[~outside], want[~outside], atol=1e-6)
    np.testing.assert_allclose(speed, np.linalg.norm(velocity), rtol=1e-6)


def test_a_streamline_round_a_vortex_is_a_circle_that_stops_when_it_closes():
    """Around a line vortex the in-plane flow is circular: RK4 on the gridded field stays
    on the circle it starts on and stops after about one turn."""
    flow = ad.Flow(swirl=ad.LineVortex([[0.0, 0.0, 0.0]], 2.0, core_radius=0.05))
    s = analysis.FlowSlice(flow, "xy", (-1.0, 1.0, -1.0, 1.0), 0.0, 200)
    ds = 0.01
    line = analysis.trace_streamline(s.interpolator(), np.array([0.5, 0.0]), 1.0, s.extent,
                                     ds, 2000, np.zeros((0, 2)))
    r = np.hypot(line[:, 0], line[:, 1])
    np.testing.assert_allclose(r, 0.5, atol=2e-3)
    turned = np.sum(np.diff(np.unwrap(np.arctan2(line[:, 1], line[:, 0]))))
    assert 2 * math.pi - 0.1 < turned < 2 * math.pi + 0.1  # counter-clockwise, once
    assert len(line) < 2000


def test_saddles_of_a_vortex_in_a_stream_only():
    """U x-hat plus a vortex b: one saddle at y = b / (2 pi U) (found by Newton in float64);
    the vortex's core, a stagnation point too, is not a saddle."""
    u, b = 1.5, 4.0
    flow = ad.Flow(wind=ad.Uniform([u, 0.0, 0.0]), swirl=ad.LineVortex([[0.0, 0.0, 0.0]], b))
    s = analysis.FlowSlice(flow, "xy", (-2.0, 2.0, -1.5, 2.0), 0.0, 120)
    np.testing.assert_allclose(s.saddles, [[0.0, b / (2 * math.pi * u)]], atol=1e-9)
    assert np.linalg.det(s.saddle_jacobians[0]) < 0
    assert s.planar  # the vortex is normal to the plane: its stream function applies
