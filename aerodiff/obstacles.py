"""Solid obstacles: shapes that bodies collide with.

Every obstacle is a region (:class:`~aerodiff.geometry.AbstractRegion`) with a signed
distance (m, negative inside) whose gradient, the outward normal, is finite everywhere: at a
sphere's centre, on a box's edges, on a mesh's vertices (norms are guarded, see
``_numerics.safe_norm``). Each carries its :class:`Contact`: every mass point of every body
feels a smooth penalty acceleration along the normal, with damping, and regularised Coulomb
friction on its tangential velocity, the law of :class:`~aerodiff.Ground` written for any
signed distance (:func:`contact_accelerations`). Pose, size and mesh vertices are array
leaves, so a trajectory is differentiable in them. An obstacle's position (``centre``, a
plane's ``point``) may be a :class:`~aerodiff.Track`: the solid then moves, and the contact
sees the velocities of the mass points relative to it (a lifting box carries what rests on
it, a moving belt drags it along by friction).

How deep a point sinks: a point arriving at speed v stops within about 0.6 v / sqrt(stiffness)
(m) of the surface (0.6 for the default damping ratio of about 0.45). A thin wall must be
more than twice that thick, or a fast point that passes its middle is pushed out the far
side: 10 m/s into a 4 cm wall needs stiffness >= 1e5 1/s^2 (the default is 2e5).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._checks import (
    as_float_array,
    check_faces,
    check_nonzero_vectors,
    check_positive,
    is_concrete,
)
from ._numerics import perpendicular_frame, safe_norm, unit
from .geometry import AbstractRegion, Box, Cylinder, Disk
from .rigs import Rig, carried_by
from .tracks import Track


class Contact(eqx.Module):
    """Penalty contact with friction between mass points and an obstacle (per unit mass).

    Arguments:
        stiffness: normal stiffness per unit mass in 1/s^2 (a point at rest sinks
            g / stiffness); default 2e5 (0.05 mm; 10 m/s stops within about 1.3 cm).
        damping: normal damping rate in 1/s; default 400 (damping ratio about 0.45).
        friction: Coulomb friction coefficient mu, >= 0; default 0.5.
        softness: width in m of the smoothed contact onset; default 0.5 mm.
        slip_speed: speed in m/s below which friction is regularised; default 0.02.
    """

    stiffness: Float[Array, ""]
    damping: Float[Array, ""]
    friction: Float[Array, ""]
    softness: Float[Array, ""]
    slip_speed: Float[Array, ""]

    def __init__(self, stiffness=2e5, damping=400.0, friction=0.5, softness=5e-4,
                 slip_speed=0.02):
        self.stiffness = as_float_array("Contact.stiffness", stiffness, ())
        self.damping = as_float_array("Contact.damping", damping, ())
        self.friction = as_float_array("Contact.friction", friction, ())
        self.softness = as_float_array("Contact.softness", softness, ())
        self.slip_speed = as_float_array("Contact.slip_speed", slip_speed, ())
        check_positive("Contact.stiffness", self.stiffness)
        check_positive("Contact.damping", self.damping, allow_zero=True)
        check_positive("Contact.friction", self.friction, allow_zero=True)
        check_positive("Contact.softness", self.softness)
        check_positive("Contact.slip_speed", self.slip_speed)

    def rates(self) -> tuple[float, float]:
        """(omega^2 in 1/s^2, damping in 1/s) for the simulator's stability check."""
        return float(self.stiffness), float(self.damping)


def contact_accelerations(contact: Contact, distance, gradient, v, h) -> Array:
    """Contact acceleration (m/s^2, shape (..., 3)) of points at signed ``distance`` (...,)
    with the distance's ``gradient`` (..., 3) and velocity ``v`` (..., 3, relative to the
    obstacle), for a step of ``h`` s.

    As :meth:`Ground.accelerations`: the penetration is a softplus of width ``softness``
    (no kink at contact), the normal acceleration stiffness x penetration minus damping,
    never pulling inward; friction is regularised below ``slip_speed`` and its rate capped
    so that it stops a sliding point within a step but never reverses it.
    """
    a = contact_components(contact, distance, tuple(jnp.moveaxis(gradient, -1, 0)),
                           tuple(jnp.moveaxis(v, -1, 0)), h)
    return jnp.stack(a, -1)


def contact_components(contact: Contact, distance, gradient, v, h
                       ) -> tuple[Array, Array, Array]:
    """:func:`contact_accelerations` on components: ``gradient`` and ``v`` are 3-tuples of
    arrays shaped as ``distance``, and so is the acceleration (m/s^2) returned. (Stacked
    (..., 3) arrays made XLA:CPU recompute a mesh's distances for every component.)"""
    w = contact.softness
    depth_over_w = -distance / w
    penetration = w * jax.nn.softplus(depth_over_w)
    touching = jax.nn.sigmoid(depth_over_w)
    # the gradient normalised, zero where it vanishes. Not ``unit``: its floor's
    # derivative overflows float32 at a zero vector, and the contact's derivatives at a
    # sphere's centre would be NaN
    g2 = _dot(gradient, gradient)
    norm = jnp.where(g2 > 0, jnp.sqrt(jnp.where(g2 > 0, g2, 1.0)), 0.0)
    inv = 1.0 / jnp.maximum(norm, 1e-6)
    n = tuple(c * inv for c in gradient)
    vn = _dot(v, n)
    normal = jnp.maximum(contact.stiffness * penetration - contact.damping * touching * vn, 0.0)
    vt = tuple(vi - vn * ni for vi, ni in zip(v, n, strict=True))
    slip2 = _dot(vt, vt) + contact.slip_speed**2
    rate = contact.friction * normal * jax.lax.rsqrt(slip2)
    rate = rate / (1.0 + rate * h)
    return tuple(normal * ni - rate * ti for ni, ti in zip(n, vt, strict=True))


def _direction(g):
    """``g`` (..., 3) normalised, zero where it vanishes (as in :func:`contact_components`)."""
    return g / jnp.maximum(safe_norm(g, keepdims=True), 1e-6)


def _position(name: str, value) -> Array | Track:
    """A position (3,) m, or a Track of them (values (M, 3)): a pose that may be keyframed."""
    if isinstance(value, Track):
        if value.shape != (3,):
            raise ValueError(f"{name} as a Track must have values of shape (M, 3), got "
                             f"{tuple(value.values.shape)}")
        return value
    return as_float_array(name, value, (3,))


def _fixed(value) -> Array:
    """A position field inside a distance formula, where :meth:`AbstractObstacle.at` has
    already evaluated any Track."""
    if isinstance(value, Track):
        raise TypeError("an obstacle's Track is evaluated by at(t) before its distance")
    return value


def _keyframes(value) -> np.ndarray:
    """Every position a (3,) field or a Track of them takes, (M, 3) m (for extents)."""
    return np.asarray(value.values if isinstance(value, Track) else value[None], float)


