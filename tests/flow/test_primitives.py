"""Flow primitives against closed forms: fields, potentials, div/curl, circulation and flux.

Every group holds K = 2 primitives with tilted, different, non-unit axes, so that indexing,
normalisation and the per-primitive frames are all exercised. One jitted probe per
(kind, profile) evaluates the velocity, its Jacobian, the potential's gradient and the
parameter gradients at a fixed set of points; the tests read its cached results.
"""

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from tests.flow.test_profiles import H_AT_ZERO, dg_closed, g_closed, h_closed

# --- the groups ---------------------------------------------------------------------------

CENTRES = np.array([[0.1, -0.2, 0.3], [1.2, 0.6, -0.4]])
AXES = np.array([[1.0, 2.0, 2.0], [0.0, -2.0, 2.0]])  # not unit, not z, not parallel
UNIT_AXES = AXES / np.linalg.norm(AXES, axis=1, keepdims=True)
CORES = np.array([0.3, 0.2])
STRENGTHS = np.array([1.3, -0.7])
MOMENTS = np.array([[0.4, -0.3, 0.9], [-0.5, 0.8, 0.2]])
U = np.array([0.7, -1.1, 0.4])

LINE_KINDS = ("line_source", "line_vortex", "line_doublet")
POINT_KINDS = ("point_source", "point_doublet")
CONFIGS = (
    [("uniform", "none")]
    + [(k, p) for k in LINE_KINDS for p in ("compact", "lamb_oseen", "softened")]
    + [(k, p) for k in POINT_KINDS for p in ("compact", "softened")]
)
IDS = [f"{k}-{p}" for k, p in CONFIGS]


def build(kind, profile, mask=(1.0, 1.0)):
    """The K = 2 group of ``kind``; ``mask`` scales each primitive's strength / moment."""
    mask = np.asarray(mask)
    strength, moment = STRENGTHS * mask, MOMENTS * mask[:, None]
    if kind == "uniform":
        return ad.Uniform(U)
    line = dict(axis=AXES, core_radius=CORES, profile=profile)
    point = dict(core_radius=CORES, profile=profile)
    return {
        "line_source": lambda: ad.LineSource(CENTRES, strength, **line),
        "line_vortex": lambda: ad.LineVortex(CENTRES, strength, **line),
        "line_doublet": lambda: ad.LineDoublet(CENTRES, moment, **line),
        "point_source": lambda: ad.PointSource(CENTRES, strength, **point),
        "point_doublet": lambda: ad.PointDoublet(CENTRES, moment, **point),
    }[kind]()


def is_line(kind):
    return kind.startswith("line")


# --- closed forms (float64) ---------------------------------------------------------------


def offsets(kind, x, axes=UNIT_AXES):
    """Per primitive: offset from the line perpendicular to its axis (or from the point)."""
    d = x[:, None, :] - CENTRES[None]  # (N, K, 3)
    if is_line(kind):
        d = d - np.sum(d * axes[None], -1, keepdims=True) * axes[None]
    return d, np.linalg.norm(d, axis=-1)


def h_any(kind, profile, r, core):
    """h and dh/dr2 of the closed forms, with the series limits at r = 0."""
    geo = "line" if is_line(kind) else "point"
    safe = np.where(r > 0, r, 1.0)
    h, dh = h_closed(geo, profile, safe, core)
    h0, dh0 = H_AT_ZERO[(geo, profile)]
    n = 2 if geo == "line" else 3
    return np.where(r > 0, h, h0 / core**n), np.where(r > 0, dh, dh0 / core ** (n + 2))


def v_closed(kind, profile, x, mask=(1.0, 1.0), axes=UNIT_AXES):
    """The documented field: singular field times g(r), or the gradient of phi = (m.p) h."""
    if kind == "uniform":
        return np.broadcast_to(U, x.shape)
    p, r = offsets(kind, x, axes)
    h, dh = h_any(kind, profile, r, CORES[None])
    mask = np.asarray(mask)
    a = (STRENGTHS * mask)[None, :, None]
    m = (MOMENTS * mask[:, None])[None]
    if kind == "line_doublet":
        m = m - np.sum(m * axes[None], -1, keepdims=True) * axes[None]
    mp = np.sum(m * p, -1, keepdims=True)
    v = {
        "line_source": lambda: a * h[..., None] * p / (2 * math.pi),
        "line_vortex": lambda: a * h[..., None] * np.cross(axes[None], p) / (2 * math.pi),
        "line_doublet": lambda: (h[..., None] * m + 2 * dh[..., None] * mp * p) / (2 * math.pi),
        "point_source": lambda: a * h[..., None] * p / (4 * math.pi),
        "point_doublet": lambda: (h[..., None] * m + 2 * dh[..., None] * mp * p) / (4 * math.pi),
    }[kind]()
    return v.sum(axis=1)


