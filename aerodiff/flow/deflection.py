"""Wind that goes around solid obstacles: one joint system of unknowns for a scene.

Each obstacle made with ``deflect=True`` (a box, cylinder, bin, mesh, or a sphere the
sphere theorem cannot take) says what its unknowns are (``AbstractObstacle.panel_surface``):

* source triangles on a closed surface (box, capped cylinder, closed mesh): uniform source
  densities sigma (m/s), the exact field of each (``aerodiff.flow.panels``), collocated at
  the faces' centroids;
* point sources inside a sphere, under the vertices of an icosphere, collocated at the
  vertices with the sphere's exact normals (a desingularised method: smooth on the surface);
* a doublet sheet on a thin wall's mid-surface (a bin, an open mesh): a vortex ring round
  each triangle, collocated at the centroids.

All of them form one linear system, so obstacles deflect each other's wind as well as the
flow's: the normal velocity of (wind + every unknown's field) vanishes at every collocation
point, or equals the surface's own normal velocity on a moving obstacle::

    A s = n . (u_surface - v_base)(c),    A_ij = n_i . v_j(c_i) per unit s_j

``v_base`` is the wind without these obstacles: the flow, its carried groups where their
rigs put them, and a deflecting plane's (the ground's) images. With such a plane every
unknown is mirrored across it as well (its image is R v_j(M x), M the mirror and R its
reflection), so the plane stays a streamline exactly, and the image's part enters A:
A_ij += n_i . R v_j(M c_i). A face lying on the plane (a box standing on the ground) is
inside the body and its image together and gets no unknown; a body below it is refused.

When the matrix is built: for obstacles that stand still it is assembled and
LU-factorised once, when the field is built (``panels.factored_solve``). One moving
obstacle alone (a Track position or a rig), with no deflecting plane, moves rigidly with
its unknowns, which leaves A unchanged: the same factors serve every time. Otherwise (two
obstacles moving relative to each other, or a moving one over a mirror) A is assembled and
solved at each evaluation time. The strengths are solved once for a steady scene and at
each time otherwise.

Accuracy and cost (``benchmarks/README.md``, "Wind around obstacles"): exact at the
collocation points; between them a first-order error for source panels (1.8% of the free
stream, median, in a box's faces at 0.25 m panels), about 1% for the bin's sheet and below
0.1% for a sphere's point sources. Per evaluation point one unknown costs 1.2 (point
source), 5.7 (sheet edge) or 14 (source triangle) point-source primitives, twice over a
mirror.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._checks import is_concrete
from ..tracks import Track, param_keyframe_values
from .panels import (
    INV_4PI,
    check_geometry,
    check_mesh,
    face_geometry,
    face_kernels,
    factored_solve,
    has_tracks,
    lu_factors,
    panels_velocity,
    segment_kernels,
    sheet_edges,
    sheet_velocity,
)
from .primitives import AbstractField, Components, split

# faces whose corners all lie within this many panel sizes of a deflecting plane are on it
ON_PLANE = 1e-4
# stability estimates: the panels' speed and gradient are sampled this many panel sizes
# off the surface (at the surface the gradient is log-singular beside the edges)
STANDOFF = 0.25
# and scaled by this margin (a sample is not a bound)
MARGIN = 2.0
# an unsteady scene's estimates are sampled at this many times over its keyframes
ESTIMATE_TIMES = 8


def _moves(obstacle) -> bool:
    """Whether a placed obstacle moves, from its structure only (traceable): a Track
    position, or a rig with a keyframed position or heading."""
    rig = getattr(obstacle, "rig", None)
    inner = getattr(obstacle, "obstacle", obstacle)
    if inner._track() is not None:
        return True
    return rig is not None and any(isinstance(p, Track) and p.times.shape[0] > 1
                                   for p in (rig.position, rig.heading))


class Surface(eqx.Module):
    """One deflecting obstacle's panels: its mesh in its own frame, the kind of panel, and
    the obstacle that puts it in the world (a placed obstacle: a carried one as
    ``CarriedObstacle``).

    ``kind`` is

    * ``"source"``: uniform source triangles on a closed surface (collocation at the
      faces' centroids);
    * ``"points"``: point sources ``depth`` m inside a smooth closed surface, under its
      vertices, which are the collocation points, with the surface's exact ``normals``
      (a desingularised method: the field is smooth on the surface, where flat panels
      leave a first-order error between centroids);
    * ``"sheet"``: a thin wall's mid-surface, open or closed, carrying uniform doublets (a
      vortex ring round each triangle, of core ``core`` m).
    """

    name: str = eqx.field(static=True)
    kind: str = eqx.field(static=True)
    obstacle: eqx.Module
    vertices: Array  # (V, 3) m in the obstacle's frame
    faces: tuple[tuple[int, int, int], ...] = eqx.field(static=True)
    core: Array | None = None
    normals: Array | None = None  # (V, 3), "points" only
    depth: Array | None = None  # (V,) m, "points" only

    def world_vertices(self, t) -> Array:
        """The vertices (V, 3) m where the obstacle is at time ``t`` s."""
        return self.obstacle.surface_to_world(self.vertices, t)  # type: ignore[attr-defined]

    def world_normals(self, t, world: Array) -> Array:
        """The vertices' unit normals (V, 3) in the world ("points" only), from the world
        vertices ``world``: the obstacle's motion is rigid."""
        assert self.normals is not None
        return self.obstacle.surface_to_world(  # type: ignore[attr-defined]
            self.vertices + self.normals, t) - world


