"""Flow: a named superposition of primitive groups (the paper's eq 4)."""

from __future__ import annotations

import keyword

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .primitives import AbstractField, AbstractLinePrimitive, AbstractPrimitive, Components, Uniform


class Flow(AbstractField):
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

    def velocity_terms(self, X: Components, t) -> Components:
        """The sum of the groups' velocity terms (see :meth:`AbstractField.velocity_terms`)."""
        acc: Components | None = None
        for group in self.groups.values():
            u, v, w = group.velocity_terms(X, t)
            acc = (u, v, w) if acc is None else (acc[0] + u, acc[1] + v, acc[2] + w)
        if acc is None:
            zero = jnp.zeros((), jnp.result_type(X[0]))
            return zero, zero, zero
        return acc

    def velocity(self, x: Float[ArrayLike, "... 3"], t: float | Array = 0.0
                 ) -> Float[Array, "... 3"]:
        """Fluid velocity in m/s at positions ``x`` (shape (..., 3), m) and time ``t`` in s."""
        return self(x, t)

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
        lines = [g for g in self.groups.values() if isinstance(g, AbstractLinePrimitive)]
        axis = lines[0].line_geometry(t)[1][0] if lines else jnp.array([0.0, 0.0, 1.0])
        total = jnp.zeros(jnp.shape(x)[:-1])
        for group in self.groups.values():
            if isinstance(group, Uniform):
                total = total + group.stream_function(x, t, axis=axis)
            else:
                total = total + group.stream_function(x, t)
        return total

    def deflected(self, obstacles, ground=None, rigs=None) -> AbstractField:
        """The flow as deflecting obstacles turn it (``deflect=True``): plus its images
        across a plane (:class:`~aerodiff.flow.images.Deflected`) or in a sphere
        (:class:`~aerodiff.flow.images.SphereDeflected`, where Weiss's theorem covers the
        flow), and a joint system of source panels on every other deflecting obstacle
        (:class:`~aerodiff.flow.deflection.ObstacleDeflected`); this flow itself when none
        deflects. ``Scene.wind`` is this for a scene's obstacles, ground and rigs.

        Arguments:
            obstacles: an obstacle, or a dict or sequence of them (a scene's ``obstacles``).
            ground: a :class:`~aerodiff.Ground` (deflecting with ``deflect=True``), or None.
            rigs: named rigs carrying groups or obstacles.

        Raises:
            ValueError: two deflecting planes (images of images are not built), or what
                :func:`~aerodiff.flow.deflection.deflected_wind` refuses.
        """
        from .deflection import deflected_wind

        wind = deflected_wind(self, ground, obstacles, rigs)
        assert wind is not None  # built
        return wind

    def speed_bound(self) -> float:
        """An upper bound of |v| over all space and keyframes, m/s (concrete values only)."""
        return float(sum(g.speed_bound() for g in self.groups.values()))

    def gradient_bound(self) -> float:
        """An upper bound of |grad v| over all space and keyframes, 1/s (concrete values
        only): the sum of the groups' bounds."""
        return float(sum(g.gradient_bound() for g in self.groups.values()))