def density_closed(kind, profile, x):
    """div v of sources and the curl of vortices from g'(r): a g'/(2 pi r), a g'/(4 pi r^2)."""
    _, r = offsets(kind, x)
    geo = "line" if is_line(kind) else "point"
    dg = dg_closed(geo, profile, r / CORES[None]) / CORES[None]
    dens = STRENGTHS[None] * dg / (2 * math.pi * r) if geo == "line" else (
        STRENGTHS[None] * dg / (4 * math.pi * r**2))
    if kind == "line_vortex":  # vorticity along each axis
        return np.sum(dens[..., None] * UNIT_AXES[None], axis=1)
    return dens.sum(axis=1)


# --- the points ---------------------------------------------------------------------------

_rng = np.random.default_rng(7)
N_RANDOM, N_CORE = 80, 12


def _perp_frame(a):
    ref = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = ref - ref.dot(a) * a
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _core_points(kind):
    """Points inside each core, at radii 0.05 to 0.98 core radii."""
    out = []
    for k in range(2):
        rho = _rng.uniform(0.05, 0.98, N_CORE) * CORES[k]
        if is_line(kind):
            e1, e2 = _perp_frame(UNIT_AXES[k])
            th = _rng.uniform(0, 2 * np.pi, N_CORE)
            s = _rng.uniform(-0.8, 0.8, N_CORE)
            d = np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2
            out.append(CENTRES[k] + s[:, None] * UNIT_AXES[k] + rho[:, None] * d)
        else:
            d = _rng.normal(size=(N_CORE, 3))
            out.append(CENTRES[k] + rho[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True))
    return np.concatenate(out)


X_RANDOM = _rng.uniform(-1.2, 2.2, size=(N_RANDOM, 3))
# the centres and a point on each axis: where singular fields are infinite
X_CENTRE = np.concatenate([CENTRES, CENTRES + np.array([[0.7], [-0.4]]) * UNIT_AXES])
RADII = np.array([0.3, 0.7, 1.0, 1.5, 3.0])  # in core radii
N_THETA, N_MU, N_PHI = 64, 8, 16


def _loops(kind):
    """Coaxial circles (lines) or concentric spheres (points) around each primitive, with
    the tangent, the outward normal and the quadrature weight of each point."""
    pts, tan, nrm, wts = [], [], [], []
    for k in range(2):
        for rad in RADII * CORES[k]:
            if is_line(kind):
                e1, e2 = _perp_frame(UNIT_AXES[k])
                th = np.arange(N_THETA) * 2 * np.pi / N_THETA
                n = np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2
                pts.append(CENTRES[k] + 0.37 * UNIT_AXES[k] + rad * n)
                tan.append(np.cross(UNIT_AXES[k], n))
                wts.append(np.full(N_THETA, rad * 2 * np.pi / N_THETA))
            else:
                mu, wmu = np.polynomial.legendre.leggauss(N_MU)
                ph = np.arange(N_PHI) * 2 * np.pi / N_PHI
                mu, ph = np.meshgrid(mu, ph, indexing="ij")
                wt = np.repeat(wmu, N_PHI) * (2 * np.pi / N_PHI) * rad**2
                sin = np.sqrt(1 - mu**2)
                n = np.stack([sin * np.cos(ph), sin * np.sin(ph), mu], -1).reshape(-1, 3)
                pts.append(CENTRES[k] + rad * n)
                tan.append(np.zeros_like(n))
                wts.append(wt)
            nrm.append(n)
    shape = (2, len(RADII), -1)
    return [np.concatenate(a).reshape(shape + ((3,) if a is not wts else ())) for a in
            (pts, tan, nrm, wts)]


def points(kind):
    """(pointwise probes (N, 3), loop points (L, 3)), as float64 numpy."""
    core = _core_points(kind) if kind != "uniform" else np.zeros((2 * N_CORE, 3))
    loops = _loops("line_source" if kind == "uniform" else kind)[0].reshape(-1, 3)
    return np.concatenate([X_RANDOM, core, X_CENTRE]), loops


