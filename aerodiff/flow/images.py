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
  A *windowed* stream is a local feature (a gust, an updraft) and is mirrored with its
  window like any other group: away from the plane it is unchanged, and an updraft whose
  region stands on the ground falls smoothly to no normal speed at it.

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
    INV_4PI,
    AbstractField,
    AbstractLinePrimitive,
    AbstractPrimitive,
    Components,
    LineDoublet,
    LineSource,
    LineVortex,
    PointDoublet,
    PointSource,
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
        if isinstance(group, Uniform) and group.window is None:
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




def _core_radii(group, centres: np.ndarray) -> np.ndarray:
    """A group's core radii (m) at its centres' keyframes, shaped as their (M, K)."""
    return np.broadcast_to(np.asarray(param_keyframe_values(group.core_radius), np.float64),
                           centres.shape[:2])


def _refuse_inside(name: str, clear: np.ndarray, body: str, theorem: str, what: str) -> None:
    """Refuse flow group ``name`` when a core reaches into the deflecting ``body``: ``clear``
    (M, K), m, is each keyframe's distance from the core's edge to the body's surface."""
    if np.any(clear < 0):
        m, k = (int(i) for i in np.argwhere(clear < 0)[0])
        raise ValueError(
            f"flow.{name}.centre[{k}] (keyframe {m}) is within its core radius of the "
            f"deflecting {body} or inside it: the {theorem} needs the {what} and its core "
            f"outside the {body}")


