"""Reparametrisations: each free parameter p as a smooth function of an unconstrained y.

An optimiser moves a dimensionless, unconstrained variable y of the parameter's shape; the
parameter's bounds choose the map (s is the parameter's scale, p0 its initial value):

=================  ========================  ==========================================
class              bounds                    p(y)
=================  ========================  ==========================================
:class:`Unbounded` none                      p0 + s y
:class:`Softplus`  (lo, None) / (None, hi)   lo + s softplus(y)  /  hi - s softplus(y)
:class:`Logistic`  (lo, hi)                  lo + (hi - lo) sigmoid(y)
=================  ========================  ==========================================

The bounded forms are evaluated as ``p0 + s (softplus(y) - softplus(y0))`` (and likewise),
the same function, but p0 exactly at y0 = :meth:`~AbstractReparam.from_value` (p0); they are
then clipped to the bounds, which only acts on the last rounding error.

:class:`IncreasingTimes` keeps a Track's keyframe times strictly increasing: they are
parametrised by their gaps, each at least ``GAP_FRACTION`` = 1e-3 of the smallest initial
gap (``gap = gap_min + s softplus(y)``, s the initial gap), anchored at the first keyframe
(affine or one-sided as above; bounded above only: at the last). With bounds ``(lo, hi)``
(one interval for all keyframes) the times are a stick-breaking sequence: each keyframe takes
the fraction sigmoid(y_i) of what is left of the interval after the previous one, so every y
gives ordered times inside the bounds. Like the bounded forms, the times are evaluated
relative to their initial values, so y0 reproduces them exactly.

Scales (:func:`auto_scale`; ``free(scale=...)`` overrides them): a strength-like parameter
is scaled element by element by its own magnitude |p0| (floored at ``SCALE_FLOOR`` = 1e-3 of
the parameter's largest), so that strengths spanning orders of magnitude all move by O(1) in
y; a vector parameter (``VECTOR_FIELDS``) has one scale, its largest vector norm: a position
is not a ratio quantity, and a centre near the origin moves as easily as one far away. A
parameter that is zero everywhere has scale 1 (SI unit).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from .._checks import brief

VECTOR_FIELDS = frozenset({
    "centre", "axis", "moment", "velocity", "velocities", "positions", "gravity", "normal",
    "lo", "hi",
})
"""Fields that hold 3-vectors: one scale per parameter (its largest norm), not per element."""

GAP_FRACTION = 1e-3
"""Keyframe gaps never shrink below this fraction of the smallest initial gap."""

SCALE_FLOOR = 1e-3
"""Strength-like scales are floored at this fraction of the parameter's largest magnitude."""


def softplus_inv(u: ArrayLike) -> Array:
    """softplus^-1(u) = log(expm1(u)) for u > 0, without overflow for large u."""
    u = jnp.asarray(u)
    return u + jnp.log(-jnp.expm1(-u))


def logit(q: ArrayLike) -> Array:
    """sigmoid^-1(q) for 0 < q < 1."""
    q = jnp.asarray(q)
    return jnp.log(q) - jnp.log1p(-q)


class AbstractReparam(eqx.Module):
    """One free parameter: its unconstrained variable y <-> its physical value p.

    Attributes:
        p0: the initial value (the parameter's shape).
        y0: ``from_value(p0)``, the variable that reproduces it exactly.
        scale: s, the parameter's typical change per unit of y (its shape).
        lo, hi: the bounds (None for an open side).
    """

    p0: eqx.AbstractVar[Array]
    y0: eqx.AbstractVar[Array]
    scale: eqx.AbstractVar[Array]
    lo: eqx.AbstractVar[Array | None]
    hi: eqx.AbstractVar[Array | None]

    @abc.abstractmethod
    def to_value(self, y: Array) -> Array:
        """The physical value p(y), inside the bounds for every finite y."""

    @abc.abstractmethod
    def from_value(self, p: Array) -> Array:
        """The y with ``to_value(y) == p`` (up to rounding; exactly for p0), for p strictly
        inside the bounds."""


