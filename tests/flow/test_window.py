"""Bounded fields: the smooth window, what it keeps and what it does not (divergence)."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad

CENTRE, RADIUS, FALLOFF = np.array([0.5, -0.3, 0.2]), 1.0, 0.6
U = np.array([1.5, -0.5, 0.8])


def smootherstep_weight(s):
    """1 - (10 s^3 - 15 s^4 + 6 s^5) on [0, 1], 1 before, 0 after; and its derivative in s."""
    s = np.clip(s, 0.0, 1.0)
    return 1 - s**3 * (10 - 15 * s + 6 * s * s), -30 * s * s * (1 - s) ** 2


@eqx.filter_jit
def fields(prim, x):
    """Velocity and Jacobian dv_i/dx_j at x (N, 3)."""
    return prim(x), jax.vmap(jax.jacfwd(prim))(x)


def radial_points(n_per=40):
    """Points at distances 0..2 R + falloff from the centre along a few directions."""
    dirs = np.array([[1.0, 0, 0], [0.0, -0.6, 0.8], [-0.48, 0.6, 0.64]])
    r = np.linspace(0.0, RADIUS + 2 * FALLOFF, n_per)
    x = CENTRE + (r[None, :, None] * dirs[:, None, :]).reshape(-1, 3)
    return x, np.tile(r, len(dirs)), np.repeat(dirs, n_per, axis=0)


@pytest.fixture(scope="module")
def sphere_window():
    return ad.Window(ad.Sphere(CENTRE, RADIUS), falloff=FALLOFF)


def test_weight_profile(sphere_window):
    x, r, _ = radial_points()
    w = np.asarray(sphere_window.weight(jnp.asarray(x, jnp.float32)))
    ref, _ = smootherstep_weight((r - RADIUS) / FALLOFF)
    np.testing.assert_allclose(w, ref, atol=1e-6)
    assert np.all(w[r <= RADIUS] == 1.0) and np.all(w[r >= RADIUS + FALLOFF] == 0.0)
    band = (r > RADIUS) & (r < RADIUS + FALLOFF)
    assert band.sum() > 10 and np.all((w[band] > 0) & (w[band] < 1))
    # C2: the radial derivatives are the closed form's, and the first and second vanish at
    # both edges of the band
    d = np.array([1.0, 0.0, 0.0])

    def along(s):
        return sphere_window.weight(jnp.asarray(CENTRE, jnp.float32) + s * d)

    derivatives = jax.jit(jax.vmap(lambda s: (jax.grad(along)(s), jax.grad(jax.grad(along))(s))))
    rs = np.concatenate([[RADIUS, RADIUS + FALLOFF], np.linspace(0.0, 2.5, 26)])
    g1, g2 = (np.asarray(g) for g in derivatives(jnp.asarray(rs, jnp.float32)))
    sb = np.clip((rs - RADIUS) / FALLOFF, 0, 1)
    np.testing.assert_allclose(g1, -30 * sb**2 * (1 - sb) ** 2 / FALLOFF, atol=1e-5)
    np.testing.assert_allclose(g2, -60 * sb * (1 - sb) * (1 - 2 * sb) / FALLOFF**2, atol=1e-4)
    assert np.all(np.abs(g1[:2]) < 1e-5) and np.all(np.abs(g2[:2]) < 1e-4)


def test_box_and_cylinder_windows_follow_their_distance():
    box = ad.Window(ad.Box([0.0, 0, 0], [2.0, 1, 1]), falloff=0.5)
    # outside a face, beyond an edge, beyond a corner, inside
    x = np.array([[2.2, 0.5, 0.5], [2.3, 1.4, 0.5], [2.1, 1.1, 1.2], [1.0, 0.5, 0.5]])
    sd = np.array([0.2, math.hypot(0.3, 0.4), math.sqrt(0.01 + 0.01 + 0.04), -0.5])
    np.testing.assert_allclose(np.asarray(box.weight(jnp.asarray(x, jnp.float32))),
                               smootherstep_weight(sd / 0.5)[0], atol=1e-6)
    cyl = ad.Window(ad.Cylinder([0.0, 0, 0], [0.0, 0, 2.0], 0.5), falloff=0.4)
    x = np.array([[0.8, 0.0, 1.0], [0.0, 0.6, 2.1], [0.1, 0.1, -0.25], [0.0, 0.0, 1.0]])
    sd = np.array([0.3, math.hypot(0.1, 0.1), 0.25, -0.5])
    np.testing.assert_allclose(np.asarray(cyl.weight(jnp.asarray(x, jnp.float32))),
                               smootherstep_weight(sd / 0.4)[0], atol=1e-6)


def test_windowed_velocity_and_its_divergence(sphere_window):
    """w v: equal to v inside, zero outside; div(w v) = grad w . v, nonzero in the band only.

    The module docstring promises exactly this: the window does not keep the flow
    divergence-free in the falloff band.
    """
    x, r, dirs = radial_points()
    wind = ad.Uniform(U, window=sphere_window)
    v, jac = (np.asarray(a, np.float64) for a in fields(wind, jnp.asarray(x, jnp.float32)))
    inside, outside = r <= RADIUS, r >= RADIUS + FALLOFF
    band = ~inside & ~outside
    np.testing.assert_allclose(v[inside], np.broadcast_to(U, v[inside].shape), rtol=1e-6)
    assert np.all(v[outside] == 0.0)
    div = np.trace(jac, axis1=1, axis2=2)
    _, dw_ds = smootherstep_weight((r - RADIUS) / FALLOFF)
    expected = dw_ds / FALLOFF * (dirs @ U)  # grad w = w'(r) r_hat
    np.testing.assert_allclose(div, expected, atol=1e-5)
    assert np.all(np.abs(div[inside | outside]) <= 1e-6)
    assert np.max(np.abs(div[band])) > 0.5  # the window adds and removes fluid there
    # a vortex windowed by a cylinder around its own axis: w depends on r only and v is
    # azimuthal, so this window happens to keep div = 0 everywhere; the field is cut off
    window = ad.Window(ad.Cylinder([0.0, 0, -5.0], [0.0, 0, 10.0], 0.8), falloff=0.5)
    vortex = ad.LineVortex([[0.0, 0, 0]], 2.0, core_radius=0.1)
    windowed = ad.LineVortex([[0.0, 0, 0]], 2.0, core_radius=0.1, window=window)
    xs = np.stack([np.linspace(0.2, 1.6, 30), np.zeros(30), np.zeros(30)], -1)
    vw, jw = (np.asarray(a) for a in fields(windowed, jnp.asarray(xs, jnp.float32)))
    v0 = np.asarray(vortex(jnp.asarray(xs, jnp.float32)))
    rr = xs[:, 0]
    w_ref, _ = smootherstep_weight((rr - 0.8) / 0.5)
    np.testing.assert_allclose(vw, w_ref[:, None] * v0, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.trace(jw, axis1=1, axis2=2), 0.0, atol=1e-5)


def test_windowed_flow_has_no_potential_and_finite_gradients(sphere_window):
    flow = ad.Flow(wind=ad.Uniform(U, window=sphere_window))
    with pytest.raises(TypeError, match=r"flow\.wind is windowed"):
        flow.potential(jnp.zeros(3))
    source = ad.LineSource([CENTRE], 1.0, window=sphere_window)
    # at the window's centre (a distance of zero) and in the band: finite in x and parameters
    x = jnp.asarray(np.stack([CENTRE, CENTRE + [0.0, 1.2, 0.0]]), jnp.float32)
    _, jac = fields(source, x)
    assert np.all(np.isfinite(np.asarray(jac)))
    g = eqx.filter_jit(eqx.filter_grad(lambda p, x: jnp.sum(p(x) ** 2)))(source, x)
    leaves = jax.tree.leaves(g)
    assert all(np.all(np.isfinite(np.asarray(leaf))) for leaf in leaves)
    # the window's own parameters get gradients: the band point moves with radius and falloff
    assert float(jnp.abs(g.window.falloff)) > 0 and float(jnp.abs(g.window.region.radius)) > 0


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: ad.Window("sphere", 0.5), TypeError, r"Window\.region must be a region"),
        (lambda: ad.Window(ad.Sphere([0.0, 0, 0], 1.0), 0.0), ValueError,
         r"Window\.falloff must be positive"),
        (lambda: ad.Window(ad.Sphere([0.0, 0, 0], 1.0), -1.0), ValueError, r"Window\.falloff"),
        (lambda: ad.Window(ad.Sphere([0.0, 0, 0], 1.0), [0.5, 0.5]), ValueError,
         r"Window\.falloff must have shape \(\)"),
        (lambda: ad.Uniform([1.0, 0, 0], window=ad.Sphere([0.0, 0, 0], 1.0)), TypeError,
         r"Uniform\.window must be an aerodiff\.Window"),
    ],
)
def test_bad_windows_are_refused(make, error, match):
    with pytest.raises(error, match=match):
        make()
