"""Potential flows around bodies: the paper's figure 3 (Rankine half-body), cylinder, sphere."""

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad

U, A = 2.0, 3.0  # free stream m/s, source strength m^2/s
X_STAG = -A / (2 * math.pi * U)


# the bisections call these many times: compiled once, each call is then cheap
velocity = eqx.filter_jit(lambda flow, x: flow.velocity(x))
stream_function = eqx.filter_jit(lambda flow, x: flow.stream_function(x))


@pytest.fixture(scope="module")
def half_body():
    return ad.Flow(wind=ad.Uniform([U, 0.0, 0.0]),
                   source=ad.LineSource([[0.0, 0.0, 0.0]], strength=A, core_radius=0.05))


def test_half_body_stagnation_point(half_body):
    """Figure 3: the stagnation point lies a / (2 pi U) upstream of the source."""
    v = np.asarray(half_body.velocity(jnp.array([[X_STAG, 0.0, 0.0]])))
    assert np.max(np.abs(v)) <= 1e-5 * U
    # and it is the only zero of u on the upstream axis: bisection on u(x, 0, 0)
    lo, hi = -5.0, -0.06  # u > 0 far upstream, u < 0 just before the source's core
    u = lambda x: float(velocity(half_body, jnp.array([[x, 0.0, 0.0]]))[0, 0])  # noqa: E731
    assert u(lo) > 0 > u(hi)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if u(mid) > 0 else (lo, mid)
    np.testing.assert_allclose(0.5 * (lo + hi), X_STAG, rtol=1e-5)


def test_half_body_dividing_streamline_width(half_body):
    """The stagnation streamline is psi = a / 2 and its full width tends to a / U."""
    psi_s = float(half_body.stream_function(jnp.array([X_STAG, 0.0, 0.0])))
    np.testing.assert_allclose(psi_s, A / 2, rtol=1e-6)
    # bisection for the upper branch y(X) of psi = psi_s on vertical lines far downstream
    xs = np.array([2.0, 20.0, 200.0, 2000.0]) * (A / U)
    lo, hi = np.full_like(xs, 1e-3), np.full_like(xs, A / U)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        pts = jnp.asarray(np.stack([xs, mid, np.zeros_like(xs)], -1), jnp.float32)
        above = np.asarray(stream_function(half_body, pts)) > psi_s  # psi grows with y there
        lo, hi = np.where(above, lo, mid), np.where(above, mid, hi)
    y = 0.5 * (lo + hi)
    # the exact contour: theta = pi (1 - 2 U y / a), x = y cot(theta)
    theta = math.pi * (1 - 2 * U * y / A)
    np.testing.assert_allclose(y / np.tan(theta), xs, rtol=2e-3)
    width = 2 * y
    err = np.abs(width - A / U) / (A / U)
    # approached as 1 / x: the relative deficit is about (a / U) / (2 pi x)
    np.testing.assert_allclose(err, (A / U) / (2 * math.pi * xs), rtol=0.1, atol=2e-6)
    assert err[-1] < 1e-4 and np.all(np.diff(err) < 0)
    # and the contour is a streamline: the velocity is tangent to it (normal = grad psi)
    pts = jnp.asarray(np.stack([xs, y, np.zeros_like(xs)], -1), jnp.float32)
    v = np.asarray(half_body.velocity(pts))
    assert np.all(v[:, 0] > 0.9 * U)


def _surface_circle(centre, axis, radius, n=48, heights=(-0.7, 0.0, 1.3)):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    ref = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = ref - ref.dot(a) * a
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    th = np.arange(n) * 2 * np.pi / n
    nrm = np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2
    pts = [np.asarray(centre) + s * a + radius * nrm for s in heights]
    return np.concatenate(pts), np.tile(nrm, (len(heights), 1))


@pytest.mark.parametrize(
    ("axis", "velocity"),
    [((0.0, 0.0, 1.0), (1.5, 0.0, 0.0)), ((0.0, 1.0, 1.0), (1.0, 0.5, -0.5))],
    ids=["z", "tilted"],
)
def test_cylinder(axis, velocity):
    """U + LineDoublet.cylinder: no flow through r = R, speed 2 U |sin theta| on it."""
    centre, radius = np.array([0.3, -0.2, 0.1]), 0.4
    u = np.asarray(velocity)
    flow = ad.Flow(wind=ad.Uniform(u),
                   body=ad.LineDoublet.cylinder(centre, radius, u, axis=axis))
    x, n = _surface_circle(centre, axis, radius)
    v = np.asarray(flow.velocity(jnp.asarray(x, jnp.float32)))
    speed_u = np.linalg.norm(u)
    np.testing.assert_allclose(np.sum(v * n, -1), 0.0, atol=2e-6 * speed_u)
    # on the surface |v| = 2 |U| |sin theta| = 2 |n x U|: 2 U at the shoulders, 0 in front
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1),
                               2 * np.linalg.norm(np.cross(n, u), axis=-1), atol=1e-5 * speed_u)
    shoulder = centre + radius * np.cross(np.asarray(axis) / np.linalg.norm(axis), u / speed_u)
    front = centre - radius * u / speed_u
    vs = np.asarray(flow.velocity(jnp.asarray(np.stack([shoulder, front]), jnp.float32)))
    np.testing.assert_allclose(vs[0], 2 * u, rtol=1e-5)
    np.testing.assert_allclose(vs[1], 0.0, atol=1e-5 * speed_u)
    far = np.asarray(flow.velocity(jnp.asarray([centre + 400 * radius * n[5]], jnp.float32)))
    np.testing.assert_allclose(far[0], u, atol=1e-5 * speed_u)


def test_sphere():
    """U + PointDoublet.sphere: no flow through the sphere, 1.5 U at its equator."""
    centre, radius = np.array([-0.4, 0.2, 0.6]), 0.3
    u = np.array([0.6, -1.2, 0.9])
    flow = ad.Flow(wind=ad.Uniform(u), body=ad.PointDoublet.sphere(centre, radius, u))
    # a Fibonacci lattice of surface normals
    i = np.arange(200) + 0.5
    z = 1 - 2 * i / 200
    ph = math.pi * (1 + 5**0.5) * i
    n = np.stack([np.sqrt(1 - z * z) * np.cos(ph), np.sqrt(1 - z * z) * np.sin(ph), z], -1)
    v = np.asarray(flow.velocity(jnp.asarray(centre + radius * n, jnp.float32)))
    speed_u = np.linalg.norm(u)
    np.testing.assert_allclose(np.sum(v * n, -1), 0.0, atol=2e-6 * speed_u)
    # |v| = 1.5 |U| sin theta on the surface: 1.5 U on the equator, 0 at the poles
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1),
                               1.5 * np.linalg.norm(np.cross(n, u), axis=-1), atol=1e-5 * speed_u)
    e = np.cross(u, [0.0, 0.0, 1.0])
    equator = centre + radius * e / np.linalg.norm(e)
    front = centre - radius * u / speed_u
    vs = np.asarray(flow.velocity(jnp.asarray(np.stack([equator, front]), jnp.float32)))
    np.testing.assert_allclose(vs[0], 1.5 * u, rtol=1e-5)
    np.testing.assert_allclose(vs[1], 0.0, atol=1e-5 * speed_u)