class SphereDeflected(AbstractField):
    """A flow with its images in a sphere (Weiss's sphere theorem, for what it covers):
    v . n = 0 on the sphere's surface, the flow unchanged far away.

    Supported groups, unwindowed: a uniform stream U (image: the doublet of moment
    2 pi a^3 U at the centre, the flow past a sphere) and point sources with the
    ``"compact"`` profile whose cores stay clear of the sphere (a source q at distance f
    from the centre has Weiss's image: a source q a / f at the inverse point, a^2 / f from
    the centre, and a uniform line sink of q / a per metre from the centre to it; the
    singular field is then the compact one wherever it meets the sphere). Other kinds are
    refused by name (their images, and windowed groups', are not built yet).

    Inside the sphere, where there is no fluid, the images are evaluated at the inverse
    point O + a^2 (x - O) / |x - O|^2: finite, continuous with the outside, and within the
    same speed and gradient bounds (those of the surface).

    Arguments:
        flow: the :class:`Flow` in the unbounded fluid.
        centre: the sphere's centre (3,) m (not a Track: a moving sphere is not supported).
        radius: a, m.
    """

    flow: Flow
    centre: Float[Array, "3"]
    radius: Float[Array, ""]

    def __init__(self, flow: Flow, centre, radius):
        if not isinstance(flow, Flow):
            raise TypeError(f"SphereDeflected.flow must be an aerodiff.Flow, got "
                            f"{type(flow).__name__}")
        if isinstance(centre, Track):
            raise TypeError("a deflecting sphere cannot move yet (its centre is a Track)")
        self.flow = flow
        self.centre = as_float_array("SphereDeflected.centre", centre, (3,))
        self.radius = as_float_array("SphereDeflected.radius", radius, ())
        for name, group in flow.groups.items():
            if getattr(group, "window", None) is not None:
                raise ValueError(f"flow.{name} is windowed: its image in a sphere is not "
                                 "built (Weiss's theorem needs a potential flow)")
            if isinstance(group, PointSource):
                if group.profile != "compact":
                    raise ValueError(f"flow.{name}: a sphere images point sources with the "
                                     f"'compact' profile only (exact outside the core), got "
                                     f"{group.profile!r}")
            elif not isinstance(group, Uniform):
                raise ValueError(f"flow.{name}: no image in a sphere for a "
                                 f"{type(group).__name__} yet (uniform streams and point "
                                 "sources only); leave the sphere undeflecting")
        if is_concrete((flow, self.centre, self.radius)):
            self._check()

    def _check(self) -> None:
        o, a = np.asarray(self.centre, np.float64), float(self.radius)
        for name, group in self.flow.groups.items():
            if not isinstance(group, PointSource):
                continue
            c = np.asarray(param_keyframe_values(group.centre), np.float64)  # (M, K, 3)
            _refuse_inside(name, np.linalg.norm(c - o, axis=-1) - _core_radii(group, c) - a,
                           "sphere", "sphere theorem", "source")

    def velocity_terms(self, X: Components, t) -> Components:
        """The flow's terms plus its images' at points (X, Y, Z)."""
        o, a = self.centre, self.radius
        d = (X[0] - o[0], X[1] - o[1], X[2] - o[2])
        r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        a2 = a * a
        # inside the sphere the images are read at the inverse point (class docstring);
        # near the centre, where that point runs off to infinity, they vanish
        deep = r2 < 1e-6 * a2
        scale = jnp.where(r2 < a2, a2 / jnp.where(deep, a2, r2), 1.0)
        # offsets from the centre; a deep point reads a finite far one (its image is dropped)
        far = 1e3 * a
        y = (jnp.where(deep, far, d[0] * scale), jnp.where(deep, 0.0, d[1] * scale),
             jnp.where(deep, 0.0, d[2] * scale))
        u, v, w = self.flow.velocity_terms(X, t)
        for group in self.flow.groups.values():
            if isinstance(group, Uniform):
                image = _sphere_doublet(evaluate(group.velocity, t), a, y)
            else:
                assert isinstance(group, PointSource)  # the constructor refused the rest
                image = _sphere_sources(group, o, a, y, t)
            u, v, w = (u + jnp.where(deep, 0.0, image[0]), v + jnp.where(deep, 0.0, image[1]),
                       w + jnp.where(deep, 0.0, image[2]))
        return u, v, w

    def _bounds(self) -> tuple[float, float]:
        """(speed, gradient) bounds of the images outside the sphere and, read at inverse
        points, inside it: a source image Q at least a - L from any fluid point (L = a^2 /
        f) has |v| <= |Q| / (4 pi (a - L)^2) and |grad v| <= 2 |Q| / (4 pi (a - L)^3)."""
        a = float(self.radius)
        o = np.asarray(self.centre, np.float64)
        speed = gradient = 0.0
        for group in self.flow.groups.values():
            if isinstance(group, Uniform):
                u = float(np.max(np.linalg.norm(np.asarray(
                    param_keyframe_values(group.velocity), np.float64), axis=-1)))
                speed, gradient = speed + u, gradient + 12.0 * u / a  # a doublet's peaks at a
                continue
            assert isinstance(group, PointSource)
            c = np.asarray(param_keyframe_values(group.centre), np.float64)
            q = np.abs(np.asarray(param_keyframe_values(group.strength), np.float64))
            f = np.linalg.norm(c - o, axis=-1)
            gap = a - a * a / f
            flux = 2.0 * q * a / f  # the image source and the line sink carry q a / f each
            speed += float(np.sum(np.max(flux / gap**2, axis=0))) * INV_4PI
            gradient += float(np.sum(np.max(2.0 * flux / gap**3, axis=0))) * INV_4PI
        return speed * 1.01, gradient * 1.01

    def speed_bound(self) -> float:
        """An upper bound of |v| (m/s): the flow's plus its images'."""
        return self.flow.speed_bound() + self._bounds()[0]

    def gradient_bound(self) -> float:
        """An upper bound of |grad v| (1/s): the flow's plus its images'."""
        return self.flow.gradient_bound() + self._bounds()[1]


def _sphere_doublet(u, a, y) -> Components:
    """The doublet 2 pi a^3 U at the sphere's centre, at offsets y from it (|y| >= a)."""
    r2 = y[0] * y[0] + y[1] * y[1] + y[2] * y[2]
    inv = 1.0 / r2
    m = 0.5 * a * a * a  # 2 pi a^3 / (4 pi)
    f = m * inv * jnp.sqrt(inv)
    uy = 3.0 * (u[0] * y[0] + u[1] * y[1] + u[2] * y[2]) * inv
    return f * (u[0] - uy * y[0]), f * (u[1] - uy * y[1]), f * (u[2] - uy * y[2])