class PanelSurface(eqx.Module):
    """What an obstacle's ``panel_surface`` gives (see :class:`Surface` for the kinds)."""

    kind: str = eqx.field(static=True)
    vertices: Array
    faces: tuple[tuple[int, int, int], ...] = eqx.field(static=True, converter=lambda f: tuple(
        (int(i), int(j), int(k)) for i, j, k in np.asarray(f)))
    core: Array | None = None
    normals: Array | None = None
    depth: Array | None = None


def surface_of(name: str, obstacle, mirror=None) -> Surface:
    """The panel surface of a deflecting obstacle named ``name``, less the faces lying on a
    deflecting plane ``mirror`` = (point, unit normal) (checked where values are concrete)."""
    spec = obstacle.panel_surface()
    vertices, faces = spec.vertices, np.asarray(spec.faces, np.int64)
    if spec.kind != "sheet":
        faces = check_mesh(faces, vertices.shape[0], f"obstacles.{name}")
    if mirror is not None and is_concrete((vertices, obstacle, mirror)):
        world = np.asarray(obstacle.surface_to_world(vertices, 0.0), np.float64)
        point, normal = (np.asarray(a, np.float64) for a in mirror)
        height = (world - point) @ normal
        size = float(np.sqrt(np.median(np.linalg.norm(np.cross(
            world[faces[:, 1]] - world[faces[:, 0]], world[faces[:, 2]] - world[faces[:, 0]]),
            axis=-1))))
        if np.any(height < -ON_PLANE * size):
            k = int(np.argmin(height))
            raise ValueError(f"obstacles.{name} reaches {-height[k]:.4g} m below the "
                             "deflecting plane (the ground): a deflecting obstacle must stand "
                             "on it or above it (its panels' images would lie in the fluid)")
        if spec.kind != "points":
            on = np.all(np.abs(height[faces]) <= ON_PLANE * size, axis=1)
            faces = faces[~on]
    elif is_concrete(vertices) and mirror is None and spec.kind == "source":
        check_geometry(f"obstacles.{name}", np.asarray(vertices), faces)
    return Surface(name, spec.kind, obstacle, vertices,
                   tuple((int(i), int(j), int(k)) for i, j, k in faces), spec.core,
                   spec.normals, spec.depth)


@functools.lru_cache(maxsize=64)
def _edges_of(faces: tuple[tuple[int, int, int], ...]) -> tuple[np.ndarray, np.ndarray]:
    return sheet_edges(np.asarray(faces, np.int64).reshape(-1, 3))


class _Layout(eqx.Module):
    """Where each surface's vertices sit in the concatenated vertices, and the unknowns'
    order: source panels, then point sources, then sheets (static)."""

    offsets: tuple[int, ...]  # each surface's first vertex
    source: tuple[int, ...]  # the source surfaces
    points: tuple[int, ...]
    sheets: tuple[int, ...]


