"""Regularised cores of the singular primitives.

A singular line primitive's field falls off as 1/r and a point primitive's as 1/r^2; both are
infinite at r = 0, and so are all their derivatives. Each core profile replaces the singular
radial factor by a smooth one, finite with all its derivatives at r = 0 (in float32 and
float64, values and gradients alike).

We write every field through one radial function h of the squared distance r2 = r^2:

* line primitives (2D, distance r from the axis): singular h(r2) = 1/r2, so that the
  source field is a/(2 pi) d h and the vortex field b/(2 pi) (axis x d) h;
* point primitives (3D): singular h(r2) = r2^(-3/2), the source field a/(4 pi) d h.

The fraction g(R) = r2 h (lines) or r^3 h (points) at r = R is the share of the singular
circulation (vortex) or flux (source) that a circle or sphere of radius R encloses:
circulation(R) = b g(R), flux(R) = a g(R).

Profiles (``core_radius`` = R_c):

* ``"compact"`` (default): a polynomial blend inside R_c, exactly the singular field for
  r >= R_c. Lines: g = 1 - (1 - s)^4 with s = r^2 / R_c^2 (C3 at r = R_c). Points:
  g = rho^3 (105 - 189 u + 135 u^2 - 35 u^3) / 16 with rho = r / R_c, u = rho^2 (C3 at R_c).
* ``"lamb_oseen"`` (lines only): g = 1 - exp(-r^2 / R_c^2), the Lamb-Oseen vortex; within
  1e-6 relative of the singular field beyond 3.72 R_c.
* ``"softened"``: lines g = r^2 / (r^2 + R_c^2) (the peer benchmark's 1/(r^2 + rc^2) field),
  points g = r^3 / (r^2 + R_c^2)^(3/2) (Plummer). Never exactly singular: the relative
  difference at r is R_c^2 / r^2 (lines).
"""

from __future__ import annotations

from typing import Literal

import jax.numpy as jnp
import numpy as np

Profile = Literal["compact", "lamb_oseen", "softened"]
LINE_PROFILES = ("compact", "lamb_oseen", "softened")
POINT_PROFILES = ("compact", "softened")

# Point-core polynomial q(u), u = (r / R_c)^2: g = rho^3 q(u) meets g(1) = 1 and g', g'', g'''
# = 0 at rho = 1 (solve the 4x4 Hermite conditions on rho^3, rho^5, rho^7, rho^9).
_Q = (105.0 / 16, -189.0 / 16, 135.0 / 16, -35.0 / 16)


# Every branch below is written so that its value AND its derivatives stay finite where
# jnp.where does not select it: an unselected infinity still meets a zero cotangent, and
# 0 * inf = NaN. So the core polynomials see s clamped into the core, the singular branch a
# distance clamped out of it, and the core enters through powers of 1 / R_c (a power of R_c
# itself underflows: R_c^10 = 1e-40 for a 0.1 mm core, and d(1/x)/dx = -1/x^2 then divides
# by zero).


def line_radial(r2, core, profile: str):
    """h(r2) and dh/dr2 for line primitives. ``r2`` any shape, ``core`` broadcastable."""
    if profile == "softened":
        # finite for every core whose square is a normal float (the other profiles below
        # work in powers of 1 / R_c); this form's reverse pass is the cheapest (the peers'
        # value+gradient ran 20% slower with h = R_c^-2 / (1 + r2 R_c^-2))
        h = 1.0 / (r2 + core * core)
        return h, -h * h
    inv_c = 1.0 / core
    inv_c2 = inv_c * inv_c
    s = r2 * inv_c2
    if profile == "compact":
        inside = s < 1.0
        si = jnp.where(inside, s, 1.0)
        inv = 1.0 / jnp.where(inside, 1.0, r2)  # the singular branch never sees r = 0
        p = 4.0 + si * (-6.0 + si * (4.0 - si))
        dp = -6.0 + si * (8.0 - 3.0 * si)
        h = jnp.where(inside, p * inv_c2, inv)
        dh = jnp.where(inside, dp * (inv_c2 * inv_c2), -inv * inv)
        return h, dh
    if profile == "lamb_oseen":
        # series below the point where its truncation error (~s^4) meets the closed form's
        # cancellation error (~eps / s) in this dtype
        small = s < (0.1 if jnp.result_type(s) == jnp.float32 else 1e-3)
        sm = jnp.where(small, s, 0.0)
        ss = jnp.where(small, 1.0, s)
        inv_ss = 1.0 / ss
        e = jnp.exp(-ss)
        phi1 = jnp.where(small, 1.0 - sm / 2 + sm * sm / 6 - sm**3 / 24, -jnp.expm1(-ss) * inv_ss)
        # e (1 + s) - 1 written as expm1(-s) + s e: no cancellation against the 1
        dphi1 = jnp.where(
            small, -0.5 + sm / 3 - sm * sm / 8 + sm**3 / 30,
            (jnp.expm1(-ss) * inv_ss + e) * inv_ss,
        )
        return phi1 * inv_c2, dphi1 * (inv_c2 * inv_c2)
    raise ValueError(f"unknown line core profile {profile!r}; choose one of {LINE_PROFILES}")