class AbstractObstacle(AbstractRegion):
    """A solid shape with a contact law; subclasses give the distance of one point."""

    contact: eqx.AbstractVar[Contact]

    def _distance(self, x: Float[Array, "3"]) -> Float[Array, ""]:
        """Signed distance of one point (3,), m, of the obstacle at rest (no Track)."""
        raise NotImplementedError

    def _pose_field(self) -> str | None:
        """The field that positions the solid (a Track of it moves the solid)."""
        return "centre"

    def _track(self) -> Track | None:
        field = self._pose_field()
        value = None if field is None else getattr(self, field)
        return value if isinstance(value, Track) else None

    @property
    def moves(self) -> bool:
        """Whether the solid moves: its position is a Track (or its rig's pose is)."""
        return self._track() is not None

    def at(self, t) -> AbstractObstacle:
        """The obstacle where it is at time ``t`` s (itself unless its position is a Track)."""
        track, field = self._track(), self._pose_field()
        if track is None or field is None:
            return self
        return eqx.tree_at(lambda o: getattr(o, field), self, track(t))

    def velocity(self, t) -> Array | None:
        """The solid's velocity (3,) m/s at time ``t`` s; None when it stands still."""
        track = self._track()
        if track is None:
            return None
        t = jnp.asarray(t, track.values.dtype)
        return jax.jvp(track, (t,), (jnp.ones_like(t),))[1]

    def signed_distance(self, x: Float[ArrayLike, "... 3"], t: ArrayLike = 0.0
                        ) -> Float[Array, "..."]:
        """Distance to the surface in m at time ``t`` s, negative inside; ``x`` has shape
        (..., 3)."""
        return jnp.vectorize(self.at(t)._distance, signature="(3)->()")(jnp.asarray(x))

    def distance_and_gradient(self, x: Float[ArrayLike, "... 3"], t=0.0
                              ) -> tuple[Float[Array, "..."], Float[Array, "... 3"]]:
        """The signed distance (...,) m and its gradient (..., 3) at time ``t`` s, finite
        everywhere."""
        return jnp.vectorize(jax.value_and_grad(self.at(t)._distance),
                             signature="(3)->(),(3)")(jnp.asarray(x))

    def outward_normal(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "... 3"]:
        """The outward unit normal (the distance's gradient, normalised), shape (..., 3);
        zero where the gradient vanishes (a sphere's centre)."""
        return _direction(self.distance_and_gradient(x, t)[1])

    def extent(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Corners (lo, hi), each (3,) m, of a box that holds the solid (concrete values;
        None for an unbounded one, a plane): what pictures frame."""
        return None

    @property
    def deflects(self) -> bool:
        """Whether the wind goes around (or along) this obstacle: made with ``deflect=True``."""
        return bool(getattr(self, "deflect", False))

    def surface(self) -> tuple[Float[Array, "V 3"], np.ndarray]:
        """The closed, outward-wound triangle mesh a deflecting obstacle's source panels lie
        on (``aerodiff.flow.deflection``), in the obstacle's own frame (origin at its
        position): vertices (V, 3) m, differentiable in its size, and faces (F, 3) int, cut
        to about ``panel_size`` m."""
        raise ValueError(f"a {type(self).__name__} has no panel surface: it cannot deflect the "
                         "wind")

    def panel_surface(self):
        """What a deflecting obstacle's panels lie on, in its own frame: a
        :class:`~aerodiff.flow.deflection.PanelSurface` (source panels on the closed
        :meth:`surface` unless the shape says otherwise)."""
        from .flow.deflection import PanelSurface

        vertices, faces = self.surface()
        return PanelSurface("source", vertices, faces)

    def surface_to_world(self, vertices: Float[Array, "V 3"], t) -> Float[Array, "V 3"]:
        """Points of :meth:`surface` (V, 3) where the obstacle puts them at time ``t`` s."""
        field = self._pose_field()
        if field is None:
            return vertices
        position = getattr(self, field)
        return vertices + (position(t) if isinstance(position, Track) else position)[None, :]

    def accelerations(self, x, v, h, t=0.0) -> tuple[Array, Array, Array]:
        """Contact acceleration (m/s^2) of points given as components x, v (3-tuples of
        arrays of shape S), for a step of h s from time t s."""
        d, g = self.distance_and_gradient(jnp.stack(x, -1), t)
        u = self.velocity(t)
        if u is not None:  # a moving solid: friction and damping see the relative velocity
            v = tuple(vi - u[i] for i, vi in enumerate(v))
        return contact_components(self.contact, d, tuple(jnp.moveaxis(g, -1, 0)), v, h)


def _contact(owner: str, contact) -> Contact:
    if contact is None:
        return Contact()
    if not isinstance(contact, Contact):
        raise TypeError(f"{owner}.contact must be an aerodiff.Contact, got {contact!r}")
    return contact


def _deflect(owner: str, deflect) -> bool:
    if not isinstance(deflect, bool):
        raise TypeError(f"{owner}.deflect must be True or False, got {deflect!r}")
    return deflect


def _panel_size(owner: str, panel_size, deflect: bool) -> float | None:
    """A positive number of metres, or None (the default: about 16 panels round the
    obstacle); only meaningful with ``deflect=True``."""
    if panel_size is None:
        return None
    if isinstance(panel_size, bool):
        raise TypeError(f"{owner}.panel_size must be a length in m, got {panel_size!r}")
    try:
        value = float(np.asarray(panel_size))
    except (TypeError, ValueError):
        raise TypeError(f"{owner}.panel_size must be a length in m, got {panel_size!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{owner}.panel_size must be a positive length in m, got {value!r}")
    if not deflect:
        raise ValueError(f"{owner}.panel_size is the size of the panels of a deflecting "
                         "obstacle: pass deflect=True with it")
    return value


def _pieces(length, panel_size: float, least: int = 1) -> int:
    """How many panels of at most ``panel_size`` m cut a length (concrete, m)."""
    return max(least, int(np.ceil(float(length) / panel_size - 1e-9)))


def _concrete(owner: str, values) -> None:
    if not is_concrete(values):
        raise ValueError(f"{owner}(deflect=True) needs concrete sizes when it is made: its "
                         "panels are counted from them (make the obstacle outside jit)")


# a doublet sheet's vortex filaments have a compact core (flow/panels.py, segment_kernels)
# of this many of its median edges (or half the wall's thickness, if more): beside a lattice
# of thin filaments |v . n| on the sheet between its collocation points was 24% of the free
# stream (median; p95 126%) on the cyclone bin's wall, 1.0% (5.4%) with this core, the
# sink's flux through the mouth 0.99 and 1.02 (benchmarks/README.md, "Wind around
# obstacles"); beyond the core the field is exactly the filaments' (irrotational)
SHEET_CORE_EDGES = 2.0


def _sheet_core(vertices, faces: np.ndarray, thickness) -> Array:
    """The core radius (m) of a sheet's vortex filaments (see SHEET_CORE_EDGES)."""
    f = np.asarray(faces)
    edges = safe_norm(vertices[f[:, 1]] - vertices[f[:, 0]])
    return jnp.maximum(0.5 * thickness, SHEET_CORE_EDGES * jnp.median(edges))


def _box_distance(q, rounding: ArrayLike = 0.0):
    """Signed distance from the offsets q = |x - centre| - half (any length) of a box."""
    return safe_norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q, -1), 0.0) - rounding


