"""Free parameters: which leaves of a Scene an optimiser may change, with bounds and ties.

``free(scene, "flow.cyclone.strength", "flow.wind.velocity", ...)`` selects array leaves of
the scene by the dotted names used everywhere else (``flow.<group>.<field>``,
``flow.<group>.<field>.values`` / ``.times`` for tracks, ``bodies.<group>.<field>``,
``gravity``, ``ground.<field>``). Each free parameter p gets an unconstrained, dimensionless
optimisation variable y of the same shape, through a smooth reparametrisation chosen by its
bounds (s is the parameter's scale, p0 its initial value):

===============  ==========================================  ===========================
bounds           p(y)                                        y0 (preimage of p0)
===============  ==========================================  ===========================
none             p0 + s y                                    0
(lo, None)       lo + s softplus(y)                          softplus^-1((p0 - lo) / s)
(None, hi)       hi - s softplus(y)                          softplus^-1((hi - p0) / s)
(lo, hi)         lo + (hi - lo) sigmoid(y)                   logit((p0 - lo) / (hi - lo))
===============  ==========================================  ===========================

The bounded forms are evaluated as ``p0 + s (softplus(y) - softplus(y0))`` (and likewise),
which is the same function but reproduces p0 exactly at y0, and are then clipped to the
bounds, which only acts on the last rounding error.

Scales (the ``scale`` argument overrides them, per parameter, broadcastable): a strength-like
parameter is scaled element by element by its own magnitude |p0| (floored at 1e-3 of the
parameter's largest), so that strengths spanning orders of magnitude all move by O(1) in y;
a vector parameter (``centre``, ``axis``, ``moment``, ``velocity``, ``positions``,
``gravity``, ...) has one scale, its largest vector norm: a position is not a ratio
quantity, and a centre near the origin moves as easily as one far away. A parameter that is
zero everywhere has scale 1 (SI unit); pass ``scale`` when that is wrong.

Keyframe times of a track stay strictly increasing: they are parametrised by their gaps,
each at least ``1e-3`` of the smallest initial gap (``gap = gap_min + s softplus(y)``, s the
initial gap), anchored at the first keyframe (affine or one-sided as above). With bounds
``(lo, hi)`` (one interval for all keyframes) the times are a stick-breaking sequence: each
keyframe takes the fraction sigmoid(y_i) of what is left of the interval after the previous
one, so every y gives ordered times inside the bounds. Like the bounded forms above, the
times are evaluated relative to their initial values, so y0 reproduces them exactly.

Ties: the first name of a tie is the free parameter; every other name of the tie is set to
its value (a warning says so when they differ initially).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import warnings
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ..flow.field import Flow
from ..scene import Scene
from ..tracks import Track

# Fields that hold 3-vectors: one scale per parameter (its largest norm), not per element.
VECTOR_FIELDS = frozenset({
    "centre", "axis", "moment", "velocity", "velocities", "positions", "gravity", "normal",
    "lo", "hi",
})
# Keyframe gaps never shrink below this fraction of the smallest initial gap.
GAP_FRACTION = 1e-3
# Strength-like scales are floored at this fraction of the parameter's largest magnitude.
SCALE_FLOOR = 1e-3

Path = tuple[tuple[str, str], ...]  # (("attr", "flow"), ("attr", "groups"), ("key", "g"), ...)


def value_at(obj, path: Path):
    """The leaf of ``obj`` (a Scene) at a resolved ``path`` of ("attr", name) / ("key", name)
    steps, as :func:`free` resolves dotted names (``eqx.tree_at`` getters use it)."""
    for kind, name in path:
        obj = getattr(obj, name) if kind == "attr" else obj[name]
    return obj


def _catalogue(scene: Scene):
    """Every inexact array leaf of ``scene`` by dotted name, plus None-valued fields.

    Returns (leaves, aliases, nones): name -> Path; alias name -> name (a Track field
    means its values); name of a None field -> a reason it is not a parameter.
    """
    leaves: dict[str, Path] = {}
    aliases: dict[str, str] = {}
    nones: dict[str, str] = {}

    def walk(obj, name: str, path: Path, field: str):
        if isinstance(obj, Track):
            leaves[name + ".values"] = path + (("attr", "values"),)
            leaves[name + ".times"] = path + (("attr", "times"),)
            aliases[name] = name + ".values"
        elif isinstance(obj, Flow):
            for key, group in obj.groups.items():
                walk(group, f"{name}.{key}", path + (("attr", "groups"), ("key", key)), key)
        elif isinstance(obj, eqx.Module):
            for f in dataclasses.fields(obj):
                if f.metadata.get("static", False):
                    continue
                sub = f"{name}.{f.name}" if name else f.name
                value = getattr(obj, f.name, None)
                if value is None:
                    nones[sub] = _none_reason(obj, f.name, sub)
                else:
                    walk(value, sub, path + (("attr", f.name),), f.name)
        elif isinstance(obj, dict):
            for key, value in obj.items():
                walk(value, f"{name}.{key}", path + (("key", key),), str(key))
        elif eqx.is_inexact_array(obj):
            leaves[name] = path

    walk(scene, "", (), "")
    return leaves, aliases, nones


def _none_reason(owner, field: str, name: str) -> str:
    if field == "axis":
        return (f"{name} is None: the lines of {type(owner).__name__} are fixed vertical "
                "(axis=None is not a parameter); give the group an explicit axis, e.g. "
                "axis=[0, 0, 1], to make its direction free")
    return f"{name} is None in this scene: there is nothing to free"


def _resolve(name, leaves, aliases, nones) -> tuple[str, Path]:
    """The canonical name and path of a free-able leaf, or a ValueError listing them."""
    if not isinstance(name, str):
        raise TypeError(f"free: parameter names must be strings, got {name!r}")
    canonical = aliases.get(name, name)
    if canonical in leaves:
        return canonical, leaves[canonical]
    for fixed, reason in nones.items():
        if name == fixed or name.startswith(fixed + "."):
            raise ValueError(f"free: {reason}")
    valid = sorted(leaves)
    under = [v for v in valid if v.startswith(name + ".")]
    if under:
        raise ValueError(
            f"free: {name!r} is not an array but a part of the scene; its parameters are: "
            + ", ".join(under)
        )
    close = difflib.get_close_matches(name, valid, n=3)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    raise ValueError(
        f"free: the scene has no parameter {name!r}.{hint} The names that can be free are: "
        + ", ".join(valid)
    )


def _softplus_inv(u):
    """softplus^-1(u) = log(expm1(u)) for u > 0, without overflow for large u."""
    return u + jnp.log(-jnp.expm1(-u))


def _logit(q):
    return jnp.log(q) - jnp.log1p(-q)


class _Reparam(eqx.Module):
    """One free parameter: its unconstrained variable y <-> its physical value p."""

    kind: str = eqx.field(static=True)  # affine | lower | upper | logistic | times-*
    p0: Array
    y0: Array
    scale: Array
    lo: Array | None
    hi: Array | None
    gap_min: Array | None

    def forward(self, y) -> Array:
        kind, p0, s = self.kind, self.p0, self.scale
        if kind == "affine":
            return p0 + s * y
        if kind == "lower":
            p = p0 + s * (jax.nn.softplus(y) - jax.nn.softplus(self.y0))
            return jnp.maximum(p, self.lo)
        if kind == "upper":
            p = p0 - s * (jax.nn.softplus(y) - jax.nn.softplus(self.y0))
            return jnp.minimum(p, self.hi)
        if kind == "logistic":
            p = p0 + (self.hi - self.lo) * (jax.nn.sigmoid(y) - jax.nn.sigmoid(self.y0))
            return jnp.clip(p, self.lo, self.hi)
        # times: as p0 + (T(y) - T(y0)), the same map up to rounding, but exact at y0
        t = p0 + (self._times(y) - self._times(self.y0))
        if self.lo is not None:
            t = jnp.maximum(t, self.lo)
        return t if self.hi is None else jnp.minimum(t, self.hi)

    def _times(self, y) -> Array:
        kind, s, g = self.kind, self.scale, self.gap_min
        m = y.shape[0]
        if kind == "times-both":
            # stick breaking: what is left of the interval after keyframe i is
            # L prod_{j<=i} (1 - sigmoid(y_j)), with L the interval less the minimum gaps
            span = self.hi - self.lo - (m - 1) * g
            left = span * jnp.exp(jnp.cumsum(jax.nn.log_sigmoid(-y)))
            return self.lo + jnp.arange(m, dtype=y.dtype) * g + (span - left)
        if kind == "times-upper":
            # anchored at the last keyframe: y[i] (i < M-1) sets the gap to keyframe i+1
            gaps = g + s[:-1] * jax.nn.softplus(y[:-1])
            last = self.hi - s[-1] * jax.nn.softplus(y[-1])
            back = jnp.concatenate([jnp.cumsum(gaps[::-1])[::-1], jnp.zeros((1,), y.dtype)])
            return last - back
        gaps = g + s[1:] * jax.nn.softplus(y[1:])
        if kind == "times-lower":
            first = self.lo + s[0] * jax.nn.softplus(y[0])
        else:
            first = self.p0[0] + s[0] * y[0]
        return first + jnp.concatenate([jnp.zeros((1,), y.dtype), jnp.cumsum(gaps)])


def _as_side(name: str, which: str, value, shape, dtype):
    """A bound side as an array of the parameter's shape, or None for an open side."""
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 and math.isinf(float(arr)):
        return None
    if not np.all(np.isfinite(arr)):
        raise ValueError(
            f"free: bounds[{name!r}] {which} must be finite numbers or None for an open side, "
            f"got {arr!r}"
        )
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(
            f"free: bounds[{name!r}] {which} has shape {arr.shape}, which does not broadcast "
            f"to the parameter's shape {tuple(shape)}"
        ) from None
    return jnp.asarray(arr, dtype)


