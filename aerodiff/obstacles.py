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

from ._checks import as_float_array, brief, check_nonzero_vectors, check_positive, is_concrete
from ._numerics import safe_norm, unit
from .geometry import AbstractRegion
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
    w = contact.softness
    depth_over_w = -distance / w
    penetration = w * jax.nn.softplus(depth_over_w)
    touching = jax.nn.sigmoid(depth_over_w)
    n = _direction(gradient)
    vn = jnp.sum(v * n, -1)
    normal = jnp.maximum(contact.stiffness * penetration - contact.damping * touching * vn, 0.0)
    vt = v - vn[..., None] * n
    slip2 = jnp.sum(vt * vt, -1) + contact.slip_speed**2
    rate = contact.friction * normal * jax.lax.rsqrt(slip2)
    rate = rate / (1.0 + rate * h)
    return normal[..., None] * n - rate[..., None] * vt


def _direction(g):
    """``g`` (..., 3) normalised, zero where it vanishes. Not ``unit``: its floor's
    derivative overflows float32 at a zero vector, and the contact's derivatives at a
    sphere's centre would be NaN."""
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

    def signed_distance(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "..."]:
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

    def accelerations(self, x, v, h, t=0.0) -> tuple[Array, Array, Array]:
        """Contact acceleration (m/s^2) of points given as components x, v (3-tuples of
        arrays of shape S), for a step of h s from time t s."""
        xs, vs = jnp.stack(x, -1), jnp.stack(v, -1)
        d, g = self.distance_and_gradient(xs, t)
        u = self.velocity(t)
        if u is not None:  # a moving solid: friction and damping see the relative velocity
            vs = vs - u.reshape((1,) * (vs.ndim - 1) + (3,))
        a = contact_accelerations(self.contact, d, g, vs, h)
        return a[..., 0], a[..., 1], a[..., 2]


def _contact(owner: str, contact) -> Contact:
    if contact is None:
        return Contact()
    if not isinstance(contact, Contact):
        raise TypeError(f"{owner}.contact must be an aerodiff.Contact, got {contact!r}")
    return contact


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


class SphereObstacle(AbstractObstacle):
    """A solid ball of ``radius`` (m) around ``centre`` (3,) m.

    With ``deflect=True`` the wind goes around it (``Scene.wind`` adds the flow's images
    in the sphere, ``aerodiff.flow.images.SphereDeflected``: uniform streams and point
    sources so far)."""

    centre: Float[Array, "3"] | Track
    radius: Float[Array, ""]
    contact: Contact
    deflect: bool = eqx.field(static=True)

    def __init__(self, centre, radius, contact: Contact | None = None, deflect: bool = False):
        self.centre = _position("SphereObstacle.centre", centre)
        self.radius = as_float_array("SphereObstacle.radius", radius, ())
        check_positive("SphereObstacle.radius", self.radius)
        self.contact = _contact("SphereObstacle", contact)
        if not isinstance(deflect, bool):
            raise TypeError(f"SphereObstacle.deflect must be True or False, got {deflect!r}")
        self.deflect = deflect

    def _distance(self, x):
        return safe_norm(x - _fixed(self.centre)) - self.radius

    def extent(self):
        c, r = _keyframes(self.centre), float(self.radius)
        return c.min(0) - r, c.max(0) + r


class BoxObstacle(AbstractObstacle):
    """An axis-aligned solid box around ``centre`` (3,) m with full edge lengths ``size``
    (3,) m, its edges and corners rounded with radius ``rounding`` m (0 for sharp ones,
    at most half the smallest size)."""

    centre: Float[Array, "3"] | Track
    size: Float[Array, "3"]
    rounding: Float[Array, ""]
    contact: Contact

    def __init__(self, centre, size, rounding=0.0, contact: Contact | None = None):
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

    def _distance(self, x):
        q = jnp.abs(x - _fixed(self.centre)) - (0.5 * self.size - self.rounding)
        return _box_distance(q, self.rounding)

    def extent(self):
        c, half = _keyframes(self.centre), 0.5 * np.asarray(self.size, float)
        return c.min(0) - half, c.max(0) + half


