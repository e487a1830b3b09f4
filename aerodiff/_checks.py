"""Input checks made in plain Python, before anything is traced.

Every public constructor converts its inputs with these helpers, so a wrong shape or a
negative mass is refused at the line that made it, with the parameter's name in the message.
Values are only checked when they are concrete: under ``jit``/``vmap`` the shapes are still
checked, the values cannot be.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.core import Tracer


def is_concrete(x) -> bool:
    """True when every array leaf of ``x`` holds a value (is not a tracer)."""
    return not any(isinstance(leaf, Tracer) for leaf in jax.tree_util.tree_leaves(x))


def _shape_text(shape: Sequence[int | str]) -> str:
    inner = ", ".join(str(s) for s in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def as_float_array(name: str, value, shape: Sequence[int | str] | None = None) -> jax.Array:
    """Convert ``value`` to a floating array and check its shape.

    ``shape`` may contain ints (fixed sizes) and strings (named sizes that must agree between
    the parameters of one object; they are only matched here against themselves, see
    :func:`check_same_size`). Raises ``TypeError`` for non-numeric input and ``ValueError``
    for a wrong shape or a non-finite value.
    """
    if isinstance(value, str) or value is None:
        raise TypeError(f"{name} must be a number or an array of numbers, got {value!r}")
    try:
        arr = jnp.asarray(value)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name} must be a number or an array of numbers, got {value!r}") from e
    if not (jnp.issubdtype(arr.dtype, jnp.floating) or jnp.issubdtype(arr.dtype, jnp.integer)
            or arr.dtype == jnp.bool_):
        raise TypeError(f"{name} must be numeric, got dtype {arr.dtype}")
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        arr = arr.astype(jnp.result_type(float))
    if shape is not None:
        ok = arr.ndim == len(shape) and all(
            isinstance(s, str) or s == d for s, d in zip(shape, arr.shape, strict=False)
        )
        if not ok:
            raise ValueError(
                f"{name} must have shape {_shape_text(shape)}, got {tuple(arr.shape)}"
            )
    check_finite(name, arr)
    return arr


def check_finite(name: str, arr) -> None:
    if is_concrete(arr) and not bool(np.all(np.isfinite(np.asarray(arr)))):
        raise ValueError(f"{name} must be finite, got {np.asarray(arr)!r}")


def check_positive(name: str, arr, *, allow_zero: bool = False) -> None:
    if not is_concrete(arr):
        return
    a = np.asarray(arr)
    bad = a < 0 if allow_zero else a <= 0
    if np.any(bad):
        what = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be {what}, got {a!r}")


def positive_number(name: str, value, unit: str) -> float:
    """``value`` as a float, or a ValueError naming ``name`` unless it is a finite number > 0
    (not a bool); ``unit`` completes the message, e.g. "of seconds" or "(1/s)"."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) \
            or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number {unit}, got {value!r}")
    return float(value)


def check_nonzero_vectors(name: str, arr) -> None:
    if not is_concrete(arr):
        return
    norms = np.linalg.norm(np.asarray(arr), axis=-1)
    if np.any(norms <= 1e-12):
        raise ValueError(f"{name} must not contain zero-length vectors, got {np.asarray(arr)!r}")


def check_same_size(owner: str, sizes: dict[str, int]) -> int:
    """All named parameters of one group must agree on their leading size K."""
    values = set(sizes.values())
    if len(values) > 1:
        listing = ", ".join(f"{k}: {v}" for k, v in sizes.items())
        raise ValueError(f"{owner}: parameters disagree on the number of primitives ({listing})")
    (k,) = values
    return k
