"""Free parameters: which leaves of a Scene an optimiser may change, with bounds and ties.

``free(scene, "flow.cyclone.strength", "flow.wind.velocity", ...)`` selects array leaves of
the scene by the dotted names used everywhere else (:mod:`~aerodiff.design.catalogue`). Each
free parameter p gets an unconstrained, dimensionless optimisation variable y of the same
shape, through a smooth reparametrisation chosen by its bounds, with a scale chosen by the
kind of parameter (:mod:`~aerodiff.design.reparam`: the formulas, and why).

Ties: the first name of a tie is the free parameter; every other name of the tie is set to
its value (a warning says so when they differ initially).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..scene import Scene
from .catalogue import Catalogue, LeafPath, dotted, field_name, is_times, value_at
from .reparam import AbstractReparam, reparam_for


class FreeParameters(eqx.Module):
    """The free parameters of a scene and their reparametrisation; made by :func:`free`.

    The optimisation variable y is a dict ``{name: array of the parameter's shape}``,
    unconstrained and dimensionless.

    Attributes:
        names: the free parameters (one per tie: its first name), in the order given.
        tied: per free parameter, all the scene names it sets (itself first).
        paths: per free parameter, the resolved paths of the scene leaves it sets.
        params: per free parameter, its :class:`~aerodiff.design.reparam.AbstractReparam`.
    """

    names: tuple[str, ...] = eqx.field(static=True)
    tied: tuple[tuple[str, ...], ...] = eqx.field(static=True)
    paths: tuple[tuple[LeafPath, ...], ...] = eqx.field(static=True)
    params: tuple[AbstractReparam, ...]

    def initial(self) -> dict[str, Array]:
        """y0: the variables that reproduce the initial scene."""
        return {n: p.y0 for n, p in zip(self.names, self.params, strict=True)}

    def _check(self, y: Any) -> None:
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

    def values(self, y: Mapping[str, Any]) -> dict[str, Array]:
        """The physical values, per scene name (tied names included)."""
        self._check(y)
        out = {}
        for n, names, p in zip(self.names, self.tied, self.params, strict=True):
            value = p.to_value(jnp.asarray(y[n]))
            for tied_name in names:
                out[tied_name] = value
        return out

    def apply(self, scene: Scene, y: Mapping[str, Any]) -> Scene:
        """``scene`` with every free (and tied) parameter set from y; pure, traceable."""
        self._check(y)
        paths, new = [], []
        for n, group, p in zip(self.names, self.paths, self.params, strict=True):
            value = p.to_value(jnp.asarray(y[n]))
            for path in group:
                paths.append(path)
                new.append(value)

        def where(s: Scene) -> tuple[Any, ...]:
            return tuple(value_at(s, path) for path in paths)

        old = where(scene)
        for path, o, v in zip(paths, old, new, strict=True):
            if jnp.shape(o) != jnp.shape(v):
                raise ValueError(
                    f"FreeParameters.apply: the scene's {dotted(path)} has shape "
                    f"{jnp.shape(o)}, the free parameter {jnp.shape(v)}: apply to the scene "
                    "the parameters were made from (or one of the same layout)"
                )
        new = tuple(v.astype(o.dtype) for o, v in zip(old, new, strict=True))
        return eqx.tree_at(where, scene, replace=new)

    def regularisation(self, y: Mapping[str, Any]) -> Float[Array, " P"]:
        """(y - y0) flattened: dimensionless residuals pulling toward the initial design."""
        self._check(y)
        parts = [jnp.ravel(jnp.asarray(y[n]) - p.y0)
                 for n, p in zip(self.names, self.params, strict=True)]
        return jnp.concatenate(parts) if parts else jnp.zeros((0,))

    @property
    def size(self) -> int:
        """Number of scalar unknowns."""
        return sum(int(p.y0.size) for p in self.params)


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
            automatic scale (:func:`~aerodiff.design.reparam.auto_scale`).

    Returns:
        A :class:`FreeParameters`.

    Raises:
        ValueError: unknown names (the valid ones are listed), names given twice, bounds
            that exclude the initial value, ties of different shapes.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"free: scene must be an aerodiff.Scene, got {type(scene).__name__}")
    if not names and not ties:
        raise ValueError(
            "free: name at least one parameter, e.g. free(scene, 'flow.wind.velocity')"
        )
    claims = _Claims(Catalogue.of(scene))
    for n in names:
        claims.add_free(n)
    for tie in _as_ties(ties):
        claims.add_tie(tie)
    for label, table in (("bounds", bounds), ("scale", scale)):
        if table is not None and not isinstance(table, Mapping):
            raise TypeError(f"free: {label} must be a dict keyed by the free names, e.g. "
                            f"{{{(names or ('flow.wind.velocity',))[0]!r}: ...}}, got {table!r}")
    tables = {"bounds": dict(bounds or {}), "scale": dict(scale or {})}
    for label, table in tables.items():
        claims.check_table(label, table)
    params, paths = [], []
    for group in claims.groups:
        _check_tie(scene, claims, group)
        head = group[0]
        path = claims.catalogue.path(head)
        params.append(reparam_for(head, field_name(scene, path), value_at(scene, path),
                                  is_times(scene, path), claims.lookup(tables["bounds"], head),
                                  claims.lookup(tables["scale"], head)))
        paths.append(tuple(claims.catalogue.path(n) for n in group))
    return FreeParameters(tuple(g[0] for g in claims.groups),
                          tuple(tuple(g) for g in claims.groups), tuple(paths), tuple(params))


def _as_ties(ties: Any) -> list[list[str]]:
    """The ties as lists of names (a single tie may be given as a flat tuple of names)."""
    if isinstance(ties, Sequence) and ties and isinstance(ties[0], str):
        ties = (ties,)
    out = []
    for tie in ties:
        tie = list(tie) if isinstance(tie, Sequence) and not isinstance(tie, str) else [tie]
        if len(tie) < 2 or not all(isinstance(t, str) for t in tie):
            raise ValueError(f"free: a tie is a tuple of two or more names, got {tie!r}")
        out.append(tie)
    return out


class _Claims:
    """Which scene leaf each given name claims, so that no leaf is set twice, and the groups
    of names each free parameter sets (its own first, then those tied to it)."""

    def __init__(self, catalogue: Catalogue):
        self.catalogue = catalogue
        self.canon: dict[str, str] = {}  # given name -> canonical name
        self.owner: dict[str, str] = {}  # canonical name -> the given name that owns it
        self.by_head: dict[str, list[str]] = {}  # canonical name of a free one -> its group

    @property
    def groups(self) -> list[list[str]]:
        return list(self.by_head.values())

    def _claim(self, given: str, why: str) -> str:
        c = self.catalogue.canonical(given)
        if c in self.owner:
            first = self.owner[c]
            same = "" if first == given else f" (as {first!r})"
            raise ValueError(f"free: {given!r} is given twice{same}: {why}")
        self.owner[c] = given
        self.canon[given] = c
        return c

    def add_free(self, name: str) -> None:
        self.by_head[self._claim(name, "list each parameter once")] = [name]

    def add_tie(self, tie: list[str]) -> None:
        head = tie[0]
        c_head = self.catalogue.canonical(head)
        if c_head in self.by_head and len(self.by_head[c_head]) == 1:
            group = self.by_head[c_head]  # the tie's free parameter is also listed in names
        elif c_head in self.owner:
            raise ValueError(
                f"free: {head!r} is in two ties, or tied and listed: merge the ties into one"
            )
        else:
            group = self.by_head[self._claim(head, "")] = [head]
        for other in tie[1:]:
            if self.catalogue.canonical(other) in self.owner:
                raise ValueError(
                    f"free: {other!r} is tied to {head!r} and also listed elsewhere (as a free "
                    "parameter or in another tie): a tied parameter is not free on its own"
                )
            self._claim(other, "")
            group.append(other)

    def check_table(self, label: str, table: Mapping[str, Any]) -> None:
        """Refuse ``bounds`` or ``scale`` entries for names that are not free parameters."""
        for key in table:
            c = self.catalogue.canonical(key)
            if c not in self.owner:
                raise ValueError(
                    f"free: {label}[{key!r}] is given for a parameter that is not free; the "
                    f"free ones are {[g[0] for g in self.groups]}"
                )
            if c not in self.by_head:
                head = next(g[0] for g in self.groups if c in {self.canon[x] for x in g})
                raise ValueError(
                    f"free: {label}[{key!r}]: {key!r} is tied to {head!r}; give the {label} "
                    f"for {head!r}, the first name of the tie"
                )

    def lookup(self, table: Mapping[str, Any], name: str) -> Any:
        """The entry of ``table`` for the given ``name`` under any of its names, or None."""
        c = self.canon[name]
        hits = [v for k, v in table.items() if self.catalogue.aliases.get(k, k) == c]
        return hits[0] if hits else None


def _check_tie(scene: Scene, claims: _Claims, group: list[str]) -> None:
    """Refuse a tie of different shapes or of times with values; warn where its names
    differ initially (they take the first one's value)."""
    head = group[0]
    head_path = claims.catalogue.path(head)
    p0 = value_at(scene, head_path)
    for other in group[1:]:
        o_path = claims.catalogue.path(other)
        o = value_at(scene, o_path)
        if tuple(o.shape) != tuple(p0.shape):
            raise ValueError(
                f"free: tied parameters must have the same shape: {head} has "
                f"{tuple(p0.shape)}, {other} has {tuple(o.shape)}"
            )
        if is_times(scene, o_path) != is_times(scene, head_path):
            raise ValueError(
                f"free: {head} and {other} cannot be tied: keyframe times may only be "
                "tied to other keyframe times"
            )
        if not np.allclose(np.asarray(o), np.asarray(p0), rtol=1e-6, atol=0.0):
            warnings.warn(
                f"free: {other} is tied to {head} but differs from it initially; it takes "
                f"{head}'s value {np.asarray(p0).tolist()}",
                stacklevel=3,
            )
