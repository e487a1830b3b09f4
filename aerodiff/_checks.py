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
    if isinstance(value, str | bool) or value is None:
        raise TypeError(f"{name} must be a number or an array of numbers, got {value!r}")
    try:
        arr = jnp.asarray(value)
    except (TypeError, ValueError) as e:
        raise TypeError(
            f"{name} must be a number or an array of numbers, got {type(value).__name__}"
        ) from e
    if not (jnp.issubdtype(arr.dtype, jnp.floating) or jnp.issubdtype(arr.dtype, jnp.integer)):
        raise TypeError(f"{name} must be numbers, got an array of {arr.dtype}")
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


def brief(value) -> str:
    """A number or an array as a user reads it in a message: up to four numbers with four
    significant digits, and the shape of a larger array (never an array repr)."""
    a = np.asarray(value)
    if a.ndim == 0:
        return f"{a.item():.4g}" if np.issubdtype(a.dtype, np.number) else repr(a.item())
    flat = a.ravel()
    shown = ", ".join(f"{x:.4g}" for x in flat[:4]) + (", ..." if flat.size > 4 else "")
    return f"[{shown}]" + (f" (shape {tuple(a.shape)})" if a.ndim > 1 or flat.size > 4 else "")


def _first_bad(name: str, a: np.ndarray, bad: np.ndarray, what: str,
               axes: Sequence[str] | None = None) -> ValueError:
    """The error for the entries of ``a`` where ``bad``: the first one, where and how many;
    ``axes`` names the axes of ``a`` (e.g. ("keyframe", "primitive")), else an index."""
    if not a.ndim:
        return ValueError(f"{name} must be {what}, got {a.item():.4g}")
    index = tuple(int(i) for i in np.argwhere(bad)[0])
    if axes is not None:
        at = ", ".join(f"{axis} {i}" for axis, i in zip(axes, index, strict=True))
    else:
        at = f"{name}[{', '.join(map(str, index))}]"
    count = int(np.count_nonzero(bad))
    more = f" ({count} of {a.size} values)" if count > 1 else ""
    return ValueError(f"{name} must be {what}, got {a[index].item():.4g} at {at}{more}")


def check_finite(name: str, arr) -> None:
    if is_concrete(arr):
        a = np.asarray(arr)
        bad = ~np.isfinite(a)
        if np.any(bad):
            raise _first_bad(name, a, bad, "finite")


def check_positive(name: str, arr, *, allow_zero: bool = False,
                   axes: Sequence[str] | None = None) -> None:
    if not is_concrete(arr):
        return
    a = np.asarray(arr)
    bad = a < 0 if allow_zero else a <= 0
    if np.any(bad):
        raise _first_bad(name, a, bad, "non-negative" if allow_zero else "positive", axes)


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
    a = np.asarray(arr)
    norms = np.linalg.norm(a, axis=-1)
    if np.any(norms <= 1e-12):
        index = tuple(int(i) for i in np.argwhere(norms <= 1e-12)[0])
        at = f"[{', '.join(map(str, index))}]" if index else ""
        raise ValueError(f"{name} must not contain zero-length vectors, got {brief(a[index])} "
                         f"at {name}{at}")


def check_same_size(owner: str, sizes: dict[str, int]) -> int:
    """All named parameters of one group must agree on their leading size K."""
    values = set(sizes.values())
    if len(values) > 1:
        listing = ", ".join(f"{k}: {v}" for k, v in sizes.items())
        raise ValueError(f"{owner}: parameters disagree on the number of primitives ({listing})")
    (k,) = values
    return k


def check_faces(name: str, faces, n_vertices: int, minimum: int = 1) -> np.ndarray:
    """A triangle mesh's faces checked: (F, 3) integers with F >= ``minimum``, each an index
    of the ``n_vertices`` vertices; returned as an int64 array. ``name`` prefixes the
    messages (e.g. ``"MeshObstacle"``)."""
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < minimum:
        raise ValueError(f"{name}.faces must have shape (F, 3) with F >= {minimum}"
                         f"{' (a closed mesh)' if minimum >= 4 else ''}, got {tuple(f.shape)}")
    if not np.issubdtype(f.dtype, np.integer):
        raise TypeError(f"{name}.faces must be integers, got {f.dtype}")
    if f.min() < 0 or f.max() >= n_vertices:
        raise ValueError(f"{name}.faces must index the {n_vertices} vertices "
                         f"(0 to {n_vertices - 1}), got {brief(f)}")
    return f.astype(np.int64)
