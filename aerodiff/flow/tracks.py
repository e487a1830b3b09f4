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

from .._checks import as_float_array, is_concrete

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
                    f"Track.times must be strictly increasing, got {np.asarray(self.times)!r}"
                )

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the parameter the track stands for (its values without the keyframe axis)."""
        return tuple(self.values.shape[1:])

    def __call__(self, t) -> Array:
        times, values = self.times, self.values
        if times.shape[0] == 1:
            return values[0]
        t = jnp.clip(jnp.asarray(t, times.dtype), times[0], times[-1])
        i = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, times.shape[0] - 2)
        t0, t1 = times[i], times[i + 1]
        h = t1 - t0
        u = (t - t0) / h
        y0, y1 = values[i], values[i + 1]
        if self.interpolation == "linear":
            return y0 + u * (y1 - y0)
        slopes = _fritsch_butland_slopes(times, values)
        m0, m1 = slopes[i], slopes[i + 1]
        u2, u3 = u * u, u * u * u
        h00 = 2 * u3 - 3 * u2 + 1
        h10 = u3 - 2 * u2 + u
        h01 = -2 * u3 + 3 * u2
        h11 = u3 - u2
        return h00 * y0 + h10 * h * m0 + h01 * y1 + h11 * h * m1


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


def param_keyframe_values(param) -> Array:
    """All values a parameter takes at its keyframes, shape (M, *S) (M = 1 for constants)."""
    return param.values if isinstance(param, Track) else param[None]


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