class Unbounded(AbstractReparam):
    """p = p0 + s y, no bounds."""

    p0: Array
    y0: Array
    scale: Array
    lo: Array | None
    hi: Array | None

    def __init__(self, p0: Array, scale: Array):
        self.p0, self.scale, self.lo, self.hi = p0, scale, None, None
        self.y0 = jnp.zeros_like(p0)

    def to_value(self, y: Array) -> Array:
        return self.p0 + self.scale * y

    def from_value(self, p: Array) -> Array:
        return (p - self.p0) / self.scale


class Softplus(AbstractReparam):
    """One bound: p = lo + s softplus(y) or p = hi - s softplus(y); the other side is None."""

    p0: Array
    y0: Array
    scale: Array
    lo: Array | None
    hi: Array | None

    def __init__(self, p0: Array, scale: Array, lo: Array | None, hi: Array | None):
        if (lo is None) == (hi is None):
            raise ValueError("Softplus: give exactly one bound, lo or hi")
        self.p0, self.scale, self.lo, self.hi = p0, scale, lo, hi
        self.y0 = self.from_value(p0)

    def _side(self) -> tuple[Array, float]:
        """The bound and the sign of p - bound inside it."""
        if self.lo is not None:
            return self.lo, 1.0
        assert self.hi is not None  # one side is set (__init__)
        return self.hi, -1.0

    def to_value(self, y: Array) -> Array:
        bound, sign = self._side()
        p = self.p0 + sign * self.scale * (jax.nn.softplus(y) - jax.nn.softplus(self.y0))
        return jnp.maximum(p, bound) if sign > 0 else jnp.minimum(p, bound)

    def from_value(self, p: Array) -> Array:
        bound, sign = self._side()
        return softplus_inv(sign * (p - bound) / self.scale)


class Logistic(AbstractReparam):
    """Two bounds: p = lo + (hi - lo) sigmoid(y). Its ``scale`` is kept for the record (a
    scene file writes it); the map does not use it."""

    p0: Array
    y0: Array
    scale: Array
    lo: Array | None
    hi: Array | None

    def __init__(self, p0: Array, scale: Array, lo: Array, hi: Array):
        self.p0, self.scale, self.lo, self.hi = p0, scale, lo, hi
        self.y0 = self.from_value(p0)

    def _interval(self) -> tuple[Array, Array]:
        assert self.lo is not None and self.hi is not None  # both set (__init__)
        return self.lo, self.hi

    def to_value(self, y: Array) -> Array:
        lo, hi = self._interval()
        p = self.p0 + (hi - lo) * (jax.nn.sigmoid(y) - jax.nn.sigmoid(self.y0))
        return jnp.clip(p, lo, hi)

    def from_value(self, p: Array) -> Array:
        lo, hi = self._interval()
        return logit((p - lo) / (hi - lo))


class IncreasingTimes(AbstractReparam):
    """Keyframe times (M,) by their gaps, strictly increasing for every y (module docstring).

    Attributes:
        lo, hi: scalar bounds of all the keyframes, or None.
        gap_min: the smallest gap, s (``GAP_FRACTION`` of the smallest initial gap).
    """

    p0: Array
    y0: Array
    scale: Array
    lo: Array | None
    hi: Array | None
    gap_min: Array

    def __init__(self, p0: Array, scale: Array, lo: Array | None, hi: Array | None,
                 gap_min: Array):
        self.p0, self.scale, self.lo, self.hi, self.gap_min = p0, scale, lo, hi, gap_min
        self.y0 = self.from_value(p0)

    def to_value(self, y: Array) -> Array:
        # as p0 + (T(y) - T(y0)): the same map up to rounding, but exact at y0
        t = self.p0 + (self._times(y) - self._times(self.y0))
        if self.lo is not None:
            t = jnp.maximum(t, self.lo)
        return t if self.hi is None else jnp.minimum(t, self.hi)

    def _times(self, y: Array) -> Array:
        s, g, m = self.scale, self.gap_min, y.shape[0]
        if self.lo is not None and self.hi is not None:
            # stick breaking: what is left of the interval after keyframe i is
            # L prod_{j<=i} (1 - sigmoid(y_j)), with L the interval less the minimum gaps
            span = self.hi - self.lo - (m - 1) * g
            left = span * jnp.exp(jnp.cumsum(jax.nn.log_sigmoid(-y)))
            return self.lo + jnp.arange(m, dtype=y.dtype) * g + (span - left)
        if self.hi is not None:
            # anchored at the last keyframe: y[i] (i < M-1) sets the gap to keyframe i+1
            gaps = g + s[:-1] * jax.nn.softplus(y[:-1])
            last = self.hi - s[-1] * jax.nn.softplus(y[-1])
            back = jnp.concatenate([jnp.cumsum(gaps[::-1])[::-1], jnp.zeros((1,), y.dtype)])
            return last - back
        gaps = g + s[1:] * jax.nn.softplus(y[1:])
        if self.lo is not None:
            first = self.lo + s[0] * jax.nn.softplus(y[0])
        else:
            first = self.p0[0] + s[0] * y[0]
        return first + jnp.concatenate([jnp.zeros((1,), y.dtype), jnp.cumsum(gaps)])

    def from_value(self, p: Array) -> Array:
        s, g, m = self.scale, self.gap_min, p.shape[0]
        dgap = jnp.diff(p) - g  # the softplus parts of the gaps
        if self.lo is not None and self.hi is not None:
            span = self.hi - self.lo - (m - 1) * g
            left = self.hi - p - jnp.arange(m - 1, -1, -1, dtype=p.dtype) * g  # L - r_i > 0
            before = jnp.concatenate([span[None], left[:-1]])
            return jnp.log(before - left) - jnp.log(left)
        if self.hi is not None:
            return jnp.concatenate([softplus_inv(dgap / s[:-1]),
                                    softplus_inv((self.hi - p[-1:]) / s[-1:])])
        if self.lo is not None:
            first = softplus_inv((p[:1] - self.lo) / s[:1])
        else:
            first = (p[:1] - self.p0[:1]) / s[:1]
        return jnp.concatenate([first, softplus_inv(dgap / s[1:])])