class CylinderObstacle(AbstractObstacle):
    """A solid capped cylinder of ``radius`` (m) around the segment from ``centre`` (3,) m
    to ``centre + axis`` (``axis`` (3,) m gives direction and length), with flat caps."""

    centre: Float[Array, "3"] | Track
    axis: Float[Array, "3"]
    radius: Float[Array, ""]
    contact: Contact

    def __init__(self, centre, axis, radius, contact: Contact | None = None):
        self.centre = _position("CylinderObstacle.centre", centre)
        self.axis = as_float_array("CylinderObstacle.axis", axis, (3,))
        self.radius = as_float_array("CylinderObstacle.radius", radius, ())
        check_nonzero_vectors("CylinderObstacle.axis", self.axis)
        check_positive("CylinderObstacle.radius", self.radius)
        self.contact = _contact("CylinderObstacle", contact)

    def _distance(self, x):
        length = safe_norm(self.axis)
        a = self.axis / length
        d = x - _fixed(self.centre)
        s = jnp.sum(d * a)
        q = jnp.stack([safe_norm(d - s * a) - self.radius, jnp.abs(s - 0.5 * length)
                       - 0.5 * length])
        return _box_distance(q)

    def extent(self):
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

    The mouth is open: a point above the floor and inside ``radius`` is outside the solid.
    """

    centre: Float[Array, "3"] | Track
    radius: Float[Array, ""]
    height: Float[Array, ""]
    thickness: Float[Array, ""]
    floor: Float[Array, ""]
    contact: Contact
    shape: str = eqx.field(static=True)

    def __init__(self, centre, radius, height, thickness=0.04, floor=None,
                 shape: str = "round", contact: Contact | None = None):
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

    def _distance(self, x):
        d = x - _fixed(self.centre)
        outer = self.radius + self.thickness
        up_wall = jnp.abs(d[2] - 0.5 * self.height) - 0.5 * self.height
        up_floor = jnp.abs(d[2] - 0.5 * self.floor) - 0.5 * self.floor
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


def _triangle_distance2(p, a, b, c):
    """Squared distances from points p to triangles a, b, c (component tuples whose arrays
    broadcast: (P, 1) against (1, F) pairs every point with every triangle).

    Inside a triangle's prism the distance is to its plane, else to the nearest edge
    (Quilez's formulation: every branch is finite, so ``jnp.where`` differentiates safely).
    """
    ba, cb, ac = _sub(b, a), _sub(c, b), _sub(a, c)
    pa, pb, pc = _sub(p, a), _sub(p, b), _sub(p, c)
    nor = _cross(ba, ac)

    def edge(e, q):
        t = jnp.clip(_dot(e, q) / _dot(e, e), 0.0, 1.0)
        r = (e[0] * t - q[0], e[1] * t - q[1], e[2] * t - q[2])
        return _dot(r, r)

    inside = (jnp.sign(_dot(_cross(ba, nor), pa)) + jnp.sign(_dot(_cross(cb, nor), pb))
              + jnp.sign(_dot(_cross(ac, nor), pc))) >= 2.0
    to_edges = jnp.minimum(jnp.minimum(edge(ba, pa), edge(cb, pb)), edge(ac, pc))
    to_plane = _dot(nor, pa) ** 2 / _dot(nor, nor)
    return jnp.where(inside, to_plane, to_edges)


def _winding_number(p, a, b, c):
    """The generalised winding number around points p of triangles a, b, c (component
    tuples, (P, 1) against (1, F)), summed over the triangles: (P,), +-1 inside a closed
    mesh, 0 outside (van Oosterom and Strackee's solid angle per triangle). Values only."""
    a, b, c = _sub(a, p), _sub(b, p), _sub(c, p)
    la, lb, lc = (jnp.sqrt(_dot(u, u)) for u in (a, b, c))
    num = _dot(a, _cross(b, c))
    den = la * lb * lc + _dot(a, b) * lc + _dot(b, c) * la + _dot(c, a) * lb
    return jnp.sum(2.0 * jnp.arctan2(num, den), axis=1) / (4.0 * jnp.pi)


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
    """

    vertices: Float[Array, "V 3"]
    faces: tuple[tuple[int, int, int], ...] = eqx.field(static=True)
    thickness: Float[Array, ""]
    contact: Contact
    closed: bool = eqx.field(static=True)

    def __init__(self, vertices, faces, thickness=None, closed: bool = False,
                 contact: Contact | None = None):
        self.vertices = as_float_array("MeshObstacle.vertices", vertices, ("V", 3))
        n_vertices = self.vertices.shape[0]
        f = np.asarray(faces)
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
            raise ValueError(f"MeshObstacle.faces must have shape (F, 3) with F >= 1, got "
                             f"{tuple(f.shape)}")
        if not np.issubdtype(f.dtype, np.integer):
            raise TypeError(f"MeshObstacle.faces must be integers, got {f.dtype}")
        if f.min() < 0 or f.max() >= n_vertices:
            raise ValueError(f"MeshObstacle.faces must index the {n_vertices} vertices "
                             f"(0 to {n_vertices - 1}), got {brief(f)}")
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

    def _pose_field(self):
        return None  # its vertices place it; they are not keyframed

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

    def signed_distance(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "..."]:
        """Distance to the surface in m, negative inside; ``x`` has shape (..., 3)."""
        return self._distances(jnp.asarray(x))

    def distance_and_gradient(self, x: Float[ArrayLike, "... 3"], t=0.0
                              ) -> tuple[Float[Array, "..."], Float[Array, "... 3"]]:
        """The signed distance (...,) m and its gradient (..., 3), finite everywhere."""
        # each distance depends on its own point only: one pull-back gives every gradient
        d, pullback = jax.vjp(self._distances, jnp.asarray(x))
        return d, pullback(jnp.ones_like(d))[0]

    def extent(self):
        v, half = np.asarray(self.vertices, float), 0.5 * float(self.thickness)
        return v.min(0) - half, v.max(0) + half


def _safe_sqrt(x):
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


OBSTACLE_KINDS = {"plane": PlaneObstacle, "sphere": SphereObstacle, "box": BoxObstacle,
                  "cylinder": CylinderObstacle, "bin": Bin, "mesh": MeshObstacle}
"""The obstacle classes by the kind a scene file names them."""