class PlaneObstacle(AbstractObstacle):
    """The half-space below the plane through ``point`` (3,) m with outward ``normal`` (3,)
    (any length: it is normalised where it is used, so that it reads back from a scene
    file as written). The ground z = h is ``PlaneObstacle([0, 0, h], [0, 0, 1])``.

    With ``deflect=True`` the wind goes along the plane rather than through it: the scene's
    wind (``Scene.wind``, what the simulator uses) adds the flow's images across it
    (``aerodiff.flow.images``)."""

    point: Float[Array, "3"] | Track
    normal: Float[Array, "3"]
    contact: Contact
    deflect: bool = eqx.field(static=True)

    def __init__(self, point, normal=(0.0, 0.0, 1.0), contact: Contact | None = None,
                 deflect: bool = False):
        self.point = _position("PlaneObstacle.point", point)
        self.normal = as_float_array("PlaneObstacle.normal", normal, (3,))
        check_nonzero_vectors("PlaneObstacle.normal", self.normal)
        self.contact = _contact("PlaneObstacle", contact)
        if not isinstance(deflect, bool):
            raise TypeError(f"PlaneObstacle.deflect must be True or False, got {deflect!r}")
        self.deflect = deflect

    def _pose_field(self):
        return "point"

    def _distance(self, x):
        return jnp.sum((x - _fixed(self.point)) * unit(self.normal))


# a deflecting sphere's point sources lie this many edge lengths of its icosphere inside it
SPHERE_DEPTH = 1.5


class SphereObstacle(AbstractObstacle):
    """A solid ball of ``radius`` (m) around ``centre`` (3,) m.

    With ``deflect=True`` the wind goes around it: alone in a flow of uniform streams and
    compact point sources, ``Scene.wind`` adds the flow's images in the sphere (Weiss's
    theorem, ``aerodiff.flow.images.SphereDeflected``, exact); otherwise (other kinds,
    windows, a moving sphere, other deflecting obstacles) source panels on an icosphere of
    about ``panel_size`` m (default: 320 faces; ``aerodiff.flow.deflection``)."""

    centre: Float[Array, "3"] | Track
    radius: Float[Array, ""]
    contact: Contact
    deflect: bool = eqx.field(static=True)
    panel_size: float | None = eqx.field(static=True)
    panel_counts: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, centre, radius, contact: Contact | None = None, deflect: bool = False,
                 panel_size: float | None = None):
        self.centre = _position("SphereObstacle.centre", centre)
        self.radius = as_float_array("SphereObstacle.radius", radius, ())
        check_positive("SphereObstacle.radius", self.radius)
        self.contact = _contact("SphereObstacle", contact)
        self.deflect = _deflect("SphereObstacle", deflect)
        self.panel_size = _panel_size("SphereObstacle", panel_size, deflect)
        self.panel_counts = ()
        if deflect:
            subdivisions = 2
            if self.panel_size is not None:
                _concrete("SphereObstacle", self.radius)
                # an icosphere's edges are about 1.1 radius / 2^s
                subdivisions = max(0, int(np.ceil(np.log2(1.1 * float(self.radius)
                                                          / self.panel_size))))
            self.panel_counts = (subdivisions,)

    def surface(self):
        """An icosphere of :attr:`radius` (20 4^s faces, s from ``panel_size``)."""
        from .flow.panels import icosphere

        unit_vertices, faces = icosphere(self.panel_counts[0] if self.panel_counts else 2)
        return jnp.asarray(unit_vertices, self.radius.dtype) * self.radius, faces

    def panel_surface(self):
        """Point sources under the icosphere's vertices (on the sphere), at a depth of
        SPHERE_DEPTH edge lengths (at most 0.9 radius): the field is smooth on the sphere,
        so |v . n| stays small between the collocation points too."""
        from .flow.deflection import PanelSurface
        from .flow.panels import icosphere

        unit_vertices, faces = icosphere(self.panel_counts[0] if self.panel_counts else 2)
        unit = jnp.asarray(unit_vertices, self.radius.dtype)
        edge = float(np.median(np.linalg.norm(unit_vertices[faces[:, 0]]
                                              - unit_vertices[faces[:, 1]], axis=-1)))
        depth = min(SPHERE_DEPTH * edge, 0.9) * self.radius
        return PanelSurface("points", unit * self.radius, faces, normals=unit, depth=depth)

    def _distance(self, x):
        return safe_norm(x - _fixed(self.centre)) - self.radius

    def extent(self):
        c, r = _keyframes(self.centre), float(self.radius)
        return c.min(0) - r, c.max(0) + r


class BoxObstacle(AbstractObstacle):
    """An axis-aligned solid box around ``centre`` (3,) m with full edge lengths ``size``
    (3,) m, its edges and corners rounded with radius ``rounding`` m (0 for sharp ones,
    at most half the smallest size).

    With ``deflect=True`` the wind goes around it: source panels on its (sharp) sides,
    squares of about ``panel_size`` m (default: 4 along the longest edge;
    ``aerodiff.flow.deflection``). The exact flow is singular at a box's edges; the
    panels' is finite there."""

    centre: Float[Array, "3"] | Track
    size: Float[Array, "3"]
    rounding: Float[Array, ""]
    contact: Contact
    deflect: bool = eqx.field(static=True)
    panel_size: float | None = eqx.field(static=True)
    panel_counts: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, centre, size, rounding=0.0, contact: Contact | None = None,
                 deflect: bool = False, panel_size: float | None = None):
        self.centre = _position("BoxObstacle.centre", centre)
        self.size = as_float_array("BoxObstacle.size", size, (3,))
        self.rounding = as_float_array("BoxObstacle.rounding", rounding, ())
        check_positive("BoxObstacle.size", self.size)
        check_positive("BoxObstacle.rounding", self.rounding, allow_zero=True)
        if is_concrete((self.size, self.rounding)) and \
                float(self.rounding) > 0.5 * float(jnp.min(self.size)):
            raise ValueError(f"BoxObstacle.rounding must be at most half the smallest size "
                             f"({0.5 * float(jnp.min(self.size)):.4g} m), got "
                             f"{float(self.rounding):.4g}")
        self.contact = _contact("BoxObstacle", contact)
        self.deflect = _deflect("BoxObstacle", deflect)
        self.panel_size = _panel_size("BoxObstacle", panel_size, deflect)
        self.panel_counts = ()
        if deflect:
            divisions = 4
            if self.panel_size is not None:
                _concrete("BoxObstacle", self.size)
                divisions = _pieces(np.max(np.asarray(self.size)), self.panel_size)
            self.panel_counts = (divisions,)

    def surface(self):
        """Panels on the box's sides: ``divisions`` x ``divisions`` squares a side."""
        from .flow.panels import box_surface

        unit_vertices, faces = box_surface((2.0, 2.0, 2.0), divisions=self.panel_counts[0]
                                           if self.panel_counts else 4)
        return jnp.asarray(unit_vertices, self.size.dtype) * (0.5 * self.size)[None, :], faces

    def _distance(self, x):
        q = jnp.abs(x - _fixed(self.centre)) - (0.5 * self.size - self.rounding)
        return _box_distance(q, self.rounding)

    def extent(self):
        c, half = _keyframes(self.centre), 0.5 * np.asarray(self.size, float)
        return c.min(0) - half, c.max(0) + half