def _sphere_sources(group: PointSource, o, a, y, t) -> Components:
    """Weiss's images of point sources (image source and line sink) at offsets y from the
    sphere's centre (|y| >= a), summed over the group."""
    c = evaluate(group.centre, t) - o[None, :]
    q = evaluate(group.strength, t) * INV_4PI
    acc = None
    for k in range(group.size):
        f = jnp.sqrt(jnp.sum(c[k] * c[k]))
        e = c[k] / f
        length = a * a / f  # the inverse point's distance from the centre
        # the image source q a / f at the inverse point
        p = (y[0] - length * e[0], y[1] - length * e[1], y[2] - length * e[2])
        r1sq = p[0] * p[0] + p[1] * p[1] + p[2] * p[2]
        r1 = jnp.sqrt(r1sq)
        s = q[k] * a / f / (r1sq * r1)
        # the line sink of q / a per metre from the centre (z = 0) to it (z = L): along e,
        # (1/r1 - 1/r0); across, rho_perp (z/r0 - (z - L)/r1) / d^2, written beyond the
        # segment's ends as L (2z - L) / (r0 r1 (z r1 + (z - L) r0)), without 0/0 on its line
        lam = -q[k] / a
        z = y[0] * e[0] + y[1] * e[1] + y[2] * e[2]
        perp = (y[0] - z * e[0], y[1] - z * e[1], y[2] - z * e[2])
        d2 = perp[0] * perp[0] + perp[1] * perp[1] + perp[2] * perp[2]
        r0 = jnp.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
        zl = z - length
        beyond = z * zl > 0
        denominator = r0 * r1 * (z * r1 + zl * r0)
        across = jnp.where(
            beyond, length * (2.0 * z - length) / jnp.where(beyond, denominator, 1.0),
            (z / r0 - zl / r1) / jnp.where(beyond, 1.0, d2))
        along = lam * (1.0 / r1 - 1.0 / r0)
        term = tuple(s * p[i] + along * e[i] + lam * across * perp[i] for i in range(3))
        acc = term if acc is None else tuple(x + dx for x, dx in zip(acc, term, strict=True))
    assert acc is not None
    return acc[0], acc[1], acc[2]


__all__ = ["Deflected", "SphereDeflected", "plane_image"]