POINTS = {kind: points(kind) for kind in {k for k, _ in CONFIGS}}
SL_RANDOM = slice(0, N_RANDOM)
SL_CORE = slice(N_RANDOM, N_RANDOM + 2 * N_CORE)
SL_CENTRE = slice(N_RANDOM + 2 * N_CORE, N_RANDOM + 2 * N_CORE + len(X_CENTRE))


# --- the probe: run eagerly -----------------------------------------------------------
# Eager evaluation compiles each small operation once per shape and dtype and reuses it for
# every (kind, profile): on this 2-core machine that is about twice as fast as compiling one
# jitted probe per configuration (reverse-mode graphs of the line groups compile slowly).


def jacobian(field, x):
    """Values at x (N, 3) and derivatives d field / dx_j, stacked on the last axis."""
    eye = jnp.eye(3, dtype=x.dtype)
    outs = [jax.jvp(field, (x,), (jnp.broadcast_to(eye[j][None, :], x.shape),)) for j in range(3)]
    return outs[0][0], jnp.stack([out[1] for out in outs], axis=-1)


def probe(prim, x, loops, derivatives=True):
    """Velocity and potential gradient at ``x`` and velocity on ``loops``; with
    ``derivatives`` also the Jacobian dv_i/dx_j, the potential and the gradient w.r.t. all
    parameters of a scalar of the velocity at the centres.

    Fields are pointwise, so forward derivatives along each axis at all points at once are
    the per-point Jacobian columns (and forward mode reuses the compiled value operations).
    """
    v = prim(jnp.concatenate([x, loops]))
    phi, gphi = jacobian(prim.potential, x)
    if not derivatives:
        return dict(v=v[: len(x)], gphi=gphi, loops=v[len(x):])
    _, jac = jacobian(prim, x)
    # weights only on the centres and axes: a NaN there survives the sum, nothing else counts
    w = jnp.zeros_like(x).at[SL_CENTRE].set(jnp.linspace(0.5, 1.5, X_CENTRE.size).reshape(
        X_CENTRE.shape))
    pgrad = eqx.filter_grad(lambda p: jnp.sum(p(x) * w))(prim)
    return dict(v=v[: len(x)], jac=jac, phi=phi, gphi=gphi, loops=v[len(x):], pgrad=pgrad)


@functools.cache
def results(kind, profile, mask=(1.0, 1.0)):
    """The float32 probe of one group (cached; float32 even when called under x64)."""
    with jax.enable_x64(False):
        x, loops = POINTS[kind]
        out = probe(build(kind, profile, mask), jnp.asarray(x, jnp.float32),
                    jnp.asarray(loops, jnp.float32), derivatives=mask == (1.0, 1.0))
        assert out["v"].dtype == jnp.float32
        return jax.tree.map(np.asarray, out)


def probe64(prim, x):
    """In float64: velocity everywhere; Jacobian and parameter gradient at the centres."""
    v, jac = jacobian(prim, x)
    w = jnp.zeros_like(x).at[SL_CENTRE].set(jnp.linspace(0.5, 1.5, X_CENTRE.size).reshape(
        X_CENTRE.shape))
    pgrad = eqx.filter_grad(lambda p: jnp.sum(p(x) * w))(prim)
    return jax.tree.map(np.asarray, dict(v=v, jac=jac[SL_CENTRE], pgrad=pgrad))


def _near_any_core(kind, x, factor):
    """Mask of the points within ``factor`` core radii of any primitive."""
    if kind == "uniform":
        return np.zeros(len(x), bool)
    _, r = offsets(kind, x)
    return np.any(r < factor * CORES[None], axis=1)


def _close(actual, desired, rtol, what, atol_scale=None):
    """|actual - desired| <= rtol (|desired| + 1e-2 max|desired|), per point (vectors)."""
    actual, desired = np.asarray(actual, np.float64), np.asarray(desired, np.float64)
    mag = np.linalg.norm(desired.reshape(len(desired), -1), axis=1)
    scale = atol_scale if atol_scale is not None else mag.max()
    err = np.linalg.norm((actual - desired).reshape(len(desired), -1), axis=1)
    bound = rtol * (mag + 1e-2 * scale)
    worst = int(np.argmax(err / bound))
    assert np.all(err <= bound), (
        f"{what}: worst point {worst}: error {err[worst]:.3g}, bound {bound[worst]:.3g}, "
        f"value {desired[worst]}")


# --- the tests ----------------------------------------------------------------------------


