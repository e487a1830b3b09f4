"""A ground plane with smooth contact and friction.

Contact is a penalty acceleration on every mass point below a smoothed penetration depth,
so that leaves rest on, slide along and are lifted from the ground, and every force is
differentiable: the penetration is a softplus of width ``softness`` (no kink at contact),
and friction is a regularised Coulomb law whose rate is capped so that it can slow a
sliding point to rest within one step but never reverse it (the semi-implicit update stays
stable however strong the normal load).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import as_float_array, check_positive
from .base import StabilityRates


class Ground(eqx.Module):
    """The plane z = ``height`` with penalty contact and friction.

    Arguments:
        height: z of the ground in m; default 0.
        stiffness: contact stiffness per unit mass in 1/s^2 (a point at rest sinks
            g / stiffness); default 2e4 (0.5 mm).
        damping: contact damping rate in 1/s; default 100.
        friction: Coulomb friction coefficient mu, >= 0; default 0.5.
        softness: width in m of the smoothed contact onset; default 0.5 mm.
        slip_speed: speed in m/s below which friction is regularised; default 0.02.
        deflect: the wind goes along the ground rather than into it (``Scene.wind`` adds
            the flow's images below it, see ``aerodiff.flow.images``); default False.
    """

    height: Float[Array, ""]
    stiffness: Float[Array, ""]
    damping: Float[Array, ""]
    friction: Float[Array, ""]
    softness: Float[Array, ""]
    slip_speed: Float[Array, ""]
    deflect: bool = eqx.field(static=True)

    def __init__(self, height=0.0, stiffness=2e4, damping=100.0, friction=0.5,
                 softness=5e-4, slip_speed=0.02, deflect: bool = False):
        if not isinstance(deflect, bool):
            raise TypeError(f"Ground.deflect must be True or False, got {deflect!r}")
        self.deflect = deflect
        self.height = as_float_array("Ground.height", height, ())
        self.stiffness = as_float_array("Ground.stiffness", stiffness, ())
        self.damping = as_float_array("Ground.damping", damping, ())
        self.friction = as_float_array("Ground.friction", friction, ())
        self.softness = as_float_array("Ground.softness", softness, ())
        self.slip_speed = as_float_array("Ground.slip_speed", slip_speed, ())
        check_positive("Ground.stiffness", self.stiffness)
        check_positive("Ground.damping", self.damping, allow_zero=True)
        check_positive("Ground.friction", self.friction, allow_zero=True)
        check_positive("Ground.softness", self.softness)
        check_positive("Ground.slip_speed", self.slip_speed)

    def accelerations(self, x, v, dt) -> tuple[Array, Array, Array]:
        """Contact acceleration (m/s^2) of points given as components x, v (3-tuples of
        arrays of shape S), for a step of dt s."""
        w = self.softness
        depth_over_w = (self.height - x[2]) / w
        penetration = w * jax.nn.softplus(depth_over_w)
        touching = jax.nn.sigmoid(depth_over_w)
        normal = jnp.maximum(self.stiffness * penetration - self.damping * touching * v[2], 0.0)
        slip2 = v[0] * v[0] + v[1] * v[1] + self.slip_speed**2
        rate = self.friction * normal * jax.lax.rsqrt(slip2)
        rate = rate / (1.0 + rate * dt)  # never more than stops the point within a step
        return -rate * v[0], -rate * v[1], normal

    def stability_rates(self) -> StabilityRates:
        return StabilityRates(float(self.stiffness), float(self.damping))
