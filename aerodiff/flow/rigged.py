"""A flow whose groups ride on rigs: what a scene with rigs blows (``Scene.wind``)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..rigs import Rig, carried_by
from .field import Flow
from .primitives import AbstractField, Components, split


class RiggedFlow(AbstractField):
    """``flow`` with the groups that ``rigs`` carry moved and turned by them.

    A carried group (and its window) is written in its rig's coordinates: its velocity at
    world points x is R(t) v_group(R(t)^T (x - p(t)), t); the other groups are as they are.

    Arguments:
        flow: the :class:`~aerodiff.Flow`.
        rigs: the scene's named :class:`~aerodiff.Rig` frames.
    """

    flow: Flow
    rigs: dict[str, Rig]

    def __init__(self, flow: Flow, rigs: dict[str, Rig]):
        self.flow = flow
        self.rigs = dict(rigs)
        for group, rig in carried_by(self.rigs, "flow").items():
            if group not in flow.groups:
                raise ValueError(f"rigs.{rig}.carries names flow.{group}, which is not a "
                                 f"group of the flow; the groups are {sorted(flow.groups)}")

    @property
    def carried(self) -> dict[str, str]:
        """``{group: rig name}`` of the carried groups."""
        return carried_by(self.rigs, "flow")

    def velocity_terms(self, X: Components, t) -> Components:
        carried = self.carried
        local: dict[str, Components] = {}  # the points in each rig's frame, once per rig
        acc: Components | None = None
        for name, group in self.flow.groups.items():
            if name in carried:
                rig = self.rigs[carried[name]]
                if carried[name] not in local:
                    local[carried[name]] = rig.to_local(X, t)
                u, v, w = rig.vector_to_world(group.velocity_terms(local[carried[name]], t), t)
            else:
                u, v, w = group.velocity_terms(X, t)
            acc = (u, v, w) if acc is None else (acc[0] + u, acc[1] + v, acc[2] + w)
        assert acc is not None  # a Flow with carried groups has groups
        return acc

    def velocity(self, x: Float[ArrayLike, "... 3"], t: float | Array = 0.0
                 ) -> Float[Array, "... 3"]:
        """Fluid velocity in m/s at world positions ``x`` (..., 3) m and time ``t`` s."""
        return self(x, t)

    def potential(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "..."]:
        """The groups' potentials (m^2/s) at world positions (a rigid motion keeps v = grad
        phi); refused for a windowed group, as by :meth:`Flow.potential`."""
        carried = self.carried
        X = split(jnp.asarray(x))
        total = jnp.zeros(jnp.shape(x)[:-1])
        for name, group in self.flow.groups.items():
            if getattr(group, "window", None) is not None:
                raise TypeError(f"flow.{name} is windowed: a windowed field has no potential")
            local = self.rigs[carried[name]].to_local(X, t) if name in carried else X
            total = total + group.potential(jnp.stack(local, -1), t)
        return total

    @property
    def groups(self):
        """The flow's groups (in their rigs' coordinates where carried)."""
        return self.flow.groups

    def placed(self, name: str, points, t, vector: bool = False) -> np.ndarray:
        """Points (..., 3) of group ``name`` given in its own coordinates, in world
        coordinates at time ``t`` s (concrete values: what pictures draw); with
        ``vector=True``, directions (turned, not moved)."""
        points = np.asarray(points, float)
        rig_name = self.carried.get(name)
        if rig_name is None:
            return points
        rig = self.rigs[rig_name]
        if vector:
            turned = rig.vector_to_world(
                (jnp.asarray(points[..., 0]), jnp.asarray(points[..., 1]),
                 jnp.asarray(points[..., 2])), t)
            return np.stack([np.asarray(c, float) for c in turned], -1)
        return np.asarray(rig.to_world(jnp.asarray(points), t), float)

    def speed_bound(self) -> float:
        """As :meth:`Flow.speed_bound`: a rigid motion keeps every speed."""
        return self.flow.speed_bound()

    def gradient_bound(self) -> float:
        """As :meth:`Flow.gradient_bound`: a rigid motion keeps the gradient's norm."""
        return self.flow.gradient_bound()