@pytest.mark.parametrize(("kind", "profile"), CONFIGS, ids=IDS)
def test_velocity_matches_closed_form(kind, profile):
    """Everywhere, the cores and the exact centres and axes included."""
    x, _ = POINTS[kind]
    _close(results(kind, profile)["v"], v_closed(kind, profile, x), 1e-4, "velocity")


@pytest.mark.parametrize(("kind", "profile"), CONFIGS, ids=IDS)
def test_velocity_is_gradient_of_potential(kind, profile):
    x, _ = POINTS[kind]
    res = results(kind, profile)
    singular_potential = kind == "line_vortex" or (kind, profile) == ("line_source",
                                                                      "lamb_oseen")
    if not singular_potential:
        # the regularised potential of sources and doublets is exact everywhere
        _close(res["v"], res["gphi"], 1e-4, "v vs grad phi")
        return
    # phi is the singular b theta / (2 pi) or a ln r / (2 pi): v = grad phi where the
    # profile equals the singular field (r >= R_c compact, r > 4 R_c Lamb-Oseen) ...
    far = ~_near_any_core(kind, x, {"compact": 1.0, "lamb_oseen": 4.0, "softened": 0.0}[
        profile])
    if profile != "softened":
        assert far.sum() > 20
        _close(res["v"][far], res["gphi"][far], 1e-4, "v vs grad phi outside the cores")
    # ... and for each primitive alone, everywhere: v_k = g(r_k) grad phi_k
    for k in range(2):
        mask = tuple(float(i == k) for i in range(2))
        one = results(kind, profile, mask)
        _, r = offsets(kind, x)
        off_axis = r[:, k] > 1e-3 * CORES[k]
        g = g_closed("line", profile, r[off_axis, k] / CORES[k])
        _close(one["v"][off_axis], g[:, None] * one["gphi"][off_axis], 1e-4,
               f"v_{k} vs g grad phi_{k}")


def _div_curl(jac):
    div = np.trace(jac, axis1=1, axis2=2)
    curl = np.stack([jac[:, 2, 1] - jac[:, 1, 2], jac[:, 0, 2] - jac[:, 2, 0],
                     jac[:, 1, 0] - jac[:, 0, 1]], -1)
    return div, curl


@pytest.mark.parametrize(("kind", "profile"), CONFIGS, ids=IDS)
def test_divergence_and_curl(kind, profile):
    x, _ = POINTS[kind]
    res = results(kind, profile)
    div, curl = _div_curl(res["jac"].astype(np.float64))
    scale = np.abs(res["jac"]).max()
    tol = 2e-5 * scale  # float32 round-off of derivatives of size `scale`
    zero = np.zeros(len(x))
    # away from the cores the field is potential flow: div = curl = 0
    far = ~_near_any_core(kind, x, {"compact": 1.0, "lamb_oseen": 4.0, "softened": np.inf,
                                    "none": 0.0}[profile])
    if profile != "softened":
        assert far.sum() > 20
        np.testing.assert_allclose(div[far], zero[far], atol=tol)
        np.testing.assert_allclose(curl[far], 0.0 * curl[far], atol=tol)
    # everywhere: sources have the documented divergence density and no curl, vortices the
    # documented vorticity and no divergence, doublets (gradients of a potential) no curl
    off_axis = ~_near_any_core(kind, x, 1e-3)
    if kind in ("line_source", "point_source"):
        dens = density_closed(kind, profile, x[off_axis])
        np.testing.assert_allclose(div[off_axis], dens, rtol=1e-4, atol=tol)
        np.testing.assert_allclose(curl, 0.0 * curl, atol=tol)
    elif kind == "line_vortex":
        dens = density_closed(kind, profile, x[off_axis])
        np.testing.assert_allclose(curl[off_axis], dens, rtol=1e-4, atol=tol)
        np.testing.assert_allclose(div, zero, atol=tol)
    else:
        np.testing.assert_allclose(curl, 0.0 * curl, atol=tol)
    if kind in ("line_source", "point_source", "line_vortex"):
        assert np.abs(div if kind != "line_vortex" else curl).max() > 0.1  # cores are seen


def _circulation_and_flux(kind, v):
    """Quadrature on the loops: (circulation, flux) per primitive and radius, shape (2, R)."""
    _, tan, nrm, wts = _loops(kind)
    v = v.astype(np.float64).reshape(tan.shape)
    return np.sum(np.sum(v * tan, -1) * wts, -1), np.sum(np.sum(v * nrm, -1) * wts, -1)


@pytest.mark.parametrize(("kind", "profile"), [c for c in CONFIGS if c[0] != "uniform"],
                         ids=[i for i in IDS if not i.startswith("uniform")])