class _Now(eqx.Module):
    """The system's geometry at one time: world vertices (V, 3), collocation points and
    normals (F, 3) in the unknowns' order, the point sources' positions (Q, 3)."""

    vertices: Array
    points: Array
    normals: Array
    sources: Array | None


class ObstacleDeflected(AbstractField):
    """The wind around deflecting obstacles: a base wind plus one joint system of panels
    on all their surfaces (see the module docstring); what :attr:`Scene.wind
    <aerodiff.Scene.wind>` is when an obstacle other than a plane deflects.

    ``field(x, t)`` and ``field.velocity_terms(X, t)`` give the deflected wind (m/s). For
    a steady scene the strengths are solved when the field is built; otherwise
    :meth:`at` solves them for one time (several point sets at that time, one solve) and
    evaluating without it solves at each call.

    Arguments:
        base: the wind without these obstacles (a Flow, a plane-deflected or rigged flow).
        surfaces: a :class:`Surface` per deflecting obstacle (:func:`surface_of`).
        mirror: (point (3,), unit normal (3,)) of a deflecting plane that ``base`` already
            respects, across which the panels are mirrored too; or None.
    """

    base: AbstractField
    surfaces: tuple[Surface, ...]
    mirror: tuple[Array, Array] | None
    matrix: Array | None
    lu: object
    strengths: Array | None
    now: _Now | None  # the geometry at the strengths' time

    def __init__(self, base: AbstractField, surfaces, mirror=None, *, _state=None):
        if not isinstance(base, AbstractField):
            raise TypeError(f"ObstacleDeflected.base must be a field, got {type(base).__name__}")
        surfaces = tuple(surfaces)
        if not surfaces:
            raise ValueError("ObstacleDeflected needs at least one deflecting surface")
        self.base = base
        self.surfaces = surfaces
        self.mirror = None if mirror is None else (jnp.asarray(mirror[0]),
                                                   jnp.asarray(mirror[1]))
        if _state is None:
            # assembled, factorised and solved in one compiled call: op by op, the system's
            # few hundred small operations each compiled on first use (seconds per scene)
            _state = _built(ObstacleDeflected(base, surfaces, mirror,
                                              _state=(None, None, None, None)))
        self.matrix, self.lu, self.strengths, self.now = _state

    # -------------------------------------------------------------------- structure
    @property
    def _layout(self) -> _Layout:
        offsets, total = [], 0
        for s in self.surfaces:
            offsets.append(total)
            total += s.vertices.shape[0]
        kinds = [s.kind for s in self.surfaces]
        pick = lambda kind: tuple(k for k, c in enumerate(kinds) if c == kind)  # noqa: E731
        return _Layout(tuple(offsets), pick("source"), pick("points"), pick("sheet"))

    def _faces(self, k: int) -> np.ndarray:
        """Surface k's faces (F_k, 3) indexing the concatenated vertices."""
        return np.asarray(self.surfaces[k].faces, np.int64).reshape(-1, 3) \
            + self._layout.offsets[k]

    @property
    def faces(self) -> np.ndarray:
        """Every surface's faces (F, 3), indexing the concatenated vertices (source
        surfaces, then point-source ones, then sheets)."""
        layout = self._layout
        return np.concatenate([self._faces(k)
                               for k in layout.source + layout.points + layout.sheets])

    @property
    def moving(self) -> bool:
        """Whether any deflecting obstacle moves."""
        return any(_moves(s.obstacle) for s in self.surfaces)

    @property
    def fixed_matrix(self) -> bool:
        """Whether A is the same at every time (factorised once)."""
        n_moving = sum(_moves(s.obstacle) for s in self.surfaces)
        return n_moving == 0 or (len(self.surfaces) == 1 and self.mirror is None)

    @property
    def steady(self) -> bool:
        """Whether the strengths are the same at every time (solved once)."""
        return not self.moving and not has_tracks(self.base)

    def panel_count(self) -> int:
        """The number of unknowns: a source panel per face, a point source per vertex of a
        "points" surface, a doublet per face of a sheet."""
        layout = self._layout
        return sum(len(self.surfaces[k].faces) for k in layout.source + layout.sheets) \
            + sum(self.surfaces[k].vertices.shape[0] for k in layout.points)

    def _world(self, t) -> Array:
        parts = [s.world_vertices(t) for s in self.surfaces]
        dtype = jnp.result_type(*parts)
        return jnp.concatenate([p.astype(dtype) for p in parts])

    def _geometry_at(self, t) -> _Now:
        """The system's geometry at time ``t`` s (see :class:`_Now`)."""
        layout = self._layout
        t = jnp.asarray(t, self.surfaces[0].vertices.dtype)
        vertices = self._world(t)
        points, normals, sources = [], [], []
        if layout.source:
            g = face_geometry(vertices, np.concatenate([self._faces(k) for k in layout.source]))
            points.append(g.centroids)
            normals.append(g.normals)
        for k in layout.points:
            surface, start = self.surfaces[k], layout.offsets[k]
            world = vertices[start:start + surface.vertices.shape[0]]
            n = surface.world_normals(t, world)
            points.append(world)
            normals.append(n)
            assert surface.depth is not None  # a "points" surface has one
            sources.append(world - jnp.broadcast_to(surface.depth, world.shape[:1])[:, None] * n)
        for k in layout.sheets:
            g = face_geometry(vertices, self._faces(k))
            points.append(g.centroids)
            normals.append(g.normals)
        return _Now(vertices, jnp.concatenate(points), jnp.concatenate(normals),
                    jnp.concatenate(sources) if sources else None)

    # -------------------------------------------------------------------- the system
    def _mirror(self, x: Array) -> tuple[Array, Array]:
        assert self.mirror is not None
        p, n = self.mirror
        s = 2.0 * jnp.sum((x - p[None]) * n[None], -1, keepdims=True)
        return x - s * n[None], n

    def _influence(self, now: _Now, x: Array, normals: Array, own: bool) -> Array:
        """(P, F): the velocity along ``normals`` (P, 3) at points x (P, 3) of each unknown
        at unit strength; ``own``: x are the collocation points (a source panel's own solid
        angle is then its outside limit, 2 pi)."""
        layout, columns = self._layout, []
        if layout.source:
            faces = np.concatenate([self._faces(k) for k in layout.source])
            g = face_geometry(now.vertices, faces)
            logs, omega = face_kernels(g, x)
            if own:
                f = faces.shape[0]
                omega = omega.at[np.arange(f), np.arange(f)].set(2.0 * math.pi)
            columns.append((sum((normals @ g.edge_normals[:, k].T) * logs[k] for k in range(3))
                            + (normals @ g.normals.T) * omega) * INV_4PI)
        if layout.points:
            assert now.sources is not None
            u, v, w = _point_kernels(now.sources, x)
            columns.append(normals[:, :1] * u + normals[:, 1:2] * v + normals[:, 2:] * w)
        for k in layout.sheets:
            edges, incidence = _edges_of(self.surfaces[k].faces)
            edges = edges + layout.offsets[k]
            a, b = now.vertices[edges[:, 0]], now.vertices[edges[:, 1]]
            core = self.surfaces[k].core
            assert core is not None  # a sheet has one
            core = jnp.broadcast_to(core, (edges.shape[0],))
            u, v, w = segment_kernels(a, b, x, core)
            along = normals[:, :1] * u + normals[:, 1:2] * v + normals[:, 2:] * w  # (P, E)
            columns.append(along @ jnp.asarray(incidence, along.dtype))
        return jnp.concatenate(columns, axis=1)

    def _assemble(self, now: _Now) -> Array:
        """A (F, F) for the geometry ``now``."""
        c, n = now.points, now.normals
        a = self._influence(now, c, n, own=True)
        if self.mirror is not None:
            mc, m = self._mirror(c)
            rn = n - 2.0 * (n @ m)[:, None] * m[None]  # R n_i (R is symmetric)
            a = a + self._influence(now, mc, rn, own=False)
        return a

    def _solve(self, t) -> Array:
        """The strengths (F,) at ``t`` s: source densities (m/s), point sources (m^3/s),
        sheet doublets (m^2/s)."""
        t = jnp.asarray(t, self.surfaces[0].vertices.dtype)
        now = self._geometry_at(t)
        u = jnp.stack(self.base.velocity_components(split(now.points), t), -1)
        if self.moving:  # the surface's own velocity at the collocation points
            along = lambda tt: self._geometry_at(tt).points  # noqa: E731
            u = u - jax.jvp(along, (t,), (jnp.ones_like(t),))[1]
        rhs = -jnp.sum(u * now.normals, -1)
        if self.fixed_matrix:
            assert self.matrix is not None
            return factored_solve(self.matrix, self.lu, rhs)
        return jnp.linalg.solve(self._assemble(now), rhs)

    def solve(self, t=0.0) -> Array:
        """The unknowns' strengths (F,) at time ``t`` s, in the order of
        :meth:`collocation`: source densities (m/s), point sources (m^3/s), then sheet
        doublets (m^2/s)."""
        return self.strengths if self.steady and self.strengths is not None else self._solve(t)

    def at(self, t) -> ObstacleDeflected:
        """This field with its strengths and surfaces solved at time ``t`` s: valid at t
        only (itself for a steady scene)."""
        if self.steady:
            return self
        return eqx.tree_at(lambda f: (f.strengths, f.now), self,
                           (self._solve(t), self._geometry_at(t)),
                           is_leaf=lambda leaf: leaf is None)

    def collocation(self, t=0.0) -> tuple[Array, Array]:
        """The collocation points (F, 3) m and their unit normals (F, 3) at time ``t`` s."""
        return _collocation(self, jnp.asarray(t, self.surfaces[0].vertices.dtype))

    def _velocity(self, now: _Now, strengths: Array, x: Array) -> Array:
        """The unknowns' velocity (P, 3) at points x (P, 3), images excluded."""
        layout, start, v = self._layout, 0, None
        if layout.source:
            faces = np.concatenate([self._faces(k) for k in layout.source])
            count = faces.shape[0]
            v = panels_velocity(now.vertices, tuple(map(tuple, faces.tolist())),
                                strengths[:count], x)
            start = count
        if layout.points:
            assert now.sources is not None
            count = now.sources.shape[0]
            part = point_sources_velocity(now.sources, strengths[start:start + count], x)
            v = part if v is None else v + part
            start += count
        for k in layout.sheets:
            count = len(self.surfaces[k].faces)
            edges, incidence = _edges_of(self.surfaces[k].faces)
            circulation = jnp.asarray(incidence, strengths.dtype) @ strengths[start:start + count]
            core = self.surfaces[k].core
            assert core is not None  # a sheet has one
            core = jnp.broadcast_to(core, (edges.shape[0],))
            part = sheet_velocity(now.vertices, edges + layout.offsets[k], circulation, core, x)
            v = part if v is None else v + part
            start += count
        assert v is not None
        return v

    # -------------------------------------------------------------------- evaluation
    def panel_velocity(self, x, t: float | Array = 0.0) -> Array:
        """The panels' part (and their images') of the velocity (m/s) at x (..., 3) m."""
        return jnp.stack(self._panel_terms(split(x), t), -1)

    def _panel_terms(self, X: Components, t) -> Components:
        if self.strengths is not None and self.now is not None:
            sigma, now = self.strengths, self.now
        else:
            sigma, now = self._solve(t), self._geometry_at(t)
        shape = jnp.shape(X[0])
        dtype = jnp.result_type(X[0], now.vertices)
        x = jnp.stack([jnp.broadcast_to(c, shape).astype(dtype).reshape(-1) for c in X], -1)
        v = self._velocity(now, sigma, x)
        if self.mirror is not None:
            mx, m = self._mirror(x)
            w = self._velocity(now, sigma, mx)
            v = v + w - 2.0 * (w @ m)[:, None] * m[None]
        return v[:, 0].reshape(shape), v[:, 1].reshape(shape), v[:, 2].reshape(shape)

    def velocity_terms(self, X: Components, t) -> Components:
        """The base wind's terms plus the panels' at points (X, Y, Z) (any shape)."""
        u, v, w = self.base.velocity_terms(X, t)
        pu, pv, pw = self._panel_terms(X, t)
        return u + pu, v + pv, w + pw

    def velocity(self, x, t=0.0) -> Array:
        """The deflected wind (m/s) at positions x (..., 3) m and time t s."""
        return self(x, t)

    def __call__(self, x, t=0.0) -> Array:
        """The deflected wind (m/s) at positions x (..., 3) m and time t s (compiled once
        per shape: the panels' sums are many small operations)."""
        return _evaluate(self, jnp.asarray(x), jnp.asarray(t, self.surfaces[0].vertices.dtype))

    # -------------------------------------------------------------------- stability
    def _panel_estimates(self) -> tuple[float, float]:
        """Estimates of the panels' largest speed (m/s) and gradient (1/s), from concrete
        values: the panels' field (their images' included) and its Jacobian sampled
        STANDOFF panel sizes off the surface, at the centroids, corners and edge midpoints,
        at t = 0 and, for an unsteady scene, at ESTIMATE_TIMES times over its keyframes;
        the largest,
        times MARGIN. Estimates, not bounds: the gradient beside an edge grows like the log
        of the distance, and a body pressed onto a surface samples it there."""
        dtype = self.surfaces[0].vertices.dtype
        times = _scene_times(self) if not self.steady else np.zeros(1)
        speed = grad = 0.0
        for t in times:
            v, j = _estimate_at(self, jnp.asarray(t, dtype))
            speed, grad = max(speed, float(v)), max(grad, float(j))
        return MARGIN * speed, MARGIN * grad

    def speed_bound(self) -> float:
        """The base wind's speed bound plus the panels' estimate (m/s; concrete values)."""
        return float(self.base.speed_bound() + self._panel_estimates()[0])

    def gradient_bound(self) -> float:
        """The base wind's gradient bound plus the panels' estimate at a standoff (1/s)."""
        return float(self.base.gradient_bound() + self._panel_estimates()[1])