def _auto_scale(field: str, p0: np.ndarray) -> np.ndarray:
    """The automatic scale s of a parameter (see the module docstring)."""
    if field in VECTOR_FIELDS and p0.ndim >= 1 and p0.shape[-1] == 3:
        big = float(np.max(np.linalg.norm(p0, axis=-1))) if p0.size else 0.0
        return np.full(p0.shape, big if big > 0 else 1.0)
    mag = np.abs(p0)
    big = float(np.max(mag)) if mag.size else 0.0
    if big == 0.0:
        return np.ones(p0.shape)
    return np.maximum(mag, SCALE_FLOOR * big)


def _user_scale(name: str, value, shape) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(
            f"free: scale[{name!r}] has shape {arr.shape}, which does not broadcast to the "
            f"parameter's shape {tuple(shape)}"
        ) from None
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"free: scale[{name!r}] must be positive and finite, got {arr!r}")
    return arr


def _outside(name: str, p0, lo, hi) -> None:
    """Refuse bounds that do not contain the initial value strictly."""
    p = np.asarray(p0)
    if lo is not None and hi is not None:
        bad = ~(np.asarray(lo) < np.asarray(hi))
        if np.any(bad):
            idx = [tuple(int(i) for i in ix) for ix in np.argwhere(bad)][:5]
            raise ValueError(
                f"free: bounds[{name!r}] are empty: lo must be below hi, got lo = "
                f"{np.asarray(lo)[bad]} and hi = {np.asarray(hi)[bad]} at indices {idx}"
            )
    for side, arr, ok in (("lower", lo, lambda b: p > b), ("upper", hi, lambda b: p < b)):
        if arr is None:
            continue
        b = np.asarray(arr)
        bad = ~ok(b)
        if np.any(bad):
            idx = [tuple(int(i) for i in ix) for ix in np.argwhere(bad)][:5]
            rel = "above" if side == "lower" else "below"
            raise ValueError(
                f"free: the initial value of {name} must lie strictly {rel} its {side} bound: "
                f"initial {p[bad][:5]} vs bound {b[bad][:5]} at indices {idx}. Widen the "
                "bounds or move the initial design inside them."
            )


