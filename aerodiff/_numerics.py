"""Small array helpers shared by every layer: a norm and unit vectors with finite gradients
at zero, a perpendicular frame, and per-point evaluation of formulas written for one point."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def safe_norm(v: Float[ArrayLike, "..."], axis: int = -1, keepdims: bool = False) -> Array:
    """|v| along ``axis``, with a finite (zero) gradient where v = 0.

    The square root of zero is never differentiated: the guarded argument keeps
    ``jnp.where`` from multiplying an infinite derivative by a zero cotangent.
    """
    n2 = jnp.sum(v * v, axis=axis, keepdims=keepdims)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def unit(v: Float[ArrayLike, "... 3"]) -> Float[Array, "... 3"]:
    """``v`` normalised along its last axis. Constructors refuse zero vectors; the floor
    keeps a zero vector's value and gradient finite."""
    v = jnp.asarray(v)
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    return v * jax.lax.rsqrt(jnp.maximum(n2, 1e-30))


def perpendicular_frame(a: Float[ArrayLike, "... 3"]) -> tuple[Array, Array]:
    """Unit vectors (e1, e2), each of ``a``'s shape (..., 3), with (e1, e2, a) a right-handed
    orthonormal frame for unit vectors ``a``. e1 is the x axis (or y, for an ``a`` near x)
    made perpendicular to ``a``."""
    a = jnp.asarray(a)
    ex = jnp.array([1.0, 0.0, 0.0], a.dtype)
    ey = jnp.array([0.0, 1.0, 0.0], a.dtype)
    ref = jnp.where(jnp.abs(a[..., :1]) < 0.9, ex, ey)
    e1 = unit(ref - jnp.sum(ref * a, -1, keepdims=True) * a)
    return e1, jnp.cross(a, e1)


def pointwise(method):
    """Evaluate ``method(self, x, *args, **kwargs)`` for one point x (3,), mapped over x of
    shape (..., 3) (the other arguments are shared by all points).

    Formulas that combine a point with (K, 3) parameters need no implicit rank broadcasting
    when they are written for one point.
    """

    @functools.wraps(method)
    def wrapper(self, x, *args, **kwargs):
        def one(xi):
            return method(self, xi, *args, **kwargs)

        return jnp.vectorize(one, signature="(3)->()")(jnp.asarray(x))

    return wrapper