def test_circulation_and_flux(kind, profile):
    """Around each primitive alone, at radii inside and outside its core: strength * g(R)."""
    geo = "line" if is_line(kind) else "point"
    frac = ad.flow.profiles.line_fraction if geo == "line" else ad.flow.profiles.point_fraction
    for k in range(2):
        mask = tuple(float(i == k) for i in range(2))
        circ, flux = _circulation_and_flux(kind, results(kind, profile, mask)["loops"])
        radii = RADII * CORES[k]
        g = g_closed(geo, profile, RADII)
        np.testing.assert_allclose(np.asarray(frac(radii, CORES[k], profile)), g, rtol=1e-5)
        expected = STRENGTHS[k] * g
        zero = np.zeros(len(RADII))
        scale = 1e-5 * abs(STRENGTHS[k])
        if kind == "line_vortex":
            np.testing.assert_allclose(circ[k], expected, rtol=1e-4, atol=scale)
            np.testing.assert_allclose(flux[k], zero, atol=scale)
        elif kind in ("line_source", "point_source"):
            np.testing.assert_allclose(flux[k], expected, rtol=1e-4, atol=scale)
            np.testing.assert_allclose(circ[k], zero, atol=scale)
        else:  # a doublet has neither (its field is odd about the centre)
            mscale = 1e-5 * np.linalg.norm(MOMENTS[k]) / CORES[k]
            np.testing.assert_allclose(flux[k], zero, atol=mscale)
            np.testing.assert_allclose(circ[k], zero, atol=mscale)


def _assert_finite(res, names):
    for name in names:
        assert np.all(np.isfinite(res[name])), name
    leaves = jax.tree.leaves(res["pgrad"])
    assert leaves and all(np.all(np.isfinite(leaf)) for leaf in leaves)


@pytest.mark.parametrize(("kind", "profile"), CONFIGS, ids=IDS)
def test_finite_at_centre_and_axis_float32(kind, profile):
    res = results(kind, profile)
    _assert_finite({n: res[n][SL_CENTRE] for n in ("v", "jac", "phi", "gphi")} | res,
                   ("v", "jac", "phi", "gphi"))
    x, _ = POINTS[kind]
    _close(res["v"][SL_CENTRE], v_closed(kind, profile, x[SL_CENTRE]), 1e-4, "v at centres")


# In float64 the doublets carry every profile (their fields use h and dh, the monopoles'
# only h), with one monopole of each geometry: every core branch at a centre, at less cost.
CONFIGS_64 = [c for c in CONFIGS if c[0] in ("uniform", "line_doublet", "point_doublet")] + [
    ("line_vortex", "compact"), ("point_source", "compact")]


@pytest.mark.parametrize(("kind", "profile"), CONFIGS_64, ids=[f"{k}-{p}" for k, p in CONFIGS_64])
def test_finite_at_centre_and_axis_float64(kind, profile, x64):
    """Also a tighter closed-form check of the whole field in float64."""
    x, _ = POINTS[kind]
    res = probe64(build(kind, profile), jnp.asarray(x))
    assert res["v"].dtype == np.float64
    _assert_finite(res, ("v", "jac"))
    _close(res["v"], v_closed(kind, profile, x), 1e-9, "velocity (float64)")
    j32 = results(kind, profile)["jac"][SL_CENTRE]
    np.testing.assert_allclose(j32, res["jac"], rtol=1e-3, atol=1e-4 * np.abs(res["jac"]).max())


@pytest.mark.parametrize(("kind", "profile"), CONFIGS, ids=IDS)
def test_speed_bound_holds(kind, profile):
    """speed_bound() >= |v| everywhere probed, cores included (the stable-dt check uses it)."""
    prim = build(kind, profile)
    res = results(kind, profile)
    speed = np.linalg.norm(np.concatenate([res["v"], res["loops"]]), axis=-1)
    assert prim.speed_bound() >= speed.max()


@pytest.mark.parametrize(("kind", "profile"), CONFIGS, ids=IDS)
def test_gradient_bound_holds(kind, profile):
    """gradient_bound() >= the spectral norm of dv/dx everywhere probed, cores included."""
    prim = build(kind, profile)
    jac = results(kind, profile)["jac"]
    assert prim.gradient_bound() >= np.linalg.norm(jac, ord=2, axis=(-2, -1)).max()


