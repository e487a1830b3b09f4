"""Regions of space shared by flow windows, leaf placement and design targets.

Every region has a signed distance (negative inside, m), an inside test and, where it has a
volume or an area, uniform random sampling. Distances are written so that their gradients are
finite everywhere (no square root of zero is differentiated).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._checks import as_float_array, check_nonzero_vectors, check_positive
from ._numerics import perpendicular_frame, pointwise, safe_norm, unit


class AbstractRegion(eqx.Module):
    """A region of space."""

    def signed_distance(self, x: Float[ArrayLike, "... 3"]) -> Float[Array, "..."]:
        """Distance to the boundary in m, negative inside. ``x`` has shape (..., 3)."""
        raise NotImplementedError

    def contains(self, x: Float[ArrayLike, "... 3"]) -> Array:
        """Boolean mask of the points of ``x`` inside the region (boundary included)."""
        return self.signed_distance(x) <= 0.0

    def sample(self, key, n: int) -> Float[Array, "n 3"]:
        """``n`` points drawn uniformly from the region."""
        raise TypeError(f"{type(self).__name__} cannot be sampled")


class Point(AbstractRegion):
    """A point with a tolerance: the ball of radius ``tolerance`` (m) around ``centre``."""

    centre: Float[Array, "3"]
    tolerance: Float[Array, ""]

    def __init__(self, centre, tolerance=0.05):
        self.centre = as_float_array("Point.centre", centre, (3,))
        self.tolerance = as_float_array("Point.tolerance", tolerance, ())
        check_positive("Point.tolerance", self.tolerance)

    @pointwise
    def signed_distance(self, x):
        return safe_norm(jnp.asarray(x) - self.centre) - self.tolerance

    def sample(self, key, n):
        return Sphere(self.centre, self.tolerance).sample(key, n)


class Sphere(AbstractRegion):
    """A ball of ``radius`` (m) around ``centre`` (shape (3,), m)."""

    centre: Float[Array, "3"]
    radius: Float[Array, ""]

    def __init__(self, centre, radius):
        self.centre = as_float_array("Sphere.centre", centre, (3,))
        self.radius = as_float_array("Sphere.radius", radius, ())
        check_positive("Sphere.radius", self.radius)

    @pointwise
    def signed_distance(self, x):
        return safe_norm(jnp.asarray(x) - self.centre) - self.radius

    def sample(self, key, n):
        k1, k2 = jax.random.split(key)
        d = unit(jax.random.normal(k1, (n, 3)))
        r = self.radius * jax.random.uniform(k2, (n, 1)) ** (1.0 / 3.0)
        return self.centre[None, :] + r * d


class Box(AbstractRegion):
    """An axis-aligned box between corners ``lo`` and ``hi`` (shape (3,), m)."""

    lo: Float[Array, "3"]
    hi: Float[Array, "3"]

    def __init__(self, lo, hi):
        self.lo = as_float_array("Box.lo", lo, (3,))
        self.hi = as_float_array("Box.hi", hi, (3,))
        check_positive("Box.hi - Box.lo (size)", self.hi - self.lo, allow_zero=True)

    @pointwise
    def signed_distance(self, x):
        centre, half = 0.5 * (self.lo + self.hi), 0.5 * (self.hi - self.lo)
        q = jnp.abs(jnp.asarray(x) - centre) - half
        outside = safe_norm(jnp.maximum(q, 0.0))
        inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
        return outside + inside

    def sample(self, key, n):
        return jax.random.uniform(key, (n, 3), minval=self.lo, maxval=self.hi)


class Cylinder(AbstractRegion):
    """A finite cylinder: ``radius`` (m) around the segment from ``centre`` along ``axis``.

    ``axis`` (shape (3,)) gives direction and length: the cylinder spans centre to
    centre + axis.
    """

    centre: Float[Array, "3"]
    axis: Float[Array, "3"]
    radius: Float[Array, ""]

    def __init__(self, centre, axis, radius):
        self.centre = as_float_array("Cylinder.centre", centre, (3,))
        self.axis = as_float_array("Cylinder.axis", axis, (3,))
        self.radius = as_float_array("Cylinder.radius", radius, ())
        check_nonzero_vectors("Cylinder.axis", self.axis)
        check_positive("Cylinder.radius", self.radius)

    @pointwise
    def signed_distance(self, x):
        length = safe_norm(self.axis)
        a = self.axis / length
        d = jnp.asarray(x) - self.centre
        s = jnp.sum(d * a, -1)
        radial = safe_norm(d - s[..., None] * a) - self.radius
        axial = jnp.abs(s - 0.5 * length) - 0.5 * length
        q = jnp.stack([radial, axial], -1)
        return safe_norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q, -1), 0.0)

    def sample(self, key, n):
        k1, k2, k3 = jax.random.split(key, 3)
        e1, e2 = perpendicular_frame(unit(self.axis))
        r = self.radius * jnp.sqrt(jax.random.uniform(k1, (n, 1)))
        th = 2 * jnp.pi * jax.random.uniform(k2, (n, 1))
        s = jax.random.uniform(k3, (n, 1))
        return self.centre[None, :] + s * self.axis[None, :] + r * (
            jnp.cos(th) * e1[None, :] + jnp.sin(th) * e2[None, :])


class Disk(AbstractRegion):
    """A flat disk (e.g. a bin's mouth): ``centre``, unit-ised ``normal`` and ``radius`` (m).

    Its signed distance is the distance to the disk (never negative); ``front`` says on which
    side of its plane a point is (+normal side positive).
    """

    centre: Float[Array, "3"]
    normal: Float[Array, "3"]
    radius: Float[Array, ""]

    def __init__(self, centre, normal, radius):
        self.centre = as_float_array("Disk.centre", centre, (3,))
        normal = as_float_array("Disk.normal", normal, (3,))
        check_nonzero_vectors("Disk.normal", normal)
        self.normal = unit(normal)
        self.radius = as_float_array("Disk.radius", radius, ())
        check_positive("Disk.radius", self.radius)

    @pointwise
    def height(self, x):
        """Signed height above the disk's plane along the normal, m."""
        return jnp.sum((jnp.asarray(x) - self.centre) * self.normal, -1)

    @pointwise
    def radial_distance(self, x):
        """Distance from the disk's axis, m."""
        d = jnp.asarray(x) - self.centre
        return safe_norm(d - self.height(x)[..., None] * self.normal)

    @pointwise
    def signed_distance(self, x):
        q = jnp.stack([self.radial_distance(x) - self.radius, jnp.abs(self.height(x))], -1)
        return safe_norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q, -1), 0.0)

    def sample(self, key, n):
        k1, k2 = jax.random.split(key)
        e1, e2 = perpendicular_frame(self.normal)
        r = self.radius * jnp.sqrt(jax.random.uniform(k1, (n, 1)))
        th = 2 * jnp.pi * jax.random.uniform(k2, (n, 1))
        return self.centre[None, :] + r * (jnp.cos(th) * e1[None, :] + jnp.sin(th) * e2[None, :])