def _point_kernels(sources: Array, x: Array) -> tuple[Array, Array, Array]:
    """Velocity components (P, Q) at points x (P, 3) of unit point sources (1 m^3/s) at
    ``sources`` (Q, 3)."""
    d = [x[:, i:i + 1] - sources[None, :, i] for i in range(3)]
    r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + 1e-12
    f = INV_4PI / (r2 * jnp.sqrt(r2))
    return f * d[0], f * d[1], f * d[2]


@eqx.filter_jit
def point_sources_velocity(sources: Array, strengths: Array, x: Array) -> Array:
    """The velocity (P, 3) at points x (P, 3) of point sources (Q, 3) of ``strengths``
    (Q,) m^3/s."""
    u, v, w = _point_kernels(sources, x)
    return jnp.stack([u @ strengths, v @ strengths, w @ strengths], -1)


@eqx.filter_jit
def _evaluate(field: ObstacleDeflected, x: Array, t: Array) -> Array:
    return jnp.stack(field.velocity_components(split(x), t), axis=-1)


@eqx.filter_jit
def _collocation(field: ObstacleDeflected, t: Array) -> tuple[Array, Array]:
    now = field._geometry_at(t)
    return now.points, now.normals


@eqx.filter_jit
def _built(field: ObstacleDeflected):
    """(matrix, LU state, strengths, geometry) of a field: the matrix and its factors where
    it is fixed, the strengths and the geometry at t = 0 where the scene is steady."""
    now = field._geometry_at(0.0)
    matrix = lu = None
    if field.fixed_matrix:
        matrix = field._assemble(now)
        lu = lu_factors(matrix)
    if not field.steady:
        return matrix, lu, None, None
    solved = ObstacleDeflected(field.base, field.surfaces, field.mirror,
                               _state=(matrix, lu, None, None))
    return matrix, lu, solved._solve(0.0), now