def point_radial(r2, core, profile: str):
    """h(r2) and dh/dr2 for point primitives (singular h = r2^-3/2)."""
    inv_c = 1.0 / core
    inv_c2 = inv_c * inv_c
    inv_c3 = inv_c2 * inv_c
    if profile == "softened":
        w = 1.0 / (1.0 + r2 * inv_c2)  # (r2 + c2) w = c2
        sw = jnp.sqrt(w)
        h = inv_c3 * w * sw
        return h, -1.5 * h * w * inv_c2
    if profile == "compact":
        u = r2 * inv_c2
        inside = u < 1.0
        ui = jnp.where(inside, u, 1.0)
        inv = 1.0 / jnp.where(inside, 1.0, r2)
        hs = inv * jnp.sqrt(inv)
        q = _Q[0] + ui * (_Q[1] + ui * (_Q[2] + ui * _Q[3]))
        dq = _Q[1] + ui * (2 * _Q[2] + ui * 3 * _Q[3])
        h = jnp.where(inside, q * inv_c3, hs)
        dh = jnp.where(inside, dq * (inv_c3 * inv_c2), -1.5 * hs * inv)
        return h, dh
    raise ValueError(f"unknown point core profile {profile!r}; choose one of {POINT_PROFILES}")


def line_fraction(radius, core, profile: str):
    """Share g(R) of the singular circulation / flux enclosed at radius R (lines)."""
    r2 = jnp.asarray(radius) ** 2
    return r2 * line_radial(r2, core, profile)[0]


def point_fraction(radius, core, profile: str):
    """Share g(R) of the singular flux through a sphere of radius R (points)."""
    r = jnp.asarray(radius)
    return r**3 * point_radial(r * r, core, profile)[0]


def _peaks(radial, profile):
    """Dimensionless maxima over r, in units of the core radius (core 1):

    the speeds of a monopole, max r h, and of a dipole, max h + 2 r2 |dh|; the velocity
    gradients (spectral norm bounds) of a monopole, max(|h|, |h + 2 r2 dh|) (its Jacobian
    h I + 2 dh d d^T has these eigenvalues), and of a dipole, max 6 r |dh| + 4 r^3 |d2h|
    (the Jacobian of m h + 2 dh (m . d) d, per unit |m|).
    """
    rho = np.linspace(1e-4, 20.0, 200_001)
    r2 = rho**2
    h, dh = (np.asarray(a, dtype=np.float64) for a in radial(r2, 1.0, profile))
    d2h = np.gradient(dh, r2)
    # |v| of a monopole is |a| h r / (2 pi) (lines) or / (4 pi) (points): rho h in core units
    return (float(np.max(rho * h)), float(np.max(np.abs(h) + 2 * r2 * np.abs(dh))),
            float(np.max(np.maximum(np.abs(h), np.abs(h + 2 * r2 * dh)))),
            float(np.max(6 * rho * np.abs(dh) + 4 * rho**3 * np.abs(d2h))))


_PEAK_CACHE: dict[tuple[str, str], tuple[float, float, float, float]] = {}


def _cached_peaks(kind: str, profile: str) -> tuple[float, float, float, float]:
    key = (kind, profile)
    if key not in _PEAK_CACHE:
        import jax

        with jax.ensure_compile_time_eval():
            _PEAK_CACHE[key] = _peaks(line_radial if kind == "line" else point_radial, profile)
    return _PEAK_CACHE[key]


def peak_factors(kind: str, profile: str) -> tuple[float, float]:
    """Dimensionless maxima used to bound a primitive's speed anywhere in space.

    For a line primitive of strength a and core R_c: max |v| = |a| / (2 pi R_c) * first;
    for a point primitive: |a| / (4 pi R_c^2) * first. Dipoles use the second number with
    |m| / (2 pi R_c^2) or |m| / (4 pi R_c^3).
    """
    return _cached_peaks(kind, profile)[:2]


def gradient_peak_factors(kind: str, profile: str) -> tuple[float, float]:
    """Dimensionless maxima used to bound a primitive's velocity gradient |grad v| (1/s).

    For a line primitive of strength a and core R_c: max |grad v| <= |a| / (2 pi R_c^2) *
    first; for a point primitive: |a| / (4 pi R_c^3) * first. Dipoles use the second number
    with |m| / (2 pi R_c^3) or |m| / (4 pi R_c^4).
    """
    return _cached_peaks(kind, profile)[2:]