class CircleDeflected(AbstractField):
    """A two-dimensional flow with an infinite circular cylinder in it (the Milne-Thomson
    circle theorem): v . n = 0 on the cylinder, the flow unchanged far away.

    In the plane across the axis, with z the complex offset from the axis and W = u - i v
    the complex velocity, a flow f whose singularities lie outside the cylinder of radius
    a becomes f(z) + conj(f(a^2 / conj(z))), whose image part has the complex velocity
    ``-(a^2 / z^2) conj(W(a^2 / conj(z)))``: the flow read at the inverse point (inside the
    cylinder, where it is analytic) and turned. So one rule images every kind the flow may
    hold, whatever its profile: uniform streams (the part along the axis passes by
    unchanged) and line primitives parallel to the axis (sources, vortices, spirals,
    doublets) whose cores stay clear of the cylinder, unwindowed. Other groups are refused
    by name. Inside the cylinder the image is read at the inverse point (finite).

    Arguments:
        flow: the :class:`Flow` (checked as above).
        centre: a point of the axis (3,) m.
        axis: the axis direction (3,) (any length).
        radius: a, m.
        base: the field the image is taken of, when it is not ``flow`` itself (``flow``
            deflected by a ground across the axis, which keeps it two-dimensional).
    """

    flow: Flow
    base: AbstractField
    centre: Float[Array, "3"]
    axis: Float[Array, "3"]
    radius: Float[Array, ""]

    def __init__(self, flow: Flow, centre, axis, radius, base: AbstractField | None = None):
        if not isinstance(flow, Flow):
            raise TypeError(f"CircleDeflected.flow must be an aerodiff.Flow, got "
                            f"{type(flow).__name__}")
        self.flow = flow
        self.base = flow if base is None else base
        if isinstance(centre, Track):
            raise TypeError("a deflecting infinite cylinder cannot move (its centre is a Track)")
        self.centre = as_float_array("CircleDeflected.centre", centre, (3,))
        self.axis = as_float_array("CircleDeflected.axis", axis, (3,))
        check_nonzero_vectors("CircleDeflected.axis", self.axis)
        self.radius = as_float_array("CircleDeflected.radius", radius, ())
        for name, group in flow.groups.items():
            if getattr(group, "window", None) is not None:
                raise ValueError(f"flow.{name} is windowed: the circle theorem needs a flow "
                                 "that is the same all along the cylinder")
            if not isinstance(group, Uniform | AbstractLinePrimitive):
                raise ValueError(f"flow.{name}: the circle theorem images uniform streams "
                                 f"and lines along the cylinder, not a {type(group).__name__}")
        if is_concrete((flow, self.centre, self.axis, self.radius)):
            self._check()

    def _check(self) -> None:
        e = np.asarray(self.axis, np.float64)
        e = e / np.linalg.norm(e)
        o, a = np.asarray(self.centre, np.float64), float(self.radius)
        for name, group in self.flow.groups.items():
            if not isinstance(group, AbstractLinePrimitive):
                continue
            axes = (np.array([[0.0, 0.0, 1.0]]) if group.axis is None
                    else np.asarray(param_keyframe_values(group.axis), np.float64).reshape(-1, 3))
            cos = np.abs(axes @ e) / np.linalg.norm(axes, axis=-1)
            if np.any(cos < 1.0 - ANGLE_TOLERANCE):
                raise ValueError(f"flow.{name}: a line not parallel to the cylinder's axis "
                                 "(the circle theorem is two-dimensional)")
            c = np.asarray(param_keyframe_values(group.centre), np.float64)  # (M, K, 3)
            d = c - o
            rho = np.linalg.norm(d - (d @ e)[..., None] * e, axis=-1)
            _refuse_inside(name, rho - _core_radii(group, c) - a, "cylinder", "circle theorem",
                           "line")

    def _frame(self):
        from .._numerics import perpendicular_frame

        e = unit(self.axis)
        e1, e2 = perpendicular_frame(e)
        return e, e1, e2

    def velocity_terms(self, X: Components, t) -> Components:
        """The base field's terms plus the image's at points (X, Y, Z)."""
        e, e1, e2 = self._frame()
        o, a2 = self.centre, self.radius * self.radius
        d = (X[0] - o[0], X[1] - o[1], X[2] - o[2])
        p = d[0] * e1[0] + d[1] * e1[1] + d[2] * e1[2]  # in-plane coordinates (p, q)
        q = d[0] * e2[0] + d[1] * e2[1] + d[2] * e2[2]
        s = d[0] * e[0] + d[1] * e[1] + d[2] * e[2]
        r2 = p * p + q * q
        # inside the cylinder the image is read at the inverse point (finite, continuous)
        deep = r2 < 1e-12 * a2
        r2 = jnp.where(deep, a2, r2)
        inside = r2 < a2
        scale = jnp.where(inside, a2 / r2, 1.0)
        p, q, r2 = p * scale, q * scale, r2 * scale * scale
        k = a2 / r2  # the inverse point of (p, q): k (p, q)
        xi = tuple(o[i] + k * p * e1[i] + k * q * e2[i] + s * e[i] for i in range(3))
        w = self.base.velocity_components((xi[0], xi[1], xi[2]), t)
        ui = w[0] * e1[0] + w[1] * e1[1] + w[2] * e1[2]
        vi = w[0] * e2[0] + w[1] * e2[1] + w[2] * e2[2]
        # -(a^2 / z^2) (ui + i vi), z = p + i q: a^2 / z^2 = a^2 conj(z)^2 / r^4
        re, im = (p * p - q * q) / (r2 * r2), -2.0 * p * q / (r2 * r2)
        iu = -a2 * (re * ui - im * vi)  # real part of the image's W: its u
        iv = a2 * (re * vi + im * ui)  # minus the imaginary part: its v
        iu, iv = jnp.where(deep, 0.0, iu), jnp.where(deep, 0.0, iv)
        u, v, ww = self.base.velocity_terms(X, t)
        return (u + iu * e1[0] + iv * e2[0], v + iu * e1[1] + iv * e2[1],
                ww + iu * e1[2] + iv * e2[2])

    def speed_bound(self) -> float:
        """An upper bound of |v| (m/s): the image's speed is at most the flow's inside the
        cylinder (|a^2 / z^2| <= 1 outside it)."""
        return 2.0 * self.base.speed_bound()

    def gradient_bound(self) -> float:
        """An upper bound of |grad v| (1/s): d/dz of the image is 2 a^2 / z^3 conj(W*) plus
        a^4 / (z^2 conj(z)^2) conj(W'*), at most 2 |W| / a + |W'| outside the cylinder."""
        return float(self.base.gradient_bound() * 2.0
                     + 2.0 * self.base.speed_bound() / float(self.radius))