def test_gradient_bound_of_a_core_is_its_rotation_rate():
    """Inside a compact line core g = 1 - (1 - s)^4 ~ 4 s: the fluid turns as a solid at
    4 b / (2 pi R^2), the largest |grad v| of a vortex; a window adds speed x slope."""
    b, rc = 3.0, 0.2
    vortex = ad.LineVortex([[0.0, 0, 0]], [b], core_radius=rc)
    np.testing.assert_allclose(vortex.gradient_bound(), 4 * b / (2 * math.pi * rc**2), rtol=0.02)
    windowed = ad.LineVortex([[0.0, 0, 0]], [b], core_radius=rc,
                             window=ad.Window(ad.Sphere([0.0, 0, 0], 1.0), falloff=0.5))
    np.testing.assert_allclose(windowed.gradient_bound() - vortex.gradient_bound(),
                               vortex.speed_bound() * 1.875 / 0.5, rtol=1e-6)
    assert ad.Uniform([3.0, 0, 0]).gradient_bound() == 0.0
    flow = ad.Flow(a=vortex, b=windowed)
    assert flow.gradient_bound() == pytest.approx(vortex.gradient_bound()
                                                  + windowed.gradient_bound())


def test_speed_bound_of_coincident_primitives():
    """K coincident vortices turn K times as fast as one: the bound is summed over K."""
    r = jnp.linspace(0.0, 0.2, sum(map(len, POINTS["line_source"])))  # a shape compiled already
    x = jnp.stack([r, jnp.zeros_like(r), jnp.zeros_like(r)], -1)
    for profile in ("compact", "lamb_oseen", "softened"):
        for cls in (ad.LineVortex, ad.LineSource):
            prim = cls([[0.0, 0, 0]] * 3, [2.0, 2.0, 2.0], core_radius=0.05, profile=profile)
            peak = float(jnp.max(jnp.linalg.norm(prim(x), axis=-1)))
            np.testing.assert_allclose(peak, 3 * 2.0 / (2 * math.pi * 0.05)
                                       * ad.flow.profiles.peak_factors("line", profile)[0],
                                       rtol=1e-3)
            assert peak <= prim.speed_bound() <= 1.02 * peak, (cls, profile)
    for profile in ("compact", "softened"):
        prim = ad.PointSource([[0.0, 0, 0]] * 2, [-3.0, -3.0], core_radius=0.05, profile=profile)
        peak = float(jnp.max(jnp.linalg.norm(prim(x), axis=-1)))
        assert peak <= prim.speed_bound() <= 1.02 * peak, profile
    track = ad.Track([0.0, 1.0], [[1.0, 5.0], [4.0, 2.0]])  # the largest |b| per vortex: 4, 5
    prim = ad.LineVortex([[0.0, 0, 0]] * 2, track, core_radius=0.05)
    np.testing.assert_allclose(prim.speed_bound(), ad.LineVortex(
        [[0.0, 0, 0]] * 2, [4.0, 5.0], core_radius=0.05).speed_bound(), rtol=1e-6)


@pytest.mark.parametrize("kind", LINE_KINDS)
def test_parallel_line_groups_match_closed_form(kind):
    """The other two axis layouts: the default fixed vertical axis and one shared axis."""
    x = np.concatenate(POINTS["line_source"])  # the probes' shapes: operations are compiled
    tilted = np.array([2.0, -1.0, 2.0])
    for axis, unit in ((None, np.array([0.0, 0.0, 1.0])), (tilted, tilted / 3.0)):
        args = dict(axis=axis, core_radius=CORES, profile="compact")
        prim = {"line_source": lambda a: ad.LineSource(CENTRES, STRENGTHS, **a),
                "line_vortex": lambda a: ad.LineVortex(CENTRES, STRENGTHS, **a),
                "line_doublet": lambda a: ad.LineDoublet(CENTRES, MOMENTS, **a)}[kind](args)
        assert prim.shared_axis
        ref = v_closed(kind, "compact", x, axes=np.stack([unit, unit]))
        _close(prim(jnp.asarray(x, jnp.float32)), ref, 1e-4, f"axis {axis}")


# --- planar flows: the stream function ----------------------------------------------------