# --- from the user's bounds and scales -----------------------------------------------------


def reparam_for(name: str, field: str, p0: Array, times: bool, bound: Any,
                user_scale: Any) -> AbstractReparam:
    """The reparametrisation of the free parameter ``name`` (its scene field ``field``,
    initial value ``p0``; ``times``: a Track's keyframe times) with ``bound`` ((lo, hi) with
    None for an open side, or None) and a user's scale (or None: :func:`auto_scale`).

    Raises:
        ValueError: bounds that are not a pair, do not broadcast, are empty or do not hold
            ``p0`` strictly inside; a scale that does not broadcast or is not positive.
    """
    lo_in, hi_in = (None, None) if bound is None else _bound_pair(name, bound)
    if times:
        return _times_reparam(name, p0, lo_in, hi_in, user_scale)
    dtype, shape = p0.dtype, tuple(p0.shape)
    p0_np = np.asarray(p0, dtype=float)
    lo = _as_side(name, "lo", lo_in, shape, dtype)
    hi = _as_side(name, "hi", hi_in, shape, dtype)
    _check_inside(name, p0_np, lo, hi)
    s_np = auto_scale(field, p0_np) if user_scale is None else _user_scale(
        name, user_scale, shape)
    s = jnp.asarray(s_np, dtype)
    if lo is not None and hi is not None:
        return Logistic(p0, s, lo, hi)
    if lo is not None:
        return Softplus(p0, s, lo, None)
    if hi is not None:
        return Softplus(p0, s, None, hi)
    return Unbounded(p0, s)


def _times_reparam(name: str, p0: Array, lo_in: Any, hi_in: Any,
                   user_scale: Any) -> IncreasingTimes:
    dtype, m = p0.dtype, p0.shape[0]
    p0_np = np.asarray(p0, dtype=float)
    sides = []
    for which, value in (("lo", lo_in), ("hi", hi_in)):
        if value is not None and np.size(value) != 1:
            raise ValueError(
                f"free: bounds[{name!r}] {which} must be one number for all keyframe times "
                f"(they stay ordered inside one interval), got shape {np.shape(value)}"
            )
        sides.append(_as_side(name, which, None if value is None else np.ravel(value)[0], (),
                              dtype))
    lo, hi = sides
    _check_inside(name, p0_np, None if lo is None else np.full(m, float(lo)),
                  None if hi is None else np.full(m, float(hi)))
    gaps = np.diff(p0_np)
    gap_min = GAP_FRACTION * float(np.min(gaps)) if m > 1 else 0.0
    if user_scale is not None:
        s_np = _user_scale(name, user_scale, (m,))
    else:
        # the anchor keyframe moves by about a mean gap per unit of y, each gap by itself
        anchor = float(np.mean(gaps)) if m > 1 else (abs(float(p0_np[0])) or 1.0)
        if lo is None and hi is not None:
            s_np = np.concatenate([gaps, [anchor]])
        else:
            s_np = np.concatenate([[anchor], gaps])
    return IncreasingTimes(p0, jnp.asarray(s_np, dtype), lo, hi, jnp.asarray(gap_min, dtype))