class CylinderObstacle(AbstractObstacle):
    """A solid capped cylinder of ``radius`` (m) around the segment from ``centre`` (3,) m
    to ``centre + axis`` (``axis`` (3,) m gives direction and length), with flat caps; with
    ``capped=False`` an infinite one along the line through ``centre`` along ``axis`` (a
    post, a trunk).

    With ``deflect=True`` the wind goes around it: a capped one gets source panels of
    about ``panel_size`` m (default: 16 round; ``aerodiff.flow.deflection``); an infinite
    one the circle theorem's images (exact, ``aerodiff.flow.images.CircleDeflected``), for
    uniform streams and lines along it, alone or over a ground across its axis."""

    centre: Float[Array, "3"] | Track
    axis: Float[Array, "3"]
    radius: Float[Array, ""]
    contact: Contact
    deflect: bool = eqx.field(static=True)
    panel_size: float | None = eqx.field(static=True)
    panel_counts: tuple[int, ...] = eqx.field(static=True)
    capped: bool = eqx.field(static=True)

    def __init__(self, centre, axis, radius, contact: Contact | None = None,
                 deflect: bool = False, panel_size: float | None = None,
                 capped: bool = True):
        if not isinstance(capped, bool):
            raise TypeError(f"CylinderObstacle.capped must be True or False, got {capped!r}")
        self.capped = capped
        self.centre = _position("CylinderObstacle.centre", centre)
        self.axis = as_float_array("CylinderObstacle.axis", axis, (3,))
        self.radius = as_float_array("CylinderObstacle.radius", radius, ())
        check_nonzero_vectors("CylinderObstacle.axis", self.axis)
        check_positive("CylinderObstacle.radius", self.radius)
        self.contact = _contact("CylinderObstacle", contact)
        self.deflect = _deflect("CylinderObstacle", deflect)
        self.panel_size = _panel_size("CylinderObstacle", panel_size, deflect)
        self.panel_counts = ()
        if deflect and not capped and panel_size is not None:
            raise ValueError("CylinderObstacle.panel_size: an infinite cylinder (capped=False) "
                             "deflects by the circle theorem, without panels")
        if deflect and capped:
            _concrete("CylinderObstacle", (self.axis, self.radius))
            r, length = float(self.radius), float(np.linalg.norm(np.asarray(self.axis)))
            size = self.panel_size or 2.0 * np.pi * r / 16
            self.panel_counts = (_pieces(2.0 * np.pi * r, size, 8), _pieces(r, size),
                                 _pieces(length, size))

    def surface(self):
        """Panels on the caps and the side, ``panel_counts`` = (round, across a cap, along)."""
        from .flow.panels import lathe_surface, round_ring

        if not self.capped:
            raise ValueError("an infinite CylinderObstacle (capped=False) has no panel "
                             "surface: it deflects by the circle theorem")
        ring, cap, side = self.panel_counts
        length = safe_norm(self.axis)
        zero = jnp.zeros_like(length)
        v, faces = lathe_surface([(zero, zero), (self.radius, zero), (self.radius, length),
                                  (zero, length)], (cap, side, cap), round_ring(ring))
        a = self.axis / length
        e1, e2 = perpendicular_frame(a)
        return v[:, :1] * e1[None] + v[:, 1:2] * e2[None] + v[:, 2:] * a[None], faces

    def _distance(self, x):
        length = safe_norm(self.axis)
        a = self.axis / length
        d = x - _fixed(self.centre)
        s = jnp.sum(d * a)
        if not self.capped:
            return safe_norm(d - s * a) - self.radius
        q = jnp.stack([safe_norm(d - s * a) - self.radius, jnp.abs(s - 0.5 * length)
                       - 0.5 * length])
        return _box_distance(q)

    def extent(self):
        if not self.capped:
            return None  # unbounded along its axis
        c, a, r = _keyframes(self.centre), np.asarray(self.axis, float), float(self.radius)
        # a cap's disk reaches r sqrt(1 - a_i^2 / |a|^2) along axis i
        reach = r * np.sqrt(np.clip(1.0 - a**2 / np.sum(a**2), 0.0, 1.0))
        return (np.minimum(c, c + a).min(0) - reach, np.maximum(c, c + a).max(0) + reach)


