"""Wind that respects a plane: the method of images (a ground the flow cannot enter).

Mirror a field across the plane through ``p`` with unit normal ``n``: M x = x - 2 ((x - p) . n) n
(an involution whose linear part R = I - 2 n n^T is a reflection). The image of a velocity
field v is R v(M x). On the plane M x = x, so v + R v(x) = 2 (v - (v . n) n): the sum has no
normal component there, to float precision, whatever v is. It is a potential flow where v
is one (its potential is phi(M x)); its singularities are the originals' mirrored below the
plane. Per kind (:func:`plane_image`, derived from R v(M x) and tested against it):

* sources, sinks and point doublets: centre M c; a doublet's moment R m (a vector reflects);
* line sources, vortices, spirals and line doublets: the line mirrored (centre M c, axis
  R a), a vortex's circulation negated (vorticity is a pseudovector: the image of a vortex
  parallel to the plane turns the other way), a line doublet's moment R m;
* a line *perpendicular* to the plane is its own image (its field already has no normal
  part: v . n = 0 everywhere), and the half of it below the plane is the image of the half
  above: it gets none. Lines are weighted 1 - (a . n)^2, exactly 1 when parallel and 0 when
  perpendicular (the weight stays differentiable); oblique lines are refused (their exact
  image is a bent, semi-infinite pair that no primitive here represents);
* a uniform stream is the wind far away, not a singularity: its image is -(U . n) n, so
  that the deflected stream is U's part along the plane. A tangential wind is unchanged
  (mirroring it, R U, would double it); a normal part cannot cross a wall and is removed.

A window is mirrored with its group (the image evaluates the group at M x, the window
included), so windowed groups deflect exactly too; so do Tracks (the image is evaluated at
time t). A plane whose ``point`` is a Track moves: a translating plane pushes the whole
half-space along, so the deflected field adds the uniform (u . n) n (u the plane's
velocity) and meets v . n = u . n on the moving plane.
"""

from __future__ import annotations

import math
from typing import TypeVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._checks import as_float_array, check_nonzero_vectors, is_concrete
from .._numerics import unit
from ..tracks import Track, evaluate, param_keyframe_values
from .field import Flow
from .primitives import (
    AbstractField,
    AbstractLinePrimitive,
    AbstractPrimitive,
    Components,
    LineDoublet,
    LineSource,
    LineVortex,
    PointDoublet,
    SpiralVortex,
    Uniform,
    _PointGroup,
)

# |cos| of the angle between a line and the plane's normal below which the line counts as
# parallel to the plane, and above 1 - this as perpendicular (float32 unit vectors of exact
# directions land within 1e-7 of these)
ANGLE_TOLERANCE = 1e-6


G = TypeVar("G", bound=AbstractPrimitive)


def _at(group: G, t) -> G:
    """``group`` with every Track evaluated at time ``t``: constant parameters."""
    return jax.tree.map(lambda leaf: leaf(t) if isinstance(leaf, Track) else leaf, group,
                        is_leaf=lambda leaf: isinstance(leaf, Track))


def _line_weights(group: AbstractLinePrimitive, n: Array, t) -> Array:
    """Image weights (K,) of lines: 1 - (a . n)^2, 1 parallel to the plane, 0 perpendicular."""
    a = group.line_geometry(t)[1]
    cos = a @ n
    return 1.0 - cos * cos


def _const(param) -> Array:
    """A parameter of a group that :func:`_at` has evaluated (no Track left)."""
    assert not isinstance(param, Track)
    return param


def _scaled(group: AbstractLinePrimitive, w: Array) -> AbstractLinePrimitive:
    """A constant line group with its strengths (moments) times the weights w (K,)."""
    if isinstance(group, LineDoublet):
        return eqx.tree_at(lambda g: g.moment, group, _const(group.moment) * w[:, None])
    if isinstance(group, SpiralVortex):
        return eqx.tree_at(lambda g: (g.strength, g.source_strength), group,
                           (_const(group.strength) * w, _const(group.source_strength) * w))
    assert isinstance(group, LineSource | LineVortex)
    return eqx.tree_at(lambda g: g.strength, group, _const(group.strength) * w)