@eqx.filter_jit
def _estimate_at(field: ObstacleDeflected, t: Array) -> tuple[Array, Array]:
    """The panels' largest speed and Jacobian norm sampled STANDOFF panel sizes off the
    surface at time t (see ``_panel_estimates``)."""
    field = field.at(t)
    g = face_geometry(field._world(t), field.faces)  # samples beside every surface's faces
    size = jnp.sqrt(jnp.median(g.area2))
    corners = g.corners
    samples = [g.centroids] + [corners[:, k] for k in range(3)]
    samples += [0.5 * (corners[:, k] + corners[:, (k + 1) % 3]) for k in range(3)]
    x = jnp.concatenate([p + STANDOFF * size * g.normals for p in samples])
    one = lambda p: field.panel_velocity(p, t)  # noqa: E731
    # the Jacobian by three forward passes over all points at once (each point's velocity
    # depends on that point only: the tangent of a batch is the batch of tangents)
    columns = [jax.jvp(one, (x,), (jnp.broadcast_to(e, x.shape),))[1]
               for e in jnp.eye(3, dtype=x.dtype)]
    jac = jnp.stack(columns, -1)
    return (jnp.max(jnp.linalg.norm(one(x), axis=-1)),
            jnp.max(jnp.sqrt(jnp.sum(jac * jac, axis=(-2, -1)))))