class Bin(AbstractObstacle):
    """An open-top bin standing upright: a wall round (cylindrical) or square and a floor.

    Arguments:
        centre: the centre of the floor's underside, (3,) m.
        radius: the inner radius of the wall (the mouth's), m; a square bin's inner half
            width (its sides along x and y).
        height: from the floor's underside to the rim, m.
        thickness: of the wall, m (outward from ``radius``); default 4 cm (see the module
            docstring: more than twice the deepest a point sinks).
        floor: thickness of the floor, m; default ``thickness``.
        shape: ``"round"`` (default) or ``"square"``.
        contact: the :class:`Contact`; default ``Contact()``.
        deflect: the wind goes around the bin and in only at its mouth, not through its
            wall: a doublet sheet on the wall's and the floor's mid-surfaces
            (``aerodiff.flow.deflection``).
        panel_size: the panels' size, m; default a 16th of the way round the outside.

    The mouth is open: a point above the floor and inside ``radius`` is outside the solid.
    The solid reaches ``thickness`` below the base (not drawn): a body pressed a little into
    the ground beside a bin standing on it meets its wall, rather than the gap under a
    floor that starts exactly at the ground's level.
    """

    centre: Float[Array, "3"] | Track
    radius: Float[Array, ""]
    height: Float[Array, ""]
    thickness: Float[Array, ""]
    floor: Float[Array, ""]
    contact: Contact
    shape: str = eqx.field(static=True)
    deflect: bool = eqx.field(static=True)
    panel_size: float | None = eqx.field(static=True)
    panel_counts: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, centre, radius, height, thickness=0.04, floor=None,
                 shape: str = "round", contact: Contact | None = None,
                 deflect: bool = False, panel_size: float | None = None):
        if shape not in ("round", "square"):
            raise ValueError(f"Bin.shape must be 'round' or 'square', got {shape!r}")
        self.shape = shape
        self.centre = _position("Bin.centre", centre)
        self.radius = as_float_array("Bin.radius", radius, ())
        self.height = as_float_array("Bin.height", height, ())
        self.thickness = as_float_array("Bin.thickness", thickness, ())
        self.floor = as_float_array("Bin.floor", thickness if floor is None else floor, ())
        for name in ("radius", "height", "thickness", "floor"):
            check_positive(f"Bin.{name}", getattr(self, name))
        if is_concrete((self.floor, self.height)) and float(self.floor) >= float(self.height):
            raise ValueError(f"Bin.floor ({float(self.floor):.4g} m) must be less than "
                             f"Bin.height ({float(self.height):.4g} m)")
        self.contact = _contact("Bin", contact)
        self.deflect = _deflect("Bin", deflect)
        self.panel_size = _panel_size("Bin", panel_size, deflect)
        self.panel_counts = ()
        if deflect:
            _concrete("Bin", (self.radius, self.height, self.thickness, self.floor))
            outer = float(self.radius + self.thickness)
            round_ = self.shape == "round"
            size = self.panel_size or (2.0 * np.pi if round_ else 8.0) * outer / 16
            around = _pieces(2.0 * np.pi * outer, size, 8) if round_ else \
                _pieces(2.0 * outer, size, 1)  # per side
            # (round, across the floor, up the wall)
            self.panel_counts = (around, _pieces(outer, size),
                                 _pieces(float(self.height - self.floor), size))

    def panel_surface(self):
        """A doublet sheet on the wall's and the floor's mid-surfaces, open at the mouth:
        source panels on both faces of a wall thinner than the panels would leak (their
        strengths grow like a doublet layer's and cancel only at the centroids)."""
        from .flow.deflection import PanelSurface
        from .flow.panels import lathe_surface, round_ring, square_ring

        around, across, up = self.panel_counts
        middle = self.radius + 0.5 * self.thickness
        zero = jnp.zeros_like(self.radius)
        profile = [(zero, 0.5 * self.floor), (middle, 0.5 * self.floor), (middle, self.height)]
        ring = round_ring(around) if self.shape == "round" else square_ring(around)
        vertices, faces = lathe_surface(profile, (across, up), ring, closed=False)
        return PanelSurface("sheet", vertices, faces,
                            core=_sheet_core(vertices, faces, self.thickness))

    def _distance(self, x):
        d = x - _fixed(self.centre)
        outer = self.radius + self.thickness
        # z from -thickness (below the base, see the docstring) to the rim and to the floor
        lo = -self.thickness
        up_wall = jnp.abs(d[2] - 0.5 * (self.height + lo)) - 0.5 * (self.height - lo)
        up_floor = jnp.abs(d[2] - 0.5 * (self.floor + lo)) - 0.5 * (self.floor - lo)
        if self.shape == "square":
            # the wall's plan is a square frame, the outer square less the inner one (exact
            # in 2D), extruded over the height; the floor a box
            q = jnp.abs(d[:2])
            frame = jnp.maximum(_box_distance(q - outer), -_box_distance(q - self.radius))
            wall = jnp.stack([frame, up_wall])
            return jnp.minimum(_box_distance(wall),
                               _box_distance(jnp.concatenate([q - outer, up_floor[None]])))
        rho = safe_norm(d[:2])
        # each part is a rectangle in the (rho, z) half-plane; the union is their minimum
        wall = jnp.stack([jnp.abs(rho - self.radius - 0.5 * self.thickness)
                          - 0.5 * self.thickness, up_wall])
        floor = jnp.stack([rho - outer, up_floor])
        return jnp.minimum(_box_distance(wall), _box_distance(floor))

    def extent(self):
        c, outer = _keyframes(self.centre), float(self.radius + self.thickness)
        return c.min(0) - [outer, outer, 0.0], c.max(0) + [outer, outer, float(self.height)]

    def mouth(self) -> Disk:
        """The mouth in the bin's own frame (origin at ``centre``): the disk of the inner
        radius at the rim, facing up (a square bin's: the disk inscribed in its mouth)."""
        zero = jnp.zeros_like(self.height)
        return Disk(centre=jnp.stack([zero, zero, self.height]), normal=[0.0, 0.0, 1.0],
                    radius=self.radius)

    def cavity(self) -> AbstractRegion:
        """The air inside the bin in its own frame (origin at ``centre``): above the floor,
        inside the wall, up to the rim; a Cylinder, or a Box for a square bin."""
        zero = jnp.zeros_like(self.height)
        if self.shape == "square":
            r = self.radius
            return Box(lo=jnp.stack([-r, -r, self.floor]), hi=jnp.stack([r, r, self.height]))
        return Cylinder(centre=jnp.stack([zero, zero, self.floor]),
                        axis=jnp.stack([zero, zero, self.height - self.floor]),
                        radius=self.radius)

    def centres(self, times: Float[Array, " F"]) -> Float[Array, "F 3"]:
        """Where the bin's frame origin (``centre``) is at ``times`` (F,) s, (F, 3) m."""
        if isinstance(self.centre, Track):
            return jax.vmap(self.centre)(times)
        return jnp.broadcast_to(self.centre, (times.shape[0], 3))


# Vectors as component 3-tuples of arrays that broadcast against each other: the mesh's
# distances pair every point with every triangle, and written on (..., 3) arrays (cross
# products, sums over the last axis) XLA:CPU ran them 240x slower (0.21 s against 0.85 ms
# for 1,000 points and 200 triangles).


def _sub(u, v):
    return u[0] - v[0], u[1] - v[1], u[2] - v[2]


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _triangle_distance2(p, a, b, c, *, xp=jnp):
    """Squared distances from points p to triangles a, b, c (component tuples whose arrays
    broadcast: (P, 1) against (1, F) pairs every point with every triangle); ``xp`` is
    ``jax.numpy`` or, for the grid built at construction, ``numpy``.

    Inside a triangle's prism the distance is to its plane, else to the nearest edge
    (Quilez's formulation: every branch is finite, so ``jnp.where`` differentiates safely).
    """
    ba, cb, ac = _sub(b, a), _sub(c, b), _sub(a, c)
    pa, pb, pc = _sub(p, a), _sub(p, b), _sub(p, c)
    nor = _cross(ba, ac)

    def edge(e, q):
        t = xp.clip(_dot(e, q) / _dot(e, e), 0.0, 1.0)
        r = (e[0] * t - q[0], e[1] * t - q[1], e[2] * t - q[2])
        return _dot(r, r)

    inside = (xp.sign(_dot(_cross(ba, nor), pa)) + xp.sign(_dot(_cross(cb, nor), pb))
              + xp.sign(_dot(_cross(ac, nor), pc))) >= 2.0
    to_edges = xp.minimum(xp.minimum(edge(ba, pa), edge(cb, pb)), edge(ac, pc))
    to_plane = _dot(nor, pa) ** 2 / _dot(nor, nor)
    return xp.where(inside, to_plane, to_edges)



def _closest_point(p, a, b, c):
    """The points of triangles a, b, c nearest to points p (component tuples of arrays of
    one shape): the foot on the plane inside the triangle's prism, else on the nearest
    edge (as :func:`_triangle_distance2`, whose distance it gives; continuous in p)."""
    ba, cb, ac = _sub(b, a), _sub(c, b), _sub(a, c)
    pa, pb, pc = _sub(p, a), _sub(p, b), _sub(p, c)
    nor = _cross(ba, ac)

    def edge(o, e, q):
        t = jnp.clip(_dot(e, q) / _dot(e, e), 0.0, 1.0)
        foot = (o[0] + e[0] * t, o[1] + e[1] * t, o[2] + e[2] * t)
        r = _sub(p, foot)
        return foot, _dot(r, r)

    inside = (jnp.sign(_dot(_cross(ba, nor), pa)) + jnp.sign(_dot(_cross(cb, nor), pb))
              + jnp.sign(_dot(_cross(ac, nor), pc))) >= 2.0
    (q1, d1), (q2, d2), (q3, d3) = edge(a, ba, pa), edge(b, cb, pb), edge(c, ac, pc)
    first = d1 <= d2
    q12 = tuple(jnp.where(first, u, w) for u, w in zip(q1, q2, strict=True))
    second = jnp.minimum(d1, d2) <= d3
    on_edge = tuple(jnp.where(second, u, w) for u, w in zip(q12, q3, strict=True))
    s = _dot(nor, pa) / _dot(nor, nor)
    foot = (p[0] - nor[0] * s, p[1] - nor[1] * s, p[2] - nor[2] * s)
    return tuple(jnp.where(inside, u, w) for u, w in zip(foot, on_edge, strict=True))