def _reparam(name: str, field: str, p0: Array, is_times: bool, bound, user_scale) -> _Reparam:
    dtype = p0.dtype
    shape = tuple(p0.shape)
    p0_np = np.asarray(p0, dtype=float)
    lo_in, hi_in = (None, None) if bound is None else _bound_pair(name, bound)
    if is_times:
        return _times_reparam(name, p0, p0_np, lo_in, hi_in, user_scale)
    lo = _as_side(name, "lo", lo_in, shape, dtype)
    hi = _as_side(name, "hi", hi_in, shape, dtype)
    _outside(name, p0_np, lo, hi)
    s_np = _auto_scale(field, p0_np) if user_scale is None else _user_scale(
        name, user_scale, shape)
    s = jnp.asarray(s_np, dtype)
    if lo is None and hi is None:
        kind, y0 = "affine", jnp.zeros(shape, dtype)
    elif hi is None:
        kind, y0 = "lower", _softplus_inv((p0 - lo) / s)
    elif lo is None:
        kind, y0 = "upper", _softplus_inv((hi - p0) / s)
    else:
        kind, y0 = "logistic", _logit((p0 - lo) / (hi - lo))
    return _Reparam(kind, p0, y0, s, lo, hi, None)


def _bound_pair(name, bound):
    if not isinstance(bound, Sequence) or isinstance(bound, str) or len(bound) != 2:
        raise ValueError(
            f"free: bounds[{name!r}] must be a pair (lo, hi) with None for an open side, "
            f"got {bound!r}"
        )
    return bound[0], bound[1]