def _scene_times(field: ObstacleDeflected) -> np.ndarray:
    """16 times over every keyframe of the base wind's Tracks and the moving surfaces."""
    keys = [np.asarray(leaf.times, float) for leaf in jax.tree.leaves(
        (field.base, [s.obstacle for s in field.surfaces]),
        is_leaf=lambda leaf: isinstance(leaf, Track)) if isinstance(leaf, Track)]
    if not keys:
        return np.zeros(1)
    every = np.concatenate(keys)
    return np.linspace(float(every.min()), float(every.max()), ESTIMATE_TIMES)


def _check_outside(flow, solids: dict, carried: dict) -> None:
    """Refuse a point primitive inside a deflecting obstacle (concrete values; keyframes
    included): its flux would come out of the solid, which neither images nor panels
    represent. Carried groups and moving obstacles are not checked."""
    from .primitives import _PointGroup

    for name, group in flow.groups.items():
        if name in carried or not isinstance(group, _PointGroup) or not is_concrete(group):
            continue
        centres = np.asarray(param_keyframe_values(group.centre), np.float64).reshape(-1, 3)
        for key, obstacle in solids.items():
            if _moves(obstacle) or not is_concrete(obstacle):
                continue
            depth = np.asarray(obstacle.signed_distance(jnp.asarray(centres)))
            if np.any(depth < 0):
                k = int(np.argmin(depth)) % group.size
                raise ValueError(
                    f"flow.{name}.centre[{k}] is {-float(depth.min()):.3g} m inside "
                    f"obstacles.{key}, which deflects the wind: neither images nor panels "
                    "represent a primitive inside a solid; move it out or make the obstacle "
                    "deflect=False")


