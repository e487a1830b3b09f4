"""Point leaves: particles pulled toward the flow velocity by drag (eqs 5-6)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._checks import as_float_array, check_positive, is_concrete
from .base import AbstractBody, StabilityRates, from_component_major, to_component_major


def _per_body(name, value, n):
    arr = as_float_array(name, value)
    if arr.ndim == 0:
        arr = jnp.full((n,), arr)
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a number or have shape ({n},), got {tuple(arr.shape)}")
    return arr


# The defaults: 1 g falling at m g / alpha = 1.5 m/s in still air, like a light leaf.
MASS = 1e-3  # kg
DRAG = 6.5e-3  # kg/s


def _is_key(key) -> bool:
    """A typed JAX key (jax.random.key) or a raw uint32 (2,) one (jax.random.PRNGKey)."""
    if not isinstance(key, jax.Array):
        return False
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key.shape == ()
    return key.shape == (2,) and key.dtype == jnp.uint32


class Particles(AbstractBody):
    """N point masses with linear drag toward the fluid: F = alpha (v_fluid - v) (eq 6).

    Arguments:
        positions: initial positions in m, shape (N, 3), N >= 1.
        velocities: initial velocities in m/s, shape (N, 3); default at rest.
        mass: m in kg, a number or shape (N,); default 1 g.
        drag: alpha, the coupling strength in kg/s (eq 6; Stokes: 6 pi eta a), a number or
            shape (N,), >= 0. alpha / m is the rate (1/s) at which a particle relaxes to the
            flow velocity, m g / alpha its terminal speed in still air. The default,
            6.5e-3 kg/s, makes the default 1 g particle fall at 1.5 m/s like a light leaf
            (and follow the wind within about 0.15 s); a particle of another mass m falls
            at the same speed with drag = m * 9.81 / 1.5.

    ``Particles.random(n, key, region)`` places ``n`` of them uniformly in a region.
    """

    positions: Float[Array, "N 3"]
    velocities: Float[Array, "N 3"]
    mass: Float[Array, " N"]
    drag: Float[Array, " N"]

    def __init__(self, positions: ArrayLike | Sequence[Any],
                 velocities: ArrayLike | Sequence[Any] | None = None,
                 mass: ArrayLike | Sequence[float] = MASS,
                 drag: ArrayLike | Sequence[float] = DRAG):
        self.positions = as_float_array("Particles.positions", positions, ("N", 3))
        n = self.positions.shape[0]
        if n == 0:
            raise ValueError("Particles.positions is empty: a body group needs at least one body")
        if velocities is None:
            velocities = jnp.zeros_like(self.positions)
        self.velocities = as_float_array("Particles.velocities", velocities, (n, 3))
        self.mass = _per_body("Particles.mass", mass, n)
        self.drag = _per_body("Particles.drag", drag, n)
        check_positive("Particles.mass", self.mass)
        check_positive("Particles.drag", self.drag, allow_zero=True)

    @classmethod
    def random(cls, n: int, key, region, *, mass: ArrayLike | Sequence[float] = MASS,
               drag: ArrayLike | Sequence[float] = DRAG,
               velocities: ArrayLike | Sequence[Any] | None = None) -> Particles:
        """``n`` particles placed uniformly at random in ``region`` (``region.sample(key,
        n)``), like :meth:`Leaves.random`: e.g. ``Particles.random(50, jax.random.key(0),
        Box(lo=[-3, -1, 0.5], hi=[-1, 1, 1.5]))``.

        Arguments:
            n: how many, a positive integer.
            key: a JAX random key (``jax.random.key(seed)``).
            region: where to place them: a :class:`~aerodiff.Box`, ``Sphere``,
                ``Cylinder``, ``Disk`` or ``Point``.
            mass, drag, velocities: as for :class:`Particles` (defaults: 1 g falling at
                1.5 m/s, at rest).
        """
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"Particles.random: n must be a positive integer, got {n!r}")
        if not _is_key(key):
            raise TypeError("Particles.random: key must be a JAX random key "
                            f"(jax.random.key(0)), got {key!r}")
        if not callable(getattr(region, "sample", None)):
            raise TypeError(f"Particles.random: region must be a region to place the "
                            f"particles in (Box, Sphere, Cylinder, Disk, Point), got {region!r}")
        try:
            positions = region.sample(key, n)
        except TypeError as e:  # a region that cannot be sampled
            raise TypeError(f"Particles.random: region: {e}") from None
        return cls(positions, velocities, mass=mass, drag=drag)

    @property
    def count(self) -> int:
        return self.positions.shape[0]

    def initial_state(self):
        return to_component_major(self.positions), to_component_major(self.velocities)

    def accelerations(self, x, v, fluid_velocity, gravity):
        rate = self.drag / self.mass
        return tuple(rate * (fluid_velocity[c] - v[c]) + gravity[c] for c in range(3))

    def stability_rates(self, relative_speed: float, flow_gradient: float = 0.0
                        ) -> StabilityRates:
        if not is_concrete((self.drag, self.mass)):
            return StabilityRates()
        rate = float(np.max(np.asarray(self.drag / self.mass)))
        return StabilityRates(rate * flow_gradient, rate)

    def terminal_speed(self, gravity_norm: float) -> float:
        d = np.asarray(self.drag)
        m = np.asarray(self.mass)
        return float(np.max(np.where(d > 0, m * gravity_norm / np.maximum(d, 1e-30), 0.0)))

    def frames(self, x, v):
        pos = from_component_major(x)
        return {"positions": pos, "velocities": from_component_major(v), "centroids": pos}
