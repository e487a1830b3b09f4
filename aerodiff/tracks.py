"""Time-varying parameters: keyframed tracks (the paper's "time-dependent flows").

Any parameter of a flow primitive is either a constant array or a :class:`Track`. A track of a
group of K primitives holds M keyframe times shared by the group and M values per primitive;
between keyframes it interpolates, outside them it holds the first or last value. Times and
values are array leaves, so both can be optimised.
"""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checks import as_float_array, brief, is_concrete

Interpolation = Literal["linear", "monotone"]


class Track(eqx.Module):
    """A keyframed parameter track.

    Arguments:
        times: keyframe times in s, shape (M,), strictly increasing, M >= 1.
        values: keyframe values, shape (M, *S) where S is the parameter's own shape
            (e.g. (K, 3) for the centres of K primitives).
        interpolation: ``"linear"`` (piecewise linear) or ``"monotone"`` (C1 piecewise cubic
            Hermite with Fritsch-Butland slopes: it never overshoots the keyframe values).

    Calling the track at a scalar time ``t`` gives an array of shape S.
    """

    times: Float[Array, " M"]
    values: Float[Array, "M ..."]
    interpolation: Interpolation = eqx.field(static=True, default="linear")

    def __init__(self, times, values, interpolation: Interpolation = "linear"):
        self.times = as_float_array("Track.times", times, ("M",))
        if self.times.shape[0] == 0:
            raise ValueError("Track.times is empty: a track needs at least one keyframe")
        self.values = as_float_array("Track.values", values)
        if self.values.ndim == 0 or self.values.shape[0] != self.times.shape[0]:
            raise ValueError(
                "Track.values must have the keyframes on its first axis, shape (M, ...) with "
                f"M = {self.times.shape[0]} (len(times)), got {tuple(self.values.shape)}"
            )
        if interpolation not in ("linear", "monotone"):
            raise ValueError(
                f"Track.interpolation must be 'linear' or 'monotone', got {interpolation!r}"
            )
        self.interpolation = interpolation
        if is_concrete(self.times) and self.times.shape[0] > 1:
            if not bool(np.all(np.diff(np.asarray(self.times)) > 0)):
                raise ValueError(
                    f"Track.times must be strictly increasing, got {brief(self.times)}")

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the parameter the track stands for (its values without the keyframe axis)."""
        return tuple(self.values.shape[1:])

    def __call__(self, t) -> Array:
        if self.interpolation == "linear":
            return interpolate(self.times, self.values, t)
        times, values = self.times, self.values
        if times.shape[0] == 1:
            return values[0]
        t = jnp.clip(jnp.asarray(t, times.dtype), times[0], times[-1])
        i = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, times.shape[0] - 2)
        t0, t1 = times[i], times[i + 1]
        h = t1 - t0
        u = (t - t0) / h
        slopes = _fritsch_butland_slopes(times, values)
        return _hermite(u, h, values[i], values[i + 1], slopes[i], slopes[i + 1])


def interpolate(times: Float[Array, " M"], values: Float[Array, "M ..."], t) -> Array:
    """``values`` (M, ...) at keyframe ``times`` (M,), interpolated linearly at times ``t`` (any
    shape) -> t.shape + values.shape[1:]; held constant before the first keyframe and after the
    last. Tracks, targets (a trajectory's saved frames are keyframes), plots and exports all
    interpolate through this."""
    t = jnp.asarray(t, times.dtype)
    if times.shape[0] == 1:
        return jnp.broadcast_to(values[0], t.shape + values.shape[1:])
    # t is clipped, not u: a clip's derivative is split at a tie, and a step landing exactly
    # on a keyframe (u = 0) would halve the derivative with respect to the keyframe times
    t = jnp.clip(t, times[0], times[-1])
    i = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, times.shape[0] - 2)
    t0, t1 = times[i], times[i + 1]
    u = (t - t0) / (t1 - t0)
    u = u.reshape(u.shape + (1,) * (values.ndim - 1))
    return values[i] + u * (values[i + 1] - values[i])


def catmull_rom(times: Float[Array, " P"], points: Float[Array, "P 3"], t) -> Array:
    """The C1 Catmull-Rom spline through ``points`` (P, 3) at ``times`` (P,), at times ``t``
    (F,) -> (F, 3): cubic Hermite segments whose tangent at a point is the secant of its two
    neighbours, one-sided at the ends; with two points it is the straight line. Held constant
    outside the times."""
    t = jnp.clip(t, times[0], times[-1])  # not u: see interpolate
    i = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, times.shape[0] - 2)
    t0 = times[i]
    h = (times[i + 1] - t0)[:, None]
    u = (t - t0)[:, None] / h
    secant = jnp.diff(points, axis=0) / jnp.diff(times)[:, None]
    inner = (points[2:] - points[:-2]) / (times[2:] - times[:-2])[:, None]
    tangents = jnp.concatenate([secant[:1], inner, secant[-1:]], axis=0)
    return _hermite(u, h, points[i], points[i + 1], tangents[i], tangents[i + 1])


def _hermite(u, h, y0, y1, m0, m1):
    """The cubic Hermite segment from y0 to y1 with slopes m0, m1 over a step h, at u in [0, 1]."""
    u2, u3 = u * u, u * u * u
    return ((2 * u3 - 3 * u2 + 1) * y0 + (u3 - 2 * u2 + u) * h * m0
            + (-2 * u3 + 3 * u2) * y1 + (u3 - u2) * h * m1)


def _fritsch_butland_slopes(times, values):
    """Monotone slopes: harmonic mean of neighbouring secants, zero at local extrema."""
    h = jnp.diff(times).reshape((-1,) + (1,) * (values.ndim - 1))
    delta = jnp.diff(values, axis=0) / h
    d0, d1 = delta[:-1], delta[1:]
    same_sign = d0 * d1 > 0
    denom = jnp.where(same_sign, d0 + d1, 1.0)  # safe: the other branch is never used
    interior = jnp.where(same_sign, 2.0 * d0 * d1 / denom, 0.0)
    return jnp.concatenate([delta[:1], interior, delta[-1:]], axis=0)


def evaluate(param, t) -> Array:
    """The value of a constant-or-track parameter at time ``t``."""
    return param(t) if isinstance(param, Track) else param


def param_shape(param) -> tuple[int, ...]:
    return param.shape if isinstance(param, Track) else tuple(param.shape)


def param_keyframe_values(param) -> Array | np.ndarray:
    """All values a parameter takes at its keyframes, shape (M, *S) (M = 1 for constants).

    A concrete constant comes back as a NumPy view: the stability check reads these for
    every primitive before each simulation, and indexing a JAX array there dispatches an
    operation each time (2-3 ms per ``simulate`` call on the peers' scene)."""
    if isinstance(param, Track):
        return param.values
    if not is_concrete(param):
        return param[None]
    return np.asarray(param)[None]


def as_param(name: str, value, shape) -> Array | Track:
    """Convert a constant or a :class:`Track` and check its parameter shape."""
    if isinstance(value, Track):
        if value.values.ndim - 1 != len(shape) or any(
            isinstance(s, int) and s != d for s, d in zip(shape, value.shape, strict=False)
        ):
            inner = ", ".join(str(s) for s in shape)
            raise ValueError(
                f"{name} is a Track whose values must have shape (M, {inner}), "
                f"got {tuple(value.values.shape)}"
            )
        return value
    return as_float_array(name, value, shape)