def _sphere_theorem_applies(flow, sphere) -> bool:
    """Whether Weiss's theorem covers this flow and sphere (SphereDeflected's conditions)."""
    from .images import SphereDeflected

    if isinstance(sphere.centre, Track):
        return False
    try:
        SphereDeflected(flow, sphere.centre, sphere.radius)
    except (ValueError, TypeError):
        return False
    return True


def deflected_wind(flow, ground=None, obstacles=None, rigs=None, prebuilt=None,
                   build: bool = True):
    """The wind the bodies feel: ``flow`` with its carried groups where ``rigs`` put them,
    deflected by a ground or plane made with ``deflect=True`` (its images) and by the other
    deflecting obstacles (a sphere's images where Weiss's theorem covers the flow, else one
    joint panel system over all of them, mirrored across the plane).

    Arguments:
        flow: the :class:`~aerodiff.Flow`.
        ground: a :class:`~aerodiff.Ground` or None.
        obstacles: the scene's named obstacles (a dict), or a sequence, or one.
        rigs: the scene's named rigs.
        prebuilt: an :class:`ObstacleDeflected` built earlier from the same scene (the
            simulator builds and factorises it once, outside its time loop): it is reused
            with this call's base wind.
        build: False checks all of this and builds no panel system (returns None then).

    Raises:
        ValueError: two deflecting planes (images of images are not built), a deflecting
            plane with carried flow groups, a deflecting plane that moves under panels, an
            obstacle that cannot deflect (see ``AbstractObstacle.surface``).
    """
    from ..obstacles import (
        AbstractObstacle,
        CylinderObstacle,
        PlaneObstacle,
        SphereObstacle,
        place,
    )
    from ..rigs import carried_by
    from .images import Deflected, SphereDeflected
    from .rigged import RiggedFlow

    rigs = dict(rigs or {})
    if obstacles is None:
        obstacles = {}
    if isinstance(obstacles, AbstractObstacle):
        obstacles = [obstacles]
    if not isinstance(obstacles, dict):
        obstacles = {str(k): o for k, o in enumerate(obstacles)}
    placed = place(obstacles, rigs)
    deflecting = {name: o for name, o in placed.items() if o.deflects}
    planes = [(f"obstacles.{n}", o) for n, o in deflecting.items()
              if isinstance(o, PlaneObstacle)]
    if ground is not None and getattr(ground, "deflect", False):
        planes.insert(0, ("the ground", ground))
    solids = {n: o for n, o in deflecting.items() if not isinstance(o, PlaneObstacle)}
    if len(planes) > 1:
        raise ValueError(f"{planes[0][0]} and {planes[1][0]} both deflect the wind: one "
                         "deflecting plane is supported (the images of images are not built)")
    carried = carried_by(rigs, "flow")
    if carried and planes:
        group, rig = next(iter(carried.items()))
        raise ValueError(f"Scene: {planes[0][0]} deflects the wind and rigs.{rig} carries "
                         f"flow.{group}: the images of carried groups are not built; make "
                         "the plane deflect=False or the group fixed")
    # the base wind: rigged groups, or the plane's images
    mirror = None
    if carried:
        base = RiggedFlow(flow, rigs)
    elif planes:
        name, plane = planes[0]
        if plane is ground:
            assert ground is not None
            h = jnp.asarray(ground.height)
            zero = jnp.zeros_like(h)
            point, normal = jnp.stack([zero, zero, h]), jnp.array([0.0, 0.0, 1.0], h.dtype)
            # the ground's normal is +z at trace time: vertical lines skip their null images
            base = Deflected(flow, point, normal, vertical=True)
        else:
            point, normal = plane.point, plane.normal
            base = Deflected(flow, point, normal)
        if solids:
            if isinstance(point, Track):
                raise ValueError(f"{name} moves and obstacles.{next(iter(solids))} deflects "
                                 "the wind too: panels are mirrored across a standing plane "
                                 "only")
            mirror = (point, normal / jnp.linalg.norm(normal))
    else:
        base = flow
    if not solids:
        return base
    if not build and not any(isinstance(o, CylinderObstacle) and not o.capped
                             for o in solids.values()):
        for n, o in solids.items():
            surface_of(n, o, mirror)
        return None
    if prebuilt is not None:
        return eqx.tree_at(lambda f: f.base, prebuilt, base)
    _check_outside(flow, solids, carried)
    columns = [n for n, o in solids.items() if isinstance(o, CylinderObstacle) and not o.capped]
    if columns:
        return _column(flow, base, solids, columns[0], planes, carried, build)
    if len(solids) == 1 and mirror is None and not carried:
        (only,) = solids.values()
        if isinstance(only, SphereObstacle) and _sphere_theorem_applies(flow, only):
            return SphereDeflected(flow, only.centre, only.radius)
    surfaces = [surface_of(n, o, mirror) for n, o in solids.items()]
    return ObstacleDeflected(base, surfaces, mirror)