def _winding_number(p, a, b, c):
    """The generalised winding number around points p of triangles a, b, c (component
    tuples, (P, 1) against (1, F)), summed over the triangles: (P,), +-1 inside a closed
    mesh, 0 outside (van Oosterom and Strackee's solid angle per triangle). Values only."""
    a, b, c = _sub(a, p), _sub(b, p), _sub(c, p)
    la, lb, lc = (jnp.sqrt(_dot(u, u)) for u in (a, b, c))
    num = _dot(a, _cross(b, c))
    den = la * lb * lc + _dot(a, b) * lc + _dot(b, c) * la + _dot(c, a) * lb
    return jnp.sum(2.0 * jnp.arctan2(num, den), axis=1) / (4.0 * jnp.pi)


# The contact's mesh distances go through a uniform grid of candidate triangles, built once
# from the vertices at construction: each point then measures K triangles (those of its
# cell), not all F (10,000 points on a 200-triangle sheet: see benchmarks/README.md).
GRID_MIN_FACES = 24  # fewer triangles: measuring them all is as cheap as the grid's gathers
GRID_MAX_CELLS = 65_536
GRID_SLACK = 0.02  # m the vertices may move (a solve) before the contact measures them all
TAIL_SOFTNESSES = 40.0  # the contact's softplus beyond this many softnesses: below 4e-18


