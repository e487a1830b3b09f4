"""Flow: a named superposition of primitive groups (the paper's eq 4)."""

from __future__ import annotations

import keyword

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .primitives import AbstractPrimitive, Components, Uniform, split


class Flow(eqx.Module):
    """The sum of named groups of flow primitives: V = v_uniform + v_sink + v_source + ...

    Example::

        flow = Flow(wind=Uniform([2.0, 0, 0]),
                    cyclone=LineVortex([[4.0, 0, 0]], strength=6.0))
        flow.velocity(x, t)   # x: (..., 3) in m, t in s -> (..., 3) in m/s

    Group names are the words used everywhere else: free parameters
    (``"flow.cyclone.strength"``), scene files, plots and error messages.
    """

    groups: dict[str, AbstractPrimitive]

    def __init__(self, groups: dict[str, AbstractPrimitive] | None = None, /, **named):
        merged = dict(groups or {})
        for name in named:
            if name in merged:
                raise ValueError(f"flow group {name!r} is given twice")
        merged.update(named)
        for name, group in merged.items():
            if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
                raise ValueError(
                    f"flow group names must be Python identifiers (they appear in dotted "
                    f"names like 'flow.{name}.strength'), got {name!r}"
                )
            if not isinstance(group, AbstractPrimitive):
                raise TypeError(
                    f"flow.{name} must be a flow primitive (Uniform, LineVortex, ...), "
                    f"got {type(group).__name__}"
                )
            group.validate(f"flow.{name}")
        self.groups = merged

    def __getitem__(self, name: str) -> AbstractPrimitive:
        try:
            return self.groups[name]
        except KeyError:
            raise KeyError(
                f"no flow group {name!r}; the groups are {sorted(self.groups)}"
            ) from None

    def __iter__(self):
        return iter(self.groups)

    def velocity_components(self, X: Components, t) -> Components:
        """Velocity components at points given as components (X, Y, Z) of any shape."""
        shape = jnp.shape(X[0])
        return tuple(jnp.broadcast_to(c, shape) for c in self.velocity_terms(X, t))

    def velocity_terms(self, X: Components, t) -> Components:
        """The velocity components, each of ``X[0]``'s shape or a scalar where it is the same
        everywhere (uniform flow, the axial part of vertical lines).

        The simulator uses these: a loop-invariant (N,) array made inside its scan (ones,
        zeros, a broadcast wind) is hoisted out by reverse mode and read by every step of the
        backward loop, which XLA:CPU runs measurably slower.
        """
        acc = None
        for group in self.groups.values():
            v = group.velocity_terms(X, t)
            acc = v if acc is None else tuple(a + b for a, b in zip(acc, v, strict=True))
        if acc is None:
            zero = jnp.zeros((), jnp.result_type(X[0]))
            return zero, zero, zero
        return acc

    def velocity(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "... 3"]:
        """Fluid velocity in m/s at positions ``x`` (shape (..., 3), m) and time ``t`` in s."""
        return jnp.stack(self.velocity_components(split(x), t), axis=-1)

    __call__ = velocity

    def potential(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "..."]:
        """Sum of the groups' potentials (m^2/s); refused if a group is windowed."""
        total = jnp.zeros(jnp.shape(x)[:-1])
        for name, group in self.groups.items():
            if getattr(group, "window", None) is not None:
                raise TypeError(f"flow.{name} is windowed: a windowed field has no potential")
            total = total + group.potential(x, t)
        return total

    def stream_function(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "..."]:
        """Planar stream function (m^2/s) of a flow made of line primitives and uniform flow.

        Valid where all line primitives share one axis and the uniform flow lies in the
        plane normal to it: then v = grad(psi) x axis in that plane.
        """
        # the plane is the one normal to the line primitives' axis (z without any): the
        # uniform flow's stream function must use that axis too
        lines = [g for g in self.groups.values() if hasattr(g, "axis")]
        axis = lines[0]._geometry(t)[1][0] if lines else jnp.array([0.0, 0.0, 1.0])
        total = jnp.zeros(jnp.shape(x)[:-1])
        for group in self.groups.values():
            if isinstance(group, Uniform):
                total = total + group.stream_function(x, t, axis=axis)
            else:
                total = total + group.stream_function(x, t)
        return total

    def speed_bound(self) -> float:
        """An upper bound of |v| over all space and keyframes, m/s (concrete values only)."""
        return float(sum(g.speed_bound() for g in self.groups.values()))