def _reflect(v: Components, n: Array) -> Components:
    """R v = v - 2 (v . n) n for components v."""
    s = 2.0 * (v[0] * n[0] + v[1] * n[1] + v[2] * n[2])
    return v[0] - s * n[0], v[1] - s * n[1], v[2] - s * n[2]


def plane_image(group: AbstractPrimitive, point: Float[ArrayLike, "3"],
                normal: Float[ArrayLike, "3"], t: float | Array = 0.0) -> AbstractPrimitive:
    """The image of a primitive group across the plane through ``point`` (3,) m with
    ``normal`` (3,) (any length), at time ``t`` s: a group of the same kind with constant
    parameters, such that ``group(x, t) + image(x)`` has no normal component on the plane.

    Lines perpendicular to the plane come back with zero strength (they are their own
    image), a uniform stream as its normal part negated; see the module docstring.

    Raises:
        TypeError: for a windowed group (its image needs a mirrored region; the deflected
            flow, :class:`Deflected`, mirrors windows by evaluating them at mirrored points).
    """
    if not isinstance(group, AbstractPrimitive):
        raise TypeError(f"plane_image: group must be a flow primitive group, got "
                        f"{type(group).__name__}")
    if getattr(group, "window", None) is not None:
        raise TypeError(f"plane_image: a windowed {type(group).__name__} has no image of its "
                        "own kind (its region would have to be mirrored); use "
                        "Flow.deflected(...), which evaluates the window at mirrored points")
    p = as_float_array("plane_image: point", point, (3,))
    n = unit(as_float_array("plane_image: normal", normal, (3,)))
    g = _at(group, t)
    r = jnp.eye(3, dtype=n.dtype) - 2.0 * jnp.outer(n, n)

    def mirror(c):  # M c for centres (K, 3)
        return c - 2.0 * ((c - p[None, :]) @ n)[:, None] * n[None, :]

    if isinstance(g, Uniform):
        u = _const(g.velocity)
        return eqx.tree_at(lambda q: q.velocity, g, -jnp.dot(u, n) * n)
    if isinstance(g, _PointGroup):
        out = eqx.tree_at(lambda q: q.centre, g, mirror(_const(g.centre)))
        if isinstance(out, PointDoublet):
            out = eqx.tree_at(lambda q: q.moment, out, _const(out.moment) @ r)
        return out
    assert isinstance(g, AbstractLinePrimitive)
    w = _line_weights(g, n, t)
    a = g._axis_at(t)
    out = eqx.tree_at(lambda q: (q.centre, q.axis), g, (mirror(_const(g.centre)), a @ r),
                      is_leaf=lambda leaf: leaf is None)
    out = _scaled(out, w)
    if isinstance(out, LineDoublet):
        out = eqx.tree_at(lambda q: q.moment, out, _const(out.moment) @ r)
    if isinstance(out, LineVortex | SpiralVortex):
        out = eqx.tree_at(lambda q: q.strength, out, -_const(out.strength))
    return out