class CellGrid:
    """Candidate triangles per cell of a uniform grid over a mesh, built from concrete
    vertices (numpy, static): every triangle within ``cover`` m of a cell is listed in it.

    Attributes:
        origin: (3,) m, the grid's low corner; ``cell``: the cell's edge, m;
        ``dims``: cells along x, y, z; ``cover``: m (see :meth:`MeshObstacle.accelerations`);
        ``vertices``: (V, 3) m, the vertices it was built from; ``table``: (cells + 1, K)
        triangle indices, padded with F (none); its last row, for points off the grid, is
        all padding.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, cover: float):
        v = np.asarray(vertices, np.float64)
        f = np.asarray(faces)
        tri = v[f]  # (F, 3, 3)
        lo, hi = v.min(0) - cover, v.max(0) + cover
        edge = np.median(np.linalg.norm(tri - np.roll(tri, 1, 1), axis=-1))
        best = None
        for size in edge * np.array([0.25, 0.5, 1.0, 2.0]):
            dims = np.maximum(np.ceil((hi - lo) / size).astype(int), 1)
            if int(np.prod(dims)) > GRID_MAX_CELLS:
                continue
            table = _cell_lists(tri, lo, size, dims, cover)
            if best is None or table.shape[1] < best[2].shape[1]:
                best = (size, dims, table)
        if best is None:  # the finest tried is too fine for the cap: the coarsest that fits
            size = float(np.max((hi - lo) / np.cbrt(GRID_MAX_CELLS))) * 1.001
            dims = np.maximum(np.ceil((hi - lo) / size).astype(int), 1)
            best = (size, dims, _cell_lists(tri, lo, size, dims, cover))
        self.origin = lo
        self.cell = float(best[0])
        self.dims = tuple(int(n) for n in best[1])
        self.cover = float(cover)
        self.vertices = v
        self.table = best[2]
        self._key = (self.origin.tobytes(), self.cell, self.dims, self.cover,
                     self.vertices.tobytes(), self.table.tobytes())

    @property
    def candidates(self) -> int:
        """K, the triangles each point measures."""
        return self.table.shape[1]

    def __eq__(self, other):
        return isinstance(other, CellGrid) and self._key == other._key

    def __hash__(self):
        return hash(self._key)

    def __repr__(self):
        return f"CellGrid(dims={self.dims}, cell={self.cell:.3g}, K={self.candidates})"


def _cell_lists(tri: np.ndarray, lo: np.ndarray, size: float, dims: np.ndarray,
                cover: float) -> np.ndarray:
    """(cells + 1, K) int32: each cell's triangles within ``cover`` of some point of it (by
    the distance from its centre, less its half diagonal), padded with F."""
    # the margin: a float32 point on a cell's face may be counted in its neighbour
    n_faces, reach = len(tri), cover + (0.5 * np.sqrt(3.0) + 1e-3) * size
    cells, faces = [], []
    for j in range(n_faces):  # each triangle's cells, within its box grown by the reach
        i0 = np.clip(np.floor((tri[j].min(0) - reach - lo) / size).astype(int), 0, dims - 1)
        i1 = np.clip(np.floor((tri[j].max(0) + reach - lo) / size).astype(int), 0, dims - 1)
        axes = (np.arange(a, b + 1) for a, b in zip(i0, i1, strict=True))
        ijk = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        cells.append(ijk)
        faces.append(np.full(len(ijk), j))
    ijk, face = np.concatenate(cells), np.concatenate(faces)
    centre = lo + (ijk + 0.5) * size
    d2 = _triangle_distance2(tuple(centre.T), *(tuple(tri[face, i].T) for i in range(3)),
                             xp=np)
    keep = d2 <= reach**2
    flat = np.asarray(np.ravel_multi_index(tuple(ijk[keep].T), tuple(dims)))
    face = face[keep]
    n_cells = int(np.prod(dims))
    counts = np.bincount(flat, minlength=n_cells)
    order = np.argsort(flat, kind="stable")
    flat, face = flat[order], face[order]
    rank = np.arange(len(flat)) - np.repeat(np.cumsum(counts) - counts, counts)
    table = np.full((n_cells + 1, max(int(counts.max(initial=0)), 1)), n_faces, np.int32)
    table[flat, rank] = face
    return table


class MeshObstacle(AbstractObstacle):
    """A triangle mesh: an open one (a slide) as a two-sided sheet of ``thickness``, a
    closed one as the solid it bounds.

    Arguments:
        vertices: (V, 3) m.
        faces: (F, 3) vertex indices (integers, static: the topology is fixed).
        thickness: m; an open mesh's solid is every point within ``thickness / 2`` of a
            triangle (default 4 cm, see the module docstring); a closed mesh's surface is
            pushed out by ``thickness / 2`` (default 0 for ``closed=True``).
        closed: whether the faces bound a volume (every edge shared by two faces): then
            the distance is negative inside, by the winding number.
        contact: the :class:`Contact`; default ``Contact()``.
        deflect: the wind goes around the solid: a closed mesh (wound counter-clockwise
            seen from outside) with a source panel on each face, an open one (a sheet) with
            a doublet panel on each face (``aerodiff.flow.deflection``).

    An open mesh of at least ``GRID_MIN_FACES`` triangles with concrete vertices gets a
    :class:`CellGrid` (``grid``, static), through which its contact measures each point
    against a few triangles (see :meth:`accelerations`); distances and normals asked for
    directly measure every triangle.
    """

    vertices: Float[Array, "V 3"]
    faces: tuple[tuple[int, int, int], ...] = eqx.field(static=True)
    thickness: Float[Array, ""]
    contact: Contact
    closed: bool = eqx.field(static=True)
    grid: CellGrid | None = eqx.field(static=True)
    deflect: bool = eqx.field(static=True)

    def __init__(self, vertices, faces, thickness=None, closed: bool = False,
                 contact: Contact | None = None, deflect: bool = False):
        self.vertices = as_float_array("MeshObstacle.vertices", vertices, ("V", 3))
        n_vertices = self.vertices.shape[0]
        f = check_faces("MeshObstacle", faces, n_vertices)
        if not isinstance(closed, bool):
            raise TypeError(f"MeshObstacle.closed must be True or False, got {closed!r}")
        self.faces = tuple((int(i), int(j), int(k)) for i, j, k in f)
        self.closed = closed
        if thickness is None:
            thickness = 0.0 if closed else 0.04
        self.thickness = as_float_array("MeshObstacle.thickness", thickness, ())
        check_positive("MeshObstacle.thickness", self.thickness, allow_zero=closed)
        if is_concrete(self.vertices):
            v = np.asarray(self.vertices)
            area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                   axis=-1)
            scale2 = max(float(np.ptp(v, axis=0).max()) ** 2, 1e-30)
            if np.any(area2 <= 1e-12 * scale2):
                k = int(np.argmax(area2 <= 1e-12 * scale2))
                raise ValueError(f"MeshObstacle.faces[{k}] is a degenerate triangle "
                                 f"(vertices {list(f[k])} are collinear or repeated)")
        if closed:
            edges: dict[tuple[int, int], int] = {}
            for tri in self.faces:
                for i, j in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
                    key = (min(i, j), max(i, j))
                    edges[key] = edges.get(key, 0) + 1
            bad = [e for e, count in edges.items() if count != 2]
            if bad:
                raise ValueError(f"MeshObstacle(closed=True): the faces do not bound a volume: "
                                 f"edge {bad[0]} belongs to {edges[bad[0]]} faces, not 2 "
                                 f"({len(bad)} such edges); pass closed=False for an open "
                                 "sheet")
        self.contact = _contact("MeshObstacle", contact)
        self.deflect = _deflect("MeshObstacle", deflect)
        if deflect and closed:
            from .flow.panels import check_geometry, check_mesh

            check_mesh(f, n_vertices, "MeshObstacle")
            if is_concrete(self.vertices):
                check_geometry("MeshObstacle", np.asarray(self.vertices), f)
        self.grid = None
        if not closed and len(self.faces) >= GRID_MIN_FACES and \
                is_concrete((self.vertices, self.thickness, self.contact.softness)):
            self.grid = CellGrid(np.asarray(self.vertices), f,
                                 float(_needed_cover(self)) + GRID_SLACK)

    def _pose_field(self):
        return None  # its vertices place it; they are not keyframed

    def surface(self):
        """A panel on each face of the (closed) mesh, its vertices as they are."""
        if not self.closed:
            raise ValueError("an open MeshObstacle has no closed surface (its panels are a "
                             "sheet: panel_surface)")
        return self.vertices, np.asarray(self.faces, np.int64)

    def panel_surface(self):
        """Source panels on a closed mesh's faces; an open mesh's faces as a doublet sheet
        of core half its thickness."""
        from .flow.deflection import PanelSurface

        faces = np.asarray(self.faces, np.int64)
        if self.closed:
            return PanelSurface("source", self.vertices, faces)
        return PanelSurface("sheet", self.vertices, faces,
                            core=_sheet_core(self.vertices, faces, self.thickness))

    def _distances(self, x):
        """Signed distances (...,) of points x (..., 3), m."""
        shape = x.shape[:-1]
        p = x.reshape(-1, 3)
        f = np.asarray(self.faces)
        tri = [self.vertices[f[:, i]] for i in range(3)]  # (F, 3) each
        # the nearest triangle of each point, by a search over all of them that is only
        # evaluated (no derivative of the (P, F) pairs is taken): the distance to the one
        # found carries the derivatives, in the points and its vertices
        fixed = jax.lax.stop_gradient((p, tri))
        columns = tuple(fixed[0][:, i:i + 1] for i in range(3))
        rows = [tuple(v[None, :, i] for i in range(3)) for v in fixed[1]]
        nearest = jnp.argmin(_triangle_distance2(columns, *rows), axis=1)
        picked = [tuple(v[nearest, i] for i in range(3)) for v in tri]
        # the guarded root: its gradient is finite (zero) on the mid-surface itself
        dist = _safe_sqrt(_triangle_distance2(tuple(p[:, i] for i in range(3)), *picked))
        if self.closed:  # the sign: piecewise constant, its derivative not wanted
            dist = jnp.where(jnp.abs(_winding_number(columns, *rows)) > 0.5, -dist, dist)
        return (dist - 0.5 * self.thickness).reshape(shape)

    def _distance(self, x):
        return self._distances(x)

    def signed_distance(self, x: Float[ArrayLike, "... 3"], t: ArrayLike = 0.0
                        ) -> Float[Array, "..."]:
        """Distance to the surface in m, negative inside; ``x`` has shape (..., 3)."""
        return self._distances(jnp.asarray(x))

    def distance_and_gradient(self, x: Float[ArrayLike, "... 3"], t=0.0
                              ) -> tuple[Float[Array, "..."], Float[Array, "... 3"]]:
        """The signed distance (...,) m and its gradient (..., 3), finite everywhere."""
        return _value_and_gradient(self._distances, jnp.asarray(x))

    def extent(self):
        v, half = np.asarray(self.vertices, float), 0.5 * float(self.thickness)
        return v.min(0) - half, v.max(0) + half

    def accelerations(self, x, v, h, t=0.0) -> tuple[Array, Array, Array]:
        """Contact acceleration (m/s^2) of points given as components x, v (3-tuples of
        arrays of shape S), for a step of h s.

        An open mesh of at least ``GRID_MIN_FACES`` triangles measures each point against
        the K triangles its cell of :attr:`grid` lists: exact wherever the point is within
        ``cover - shift`` m of the mid-surface (``shift``, m: how far the vertices have
        moved since construction), that distance beyond it, where the contact's force is
        below float32's resolution (``TAIL_SOFTNESSES`` softnesses past the surface).
        Where the vertices, the thickness or the softness have changed more than the grid
        allows, every point measures every triangle (exact, F / K times slower).
        """
        if self.grid is None:
            return super().accelerations(x, v, h, t)
        d, g = self._grid_distance_and_gradient(x)
        return contact_components(self.contact, d, g, v, h)

    def _grid_distance_and_gradient(self, x):
        """Signed distances (S) m and their gradients (a 3-tuple of (S)) of points given as
        components x (a 3-tuple of arrays of shape S): from the mid-surface min(exact,
        cover - shift) through the grid, exact where the grid no longer fits; less half the
        thickness."""
        grid = self.grid
        assert grid is not None
        shape = jnp.shape(x[0])
        p = tuple(jnp.ravel(c) for c in x)
        f = np.asarray(self.faces)
        packed = jnp.concatenate([self.vertices[f[:, i]] for i in range(3)], axis=1)  # (F, 9)
        shift = jnp.max(safe_norm(self.vertices - jnp.asarray(grid.vertices,
                                                                self.vertices.dtype)))
        fits = shift + _needed_cover(self) <= grid.cover
        fixed = jax.lax.stop_gradient((p, packed))
        # only the search is conditional: the distance below fuses with the contact (the
        # whole of it in the branch ran 2x slower)
        nearest = jax.lax.cond(fits, lambda *a: _nearest_listed(grid, *a), _nearest_of_all,
                               *fixed)
        # nine (P,) gathers, not one (P, 9): its cotangent, stacked in one fusion, had
        # XLA:CPU recompute the contact's derivatives for each column (value+gradient 10x
        # slower)
        cols = [jnp.take(packed[:, j], nearest, mode="clip") for j in range(9)]
        q = _closest_point(p, *(tuple(cols[3 * i + j] for j in range(3)) for i in range(3)))
        r = _sub(p, q)
        r2 = _dot(r, r)
        dist = _safe_sqrt(r2)
        inv = jnp.where(r2 > 0, jax.lax.rsqrt(jnp.where(r2 > 0, r2, 1.0)), 0.0)
        far = jax.lax.stop_gradient(jnp.where(fits, grid.cover - shift, jnp.inf))
        near = (nearest < len(self.faces)) & (dist < far)
        dist = jnp.where(near, dist, far) - 0.5 * self.thickness
        grad = tuple(jnp.where(near, c * inv, 0.0).reshape(shape) for c in r)
        return dist.reshape(shape), grad


def _nearest_listed(grid: CellGrid, p, packed):
    """The index (P,) of the nearest triangle that each point's cell lists (F where it lists
    none), for points p (3-tuple of (P,)) and triangles packed (F, 9) (a, b, c)."""
    n_faces = packed.shape[0]
    cell = jnp.zeros(p[0].shape, jnp.int32)
    on = jnp.ones(p[0].shape, bool)
    for i in range(3):
        j = jnp.floor((p[i] - grid.origin[i]) / grid.cell).astype(jnp.int32)
        on = on & (j >= 0) & (j < grid.dims[i])
        cell = cell * grid.dims[i] + j
    # off the grid: its last row, all padding; mode="clip" gathers measured 3x faster
    cell = jnp.where(on, cell, grid.table.shape[0] - 1)
    listed = jnp.take(jnp.asarray(grid.table), cell, axis=0, mode="clip")  # (P, K)
    # a running minimum over the K columns: argmin's reduction ran 5x slower
    best, nearest = jnp.full(p[0].shape, jnp.inf, p[0].dtype), listed[:, 0]
    for k in range(grid.candidates):
        rows = jnp.take(packed, listed[:, k], axis=0, mode="clip")
        d2 = _triangle_distance2(p, *(tuple(rows[:, 3 * i + j] for j in range(3))
                                      for i in range(3)))
        closer = (listed[:, k] < n_faces) & (d2 < best)
        best, nearest = jnp.where(closer, d2, best), jnp.where(closer, listed[:, k], nearest)
    return nearest


def _nearest_of_all(p, packed):
    """The index (P,) of the nearest of all triangles (as :func:`_nearest_listed`)."""
    d2 = _triangle_distance2(tuple(c[:, None] for c in p),
                             *(tuple(packed[None, :, 3 * i + j] for j in range(3))
                               for i in range(3)))
    return jnp.argmin(d2, axis=1).astype(jnp.int32)


def _needed_cover(mesh: MeshObstacle):
    """How far from the mid-surface, m, the contact must see exact distances: half the
    thickness, then its softplus's tail (at least 1 cm)."""
    tail = jnp.maximum(TAIL_SOFTNESSES * mesh.contact.softness, 0.01)
    return 0.5 * mesh.thickness + tail


