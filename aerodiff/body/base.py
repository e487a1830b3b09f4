"""What every body group gives the simulator.

Bodies know nothing of flows: the simulator evaluates the fluid velocity at a body's mass
points and hands it to :meth:`AbstractBody.accelerations`. Inside the simulator positions
and velocities are *components*: a 3-tuple of arrays of shape S for mass points of shape S.
Per-coordinate arrays fuse into one fast loop on XLA:CPU; a stacked (3, *S) array is
computed by a concatenating loop that evaluates the shared flow terms once per component.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

# the kinds of body group, as scene files and the built-in scenes' ``body=`` name them
BODY_KINDS = ("leaves", "particles")


class StabilityRates(eqx.Module):
    """Rates that bound a stable time step (concrete floats).

    ``omega2`` (1/s^2): the largest squared natural frequency of the forces integrated
    explicitly; ``damping`` (1/s): the largest velocity-damping rate of those (drag, spring
    damping). Semi-implicit Euler is stable for dt^2 omega2 + 2 dt damping < 4. ``parts``:
    where the rates come from, (name, omega2, damping) triples that sum to the two totals,
    so that a refused step can say what limits it; forces integrated implicitly (leaves'
    springs with ``spring_integration="implicit"``) are not among them. A part with negative
    damping is a force integrated implicitly whose explicit coupling grows with its rate (the
    leaves' drag with ``"xpbd"``); ``aerodiff.sim.max_stable_dt`` checks the bound with and
    without it.
    """

    omega2: float = 0.0
    damping: float = 0.0
    parts: tuple[tuple[str, float, float], ...] = ()

    def __add__(self, other: StabilityRates) -> StabilityRates:
        return StabilityRates(self.omega2 + other.omega2, self.damping + other.damping,
                              self.parts + other.parts)


class AbstractBody(eqx.Module):
    """A group of bodies made of mass points, of shape S (e.g. (N,) or (L, V))."""

    @abc.abstractmethod
    def initial_state(self) -> tuple[Float[Array, "3 ..."], Float[Array, "3 ..."]]:
        """Initial positions and velocities, component-major (3, *S)."""

    @abc.abstractmethod
    def accelerations(self, x, v, fluid_velocity, gravity) -> tuple[Array, Array, Array]:
        """Accelerations (m/s^2) of the mass points as components (3-tuple, shape S each).

        Arguments:
            x, v: positions (m) and velocities (m/s), 3-tuples of arrays of shape S.
            fluid_velocity: the flow's velocity at ``x``, a 3-tuple like ``x``.
            gravity: (3,) m/s^2.
        """

    def velocity_update(self, x, v, acceleration, h, fluid_velocity=None
                        ) -> tuple[Array, Array, Array]:
        """The new velocities (components) after a step of ``h`` s from positions ``x`` and
        velocities ``v`` with the accelerations ``acceleration`` (the body's, the ground's
        and gravity, each a 3-tuple of arrays of shape S).

        Semi-implicit Euler, v + h a, unless a body integrates some of its forces
        implicitly (:class:`~aerodiff.Leaves` with ``spring_integration="implicit"`` or
        ``"xpbd"``); ``fluid_velocity``: the flow's velocity at ``x`` (components), for
        bodies whose update needs it.
        """
        a = acceleration
        return v[0] + h * a[0], v[1] + h * a[1], v[2] + h * a[2]

    @abc.abstractmethod
    def stability_rates(self, relative_speed: float, flow_gradient: float = 0.0
                        ) -> StabilityRates:
        """Stability rates when the fluid moves past the body at up to ``relative_speed``
        (m/s) and its velocity changes in space by up to ``flow_gradient`` (1/s).

        A body that drags toward the fluid velocity at a rate c (1/s) in a flow whose
        velocity changes by G per metre feels a stiffness c G (1/s^2): near a sink's core the
        flow pulls it toward the axis like a spring.
        """

    @abc.abstractmethod
    def frames(self, x, v) -> dict[str, Array]:
        """Saved quantities for frames of component-major states x, v of shape (F, 3, *S):
        at least ``positions``, ``velocities`` ((F, *S, 3)) and ``centroids`` ((F, B, 3))."""

    @property
    @abc.abstractmethod
    def count(self) -> int:
        """Number of bodies in the group (particles or leaves)."""

    def terminal_speed(self, gravity_norm: float) -> float:
        """Speed of free fall through still air, m/s (an estimate for stability checks)."""
        return 0.0


def to_component_major(a) -> Array:
    """(..., 3) -> (3, ...)."""
    return jnp.moveaxis(jnp.asarray(a), -1, 0)


def from_component_major(a) -> Array:
    """(F, 3, ...) -> (F, ..., 3)."""
    return jnp.moveaxis(a, 1, -1)