def _times_reparam(name, p0, p0_np, lo_in, hi_in, user_scale) -> _Reparam:
    dtype, m = p0.dtype, p0.shape[0]
    sides = []
    for which, value in (("lo", lo_in), ("hi", hi_in)):
        if value is not None and np.size(value) != 1:
            raise ValueError(
                f"free: bounds[{name!r}] {which} must be one number for all keyframe times "
                f"(they stay ordered inside one interval), got shape {np.shape(value)}"
            )
        side = _as_side(name, which, None if value is None else np.ravel(value)[0], (), dtype)
        sides.append(side)
    lo, hi = sides
    _outside(name, p0_np, None if lo is None else np.full(m, float(lo)),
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
    g = jnp.asarray(gap_min, dtype)
    s = jnp.asarray(s_np, dtype)
    dgap = jnp.diff(p0) - g  # the softplus parts of the gaps
    if lo is not None and hi is not None:
        kind = "times-both"
        span = hi - lo - (m - 1) * g
        left = hi - p0 - jnp.arange(m - 1, -1, -1, dtype=dtype) * g  # L - r_i, all > 0
        before = jnp.concatenate([span[None], left[:-1]])
        y0 = jnp.log(before - left) - jnp.log(left)
    elif hi is not None:
        kind = "times-upper"
        y0 = jnp.concatenate([_softplus_inv(dgap / s[:-1]),
                              _softplus_inv((hi - p0[-1:]) / s[-1:])])
    else:
        first = jnp.zeros((1,), dtype)
        kind = "times-affine"
        if lo is not None:
            kind = "times-lower"
            first = _softplus_inv((p0[:1] - lo) / s[:1])
        y0 = jnp.concatenate([first, _softplus_inv(dgap / s[1:])])
    return _Reparam(kind, p0, y0, s, lo, hi, g)


class FreeParameters(eqx.Module):
    """The free parameters of a scene and their reparametrisation; made by :func:`free`.

    The optimisation variable y is a dict ``{name: array of the parameter's shape}``,
    unconstrained and dimensionless.

    Attributes:
        names: the free parameters (one per tie: its first name), in the order given.
        tied: per free parameter, all the scene names it sets (itself first).
    """

    names: tuple[str, ...] = eqx.field(static=True)
    tied: tuple[tuple[str, ...], ...] = eqx.field(static=True)
    paths: tuple[tuple[Path, ...], ...] = eqx.field(static=True)
    params: tuple[_Reparam, ...]

    def initial(self) -> PyTree[Array]:
        """y0: the variables that reproduce the initial scene."""
        return {n: p.y0 for n, p in zip(self.names, self.params, strict=True)}

    def _check(self, y):
        if not isinstance(y, Mapping) or set(y) != set(self.names):
            got = sorted(y) if isinstance(y, Mapping) else type(y).__name__
            raise ValueError(
                f"FreeParameters: y must be a dict with the keys {list(self.names)}, got {got}"
            )
        for n, p in zip(self.names, self.params, strict=True):
            if jnp.shape(y[n]) != p.y0.shape:
                raise ValueError(
                    f"FreeParameters: y[{n!r}] must have shape {p.y0.shape}, "
                    f"got {jnp.shape(y[n])}"
                )

    def values(self, y) -> dict[str, Array]:
        """The physical values, per scene name (tied names included)."""
        self._check(y)
        out = {}
        for n, names, p in zip(self.names, self.tied, self.params, strict=True):
            value = p.forward(jnp.asarray(y[n]))
            for tied_name in names:
                out[tied_name] = value
        return out

    def apply(self, scene: Scene, y) -> Scene:
        """``scene`` with every free (and tied) parameter set from y; pure, traceable."""
        self._check(y)
        paths, new = [], []
        for n, group, p in zip(self.names, self.paths, self.params, strict=True):
            value = p.forward(jnp.asarray(y[n]))
            for path in group:
                paths.append(path)
                new.append(value)

        def where(s):
            return tuple(value_at(s, path) for path in paths)

        old = where(scene)
        for path, o, v in zip(paths, old, new, strict=True):
            if jnp.shape(o) != jnp.shape(v):
                raise ValueError(
                    f"FreeParameters.apply: the scene's {_dotted(path)} has shape "
                    f"{jnp.shape(o)}, the free parameter {jnp.shape(v)}: apply to the scene "
                    "the parameters were made from (or one of the same layout)"
                )
        new = tuple(v.astype(o.dtype) for o, v in zip(old, new, strict=True))
        return eqx.tree_at(where, scene, replace=new)

    def regularisation(self, y) -> Float[Array, " P"]:
        """(y - y0) flattened: dimensionless residuals pulling toward the initial design."""
        self._check(y)
        parts = [jnp.ravel(jnp.asarray(y[n]) - p.y0)
                 for n, p in zip(self.names, self.params, strict=True)]
        return jnp.concatenate(parts) if parts else jnp.zeros((0,))

    @property
    def size(self) -> int:
        """Number of scalar unknowns."""
        return sum(int(p.y0.size) for p in self.params)


def _dotted(path: Path) -> str:
    return ".".join(name for kind, name in path if name != "groups" or kind != "attr")


def free(
    scene: Scene,
    *names: str,
    bounds: Mapping[str, tuple] | None = None,
    ties: Sequence[Sequence[str]] = (),
    scale: Mapping[str, object] | None = None,
) -> FreeParameters:
    """Select the parameters of ``scene`` an optimiser may change.

    Arguments:
        scene: the :class:`~aerodiff.Scene` (its values are the initial design).
        names: dotted names of array leaves, e.g. ``"flow.cyclone.strength"``,
            ``"flow.gust.strength.times"`` (a Track's keyframe times; a plain Track name
            means its values), ``"bodies.dust.drag"``, ``"gravity"``, ``"ground.friction"``.
        bounds: ``{name: (lo, hi)}`` with None for an open side; numbers or arrays that
            broadcast to the parameter (keyframe times: one number per side). The initial
            value must lie strictly inside.
        ties: tuples of names of the same shape that stay equal; the first is the free
            one (it may also be listed in ``names``), the others take its value.
        scale: ``{name: typical magnitude}`` (broadcastable, positive), overriding the
            automatic scale (see the module docstring).

    Returns:
        A :class:`FreeParameters`.

    Raises:
        ValueError: unknown names (the valid ones are listed), names given twice, bounds
            that exclude the initial value, ties of different shapes.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"free: scene must be an aerodiff.Scene, got {type(scene).__name__}")
    leaves, aliases, nones = _catalogue(scene)
    bounds = dict(bounds or {})
    scale = dict(scale or {})

    canon: dict[str, str] = {}  # given name -> canonical name
    owner: dict[str, str] = {}  # canonical -> the given name that owns it

    def claim(given: str, why: str):
        c, _ = _resolve(given, leaves, aliases, nones)
        if c in owner:
            first = owner[c]
            same = "" if first == given else f" (as {first!r})"
            raise ValueError(f"free: {given!r} is given twice{same}: {why}")
        owner[c] = given
        canon[given] = c
        return c

    if not names and not ties:
        raise ValueError(
            "free: name at least one parameter, e.g. free(scene, 'flow.wind.velocity')"
        )
    groups: dict[str, list[str]] = {}  # canonical name of a free parameter -> its scene names
    for n in names:
        groups[claim(n, "list each parameter once")] = [n]
    if isinstance(ties, Sequence) and ties and isinstance(ties[0], str):
        ties = (ties,)  # a single tie given as a flat tuple of names
    for tie in ties:
        tie = list(tie) if isinstance(tie, Sequence) and not isinstance(tie, str) else [tie]
        if len(tie) < 2 or not all(isinstance(t, str) for t in tie):
            raise ValueError(f"free: a tie is a tuple of two or more names, got {tie!r}")
        head = tie[0]
        c_head, _ = _resolve(head, leaves, aliases, nones)
        if c_head in groups and len(groups[c_head]) == 1:
            group = groups[c_head]  # the tie's free parameter is also listed in names
        elif c_head in owner:
            raise ValueError(
                f"free: {head!r} is in two ties, or tied and listed: merge the ties into one"
            )
        else:
            group = groups[claim(head, "")] = [head]
        for other in tie[1:]:
            c_other, _ = _resolve(other, leaves, aliases, nones)
            if c_other in owner:
                raise ValueError(
                    f"free: {other!r} is tied to {head!r} and also listed elsewhere (as a free "
                    "parameter or in another tie): a tied parameter is not free on its own"
                )
            claim(other, "")
            group.append(other)
    order = [g[0] for g in groups.values()]
    free_canon = set(groups)
    for label, table in (("bounds", bounds), ("scale", scale)):
        for key in table:
            c, _ = _resolve(key, leaves, aliases, nones)
            if c not in owner:
                raise ValueError(
                    f"free: {label}[{key!r}] is given for a parameter that is not free; the "
                    f"free ones are {order}"
                )
            if c not in free_canon:
                head = next(g[0] for g in groups.values() if c in {canon[x] for x in g})
                raise ValueError(
                    f"free: {label}[{key!r}]: {key!r} is tied to {head!r}; give the {label} "
                    f"for {head!r}, the first name of the tie"
                )

    def lookup(table, name):
        c = canon[name]
        hits = [v for k, v in table.items() if aliases.get(k, k) == c]
        return hits[0] if hits else None

    params, paths, tied = [], [], []
    for group in groups.values():
        head = group[0]
        head_path = leaves[canon[head]]
        p0 = value_at(scene, head_path)
        is_times = canon[head].endswith(".times") and isinstance(
            value_at(scene, head_path[:-1]), Track)
        for other in group[1:]:
            o_path = leaves[canon[other]]
            o = value_at(scene, o_path)
            if tuple(o.shape) != tuple(p0.shape):
                raise ValueError(
                    f"free: tied parameters must have the same shape: {head} has "
                    f"{tuple(p0.shape)}, {other} has {tuple(o.shape)}"
                )
            o_times = canon[other].endswith(".times") and isinstance(
                value_at(scene, o_path[:-1]), Track)
            if o_times != is_times:
                raise ValueError(
                    f"free: {head} and {other} cannot be tied: keyframe times may only be "
                    "tied to other keyframe times"
                )
            if not np.allclose(np.asarray(o), np.asarray(p0), rtol=1e-6, atol=0.0):
                warnings.warn(
                    f"free: {other} is tied to {head} but differs from it initially; it takes "
                    f"{head}'s value {np.asarray(p0).tolist()}",
                    stacklevel=2,
                )
        in_track = len(head_path) > 1 and isinstance(value_at(scene, head_path[:-1]), Track)
        field = head_path[-2][1] if in_track else head_path[-1][1]
        params.append(_reparam(head, field, p0, is_times, lookup(bounds, head),
                               lookup(scale, head)))
        paths.append(tuple(leaves[canon[n]] for n in group))
        tied.append(tuple(group))
    return FreeParameters(tuple(order), tuple(tied), tuple(paths), tuple(params))