@pytest.fixture(scope="module")
def planar():
    """Line primitives on one shared tilted axis, plus a uniform flow in their plane."""
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    u = np.array([1.0, 2.0, 0.0])  # perpendicular to the axis
    common = dict(axis=axis * 1.5, core_radius=[0.2, 0.3])
    c = [[0.0, 0.0, 0.0], [0.9, 0.4, -0.3]]
    groups = dict(
        wind=ad.Uniform(u),
        source=ad.LineSource(c, [1.0, -0.6], **common),
        vortex=ad.LineVortex(c, [0.8, 1.7], **common),
        doublet=ad.LineDoublet(c, [[0.3, 0.2, -0.1], [0.0, -0.4, 0.5]], **common),
    )
    x = np.random.default_rng(3).uniform(-1.5, 2.0, size=(60, 3))
    d = x[:, None] - np.asarray(c)[None]
    r = np.linalg.norm(d - np.sum(d * axis, -1, keepdims=True) * axis, axis=-1)
    outside = np.all(r > np.array([0.2, 0.3]), axis=1)

    @jax.jit
    def fields(flow, x):
        v = flow.velocity(x)
        gpsi = jax.vmap(jax.grad(flow.stream_function))(x)
        return v, jnp.cross(gpsi, jnp.asarray(axis, gpsi.dtype)[None, :])

    return groups, x, outside, fields


def test_velocity_is_curl_of_stream_function(planar):
    """v = grad(psi) x axis for each line primitive and their sum (eq 4), outside cores."""
    groups, x, outside, fields = planar
    assert outside.sum() > 20
    v, v_psi = fields(ad.Flow(**groups), jnp.asarray(x, jnp.float32))
    _close(np.asarray(v)[outside], np.asarray(v_psi)[outside], 1e-4, "flow")
    # the regularised vortex stream function holds inside the cores too
    v, v_psi = fields(ad.Flow(vortex=groups["vortex"]), jnp.asarray(x, jnp.float32))
    _close(np.asarray(v), np.asarray(v_psi), 1e-4, "vortex")


def test_point_primitives_have_no_stream_function():
    with pytest.raises(TypeError, match="stream function"):
        build("point_source", "compact").stream_function(jnp.zeros(3))


# --- the Flow: superposition and contracts ------------------------------------------------


def test_flow_is_the_sum_of_its_groups():
    configs = [(k, p) for k, p in CONFIGS if p in ("compact", "none") and not k.startswith("point")]
    flow = ad.Flow(**{f"{k}_{p}": build(k, p) for k, p in configs})
    # the line probes' own points and shapes: the eager operations are compiled already
    x = np.concatenate(POINTS["line_source"])
    ref = sum(v_closed(k, p, x) for k, p in configs)
    _close(flow.velocity(jnp.asarray(x, jnp.float32)), ref, 1e-4, "flow velocity")
    assert set(flow) == {f"{k}_{p}" for k, p in configs}
    with pytest.raises(KeyError, match="no flow group 'gust'"):
        flow["gust"]


def test_velocity_does_not_retrace_when_values_change():
    traces = {"count": 0}

    @jax.jit
    def fields(flow, x):
        traces["count"] += 1
        return flow.velocity(x), flow.potential(x)

    def make(scale):
        return ad.Flow(
            wind=ad.Uniform([2.0 * scale, 0.0, 0.0]),
            cyclone=ad.LineVortex([[4.0 * scale, 0, 0]], strength=6.0 * scale,
                                  axis=[[0.0, 0.3, 1.0]], core_radius=0.1 * scale),
            inhale=ad.PointSource([[4.0, 0, 0.8 * scale]], strength=-20.0 * scale),
        )

    x = jnp.ones((2, 5, 3)) + jnp.arange(5.0)[None, :, None]  # any leading shape (..., 3)
    v1, phi1 = fields(make(1.0), x)
    v2, phi2 = fields(make(1.7), x)
    assert traces["count"] == 1
    assert v1.shape == (2, 5, 3) and phi1.shape == (2, 5)
    assert not np.allclose(v1, v2) and not np.allclose(phi1, phi2)
    # the values are those of the new flow (closed forms of the three groups at one point)
    d = np.array([1.0, 1.0, 1.0]) - [4.0 * 1.7, 0, 0]
    a = np.array([0.0, 0.3, 1.0]) / np.linalg.norm([0.0, 0.3, 1.0])
    p = d - d.dot(a) * a
    dp = np.array([1.0, 1.0, 1.0]) - [4.0, 0, 0.8 * 1.7]
    ref = ([3.4, 0, 0] + 6.0 * 1.7 * np.cross(a, p) / (2 * np.pi * p.dot(p))
           - 20.0 * 1.7 * dp / (4 * np.pi * np.linalg.norm(dp) ** 3))
    np.testing.assert_allclose(v2[0, 0], ref, rtol=1e-5)