def _value_and_gradient(distances, x):
    """``distances(x)`` (...,) and its gradient w.r.t. x (..., 3), when each distance
    depends on its own point only (one pull-back)."""
    d, pullback = jax.vjp(distances, x)
    return d, pullback(jnp.ones_like(d))[0]


def _safe_sqrt(x):
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


OBSTACLE_KINDS = {"plane": PlaneObstacle, "sphere": SphereObstacle, "box": BoxObstacle,
                  "cylinder": CylinderObstacle, "bin": Bin, "mesh": MeshObstacle}
"""The obstacle classes by the kind a scene file names them."""


class CarriedObstacle(AbstractObstacle):
    """An obstacle written in a :class:`~aerodiff.Rig`'s coordinates, where the rig puts
    it: moved, turned about +z, and carrying what it touches (the contact sees velocities
    relative to the rig's material, its turn included). What :func:`place` makes of a
    carried obstacle; its parameters stay the obstacle's and the rig's."""

    obstacle: AbstractObstacle
    rig: Rig
    contact: Contact

    def __init__(self, obstacle: AbstractObstacle, rig: Rig):
        self.obstacle = obstacle
        self.rig = rig
        self.contact = obstacle.contact

    def _pose_field(self):
        return None  # the rig places it

    @property
    def moves(self) -> bool:
        """Whether the rig moves or turns it, or its own position is a Track."""
        return self.obstacle.moves or self.rig.keyframe_times().size > 1

    @property
    def deflects(self) -> bool:
        return self.obstacle.deflects

    def panel_surface(self):
        """The carried obstacle's panels, in its own frame."""
        return self.obstacle.panel_surface()

    def surface_to_world(self, vertices, t):
        """Points of :meth:`surface` where the obstacle and its rig put them at ``t`` s."""
        return self.rig.to_world(self.obstacle.surface_to_world(vertices, t), t)

    def _local(self, x, t):
        x = jnp.asarray(x)
        return jnp.stack(self.rig.to_local((x[..., 0], x[..., 1], x[..., 2]), t), -1)

    def signed_distance(self, x: Float[ArrayLike, "... 3"], t: ArrayLike = 0.0
                        ) -> Float[Array, "..."]:
        """Distance to the surface in m at time ``t`` s, negative inside; ``x`` (..., 3)."""
        return self.obstacle.signed_distance(self._local(x, t), t)

    def distance_and_gradient(self, x: Float[ArrayLike, "... 3"], t=0.0
                              ) -> tuple[Float[Array, "..."], Float[Array, "... 3"]]:
        """The signed distance (...,) m and its gradient (..., 3) at time ``t`` s."""
        d, g = self.obstacle.distance_and_gradient(self._local(x, t), t)
        return d, jnp.stack(self.rig.vector_to_world((g[..., 0], g[..., 1], g[..., 2]), t), -1)

    def extent(self):
        inner = self.obstacle.extent()
        if inner is None:
            return None
        lo, hi = (np.asarray(c, float) for c in inner)
        corners = np.stack(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij"), -1)
        reach = float(np.linalg.norm(corners.reshape(-1, 3)[:, :2], axis=-1).max())
        origins = self.rig.positions()  # any heading: the plan's farthest corner turns round
        return (origins.min(0) + [-reach, -reach, lo[2]],
                origins.max(0) + [reach, reach, hi[2]])

    def accelerations(self, x, v, h, t=0.0) -> tuple[Array, Array, Array]:
        """Contact acceleration (m/s^2) of points given as world components x, v (3-tuples
        of arrays of shape S), for a step of h s from time t s."""
        rig = self.rig
        material = rig.point_velocity(x, t)
        relative = rig.vector_to_local(tuple(vi - ui for vi, ui in zip(v, material,
                                                                        strict=True)), t)
        a = self.obstacle.accelerations(rig.to_local(x, t), relative, h, t)
        return rig.vector_to_world(a, t)


def place(obstacles: dict[str, AbstractObstacle], rigs: dict[str, Rig]
          ) -> dict[str, AbstractObstacle]:
    """The named ``obstacles`` where ``rigs`` put them: a carried one as a
    :class:`CarriedObstacle`, the others as they are."""
    carried = carried_by(rigs, "obstacles")
    return {name: CarriedObstacle(o, rigs[carried[name]]) if name in carried else o
            for name, o in obstacles.items()}
