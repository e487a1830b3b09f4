"""Mass-spring leaves: triangle meshes in the flow (the paper's eqs 7-10).

Each leaf is a triangle mesh with a mass point at every vertex. Per triangle the relative
velocity v_rel = v_fluid - v_body (both averaged over the triangle's vertices) is split into
its part v_n along the triangle's unit normal and the tangential rest v_t, and the triangle
feels (eq 9)

    F_n = alpha_n A |v_rel| v_n      (``normal_force="paper"``; ``"plate"``: alpha_n A |v_n| v_n)
    F_t = alpha_t A v_t

shared equally by its three vertices. Springs along the edges and across neighbouring
triangles (bending) keep the shape, with damping along each spring; gravity acts on every
mass point (eq 10).

All leaves of one group share a topology (static), and differ in their vertex positions,
masses, rest lengths and stiffness (arrays of leading size L).
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Mapping
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._checks import as_float_array, check_positive, is_concrete
from .._numerics import safe_norm
from .base import AbstractBody, StabilityRates, from_component_major, to_component_major

NormalForce = Literal["paper", "plate"]
SpringIntegration = Literal["explicit", "implicit", "xpbd"]


def _per_leaf(name, value, shape):
    arr = as_float_array(name, value)
    try:
        return jnp.broadcast_to(arr, shape) + jnp.zeros(shape, arr.dtype)
    except ValueError:
        raise ValueError(
            f"{name} must be a number or broadcast to shape {shape}, got {tuple(arr.shape)}"
        ) from None


def _cross(a, b):
    return jnp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                      a[0] * b[1] - a[1] * b[0]])


def default_springs(triangles) -> tuple[tuple[int, int], ...]:
    """Edges of the mesh plus one bending spring across every edge shared by two triangles."""
    edges: dict[tuple[int, int], list[int]] = {}
    for tri in triangles:
        for a, b, opposite in ((tri[0], tri[1], tri[2]), (tri[1], tri[2], tri[0]),
                               (tri[2], tri[0], tri[1])):
            edges.setdefault((min(a, b), max(a, b)), []).append(opposite)
    springs = list(edges)
    for opposite in edges.values():
        if len(opposite) == 2:
            springs.append((min(opposite), max(opposite)))
    return tuple(dict.fromkeys(springs))


def leaf_template(length=0.07, width=0.05, dome=0.003):
    """The paper's leaf of six triangles: a fan around a centre vertex.

    Returns vertices (7, 3) in m in the leaf's body frame (tip along +x, upper face +z, the
    centre vertex ``dome`` m above the rim: a slightly domed leaf falls face down like a
    parachute, and its springs resist bending to first order) and the six triangles,
    counter-clockwise seen from +z.
    """
    half_l, half_w = 0.5 * length, 0.5 * width
    rim = [(half_l, 0.0), (0.2 * half_l, half_w), (-0.55 * half_l, 0.8 * half_w),
           (-half_l, 0.0), (-0.55 * half_l, -0.8 * half_w), (0.2 * half_l, -half_w)]
    verts = np.array([(0.0, 0.0, dome)] + [(x, y, 0.0) for x, y in rim])
    tris = tuple((0, 1 + i, 1 + (i + 1) % 6) for i in range(6))
    return verts, tris


def _random_rotations(key, n, flat: bool):
    """Rotation matrices (n, 3, 3): uniform over SO(3), or random yaw only when ``flat``."""
    if flat:
        yaw = jax.random.uniform(key, (n,), minval=0.0, maxval=2 * math.pi)
        c, s = jnp.cos(yaw), jnp.sin(yaw)
        z, o = jnp.zeros_like(c), jnp.ones_like(c)
        return jnp.stack([jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1),
                          jnp.stack([z, z, o], -1)], -2)
    q = jax.random.normal(key, (n, 4))
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return quaternion_to_matrix(q)


def quaternion_to_matrix(q):
    """Unit quaternions (..., 4) as (w, x, y, z) to rotation matrices (..., 3, 3)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quaternion(r):
    """Rotation matrices (..., 3, 3) to unit quaternions (..., 4) (w, x, y, z), w >= 0.

    Shepperd's method: of the four candidate formulas the one with the largest pivot is
    used, so the result is accurate for every rotation.
    """
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    trace = m00 + m11 + m22
    cands = jnp.stack([
        jnp.stack([1 + trace, r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                   r[..., 1, 0] - r[..., 0, 1]], -1),
        jnp.stack([r[..., 2, 1] - r[..., 1, 2], 1 + m00 - m11 - m22,
                   r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0]], -1),
        jnp.stack([r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0],
                   1 - m00 + m11 - m22, r[..., 1, 2] + r[..., 2, 1]], -1),
        jnp.stack([r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0],
                   r[..., 1, 2] + r[..., 2, 1], 1 - m00 - m11 + m22], -1),
    ], -2)
    pivots = jnp.stack([1 + trace, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                        1 - m00 - m11 + m22], -1)
    best = jnp.argmax(pivots, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return jnp.where(q[..., :1] < 0, -q, q)


@eqx.filter_jit
def _random_leaf_arrays(key, region, n: int, flat: bool, ranges, mass_jitter, stiffness,
                        stiffness_jitter):
    """Vertex positions (n, 7, 3), vertex masses (n, 7) and stiffness (n, S) of
    :meth:`Leaves.random`; compiled once (eagerly, its many small ops took seconds)."""
    keys = jax.random.split(key, 8)
    u = lambda k, lo_hi, shape=(n,): jax.random.uniform(  # noqa: E731
        k, shape, minval=lo_hi[0], maxval=lo_hi[1])
    lengths, aspects = u(keys[0], ranges[0]), u(keys[1], ranges[1])
    masses, domes = u(keys[2], ranges[2]), u(keys[3], ranges[3])
    base_np, tris = leaf_template(1.0, 1.0, 0.0)
    base = jnp.asarray(base_np)
    verts = base[None] * jnp.stack([lengths, lengths * aspects, lengths], -1)[:, None]
    verts = verts.at[:, 0, 2].set(domes * lengths)
    # vertex shares of the area, jittered, normalised to each leaf's total mass
    shares = np.zeros(base.shape[0])
    for tri in tris:
        # a third of each triangle's area; scaling x and y scales every area alike
        a, b, c = base_np[list(tri)]
        shares[list(tri)] += np.linalg.norm(np.cross(b - a, c - a)) / 6.0
    jitter = 1.0 + mass_jitter * jax.random.uniform(
        keys[4], (n, base.shape[0]), minval=-1.0, maxval=1.0)
    w = jnp.asarray(shares)[None] * jitter
    vmass = masses[:, None] * w / jnp.sum(w, -1, keepdims=True)
    com = jnp.sum(vmass[..., None] * verts, 1) / jnp.sum(vmass, -1)[:, None]
    rot = _random_rotations(keys[5], n, flat)
    world = jnp.einsum("lij,lvj->lvi", rot, verts - com[:, None]) + region.sample(
        keys[6], n)[:, None]
    n_springs = len(default_springs(tris))
    k = stiffness * (1.0 + stiffness_jitter * jax.random.uniform(
        keys[7], (n, n_springs), minval=-1.0, maxval=1.0))
    return world, vmass, k


def _axis_vertices(value, n_verts: int) -> tuple[int, int]:
    """(tip, stem): two different vertex indices."""
    try:
        tip, stem = (operator.index(i) for i in value)
    except (TypeError, ValueError):
        raise TypeError(f"Leaves.axis_vertices must be two vertex indices (tip, stem), "
                        f"got {value!r}") from None
    if not (0 <= tip < n_verts and 0 <= stem < n_verts) or tip == stem:
        raise ValueError(f"Leaves.axis_vertices must be two different vertex indices in "
                         f"[0, {n_verts}), got {(tip, stem)}")
    return tip, stem


def _check_random(n, region, **ranges) -> None:
    """Leaves.random's arguments, each named in its error."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"Leaves.random: n must be a positive integer, got {n!r}")
    if not callable(getattr(region, "sample", None)):
        raise TypeError(f"Leaves.random: region must be a region to place the leaves in "
                        f"(Box, Sphere, Cylinder, Disk), got {region!r}")
    for name in ("length", "aspect", "mass", "dome"):
        rng = ranges[name]
        try:
            low, high = (float(v) for v in rng)
        except (TypeError, ValueError):
            raise ValueError(f"Leaves.random: {name} must be a (low, high) pair of numbers, "
                             f"got {rng!r}") from None
        positive = name != "dome"
        if not (math.isfinite(low) and math.isfinite(high) and low <= high) or (
                positive and low <= 0):
            need = "0 < low <= high" if positive else "low <= high, both finite"
            raise ValueError(f"Leaves.random: {name} must be a (low, high) pair with {need}, "
                             f"got {rng!r}")
    for name, top in (("mass_jitter", 1.0), ("stiffness_jitter", 1.0), ("stiffness", math.inf)):
        v = ranges[name]
        ok = not isinstance(v, bool) and isinstance(v, numbers.Real)
        if not ok or not 0 <= float(v) < top or (name == "stiffness" and float(v) == 0):
            span = "a positive number" if name == "stiffness" else "a number in [0, 1)"
            raise ValueError(f"Leaves.random: {name} must be {span}, got {v!r}")


def _edge_colouring(springs) -> tuple[tuple[tuple[int, int, int], ...], ...]:
    """The springs as (index, i, j) in groups of which no two share a vertex (greedy), so
    that a Gauss-Seidel pass updates each group at once."""
    groups: list[list[tuple[int, int, int]]] = []
    for s, (i, j) in enumerate(springs):
        for g in groups:
            if all({i, j}.isdisjoint((a, b)) for _, a, b in g):
                g.append((s, i, j))
                break
        else:
            groups.append([(s, i, j)])
    return tuple(tuple(g) for g in groups)


def _solve_inertia(trace, outer, b):
    """w with I w = b for the inertia tensors I = trace 1 - outer, per leaf: ``trace``
    (L,) = sum m |r|^2, ``outer`` (3, 3, L) = sum m r r^T, b (3, L); by cofactors (an
    elementwise expression: a batched 3 x 3 solve is a LAPACK call per leaf on the CPU).
    Scaled by the trace first: a leaf's det I ~ (m r^2)^3 ~ 1e-20 kg^3 m^6, whose square in
    the gradient underflowed float32 (non-finite gradients)."""
    outer = outer / trace[None, None]
    b = b / trace[None]
    trace = jnp.ones_like(trace)
    i = [[(trace if a == c else 0.0) - outer[a, c] for c in range(3)] for a in range(3)]
    cof = [[i[(a + 1) % 3][(c + 1) % 3] * i[(a + 2) % 3][(c + 2) % 3]
            - i[(a + 1) % 3][(c + 2) % 3] * i[(a + 2) % 3][(c + 1) % 3]
            for c in range(3)] for a in range(3)]
    det = i[0][0] * cof[0][0] + i[0][1] * cof[0][1] + i[0][2] * cof[0][2]
    # I symmetric: I^-1 = cof^T / det = cof / det
    return jnp.stack([(cof[a][0] * b[0] + cof[a][1] * b[1] + cof[a][2] * b[2]) / det
                      for a in range(3)])


def _spd_solve(matrix, rhs):
    """x with matrix x = rhs for a batch of symmetric positive definite matrices (L, n, n)
    and right-hand sides (L, n): a Cholesky factorisation (LAPACK on the CPU; measured
    faster than an LU solve, a matrix-free conjugate gradient and Gauss-Jordan or Cholesky
    written out in array operations, see benchmarks/README.md)."""
    factor = jax.scipy.linalg.cho_factor(matrix, lower=True)
    return jax.scipy.linalg.cho_solve(factor, rhs[..., None])[..., 0]


class Leaves(AbstractBody):
    """L mass-spring leaves of one shared triangle topology.

    Arguments:
        positions: vertex positions in m, shape (L, V, 3).
        triangles: vertex index triples, (T, 3) ints; the mesh of every leaf.
        masses: vertex masses in kg, shape (L, V) (or a number for all).
        velocities: initial vertex velocities in m/s, (L, V, 3); default at rest.
        springs: vertex index pairs (S, 2); default :func:`default_springs`.
        rest_lengths: (L, S) m; default the lengths in ``positions``.
        stiffness: spring stiffness in N/m, a number or (L, S); default 1.
        damping: spring damping in N s/m, a number or (L, S); default 1e-3.
        normal_drag: alpha_n of eq 9 in kg/m^3, a number or (L,); default 1.5, near the air
            density (eq 7's rho). Held flat, the default leaves would fall at 1.4-2.6 m/s;
            free, they tilt, glide and tumble (nothing in eq 9 holds them flat) and fall up
            to about 2x faster.
        tangential_drag: alpha_t of eq 9 in kg/(m^2 s), a number or (L,).
        normal_force: ``"paper"`` (F_n = alpha_n A |v_rel| v_n, eq 9) or ``"plate"``
            (alpha_n A |v_n| v_n).
        axis_vertices: (tip, stem) vertex indices that define a leaf's body x axis, used for
            its orientation; None: (1, 4), the tip and stem of :func:`leaf_template`'s seven
            vertices, or (1, 0) for a mesh of another size.
        spring_integration: ``"explicit"`` (semi-implicit Euler for every force, the
            reference; stiff springs need small steps) or ``"implicit"``: the springs and
            their damping by linearised backward Euler (Baraff & Witkin 1998), one solve of
            3V unknowns per leaf per step with the springs' Jacobians at the current
            positions, while the aerodynamic, gravity and ground forces stay explicit; the
            step is then limited by those alone (see :meth:`velocity_update`). ``"xpbd"``:
            the springs as compliant distance constraints (XPBD, Macklin et al. 2016) and the
            aerodynamic drag by backward Euler linearised per vertex; the step is limited by
            the ground and by how fast the flow changes along a leaf's path.
        constraint_iterations: Gauss-Seidel passes over the springs per step with
            ``"xpbd"`` (default 4; fewer are faster and leave the leaves softer).
    """

    positions: Float[Array, "L V 3"]
    velocities: Float[Array, "L V 3"]
    masses: Float[Array, "L V"]
    rest_lengths: Float[Array, "L S"]
    stiffness: Float[Array, "L S"]
    damping: Float[Array, "L S"]
    normal_drag: Float[Array, " L"]
    tangential_drag: Float[Array, " L"]
    triangles: tuple[tuple[int, int, int], ...] = eqx.field(static=True)
    springs: tuple[tuple[int, int], ...] = eqx.field(static=True)
    normal_force: str = eqx.field(static=True)
    axis_vertices: tuple[int, int] = eqx.field(static=True)
    spring_integration: str = eqx.field(static=True)
    constraint_iterations: int = eqx.field(static=True)

    def __init__(self, positions, triangles, masses, velocities=None, springs=None,
                 rest_lengths=None, stiffness=1.0, damping=1e-3, normal_drag=1.5,
                 tangential_drag=0.2, normal_force: NormalForce = "paper",
                 axis_vertices: tuple[int, int] | None = None,
                 spring_integration: SpringIntegration = "explicit",
                 constraint_iterations: int = 4):
        self.positions = as_float_array("Leaves.positions", positions, ("L", "V", 3))
        n_leaves, n_verts, _ = self.positions.shape
        if n_leaves == 0:
            raise ValueError("Leaves.positions is empty: a body group needs at least one leaf")
        tris = np.asarray(triangles)
        if tris.ndim != 2 or tris.shape[1] != 3 or tris.shape[0] == 0:
            raise ValueError(f"Leaves.triangles must have shape (T, 3), got {tris.shape}")
        if not np.issubdtype(tris.dtype, np.integer) or tris.min() < 0 or tris.max() >= n_verts:
            raise ValueError(f"Leaves.triangles must be vertex indices in [0, {n_verts})")
        self.triangles = tuple((int(a), int(b), int(c)) for a, b, c in tris)
        sp = default_springs(self.triangles) if springs is None else springs
        sp_arr = np.asarray(sp)
        if sp_arr.ndim != 2 or sp_arr.shape[1] != 2 or sp_arr.min() < 0 or \
                sp_arr.max() >= n_verts:
            raise ValueError(f"Leaves.springs must be (S, 2) vertex indices in [0, {n_verts})")
        self.springs = tuple((int(i), int(j)) for i, j in sp_arr)
        n_springs = len(self.springs)
        if velocities is None:
            velocities = jnp.zeros_like(self.positions)
        self.velocities = as_float_array("Leaves.velocities", velocities, (n_leaves, n_verts, 3))
        self.masses = _per_leaf("Leaves.masses", masses, (n_leaves, n_verts))
        if rest_lengths is None:
            i, j = sp_arr[:, 0], sp_arr[:, 1]
            rest_lengths = jnp.linalg.norm(self.positions[:, j] - self.positions[:, i], axis=-1)
        self.rest_lengths = _per_leaf("Leaves.rest_lengths", rest_lengths, (n_leaves, n_springs))
        self.stiffness = _per_leaf("Leaves.stiffness", stiffness, (n_leaves, n_springs))
        self.damping = _per_leaf("Leaves.damping", damping, (n_leaves, n_springs))
        self.normal_drag = _per_leaf("Leaves.normal_drag", normal_drag, (n_leaves,))
        self.tangential_drag = _per_leaf("Leaves.tangential_drag", tangential_drag, (n_leaves,))
        if normal_force not in ("paper", "plate"):
            raise ValueError(
                f"Leaves.normal_force must be 'paper' or 'plate', got {normal_force!r}")
        self.normal_force = normal_force
        if spring_integration not in ("explicit", "implicit", "xpbd"):
            raise ValueError(f"Leaves.spring_integration must be 'explicit', 'implicit' or "
                             f"'xpbd', got {spring_integration!r}")
        self.spring_integration = spring_integration
        if isinstance(constraint_iterations, bool) or not isinstance(
                constraint_iterations, int) or constraint_iterations < 1:
            raise ValueError(f"Leaves.constraint_iterations must be a positive integer, got "
                             f"{constraint_iterations!r}")
        self.constraint_iterations = constraint_iterations
        if axis_vertices is None:
            axis_vertices = (1, 4) if n_verts == 7 else (1, 0)
        self.axis_vertices = _axis_vertices(axis_vertices, n_verts)
        check_positive("Leaves.masses", self.masses)
        check_positive("Leaves.rest_lengths", self.rest_lengths)
        check_positive("Leaves.stiffness", self.stiffness, allow_zero=True)
        check_positive("Leaves.damping", self.damping, allow_zero=True)
        check_positive("Leaves.normal_drag", self.normal_drag, allow_zero=True)
        check_positive("Leaves.tangential_drag", self.tangential_drag, allow_zero=True)
        if is_concrete(self.positions):
            areas = self._areas_np()
            if np.any(areas <= 1e-12):
                raise ValueError("Leaves.positions contain degenerate (zero-area) triangles")

    @classmethod
    def random(cls, n: int, key, region, *, length=(0.06, 0.08), aspect=(0.65, 0.8),
               mass=(1e-3, 1.5e-3), dome=(0.02, 0.08), mass_jitter=0.25, stiffness=1.0,
               stiffness_jitter=0.2, flat=False, **kwargs) -> Leaves:
        """``n`` six-triangle leaves placed uniformly in ``region`` with seeded variations.

        As in the paper, "duplicated with slight variations": per leaf a length (m), an
        aspect ratio (width / length), a total mass (kg) and a doming (the centre's height
        above the rim as a fraction of the length) drawn uniformly from the given (low, high)
        ranges; vertex masses vary by
        +- ``mass_jitter`` around area-weighted shares; spring stiffness (N/m) varies by
        +- ``stiffness_jitter``. Orientation is uniformly random, or a random yaw lying flat
        (upper face up) when ``flat``. Other keyword arguments go to :class:`Leaves`.
        """
        _check_random(n, region, length=length, aspect=aspect, mass=mass, dome=dome,
                      mass_jitter=mass_jitter, stiffness=stiffness,
                      stiffness_jitter=stiffness_jitter)
        ranges = jnp.asarray([length, aspect, mass, dome], jnp.result_type(float))
        world, vmass, k = _random_leaf_arrays(
            key, region, n, bool(flat), ranges, jnp.asarray(mass_jitter, ranges.dtype),
            jnp.asarray(stiffness, ranges.dtype), jnp.asarray(stiffness_jitter, ranges.dtype))
        _, tris = leaf_template(1.0, 1.0, 0.0)
        return cls(world, tris, vmass, stiffness=k, **kwargs)

    @property
    def count(self) -> int:
        return self.positions.shape[0]

    def _areas_np(self):
        p = np.asarray(self.positions)
        t = np.asarray(self.triangles)
        n = np.cross(p[:, t[:, 1]] - p[:, t[:, 0]], p[:, t[:, 2]] - p[:, t[:, 0]])
        return 0.5 * np.linalg.norm(n, axis=-1)  # (L, T)

    def initial_state(self):
        return to_component_major(self.positions), to_component_major(self.velocities)

    def _aerodynamics(self, x, v, fluid_velocity):
        """Eq 9's force on the vertices, (3, L, V) N, and the drag's rates
        per vertex (1/s, (L, V) each) across the leaf and along it, c_n and c_t, and the
        unit vertex normals (3, L, V) (area-weighted)."""
        # Vectorised over triangles (gathers by static vertex indices, forces summed onto
        # vertices by a constant incidence matrix): a loop per triangle made a graph whose
        # reverse-mode compile took over a minute.
        vf = tuple(jnp.broadcast_to(c, jnp.shape(x[0])) for c in fluid_velocity)
        x, v, vf = (jnp.stack(c) for c in (x, v, vf))  # (3, L, V)
        tri = np.asarray(self.triangles)  # (T, 3)
        xi, xj, xk = (x[:, :, tri[:, c]] for c in range(3))  # (3, L, T)
        n_raw = _cross(xj - xi, xk - xi)
        twice_area = safe_norm(n_raw, axis=0)  # (L, T)
        normal = n_raw / jnp.maximum(twice_area, 1e-12)[None]
        area = 0.5 * twice_area
        v_rel = (vf[:, :, tri].sum(-1) - v[:, :, tri].sum(-1)) / 3.0  # (3, L, T)
        vn_scalar = jnp.sum(v_rel * normal, 0)
        v_n = vn_scalar[None] * normal
        v_t = v_rel - v_n
        paper = self.normal_force == "paper"
        speed = safe_norm(v_rel, axis=0) if paper else jnp.abs(vn_scalar)
        f_tri = ((area * self.normal_drag[:, None] * speed / 3.0)[None] * v_n
                 + (area * self.tangential_drag[:, None] / 3.0)[None] * v_t)
        tri_to_vertex, _ = self._incidence(x.shape[-1], x.dtype)
        force = f_tri @ tri_to_vertex  # (the rates below are dropped by XLA when unused)
        # d(|w| w.n)/d(w.n) = |w| + (w.n)^2 / |w| ("paper"), 2 |w.n| ("plate"); each vertex
        # gets a third of its triangles' (the leaf moves as one at these rates)
        rate_n = speed + vn_scalar ** 2 / jnp.maximum(speed, 1e-12) if paper else 2 * speed
        c_n = (area / 3.0 * self.normal_drag[:, None] * rate_n) @ tri_to_vertex / self.masses
        c_t = (area / 3.0 * self.tangential_drag[:, None]) @ tri_to_vertex / self.masses
        n_v = n_raw @ tri_to_vertex
        n_v = n_v / jnp.maximum(safe_norm(n_v, axis=0), 1e-12)[None]
        return force, c_n, c_t, n_v

    def accelerations(self, x, v, fluid_velocity, gravity):
        if self.spring_integration == "xpbd":
            # the drag (implicit) and the springs (constraints) are in velocity_update
            shape = jnp.shape(x[0])
            return (jnp.broadcast_to(gravity[0], shape), jnp.broadcast_to(gravity[1], shape),
                    jnp.broadcast_to(gravity[2], shape))
        f_tri = self._aerodynamics(x, v, fluid_velocity)[0]
        x, v = jnp.stack(x), jnp.stack(v)
        _, spring_to_vertex = self._incidence(x.shape[-1], x.dtype)
        spr = np.asarray(self.springs)  # (S, 2)
        d = x[:, :, spr[:, 1]] - x[:, :, spr[:, 0]]  # (3, L, S)
        length = safe_norm(d, axis=0)
        unit = d / jnp.maximum(length, 1e-12)[None]
        closing = jnp.sum((v[:, :, spr[:, 1]] - v[:, :, spr[:, 0]]) * unit, 0)
        f_spr = (self.stiffness * (length - self.rest_lengths)
                 + self.damping * closing)[None] * unit  # pulls vertex 0 toward vertex 1
        force = f_tri + f_spr @ spring_to_vertex  # (3, L, V)
        acc = force / self.masses[None] + gravity[:, None, None]
        return acc[0], acc[1], acc[2]

    def velocity_update(self, x, v, acceleration, h, fluid_velocity=None):
        """New vertex velocities after a step of ``h`` s (components, shape (L, V) each);
        ``fluid_velocity``: the flow's velocity at the vertices (components), which
        ``"xpbd"`` needs.

        ``"explicit"``: v + h a. ``"implicit"``: linearised backward Euler for the springs
        (Baraff & Witkin 1998), per leaf

            (M + h^2 K + h C) dv = h (M a + h K v) with K = -df_spring/dx, C = -df_spring/dv

        at the current positions and velocities (``a`` holds every force, the springs' too),
        v + dv. A spring of stiffness k, rest length l0 and damping c along u at length l
        gives the 3x3 block k (u u^T + s (I - u u^T)) + c u u^T with s = max(1 - l0 / l, 0):
        a compressed spring's negative transverse stiffness is dropped, so that the matrix
        is symmetric positive definite (and the step stable) however the leaf is deformed.

        ``"xpbd"`` (``a`` then holds gravity, ground and obstacles; :meth:`accelerations`
        leaves out the springs and the drag): the drag is stepped by backward Euler
        linearised per vertex, (I + h D) dv = h (a + F_drag / m) with
        D = c_t I + (c_n - c_t) n n^T (c_n, c_t: the drag's rates across and along the
        leaf, n: the vertex normal; exact for a rigid flat leaf's linear drag), so that it
        never overshoots the flow however fast the leaf moves through it; then from the
        predicted positions x + h (v + dv) ``constraint_iterations`` Gauss-Seidel passes
        over the springs (grouped so that no two in a group share a vertex) solve the
        compliant constraints |x_j - x_i| - l0 = -lambda / (k h^2) with damping (XPBD,
        Macklin et al. 2016, eq 26); each correction is along its spring and weighted by
        inverse mass, so linear and angular momentum are kept. v = (x_new - x) / h.
        """
        if self.spring_integration == "explicit":
            return super().velocity_update(x, v, acceleration, h)
        if self.spring_integration == "xpbd":
            return self._xpbd_update(x, v, acceleration, h, fluid_velocity)
        spr = np.asarray(self.springs)
        i, j = spr[:, 0], spr[:, 1]
        n_leaves, n_verts = x[0].shape
        dtype = x[0].dtype
        xs, vs = jnp.stack(x), jnp.stack(v)  # (3, L, V)
        d = xs[:, :, j] - xs[:, :, i]  # (3, L, S)
        length = safe_norm(d, axis=0)
        u = d / jnp.maximum(length, 1e-12)[None]
        k = self.stiffness
        # The transverse (geometric) stiffness k s of a spring stretched by s = 1 - l0 / l is
        # what turns its tension with the spring; integrated implicitly it damps a tumbling
        # leaf's spin (at one step per 1/240 s a free leaf lost 70% of its angular momentum
        # in 0.5 s). So only the part of s beyond s_max, which an explicit step could not
        # follow, is implicit: h^2 k s_max / m = 1/4 keeps the explicit rest stable with the
        # six springs a vertex has at most; a compressed spring's negative transverse
        # stiffness is left explicit too, which keeps the matrix positive definite.
        spr_mass = jnp.minimum(self.masses[:, i], self.masses[:, j])
        s_max = 0.25 * spr_mass / (h * h * k + 1e-30)
        stretch = jnp.maximum(1.0 - self.rest_lengths / jnp.maximum(length, 1e-12) - s_max, 0.0)
        # the right-hand side h (M a + h K v): K v pulls an end by k (s w + (1 - s) u (u.w))
        # for the ends' velocity difference w, as the spring force does
        w = vs[:, :, j] - vs[:, :, i]
        uw = jnp.sum(u * w, 0)
        _, inc = self._incidence_np(n_verts)  # (S, V): +1 at i, -1 at j
        kv = (h * k * stretch)[None] * w + (h * k * (1.0 - stretch) * uw)[None] * u
        rhs = h * (self.masses[None] * jnp.stack(acceleration) + kv @ jnp.asarray(inc, dtype))
        iso = h * h * k * stretch
        along = h * h * k * (1.0 - stretch) + h * self.damping
        # One product assembles the (3V, 3V) matrices' 3x3 blocks of (V, V) vertex entries:
        # each spring adds its 3x3 block to the (i, i) and (j, j) vertex entries and
        # subtracts it from (i, j) and (j, i); then the masses on the diagonal. (Blocks
        # concatenated: a transpose of the product into place took 3x longer on XLA:CPU.)
        eye3 = jnp.asarray(np.eye(3), dtype)[:, :, None, None]
        coef = along[None, None] * u[:, None] * u[None] + eye3 * iso[None, None]  # 3,3,L,S
        pattern = jnp.asarray(np.einsum("sp,sq->spq", inc, inc).reshape(len(spr), -1), dtype)
        blocks = (coef @ pattern).reshape(3, 3, n_leaves, n_verts, n_verts)
        mass = self.masses[:, :, None] * jnp.asarray(np.eye(n_verts), dtype)[None]
        matrix = jnp.concatenate(
            [jnp.concatenate([blocks[a, b] + mass if a == b else blocks[a, b]
                              for b in range(3)], -1) for a in range(3)], -2)
        n = 3 * n_verts
        dv = _spd_solve(matrix, rhs.transpose(1, 0, 2).reshape(n_leaves, n))  # (L, 3V)
        return tuple(v[c] + dv[:, c * n_verts:(c + 1) * n_verts] for c in range(3))

    def _xpbd_update(self, x, v, acceleration, h, fluid_velocity):
        """spring_integration="xpbd": see :meth:`velocity_update`."""
        if fluid_velocity is None:
            raise ValueError("Leaves.velocity_update: spring_integration='xpbd' needs the "
                             "fluid velocity at the vertices")
        force, c_n, c_t, nv = self._aerodynamics(x, v, fluid_velocity)
        a = tuple(acceleration[c] + force[c] / self.masses for c in range(3))
        # (I + h D) dv = h a with D = c_t I + (c_n - c_t) n n^T per vertex, in closed form
        an = a[0] * nv[0] + a[1] * nv[1] + a[2] * nv[2]
        inv_t = 1.0 / (1.0 + h * c_t)
        shrink = h * (c_n - c_t) / (1.0 + h * c_n)
        x0 = jnp.stack(x)  # (3, L, V)
        v1 = jnp.stack([v[c] + h * inv_t * (a[c] - shrink * an * nv[c]) for c in range(3)])
        pos = x0 + h * v1
        inv_m = 1.0 / self.masses
        k = jnp.maximum(self.stiffness, 1e-30)
        comp = 1.0 / (h * h * k)  # XPBD's alpha~ = compliance / h^2, compliance 1 / k
        gamma = self.damping / (h * k)  # alpha~ beta~ / h with beta~ = h^2 c
        # Per group of springs with no vertex in common, gathers and updates by static
        # slices of the vertex axis, which XLA:CPU fuses (small dots and scatters it does not)
        cols = [np.asarray(g) for g in _edge_colouring(self.springs)]  # (n, 3): s, i, j
        lam = [jnp.zeros(x[0].shape[:1] + (len(g),), x0.dtype) for g in cols]
        denom = [(1.0 + gamma[:, g[:, 0]]) * (inv_m[:, g[:, 1]] + inv_m[:, g[:, 2]])
                 + comp[:, g[:, 0]] for g in cols]

        def take(arr, idx):
            return jnp.stack([arr[..., q] for q in idx], -1)

        start = [take(x0, g[:, 2]) - take(x0, g[:, 1]) for g in cols]
        n_verts = x[0].shape[-1]

        def sweep(_, carry):
            pos, lam = carry
            lam = list(lam)
            for n, g in enumerate(cols):
                s, vi, vj = g[:, 0], [int(q) for q in g[:, 1]], [int(q) for q in g[:, 2]]
                d = take(pos, vj) - take(pos, vi)  # (3, L, n): x_j - x_i
                length = jnp.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + 1e-24)
                e = d - start[n]  # how far the spring's ends moved apart in this step
                moved = (d[0] * e[0] + d[1] * e[1] + d[2] * e[2]) / length
                dl = (self.rest_lengths[:, s] - length - comp[:, s] * lam[n]
                      - gamma[:, s] * moved) / denom[n]
                lam[n] = lam[n] + dl
                push = (dl / length)[None] * d  # along the spring: + on j, - on i
                pos = jnp.stack([
                    pos[..., q] - push[..., vi.index(q)] * inv_m[None, :, q] if q in vi else
                    pos[..., q] + push[..., vj.index(q)] * inv_m[None, :, q] if q in vj else
                    pos[..., q] for q in range(n_verts)], -1)
            return pos, tuple(lam)

        # a loop, not unrolled: the sweeps' graph compiled 4x slower unrolled
        pos, _ = jax.lax.fori_loop(0, self.constraint_iterations, sweep, (pos, tuple(lam)))
        vel = (pos - x0) / h
        # The constraints' impulses act along the springs at the new positions, not at x:
        # like any backward Euler of the springs they spin a tumbling leaf down (a free spin
        # lost 37% of its angular momentum in 0.5 s). A rigid spin d_omega x r, with
        # I(x) d_omega their angular impulse about the centre of mass at x, takes that back:
        # the angular momentum about x is then the forces' alone, as in the explicit step,
        # and the linear momentum is unchanged.
        m = self.masses[None]
        r = x0 - jnp.sum(m * x0, -1, keepdims=True) / jnp.sum(m, -1, keepdims=True)
        tau = jnp.sum(m * _cross(r, vel - v1), -1)  # (3, L)
        d_omega = _solve_inertia(jnp.sum(m * r * r, (0, -1)), jnp.sum(
            m[None] * r[:, None] * r[None], -1), tau)
        vel = vel - _cross(d_omega[:, :, None], r)
        return vel[0], vel[1], vel[2]

    def _incidence(self, n_verts: int, dtype):
        """Constant (T, V) and (S, V) matrices: each triangle's force goes (a third, already
        in f_tri) to its three vertices; a spring pulls its ends with opposite signs."""
        tri, spr = self._incidence_np(n_verts)
        return jnp.asarray(tri, dtype), jnp.asarray(spr, dtype)

    def _incidence_np(self, n_verts: int) -> tuple[np.ndarray, np.ndarray]:
        tri = np.zeros((len(self.triangles), n_verts))
        for t, verts in enumerate(self.triangles):
            tri[t, list(verts)] = 1.0
        spr = np.zeros((len(self.springs), n_verts))
        for s, (i, j) in enumerate(self.springs):
            spr[s, i] += 1.0
            spr[s, j] -= 1.0
        return tri, spr

    def vertex_areas(self) -> np.ndarray:
        """Area (m^2) attributed to each vertex (a third of each adjacent triangle), (L, V)."""
        areas = self._areas_np()
        out = np.zeros(np.asarray(self.masses).shape)
        for t, tri in enumerate(self.triangles):
            for i in tri:
                out[:, i] += areas[:, t] / 3.0
        return out

    def stability_rates(self, relative_speed: float, flow_gradient: float = 0.0
                        ) -> StabilityRates:
        """The rates of the forces integrated explicitly: the springs' (exact largest
        eigenvalues of M^-1 K and M^-1 C at rest) unless ``spring_integration`` is
        ``"implicit"`` or ``"xpbd"``, the aerodynamic drag rate
        c = (2 alpha_n |v_rel| + alpha_t) A / m at ``relative_speed`` (1/s) and the flow's
        pull c G (1/s^2). With ``"xpbd"`` the drag is implicit: one part, c G with damping
        -c (see :func:`aerodiff.sim.max_stable_dt`)."""
        if not is_concrete(self):
            return StabilityRates()
        m = np.asarray(self.masses, np.float64)
        area = self.vertex_areas()
        an = np.asarray(self.normal_drag)[:, None]
        at = np.asarray(self.tangential_drag)[:, None]
        aero = float((area * (2 * an * relative_speed + at) / m).max())
        if self.spring_integration == "xpbd":
            # Backward Euler of a drag c toward a flow whose velocity changes by G per metre,
            # with the explicit rest (stiffness w2, damping d): stable while
            # h^2 (w2 + c G) + 2 h d - 2 h c < 4 (a linear test). Linear in c, so it holds
            # for every c in [0, c_max] when it holds at both ends: the part below (negative
            # damping) is checked with and without (sim.max_stable_dt). With h G < 2 it never
            # binds: a leaf that follows the flow takes forward Euler steps along it.
            return StabilityRates(aero * flow_gradient, -aero, (
                ("drag (implicit) x the flow's gradient", aero * flow_gradient, -aero),))
        parts = (("aerodynamic drag", 0.0, aero),
                 ("drag rate x the flow's gradient", aero * flow_gradient, 0.0))
        if self.spring_integration == "implicit":
            return StabilityRates(aero * flow_gradient, aero, parts)
        x = np.asarray(self.positions, np.float64)
        n_leaves, n_verts = m.shape
        # exact largest eigenvalues of M^-1 K and M^-1 C for the springs at rest
        stiff = np.zeros((n_leaves, 3 * n_verts, 3 * n_verts))
        damp = np.zeros_like(stiff)
        for s, (i, j) in enumerate(self.springs):
            d = x[:, j] - x[:, i]
            u = d / np.linalg.norm(d, axis=-1, keepdims=True)
            block = u[:, :, None] * u[:, None, :]
            for mat, coef in ((stiff, np.asarray(self.stiffness)[:, s]),
                              (damp, np.asarray(self.damping)[:, s])):
                b = coef[:, None, None] * block
                for a, c, sign in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
                    mat[:, 3 * a:3 * a + 3, 3 * c:3 * c + 3] += sign * b
        w = 1.0 / np.sqrt(np.repeat(m, 3, axis=1))
        scale = w[:, :, None] * w[:, None, :]
        omega2 = float(np.linalg.eigvalsh(stiff * scale)[:, -1].max())
        spring_damping = float(np.linalg.eigvalsh(damp * scale)[:, -1].max())
        parts = (("springs (explicit)", omega2, spring_damping), *parts)
        return StabilityRates(omega2 + aero * flow_gradient, spring_damping + aero, parts)

    def terminal_speed(self, gravity_norm: float) -> float:
        area = self._areas_np().sum(-1)
        mass = np.asarray(self.masses).sum(-1)
        an = np.maximum(np.asarray(self.normal_drag), 1e-30)
        return float(np.max(np.sqrt(mass * gravity_norm / (an * area))))

    def frames(self, x, v):
        """Per frame: vertex positions/velocities, centres of mass, orientations."""
        pos = from_component_major(x)  # (F, L, V, 3)
        m = self.masses[None, :, :, None]
        centroids = jnp.sum(m * pos, -2) / jnp.sum(m, -2)
        return {"positions": pos, "velocities": from_component_major(v),
                "centroids": centroids, "orientations": self.orientations(pos)}

    def orientations(self, pos) -> Array:
        """Unit quaternions (w, x, y, z), shape (..., L, 4), of the leaves' body frames.

        The body frame has x from the stem to the tip vertex and z along the area-weighted
        normal of the mesh, so it rotates the template of :func:`leaf_template` onto the leaf.
        """
        tip, stem = self.axis_vertices
        normal = 0.0
        for i, j, k in self.triangles:
            normal = normal + jnp.cross(pos[..., j, :] - pos[..., i, :],
                                        pos[..., k, :] - pos[..., i, :])
        ez = normal / jnp.linalg.norm(normal, axis=-1, keepdims=True)
        ex = pos[..., tip, :] - pos[..., stem, :]
        ex = ex - jnp.sum(ex * ez, -1, keepdims=True) * ez
        ex = ex / jnp.linalg.norm(ex, axis=-1, keepdims=True)
        ey = jnp.cross(ez, ex)
        return matrix_to_quaternion(jnp.stack([ex, ey, ez], -1))


def leaf_triangles(triangles, group: str, n_vertices: int,
                   caller: str = "export") -> np.ndarray:
    """The mesh (T, 3) of the leaves of ``group``, as int64 vertex indices in
    [0, ``n_vertices``): one rule for exports and pictures.

    Arguments:
        triangles: the :class:`~aerodiff.Scene` that was simulated or a dict of its body
            groups (the group's :class:`~aerodiff.Leaves` give the mesh), a dict
            group -> (T, 3) indices, the :class:`~aerodiff.Leaves` themselves, (T, 3) indices,
            or None: the six triangles of :func:`~aerodiff.leaf_template`, for leaves of its
            7 vertices.
        group: the body group's name. ``n_vertices``: vertices per leaf (V of the positions
            (F, L, V, 3)). ``caller``: the function named in error messages.

    Raises:
        ValueError: no triangles for leaves of another vertex count than the template's,
            a Scene or dict without ``group``, or indices that are not (T, 3) integers in range.
    """
    if triangles is None:
        verts, tris = leaf_template()
        if n_vertices != len(verts):
            raise ValueError(
                f"{caller}: the leaves of {group!r} have {n_vertices} vertices, not the "
                f"template's {len(verts)}: pass triangles= (the Scene that was simulated)")
        return np.asarray(tris, dtype=np.int64)
    bodies = getattr(triangles, "bodies", triangles)  # a Scene, or a mapping
    if isinstance(bodies, Mapping):
        if group not in bodies:
            raise ValueError(f"{caller}: triangles must be a Scene or a dict with body group "
                             f"{group!r}, got one with {sorted(bodies)}")
        triangles = bodies[group]
    if isinstance(triangles, Leaves):
        triangles = triangles.triangles
    tris = np.asarray(triangles)
    if tris.ndim != 2 or tris.shape[0] == 0 or tris.shape[1] != 3 \
            or not np.issubdtype(tris.dtype, np.integer) \
            or tris.min() < 0 or tris.max() >= n_vertices:
        raise ValueError(f"{caller}: triangles of {group!r} must be (T, 3) integer vertex "
                         f"indices in [0, {n_vertices}), got shape {tris.shape}")
    return tris.astype(np.int64)