def test_a_batch_of_flows_vmaps():
    scales = jnp.array([0.5, 1.0, 2.0])
    flows = eqx.filter_vmap(lambda s: ad.Flow(vortex=ad.LineVortex(
        [[0.0, 0, 0]], strength=s[None], core_radius=0.1)))(scales)
    x = jnp.array([[1.0, 0.0, 0.0]])
    v = eqx.filter_vmap(lambda f: f.velocity(x))(flows)
    np.testing.assert_allclose(v[:, 0, 1], np.asarray(scales) / (2 * math.pi), rtol=1e-6)


# --- bad input ----------------------------------------------------------------------------

C2 = [[0.0, 0, 0], [1.0, 0, 0]]


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: ad.LineVortex([0.0, 0, 0], 1.0), ValueError,
         r"LineVortex\.centre must have shape \(K, 3\), got \(3,\).*\[\[x, y, z\]\]"),
        (lambda: ad.PointSource([[0.0, 0]], 1.0), ValueError, r"PointSource\.centre"),
        (lambda: ad.LineSource(C2, [1.0, 2.0, 3.0]), ValueError, r"strength: 3"),
        (lambda: ad.LineVortex(C2, 1.0, core_radius=[0.1, 0.1, 0.1]), ValueError,
         r"core_radius: 3"),
        (lambda: ad.LineDoublet(C2, [[1.0, 0, 0]]), ValueError, r"moment: 1"),
        (lambda: ad.PointDoublet(C2, [[1.0, 0, 0]] * 3), ValueError, r"moment: 3"),
        (lambda: ad.LineVortex(C2, 1.0, axis=[[0, 0, 1.0]] * 3), ValueError, r"axis"),
        (lambda: ad.LineVortex(C2, [1.0, np.nan]), ValueError,
         r"LineVortex\.strength must be finite"),
        (lambda: ad.PointSource([[0.0, np.inf, 0]], 1.0), ValueError,
         r"PointSource\.centre must be finite"),
        (lambda: ad.Uniform([1.0, np.nan, 0]), ValueError, r"Uniform\.velocity must be finite"),
        (lambda: ad.Uniform([1.0, 0]), ValueError, r"Uniform\.velocity must have shape \(3,\)"),
        (lambda: ad.LineVortex(C2, 1.0, core_radius=-0.1), ValueError,
         r"LineVortex\.core_radius must be positive"),
        (lambda: ad.PointSource(C2, 1.0, core_radius=[0.1, 0.0]), ValueError,
         r"PointSource\.core_radius must be positive"),
        (lambda: ad.LineSource(C2, 1.0, axis=[0.0, 0, 0]), ValueError,
         r"LineSource\.axis must not contain zero-length"),
        (lambda: ad.LineDoublet(C2, [[1.0, 0, 0]] * 2, axis=[[0, 0, 1.0], [0, 0, 0]]),
         ValueError, r"LineDoublet\.axis must not contain zero-length"),
        (lambda: ad.LineVortex(C2, 1.0, profile="gaussian"), ValueError,
         r"LineVortex\.profile must be one of"),
        (lambda: ad.PointSource(C2, 1.0, profile="lamb_oseen"), ValueError,
         r"PointSource\.profile must be one of"),
        (lambda: ad.LineVortex(C2, "strong"), TypeError, r"LineVortex\.strength"),
        (lambda: ad.LineVortex(C2, 1.0, window="sphere"), TypeError, r"LineVortex\.window"),
        (lambda: ad.Flow(**{"my-wind": ad.Uniform([1.0, 0, 0])}), ValueError,
         r"Python identifiers.*'my-wind'"),
        (lambda: ad.Flow(**{"class": ad.Uniform([1.0, 0, 0])}), ValueError, r"'class'"),
        (lambda: ad.Flow({"wind": ad.Uniform([1.0, 0, 0])}, wind=ad.Uniform([1.0, 0, 0])),
         ValueError, r"'wind' is given twice"),
        (lambda: ad.Flow(wind=[1.0, 0, 0]), TypeError, r"flow\.wind must be a flow primitive"),
        (lambda: ad.Flow(wind=ad.Sphere([0.0, 0, 0], 1.0)), TypeError, r"flow\.wind"),
    ],
)
def test_bad_input_is_refused_with_the_parameter_named(make, error, match):
    with pytest.raises(error, match=match):
        make()


def test_positions_must_end_in_three():
    with pytest.raises(ValueError, match=r"positions must have shape \(\.\.\., 3\)"):
        ad.Uniform([1.0, 0, 0])(jnp.zeros((4, 2)))
