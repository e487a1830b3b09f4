"""Bounded fields: a smooth spatial window that limits a primitive group's extent.

The paper bounds flows so that "collections of objects follow specified paths". A window
multiplies a group's velocity by a weight w(x): 1 inside the region, 0 beyond ``falloff``
metres outside it, and a C2 smootherstep of the signed distance in between.

Divergence: the windowed field w v has div(w v) = grad(w) . v, which is zero inside the
region and outside the band but *not* in the falloff band, where the window adds or removes
fluid. A windowed field is therefore not a potential flow there (it has no potential); it is
the price of bounding a field without solving for a boundary. Keep ``falloff`` wide compared
with the features the bodies should follow.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import as_float_array, check_positive
from ..geometry import AbstractRegion


class Window(eqx.Module):
    """Weight 1 inside ``region``, falling smoothly to 0 over ``falloff`` m outside it."""

    region: AbstractRegion
    falloff: Float[Array, ""]

    def __init__(self, region: AbstractRegion, falloff=0.5):
        if not isinstance(region, AbstractRegion):
            raise TypeError(f"Window.region must be a region (Box, Sphere, ...), got {region!r}")
        self.region = region
        self.falloff = as_float_array("Window.falloff", falloff, ())
        check_positive("Window.falloff", self.falloff)

    def weight(self, x) -> Array:
        """w(x) in [0, 1] for positions of shape (..., 3)."""
        s = jnp.clip(self.region.signed_distance(x) / self.falloff, 0.0, 1.0)
        return 1.0 - s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