def _column(flow, base, solids: dict, name: str, planes, carried, build: bool):
    """An infinite deflecting cylinder: the circle theorem's images of ``base`` (the flow,
    or the flow over a ground across the cylinder's axis), alone."""
    from .images import CircleDeflected

    column = solids[name]
    if len(solids) > 1:
        other = next(n for n in solids if n != name)
        raise ValueError(f"obstacles.{name} is an infinite cylinder that deflects the wind and "
                         f"obstacles.{other} deflects it too: the circle theorem's images of "
                         "panels are not built; make one of them deflect=False")
    if carried or _moves(column):
        raise ValueError(f"obstacles.{name}: an infinite deflecting cylinder stands still "
                         "and takes no carried flow groups (the circle theorem's images)")
    if planes and is_concrete(column.axis):
        normal = np.asarray(planes[0][1].normal if hasattr(planes[0][1], "normal")
                            else (0.0, 0.0, 1.0), np.float64)
        a = np.asarray(column.axis, np.float64)
        cos = abs(a @ normal) / (np.linalg.norm(a) * np.linalg.norm(normal))
        if cos < 1.0 - 1e-6:
            raise ValueError(f"obstacles.{name} is an infinite cylinder that is not "
                             f"perpendicular to {planes[0][0]}, which deflects the wind too: "
                             "their images together are built only for a cylinder across "
                             "the plane")
    field = CircleDeflected(flow, column.centre, column.axis, column.radius, base=base)
    return field if build else None