def _bound_pair(name: str, bound: Any) -> tuple[Any, Any]:
    if not isinstance(bound, Sequence) or isinstance(bound, str) or len(bound) != 2:
        raise ValueError(
            f"free: bounds[{name!r}] must be a pair (lo, hi) with None for an open side, "
            f"got {bound!r}"
        )
    return bound[0], bound[1]


def _as_side(name: str, which: str, value: Any, shape: tuple[int, ...],
             dtype: Any) -> Array | None:
    """A bound side as an array of the parameter's shape, or None for an open side."""
    if value is None:
        return None
    arr = _numbers(f"bounds[{name!r}] {which}", value)
    if arr.ndim == 0 and math.isinf(float(arr)):
        return None
    if not np.all(np.isfinite(arr)):
        raise ValueError(
            f"free: bounds[{name!r}] {which} must be finite numbers or None for an open side, "
            f"got {brief(arr)}"
        )
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(
            f"free: bounds[{name!r}] {which} has shape {arr.shape}, which does not broadcast "
            f"to the parameter's shape {tuple(shape)}"
        ) from None
    return jnp.asarray(arr, dtype)


def auto_scale(field: str, p0: np.ndarray) -> np.ndarray:
    """The automatic scale s of a parameter of the scene field ``field`` (module
    docstring), the shape of ``p0``."""
    if field in VECTOR_FIELDS and p0.ndim >= 1 and p0.shape[-1] == 3:
        big = float(np.max(np.linalg.norm(p0, axis=-1))) if p0.size else 0.0
        return np.full(p0.shape, big if big > 0 else 1.0)
    mag = np.abs(p0)
    big = float(np.max(mag)) if mag.size else 0.0
    if big == 0.0:
        return np.ones(p0.shape)
    return np.maximum(mag, SCALE_FLOOR * big)


def _numbers(what: str, value: Any) -> np.ndarray:
    """``value`` as float64 numbers, or a TypeError naming ``what`` (never numpy's own)."""
    if isinstance(value, str | bool) or value is None:
        raise TypeError(f"free: {what} must be a number or an array of numbers, got {value!r}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"free: {what} must be a number or an array of numbers, "
                        f"got {value!r}") from None


def _user_scale(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = _numbers(f"scale[{name!r}]", value)
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(
            f"free: scale[{name!r}] has shape {arr.shape}, which does not broadcast to the "
            f"parameter's shape {tuple(shape)}"
        ) from None
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"free: scale[{name!r}] must be positive and finite, got {brief(arr)}")
    return arr


def _indices(bad: np.ndarray) -> list[tuple[int, ...]]:
    return [tuple(int(i) for i in ix) for ix in np.argwhere(bad)][:5]


def _check_inside(name: str, p0: np.ndarray, lo: ArrayLike | None,
                  hi: ArrayLike | None) -> None:
    """Refuse bounds that do not contain the initial value strictly."""
    if lo is not None and hi is not None:
        bad = ~(np.asarray(lo) < np.asarray(hi))
        if np.any(bad):
            raise ValueError(
                f"free: bounds[{name!r}] are empty: lo must be below hi, got lo = "
                f"{np.asarray(lo)[bad]} and hi = {np.asarray(hi)[bad]} at indices "
                f"{_indices(bad)}"
            )
    for side, arr in (("lower", lo), ("upper", hi)):
        if arr is None:
            continue
        b = np.asarray(arr)
        bad = ~(p0 > b) if side == "lower" else ~(p0 < b)
        if np.any(bad):
            rel = "above" if side == "lower" else "below"
            raise ValueError(
                f"free: the initial value of {name} must lie strictly {rel} its {side} bound: "
                f"initial {p0[bad][:5]} vs bound {b[bad][:5]} at indices {_indices(bad)}. "
                "Widen the bounds or move the initial design inside them."
            )