class Deflected(AbstractField):
    """A flow with its images across one plane: the wind that the plane deflects.

    ``v(x, t) = flow(x, t) + sum over groups of image(x, t)`` (see the module docstring),
    with v . n = 0 on the plane (v . n = u . n on a plane whose ``point`` is a Track moving
    at u). Evaluate it like a flow: ``deflected(x, t)``, ``velocity_terms``; build it with
    :meth:`Flow.deflected` or :attr:`Scene.wind <aerodiff.Scene.wind>`.

    Arguments:
        flow: the :class:`Flow` in the unbounded fluid.
        point: a point of the plane (3,) m, or a Track of them.
        normal: the plane's normal (3,) pointing into the fluid (any length).
        vertical: the normal is known at trace time to be +z (the ground): vertical line
            groups (``axis=None``) then need no image and cost none.

    Raises (concrete values only): ValueError for a line oblique to the plane, a primitive
    below it (its image would lie in the fluid) or ``vertical`` with another normal.
    """

    flow: Flow
    point: Float[Array, "3"] | Track
    normal: Float[Array, "3"]
    vertical: bool = eqx.field(static=True)

    def __init__(self, flow: Flow, point, normal=(0.0, 0.0, 1.0), *, vertical: bool = False):
        if not isinstance(flow, Flow):
            raise TypeError(f"Deflected.flow must be an aerodiff.Flow, got {type(flow).__name__}")
        if not isinstance(vertical, bool):
            raise TypeError(f"Deflected.vertical must be True or False, got {vertical!r}")
        self.flow = flow
        if isinstance(point, Track):
            if point.shape != (3,):
                raise ValueError("Deflected.point as a Track must have values of shape (M, 3), "
                                 f"got {tuple(point.values.shape)}")
            self.point = point
        else:
            self.point = as_float_array("Deflected.point", point, (3,))
        self.normal = as_float_array("Deflected.normal", normal, (3,))
        check_nonzero_vectors("Deflected.normal", self.normal)
        self.vertical = vertical
        if is_concrete((self.normal, self.point)):
            self._check()

    def _check(self) -> None:
        n = np.asarray(self.normal, np.float64)
        n = n / np.linalg.norm(n)
        if self.vertical and not np.allclose(n, [0.0, 0.0, 1.0], atol=ANGLE_TOLERANCE):
            raise ValueError(f"Deflected(vertical=True) needs the normal (0, 0, 1), got {n}")
        point = None if isinstance(self.point, Track) else np.asarray(self.point, np.float64)
        for name, group in self.flow.groups.items():
            if not isinstance(group, AbstractLinePrimitive | _PointGroup) \
                    or not is_concrete(group):
                continue
            centres = np.asarray(param_keyframe_values(group.centre), np.float64)  # (M, K, 3)
            count = centres.shape[1]
            if isinstance(group, AbstractLinePrimitive):
                if group.axis is None:
                    cos = np.full((1, count), abs(n[2]))
                else:
                    a = np.asarray(param_keyframe_values(group.axis), np.float64)
                    cos = np.abs((a / np.linalg.norm(a, axis=-1, keepdims=True)) @ n)
                    if cos.ndim == 1:  # one axis shared by the group, per keyframe
                        cos = np.broadcast_to(cos[:, None], (cos.shape[0], count))
                oblique = (cos > ANGLE_TOLERANCE) & (cos < 1.0 - ANGLE_TOLERANCE)
                if np.any(oblique):
                    m, k = (int(i) for i in np.argwhere(oblique)[0])
                    angle = math.degrees(math.asin(min(1.0, float(cos[m, k]))))
                    raise ValueError(
                        f"flow.{name}: line {k} makes {angle:.3g} degrees with the deflecting "
                        f"plane (keyframe {m}): an image exists for lines parallel to the "
                        "plane or perpendicular to it (their own image), not oblique ones; "
                        "tilt the line or the plane, or leave the plane undeflecting")
                # a perpendicular line pierces the plane: only parallel ones have a side
                sided = np.all(cos < 0.5, axis=0)
            else:
                sided = np.ones(count, bool)
            if point is None:
                continue
            height = (centres - point) @ n  # (M, K)
            under = (height < -1e-6 * max(1.0, float(np.max(np.abs(centres))))) & sided
            if np.any(under):
                m, k = (int(i) for i in np.argwhere(under)[0])
                raise ValueError(
                    f"flow.{name}.centre[{k}] is {-height[m, k]:.4g} m below the deflecting "
                    f"plane (keyframe {m}): its image would lie in the fluid; a deflected "
                    "flow's primitives must be on the fluid side of the plane")

    def _geometry(self, t):
        p = evaluate(self.point, t)
        return p, unit(self.normal.astype(jnp.result_type(p)))

    def velocity_terms(self, X: Components, t) -> Components:
        """The flow's terms plus its images' at points (X, Y, Z) (components of any shape)."""
        p, n = self._geometry(t)
        # the mirrored points M x, shared by every group's image
        s = 2.0 * ((X[0] - p[0]) * n[0] + (X[1] - p[1]) * n[1] + (X[2] - p[2]) * n[2])
        mx = (X[0] - s * n[0], X[1] - s * n[1], X[2] - s * n[2])
        u, v, w = self.flow.velocity_terms(X, t)
        for group in self.flow.groups.values():
            image = self._image_terms(group, X, mx, n, t)
            if image is not None:
                u, v, w = u + image[0], v + image[1], w + image[2]
        if isinstance(self.point, Track):
            un = jnp.dot(self.plane_velocity(t), n)  # the moving plane pushes the fluid
            u, v, w = u + un * n[0], v + un * n[1], w + un * n[2]
        return u, v, w

    def _image_terms(self, group, X, mx, n, t) -> Components | None:
        if isinstance(group, Uniform):
            # the wind at infinity keeps its part along the plane (module docstring)
            g = group.velocity_terms(X, t)
            un = g[0] * n[0] + g[1] * n[1] + g[2] * n[2]
            return -un * n[0], -un * n[1], -un * n[2]
        if isinstance(group, AbstractLinePrimitive):
            if group.axis is None and self.vertical:
                return None  # vertical lines over the ground: their own image
            g = _at(group, t)
            group = _scaled(g, _line_weights(g, n, t))
        return _reflect(group.velocity_terms(mx, t), n)

    def plane_velocity(self, t) -> Array:
        """The plane's velocity (3,) m/s at time ``t`` s (zero unless ``point`` is a Track)."""
        if not isinstance(self.point, Track):
            return jnp.zeros(3, self.normal.dtype)
        track = self.point
        t = jnp.asarray(t, track.values.dtype)
        return jax.jvp(track, (t,), (jnp.ones_like(t),))[1]

    def _skipped(self, group) -> bool:
        return isinstance(group, AbstractLinePrimitive) and group.axis is None and self.vertical

    def speed_bound(self) -> float:
        """An upper bound of |v| (m/s): each image is bounded by its group (a reflection
        keeps lengths; line weights are at most 1), plus the moving plane's speed."""
        total = self.flow.speed_bound()
        total += sum(g.speed_bound() for g in self.flow.groups.values() if not self._skipped(g))
        return float(total + _track_speed_bound(self.point))

    def gradient_bound(self) -> float:
        """An upper bound of |grad v| (1/s): an image's Jacobian R J(M x) R has its group's
        norm."""
        total = self.flow.gradient_bound()
        total += sum(g.gradient_bound() for g in self.flow.groups.values()
                     if not self._skipped(g))
        return float(total)


def _track_speed_bound(point) -> float:
    """An upper bound of a position Track's speed (m/s): its largest secant speed, times 10
    for monotone cubics (per component, Fritsch-Butland slopes are at most twice a
    neighbouring secant and a Hermite segment's slope at most 1.5 secants plus its two end
    slopes: 5.5 secants; sqrt(3) more for the vector's length)."""
    if not isinstance(point, Track) or point.times.shape[0] < 2:
        return 0.0
    times = np.asarray(point.times, np.float64)
    values = np.asarray(point.values, np.float64)
    secant = np.linalg.norm(np.diff(values, axis=0), axis=-1) / np.diff(times)
    return float(np.max(secant)) * (1.0 if point.interpolation == "linear" else 10.0)


__all__ = ["Deflected", "plane_image"]
