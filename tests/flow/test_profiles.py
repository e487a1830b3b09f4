"""Core profiles against their documented closed forms (aerodiff.flow.profiles).

The closed forms below are written from the module docstring (the fraction g of the singular
circulation / flux enclosed at radius r), independently of the implementation; the field tests
in test_primitives.py use them too.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aerodiff.flow import profiles

LINE = ("compact", "lamb_oseen", "softened")
POINT = ("compact", "softened")


# --- closed forms (float64 numpy); rho = r / R_c ------------------------------------------


def g_closed(kind, profile, rho):
    """Documented enclosed fraction g(r) of a line or point primitive."""
    rho = np.asarray(rho, np.float64)
    u = rho * rho
    inside = u < 1.0
    if kind == "line":
        if profile == "compact":
            # 1 - (1 - u)^4 expanded, so that it keeps its digits at small u
            return np.where(inside, u * (4.0 + u * (-6.0 + u * (4.0 - u))), 1.0)
        if profile == "lamb_oseen":
            return -np.expm1(-u)
        return u / (u + 1.0)
    if profile == "compact":
        return np.where(inside, (105 * rho**3 - 189 * rho**5 + 135 * rho**7 - 35 * rho**9) / 16,
                        1.0)
    return rho**3 / (u + 1.0) ** 1.5


def dg_closed(kind, profile, rho):
    """dg/dr in units of 1/R_c (hand-differentiated closed forms)."""
    rho = np.asarray(rho, np.float64)
    u = rho * rho
    inside = u < 1.0
    if kind == "line":
        if profile == "compact":
            return np.where(inside, 8 * rho * (1 - np.minimum(u, 1.0)) ** 3, 0.0)
        if profile == "lamb_oseen":
            return 2 * rho * np.exp(-u)
        return 2 * rho / (u + 1.0) ** 2
    if profile == "compact":
        return np.where(inside, 315 * u * (1 - np.minimum(u, 1.0)) ** 3 / 16, 0.0)
    return 3 * u / (u + 1.0) ** 2.5


def h_closed(kind, profile, r, core):
    """Radial function h(r^2) = g / r^2 (lines) or g / r^3 (points) and dh/d(r^2), r > 0."""
    r = np.asarray(r, np.float64)
    rho = r / core
    g = g_closed(kind, profile, rho)
    dg_dr2 = dg_closed(kind, profile, rho) / core / (2 * r)
    if kind == "line":
        return g / r**2, dg_dr2 / r**2 - g / r**4
    return g / r**3, dg_dr2 / r**3 - 1.5 * g / r**5


# h(0) and dh/dr2(0) in units of R_c^-2, R_c^-4 (lines) and R_c^-3, R_c^-5 (points): the
# series of the closed forms at r = 0.
H_AT_ZERO = {
    ("line", "compact"): (4.0, -6.0),
    ("line", "lamb_oseen"): (1.0, -0.5),
    ("line", "softened"): (1.0, -1.0),
    ("point", "compact"): (105 / 16, -189 / 16),
    ("point", "softened"): (1.0, -1.5),
}

RHO = np.concatenate([np.geomspace(1e-3, 0.5, 40), np.linspace(0.5, 1.5, 41)[1:],
                      np.geomspace(1.5, 12.0, 20)[1:]])
CASES = [("line", p) for p in LINE] + [("point", p) for p in POINT]


def _radial(kind):
    return profiles.line_radial if kind == "line" else profiles.point_radial


def test_closed_forms_are_self_consistent():
    """The hand derivatives dg/dr agree with finite differences of g (guards the helpers)."""
    rho = np.linspace(0.05, 3.0, 60)
    for kind, profile in CASES:
        fd = (g_closed(kind, profile, rho + 1e-6) - g_closed(kind, profile, rho - 1e-6)) / 2e-6
        np.testing.assert_allclose(dg_closed(kind, profile, rho), fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_radial_functions_match_closed_forms(dtype):
    with jax.enable_x64(dtype == "float64"):
        core = 0.37
        r = RHO * core
        rtol = 2e-5 if dtype == "float32" else 1e-9
        for kind, profile in CASES:
            h, dh = _radial(kind)(jnp.asarray(r * r, dtype), jnp.asarray(core, dtype), profile)
            assert h.dtype == dtype and dh.dtype == dtype
            h_ref, dh_ref = h_closed(kind, profile, r, core)
            np.testing.assert_allclose(np.asarray(h), h_ref, rtol=rtol, err_msg=f"{kind} {profile}")
            # dh loses digits where the cancelling closed form is small (the compact line
            # polynomial near its zero crossing): compare against the function's scale too
            scale = np.max(np.abs(dh_ref))
            np.testing.assert_allclose(np.asarray(dh), dh_ref, rtol=5 * rtol, atol=5 * rtol
                                       * scale, err_msg=f"{kind} {profile} dh")


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_fractions_match_documentation(dtype):
    with jax.enable_x64(dtype == "float64"):
        core = 0.2
        r = RHO * core
        tol = 1e-6 if dtype == "float32" else 1e-12
        for kind, profile in CASES:
            frac = profiles.line_fraction if kind == "line" else profiles.point_fraction
            g = np.asarray(frac(jnp.asarray(r, dtype), core, profile), np.float64)
            np.testing.assert_allclose(g, g_closed(kind, profile, RHO), rtol=10 * tol, atol=tol,
                                       err_msg=f"{kind} {profile}")
            if profile == "compact":  # the singular field from one core radius on (to ulps)
                eps = float(jnp.finfo(dtype).eps)
                assert np.max(np.abs(g[RHO >= 1.0] - 1.0)) <= 2 * eps


def test_values_at_zero_are_the_series_limits():
    core = 0.4
    for kind, profile in CASES:
        h, dh = _radial(kind)(jnp.zeros(3), core, profile)
        h0, dh0 = H_AT_ZERO[(kind, profile)]
        n = 2 if kind == "line" else 3
        np.testing.assert_allclose(np.asarray(h), h0 / core**n, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(dh), dh0 / core ** (n + 2), rtol=1e-6)


def test_lamb_oseen_documented_accuracy():
    """'within 1e-6 relative of the singular field beyond 3.72 R_c' (and not much earlier)."""
    with jax.enable_x64(True):
        rho = np.concatenate([[3.5], np.linspace(3.72, 10.0, 50)])
        g = np.asarray(profiles.line_fraction(jnp.asarray(rho), 1.0, "lamb_oseen"))
        assert np.max(1.0 - g[1:]) <= 1e-6
        assert 1.0 - g[0] > 1e-6


def test_compact_profile_is_c3_at_the_core_radius(x64):
    """Derivatives of h up to the third agree from both sides of r = R_c (float64)."""
    core = 0.5
    for kind in ("line", "point"):
        def h(r, kind=kind):
            return _radial(kind)(r * r, core, "compact")[0]

        derivs = [h]
        for _ in range(3):
            derivs.append(jax.grad(derivs[-1]))
        at = jax.jit(jax.vmap(lambda r, derivs=derivs: jnp.stack([d(r) for d in derivs])))
        left, right, far = np.asarray(at(jnp.array([core * (1 - 1e-7), core * (1 + 1e-7),
                                                    1.5 * core])))
        np.testing.assert_allclose(left, right, rtol=1e-4, atol=1e-4 * np.abs(far).max(),
                                   err_msg=kind)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_gradients_finite_at_zero_and_at_the_core_edge(dtype):
    with jax.enable_x64(dtype == "float64"):
        r2 = jnp.asarray([0.0, 1e-9, 0.0899999, 0.09], dtype)  # core^2 = 0.09
        core = jnp.full(4, 0.3, dtype)

        def f(r2, core):  # a NaN anywhere in any profile's gradient survives the sum
            return sum(jnp.sum(jnp.stack(_radial(kind)(r2, core, profile)))
                       for kind, profile in CASES)

        grads = jax.jit(jax.vmap(jax.grad(f, argnums=(0, 1))))(r2, core)
        assert all(np.all(np.isfinite(np.asarray(g))) for g in grads)


def test_unknown_profile_is_refused():
    with pytest.raises(ValueError, match="line core profile"):
        profiles.line_radial(jnp.ones(2), 1.0, "gaussian")
    with pytest.raises(ValueError, match="point core profile"):
        profiles.point_radial(jnp.ones(2), 1.0, "lamb_oseen")


def test_peak_factors_are_the_maxima_of_the_speed():
    """first: max over r of |v| of a unit monopole in core units; second: of a unit dipole."""
    rho = np.linspace(1e-4, 30.0, 300_001)
    for kind, profile in CASES:
        g = g_closed(kind, profile, rho)
        # monopole speed in units of a / (2 pi R_c) (lines) or a / (4 pi R_c^2) (points)
        mono = g / rho if kind == "line" else g / rho**2
        h, dh = h_closed(kind, profile, rho, 1.0)
        dip = np.abs(h) + 2 * rho**2 * np.abs(dh)
        first, second = profiles.peak_factors(kind, profile)
        np.testing.assert_allclose(first, mono.max(), rtol=1e-4, err_msg=f"{kind} {profile}")
        np.testing.assert_allclose(second, dip.max(), rtol=1e-4, err_msg=f"{kind} {profile}")
