"""Wind that goes around any closed triangle mesh: a differentiable source-panel method.

Each face j of a closed, outward-wound mesh carries a uniform source density sigma_j
(m/s: volume flux per unit area). Its velocity is the exact one of a flat uniform source
triangle T (Hess & Smith; the gradient of the single-layer potential)::

    v_j(x) = sigma_j / (4 pi) [ sum_edges m_k L_k(x) + n_j Omega_j(x) ]

with n_j the face's outward unit normal, m_k the in-plane outward normals of its edges,
L_k = integral of ds / |x - s| along edge k = log((r_a + r_b + l) / (r_a + r_b - l))
(r_a, r_b the distances to the edge's ends, l its length) and Omega_j = integral of
h / |x - y|^3 dA over T, the solid angle T subtends, signed by the height h of x over the
face (van Oosterom & Strackee). Just outside a face Omega -> 2 pi, so the face's own
normal velocity is sigma_j / 2; on the surface itself (|h| below 1e-5 panel sizes) the
field is this outside limit, finite everywhere (beside an edge L grows like the log of the
distance, floored at 1e-12 edge lengths).

Per point and face: three distances, three logs and one arctan (a polynomial one: XLA's
is not vectorised), then four matrix products sum the faces. No far-field approximation is
made: evaluated for all points at once, a switch to a point source beyond a few panel
sizes computes both branches and costs more, not less.

The strengths make the normal velocity of (free flow + panels) vanish at the faces'
centroids (collocation points): A sigma = -n . v_free(c), A_ij = n_i . v_j(c_i) per unit
sigma_j, A_ii = 1/2. The matrix depends on the mesh only: it is assembled and LU-factorised
once, when the field is built (:func:`factored_solve`). A flow without Tracks is solved
then too; a flow with Tracks is re-solved (one back-substitution, O(F^2)) at every time it
is evaluated.

Accuracy (``benchmarks/bench_panels.py``, float32): |v . n| is below 2e-6 of the free
stream at the collocation points. Between them constant strengths on flat faces leave a
first-order error, largest beside the edges, where a neighbour's log reaches across the
bend: on a 320-face sphere a median of 3% and a maximum of 36% at random points 1e-3
panel sizes off the faces, 1% and 5% near the centroids (barycentric coordinates >= 0.2),
11% and 24% at the edges' midpoints; it halves with four times the faces. A box's edges
are singular in the exact flow too: errors beside them reach 100-270%.
Against the smooth body the flat faces add another first-order error (a flat panel misses
its own curvature): 0.4% of U at twice the radius of a 320-face sphere.
"""

from __future__ import annotations

import itertools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._checks import as_float_array, check_faces, is_concrete
from ..tracks import Track
from .primitives import INV_4PI, AbstractField, Components, split

# |h| below this many panel sizes (sqrt of twice the area) counts as on the face: the
# outside limit (float32 rounding of a point on the face is ~1e-7 sizes, or more for a
# small face far from the origin)
ON_FACE = 1e-5
# r_a + r_b - l is floored at this many edge lengths: finite (log ~ 28) on an edge's line
ON_EDGE = 1e-12
# points evaluated per block above this many: bounds the (points x panels) intermediates
POINT_BLOCK = 4096


def check_mesh(faces, n_vertices: int, name: str = "PanelDeflected") -> np.ndarray:
    """Check the faces of a closed, consistently wound triangle mesh.

    Arguments:
        faces: (F, 3) vertex indices (integers).
        n_vertices: V, the number of vertices.
        name: prefixes the messages.

    Returns:
        the faces as an (F, 3) int64 array.

    Raises:
        TypeError, ValueError: faces not (F, 3) integers in range, a repeated corner, an
            edge not shared by exactly two faces (an open or non-manifold mesh) or two
            faces running along an edge the same way (inconsistent winding).
    """
    f = check_faces(name, faces, n_vertices, minimum=4)
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    if np.any(repeated):
        k = int(np.argmax(repeated))
        raise ValueError(f"{name}.faces[{k}] repeats a vertex: {list(f[k])}")
    directed: dict[tuple[int, int], int] = {}
    for j, tri in enumerate(f.tolist()):
        for k in range(3):
            key = (tri[k], tri[(k + 1) % 3])
            if key in directed:
                raise ValueError(
                    f"{name}.faces[{directed[key]}] and faces[{j}] both run along the edge "
                    f"{key[0]} -> {key[1]}: the faces are not wound consistently (or three "
                    "faces share the edge); every edge must be crossed once each way")
            directed[key] = j
    for j, tri in enumerate(f.tolist()):
        for k in range(3):
            a, b = tri[k], tri[(k + 1) % 3]
            if (b, a) not in directed:
                raise ValueError(
                    f"{name}: the edge {a} -> {b} of faces[{j}] belongs to no other face: "
                    "the mesh is not closed (the panel method needs a surface that bounds "
                    "a volume)")
    return f


def check_geometry(name: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Degenerate triangles and inward winding (concrete vertices only)."""
    v = vertices.astype(np.float64)
    p = v[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.linalg.norm(cross, axis=-1)
    scale2 = max(float(np.ptp(v, axis=0).max()) ** 2, 1e-30)
    small = area2 <= 1e-10 * scale2
    if np.any(small):
        k = int(np.argmax(small))
        raise ValueError(f"{name}.faces[{k}] is a degenerate triangle (vertices "
                         f"{list(faces[k])} are collinear or nearly so)")
    volume = float(np.sum(cross * p[:, 0])) / 6.0
    if volume <= 0:
        raise ValueError(f"{name}: the faces are wound inward (the enclosed volume comes out "
                         f"{volume:.4g} m^3): list each face's vertices counter-clockwise "
                         "seen from outside (reverse them all)")


class FaceGeometry(eqx.Module):
    """Per-face and per-edge quantities from the vertices (differentiable)."""

    corners: Array  # (F, 3, 3) corner positions
    normals: Array  # (F, 3) outward unit normals
    area2: Array  # (F,) twice the areas (|N|)
    edge_normals: Array  # (F, 3, 3) in-plane outward normal of edge k of each face
    side2: Array  # (F, 3) squared length of edge k (corner k to k + 1)

    @property
    def centroids(self) -> Array:
        return jnp.mean(self.corners, axis=1)


def face_geometry(vertices: Array, faces: np.ndarray) -> FaceGeometry:
    """Corners, unit normals, doubled areas and in-plane edge normals of the triangles
    ``faces`` (F, 3) of ``vertices`` (V, 3) (differentiable in the vertices)."""
    p = vertices[faces]
    big_n = jnp.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = jnp.sqrt(jnp.sum(big_n * big_n, -1))
    n = big_n / area2[:, None]
    d = jnp.roll(p, -1, axis=1) - p  # edge k: corner k -> k + 1
    side2 = jnp.sum(d * d, -1)
    m = jnp.cross(d, jnp.broadcast_to(n[:, None, :], d.shape)) / jnp.sqrt(side2)[..., None]
    return FaceGeometry(p, n, area2, m, side2)


# atan(a) / a on [0, 1] as a polynomial in a^2 (a least-squares fit, |error| < 2e-10):
# XLA:CPU's arctan2 is not vectorised and cost 20 times the rest of a panel
_ATAN = (0.99999999658685323, -0.33333301580744601, 0.19999121187504187,
         -0.14274368800022411, 0.11028418032789226, -0.087134404882369718,
         0.065411783743047666, -0.042093589277318072, 0.020478248201860973,
         -0.0064019449697796695, 0.00093938576562984256)


@jax.custom_jvp
def _arctan2(y: Array, x: Array) -> Array:
    """arctan2(y, x) in (-pi, pi] for y != 0 or x > 0 (|error| < 3e-10)."""
    ax, ay = jnp.abs(x), jnp.abs(y)
    hi = jnp.maximum(ax, ay)
    a = jnp.minimum(ax, ay) / jnp.where(hi > 0, hi, 1.0)
    s = a * a
    p = jnp.full_like(s, _ATAN[-1])
    for c in _ATAN[-2::-1]:
        p = p * s + c
    r = p * a
    r = jnp.where(ay > ax, 0.5 * math.pi - r, r)
    r = jnp.where(x < 0, math.pi - r, r)
    return jnp.where(y < 0, -r, r)


@_arctan2.defjvp
def _arctan2_jvp(primals, tangents):
    # the exact derivative, not the polynomial's: the field's Jacobian stays symmetric
    y, x = primals
    dy, dx = tangents
    rho2 = x * x + y * y
    return _arctan2(y, x), (x * dy - y * dx) / jnp.where(rho2 > 0, rho2, 1.0)


def face_kernels(g: FaceGeometry, x: Array) -> tuple[tuple[Array, Array, Array], Array]:
    """Edge integrals L_k (P, F), one per edge k of each face (corner k to k + 1), and
    solid angles Omega (P, F) at points x (P, 3).

    Written per face corner (three distances per face, each edge's log twice): gathering
    shared vertex distances cost more than the logs they save.
    """
    p = g.corners
    d = [[x[:, i : i + 1] - p[None, :, k, i] for i in range(3)] for k in range(3)]
    r2 = [dk[0] * dk[0] + dk[1] * dk[1] + dk[2] * dk[2] for dk in d]
    r = [jnp.sqrt(jnp.maximum(q, 1e-30)) for q in r2]  # on a corner: a finite gradient
    side2 = [g.side2[None, :, k] for k in range(3)]
    logs = []
    for k in range(3):
        length = jnp.sqrt(side2[k])
        gap = jnp.maximum(r[k] + r[(k + 1) % 3] - length, ON_EDGE * length)
        logs.append(jnp.log1p(2.0 * length / gap))  # log((s + l) / (s - l)), exact far away
    # van Oosterom & Strackee's denominator, its dot products from distances and sides
    den = r[0] * r[1] * r[2] + 0.5 * ((r2[0] + r2[1] - side2[0]) * r[2]
                                      + (r2[1] + r2[2] - side2[1]) * r[0]
                                      + (r2[2] + r2[0] - side2[2]) * r[1])
    n = g.normals
    h = d[0][0] * n[None, :, 0] + d[0][1] * n[None, :, 1] + d[0][2] * n[None, :, 2]
    # on the face (|h| below tol) the outside limit: y = +0 (the smallest normal float)
    on_face = jnp.abs(h) < ON_FACE * jnp.sqrt(g.area2)[None, :]
    y = jnp.where(on_face, jnp.finfo(h.dtype).tiny, h * g.area2[None, :])
    omega = 2.0 * _arctan2(y, den)
    return (logs[0], logs[1], logs[2]), omega


def influence_matrix(vertices: Float[ArrayLike, "V 3"], faces) -> Float[Array, "F F"]:
    """A (F, F): the normal velocity (m/s) at face i's centroid along its outward normal
    induced by face j at unit source density (1 m/s); A_ii = 1/2.

    Arguments:
        vertices: (V, 3) m.
        faces: (F, 3) vertex indices of a closed mesh wound counter-clockwise seen from
            outside (checked: see :func:`check_mesh`).
    """
    v = as_float_array("influence_matrix: vertices", vertices, ("V", 3))
    f = check_mesh(faces, v.shape[0], "influence_matrix")
    return _factorised(v, _as_tuple(f))[0]


def _as_tuple(faces: np.ndarray) -> tuple[tuple[int, int, int], ...]:
    return tuple((int(i), int(j), int(k)) for i, j, k in faces)


def lu_factors(matrix: Float[Array, "F F"]) -> tuple[Array, Array]:
    """The LU factors and pivots of ``matrix`` (``jax.scipy.linalg.lu_factor``), with their
    gradient stopped: :func:`factored_solve` differentiates through the matrix instead."""
    return jax.scipy.linalg.lu_factor(jax.lax.stop_gradient(matrix))


@jax.custom_jvp
def factored_solve(matrix: Float[Array, "F F"], factors: tuple[Array, Array],
                   rhs: Float[Array, " F"]) -> Float[Array, " F"]:
    """matrix^-1 rhs (F,) by its :func:`lu_factors`; the derivative
    x' = matrix^-1 (rhs' - matrix' x). Not lineax: its derivative raises on any non-finite
    input, inside a solver's compiled step too, where a trial design is to be flagged and
    rejected, not end the solve (``aerodiff.solve`` never raises for a failed design)."""
    return jax.scipy.linalg.lu_solve(factors, rhs)


@factored_solve.defjvp
def _factored_solve_jvp(primals, tangents):
    _, factors, rhs = primals
    d_matrix, _, d_rhs = tangents
    x = jax.scipy.linalg.lu_solve(factors, rhs)
    return x, jax.scipy.linalg.lu_solve(factors, d_rhs - d_matrix @ x)


# jitted: built eagerly, the matrix's few dozen small operations each compile on first use
@eqx.filter_jit
def _factorised(vertices: Array, faces: tuple[tuple[int, int, int], ...]):
    """The influence matrix (F, F) and its :func:`lu_factors`."""
    matrix = _matrix(vertices, np.asarray(faces, np.int64))
    return matrix, lu_factors(matrix)


def _matrix(vertices: Array, faces: np.ndarray) -> Array:
    g = face_geometry(vertices, faces)
    logs, omega = face_kernels(g, g.centroids)
    omega = jnp.where(np.eye(faces.shape[0], dtype=bool), 2.0 * math.pi, omega)
    n = g.normals
    edge_part = sum((n @ g.edge_normals[:, k].T) * logs[k] for k in range(3))  # n_i . m_jk
    return (edge_part + (n @ n.T) * omega) * INV_4PI


def has_tracks(tree) -> bool:
    """Whether any leaf of ``tree`` is a Track (a field whose values change in time)."""
    return any(isinstance(leaf, Track)
               for leaf in jax.tree.leaves(tree, is_leaf=lambda leaf: isinstance(leaf, Track)))


class PanelDeflected(AbstractField):
    """A flow deflected by a closed triangle mesh: v . n = 0 at the faces' centroids, and
    within the method's error between them (see the module docstring).

    ``field(x, t)`` and ``field.velocity(x, t)`` give the deflected wind (m/s) at x (..., 3)
    m; it is a potential flow outside the mesh where ``flow`` is one, and ``flow`` itself
    far away. The constructor assembles and LU-factorises the influence matrix (F x F),
    and, for a flow without Tracks, solves for the strengths once: evaluating then costs
    three logs and one arctan per face and point. For a flow with Tracks the strengths
    are re-solved by back-substitution at each evaluation time t (:meth:`at` solves once
    for several evaluations at one time). The mesh does not move (vertices are arrays,
    not Tracks).

    Everything stored is computed from ``flow`` and ``vertices`` when the field is built,
    differentiably: to differentiate with respect to either, build the field inside the
    function you differentiate (or call :meth:`rebuilt` after changing them with
    ``eqx.tree_at``); a field built outside holds the strengths of the values it saw.

    Arguments:
        flow: the wind in the unbounded fluid (a :class:`~aerodiff.Flow` or any field).
        vertices: (V, 3) m, the mesh's corners.
        faces: (F, 3) vertex indices (static), a closed mesh (every edge shared by two
            faces) wound counter-clockwise seen from outside.

    Raises:
        TypeError, ValueError: a bad mesh (see :func:`check_mesh`), a degenerate
            triangle or inward winding (concrete vertices), or ``flow`` not a field.
    """

    flow: AbstractField
    vertices: Float[Array, "V 3"]
    faces: tuple[tuple[int, int, int], ...] = eqx.field(static=True)
    matrix: Float[Array, "F F"]
    lu: tuple
    strengths: Float[Array, " F"] | None

    def __init__(self, flow: AbstractField, vertices: Float[ArrayLike, "V 3"], faces):
        if not isinstance(flow, AbstractField):
            raise TypeError(f"PanelDeflected.flow must be an aerodiff.Flow (or another "
                            f"field), got {type(flow).__name__}")
        v = as_float_array("PanelDeflected.vertices", vertices, ("V", 3))
        f = check_mesh(faces, v.shape[0])
        if is_concrete(v):
            check_geometry("PanelDeflected", np.asarray(v), f)
        self.flow = flow
        self.vertices = v
        self.faces = _as_tuple(f)
        self.matrix, self.lu = _factorised(v, self.faces)
        self.strengths = None
        if not has_tracks(flow):
            self.strengths = self.solve(0.0)

    def rebuilt(self) -> PanelDeflected:
        """A new field from this one's flow and vertices (after changing them)."""
        return PanelDeflected(self.flow, self.vertices, self.faces)

    @property
    def time_dependent(self) -> bool:
        """Whether the strengths are re-solved at each evaluation time (a flow with Tracks)."""
        return self.strengths is None

    def collocation(self) -> tuple[Float[Array, "F 3"], Float[Array, "F 3"]]:
        """The faces' centroids (F, 3) m and outward unit normals (F, 3)."""
        return _collocation(self.vertices, self.faces)

    def solve(self, t: float | Array = 0.0) -> Float[Array, " F"]:
        """Source densities sigma (F,) m/s that cancel the flow's normal velocity at the
        centroids at time t s (one LU back-substitution)."""
        # an array, not a Python float: the jitted solve would compile once per value
        return _solve(self, jnp.asarray(t, self.vertices.dtype))

    def at(self, t: float | Array) -> PanelDeflected:
        """This field with the strengths solved at time t s stored: for evaluating several
        point sets at one time (a simulator's body groups) with one solve. Valid at t only
        when the flow has Tracks; itself when it has none."""
        if self.strengths is not None:
            return self
        return eqx.tree_at(lambda f: f.strengths, self, self.solve(t),
                           is_leaf=lambda leaf: leaf is None)

    def panel_strengths(self, t: float | Array = 0.0) -> Float[Array, " F"]:
        """sigma (F,) m/s at time t: the stored solution, or solved now for a Track flow."""
        return self.solve(t) if self.strengths is None else self.strengths

    def panel_velocity(self, x: Float[ArrayLike, "... 3"], t: float | Array = 0.0
                       ) -> Float[Array, "... 3"]:
        """The panels' part of the velocity (m/s) at x (..., 3) m: the field minus the flow."""
        return jnp.stack(self._panel_terms(split(x), t), axis=-1)

    def _panel_terms(self, X: Components, t) -> Components:
        shape = jnp.shape(X[0])
        dtype = jnp.result_type(X[0], self.vertices)
        x = jnp.stack([jnp.broadcast_to(c, shape).astype(dtype).reshape(-1) for c in X], -1)
        v = panels_velocity(self.vertices, self.faces, self.panel_strengths(t), x)
        return v[:, 0].reshape(shape), v[:, 1].reshape(shape), v[:, 2].reshape(shape)

    def velocity_terms(self, X: Components, t) -> Components:
        """The flow's terms plus the panels' at points (X, Y, Z) (components of any shape)."""
        u, v, w = self.flow.velocity_terms(X, t)
        pu, pv, pw = self._panel_terms(X, t)
        return u + pu, v + pv, w + pw

    def velocity(self, x: Float[ArrayLike, "... 3"], t: float | Array = 0.0
                 ) -> Float[Array, "... 3"]:
        """The deflected wind (m/s) at positions x (..., 3) m and time t s."""
        return self(x, t)


@eqx.filter_jit
def _collocation(vertices: Array, faces: tuple[tuple[int, int, int], ...]
                 ) -> tuple[Array, Array]:
    g = face_geometry(vertices, np.asarray(faces, np.int64))
    return g.centroids, g.normals


@eqx.filter_jit
def _solve(field: PanelDeflected, t) -> Array:
    c, n = field.collocation()
    u = jnp.stack(field.flow.velocity_components(split(c), t), axis=-1)
    rhs = -jnp.sum(u * n, axis=-1)
    return factored_solve(field.matrix, field.lu, rhs)


@eqx.filter_jit
def panels_velocity(vertices: Array, faces: tuple[tuple[int, int, int], ...], sigma: Array,
                    x: Array) -> Array:
    """The panels' velocity (P, 3) at points x (P, 3) for densities sigma (F,), in blocks of
    POINT_BLOCK points (compiled once per mesh and number of points, whatever the flow)."""
    g = face_geometry(vertices, np.asarray(faces, np.int64))
    sm = [sigma[:, None] * g.edge_normals[:, k] for k in range(3)]
    sn = sigma[:, None] * g.normals

    def block(xb):
        logs, omega = face_kernels(g, xb)
        return (logs[0] @ sm[0] + logs[1] @ sm[1] + logs[2] @ sm[2] + omega @ sn) * INV_4PI

    return _in_blocks(block, x)


def _in_blocks(block, x: Array) -> Array:
    """``block`` (points (B, 3) -> (B, 3)) over x (P, 3) in blocks of POINT_BLOCK points,
    which bounds the (points x elements) intermediates."""
    count = x.shape[0]
    if count <= POINT_BLOCK:
        return block(x)
    n_blocks = -(-count // POINT_BLOCK)
    pad = n_blocks * POINT_BLOCK - count
    # padded points repeat the first one: a real point, finite everywhere
    xp = jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad, 3))]) if pad else x
    v = jax.lax.map(block, xp.reshape(n_blocks, POINT_BLOCK, 3))
    return v.reshape(-1, 3)[:count]


def icosphere(subdivisions: int = 2, radius: float = 1.0, centre=(0.0, 0.0, 0.0)
              ) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-wound sphere mesh: an icosahedron whose faces are split in four
    ``subdivisions`` times (20 4^s faces: 320 for 2), vertices on the sphere.

    Returns vertices (V, 3) m and faces (F, 3) int.
    """
    if not isinstance(subdivisions, int) or isinstance(subdivisions, bool) or subdivisions < 0:
        raise ValueError(f"icosphere: subdivisions must be an int >= 0, got {subdivisions!r}")
    t = (1.0 + 5.0**0.5) / 2.0
    points = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
              [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
             [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
             [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    v = [np.asarray(p, float) / np.linalg.norm(p) for p in points]
    middle: dict[tuple[int, int], int] = {}  # edge -> its new vertex (keys never recur)

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in middle:
            p = v[a] + v[b]
            v.append(p / np.linalg.norm(p))
            middle[key] = len(v) - 1
        return middle[key]

    for _ in range(subdivisions):
        split_faces = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            split_faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = split_faces
    return np.asarray(centre, float) + radius * np.asarray(v), np.asarray(faces, np.int64)


def box_surface(size=(1.0, 1.0, 1.0), centre=(0.0, 0.0, 0.0), divisions: int = 2
                ) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-wound box mesh: each side cut into ``divisions`` x ``divisions``
    squares of two triangles (12 divisions^2 faces).

    Arguments:
        size: the edge lengths (3,) m.
        centre: (3,) m.
        divisions: squares along each edge of a side (>= 1).

    Returns vertices (V, 3) m and faces (F, 3) int.
    """
    if not isinstance(divisions, int) or isinstance(divisions, bool) or divisions < 1:
        raise ValueError(f"box_surface: divisions must be an int >= 1, got {divisions!r}")
    half = np.asarray(size, float) / 2.0
    verts: list[np.ndarray] = []
    index: dict[tuple[float, ...], int] = {}

    def vertex(p: np.ndarray) -> int:
        key = tuple(np.round(p, 12))
        if key not in index:
            index[key] = len(verts)
            verts.append(p * half)
        return index[key]

    grid = np.linspace(-1.0, 1.0, divisions + 1)
    faces = []
    for axis in range(3):
        u, w = (axis + 1) % 3, (axis + 2) % 3  # (u, w, axis) right-handed
        for sign in (-1.0, 1.0):
            for i in range(divisions):
                for j in range(divisions):
                    quad = []
                    for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                        p = np.zeros(3)
                        p[axis], p[u], p[w] = sign, grid[a], grid[b]
                        quad.append(vertex(p))
                    q0, q1, q2, q3 = quad if sign > 0 else quad[::-1]
                    faces += [[q0, q1, q2], [q0, q2, q3]]
    return np.asarray(centre, float) + np.asarray(verts), np.asarray(faces, np.int64)


__all__ = ["PanelDeflected", "box_surface", "check_mesh", "icosphere", "influence_matrix"]


def lathe_surface(profile, pieces, ring, closed: bool = True) -> tuple[Array, np.ndarray]:
    """A closed surface of revolution (or of a prism's plan): a profile in the (rho, z)
    half-plane from a point on the axis out and round to another point on the axis, swept
    round a plan ring.

    Arguments:
        profile: (rho, z) pairs (numbers or scalar arrays, differentiable), m: the first
            and last with rho = 0 (on the axis), the others with rho > 0, in the order
            that runs out along the bottom, up the outside and back in along the top.
        pieces: how many panels each of the profile's segments is cut into (ints).
        ring: (N, 2) the plan's ring at rho = 1 (a unit circle's points for a round body,
            a unit square's for a square one), counter-clockwise seen from above.
        closed: False for an open sheet (a cup), whose profile ends off the axis.

    Returns vertices (V, 3) m and faces (F, 3) int, wound counter-clockwise seen from
    outside: each profile point but the two on the axis gives N vertices, the axis points
    one each.
    """
    ring = np.asarray(ring, np.float64)
    count = ring.shape[0]
    if len(pieces) != len(profile) - 1 or any(int(p) < 1 for p in pieces):
        raise ValueError(f"lathe_surface: pieces must give an int >= 1 per profile segment "
                         f"({len(profile) - 1}), got {pieces!r}")
    points = []  # (rho, z) along the profile, subdivided
    for (r0, z0), (r1, z1), n in zip(profile[:-1], profile[1:], pieces, strict=True):
        for k in range(int(n)):
            s = k / int(n)
            points.append(((1 - s) * jnp.asarray(r0) + s * jnp.asarray(r1),
                           (1 - s) * jnp.asarray(z0) + s * jnp.asarray(z1)))
    points.append(tuple(jnp.asarray(c) for c in profile[-1]))
    rx, ry = jnp.asarray(ring[:, 0]), jnp.asarray(ring[:, 1])
    rows, index, vertices = [], 0, []
    for k, (rho, z) in enumerate(points):
        if k == 0 or (closed and k == len(points) - 1):  # on the axis: one vertex
            vertices.append(jnp.stack([0.0 * rho, 0.0 * rho, z])[None])
            rows.append([index] * count)
            index += 1
        else:
            vertices.append(jnp.stack([rx * rho, ry * rho, jnp.broadcast_to(z, (count,))], -1))
            rows.append(list(range(index, index + count)))
            index += count
    faces = []
    for a, b in itertools.pairwise(rows):
        for i in range(count):
            j = (i + 1) % count
            # out along the bottom (z low) the outward side is -z: (a_i, b_i, b_j) turns
            # counter-clockwise seen from below
            if a[i] == a[j]:
                faces.append([a[i], b[j], b[i]])
            elif b[i] == b[j]:
                faces.append([a[i], a[j], b[i]])
            else:
                faces += [[a[i], a[j], b[j]], [a[i], b[j], b[i]]]
    dtype = jnp.result_type(*[v.dtype for v in vertices])
    return jnp.concatenate([v.astype(dtype) for v in vertices]), np.asarray(faces, np.int64)


def round_ring(count: int) -> np.ndarray:
    """(count, 2) points of the unit circle, counter-clockwise from +x."""
    theta = 2.0 * np.pi * np.arange(count) / count
    return np.stack([np.cos(theta), np.sin(theta)], -1)


def square_ring(per_side: int) -> np.ndarray:
    """(4 per_side, 2) points round the square of half width 1, counter-clockwise from
    (1, -1)."""
    s = np.linspace(-1.0, 1.0, per_side + 1)[:-1]
    one = np.ones_like(s)
    return np.concatenate([np.stack([one, s], -1), np.stack([-s, one], -1),
                           np.stack([-one, -s], -1), np.stack([s, -one], -1)])


# A vortex filament's core, in panel sizes, for sheets whose thickness is not given
SHEET_CORE = 0.1


# m^2: a squared distance from a segment's end below which it is taken as this (the
# reciprocal square roots and their derivatives stay finite on a mesh's vertices)
_NEAR_END2 = 1e-12


def segment_kernels(a: Array, b: Array, x: Array, core: Array) -> tuple[Array, Array, Array]:
    """Velocity components (P, E) at points x (P, 3) of straight vortex segments a -> b
    (E, 3 each) of unit circulation (Biot-Savart), with a compact core of radius ``core``
    (E,) m: within the distance ``core`` of the segment's line, h, the field is scaled by
    1 - (1 - h^2 / core^2)^3 (finite on the filament, twice differentiable at the core's
    edge), and beyond it exact, so irrotational there. Written with r1 x r2 = r0 x r1,
    r0 . r2 = r0 . r1 - |r0|^2, two reciprocal square roots and one division per pair
    (XLA:CPU does not fuse past a square root or a division with several consumers): about
    6 point sources a segment, against 14 written from r1 / |r1| and r2 / |r2|; a Lamb-Oseen
    core cost 20, an algebraic one, h^2 / (h^2 + core^2), 4.6, but that one left 1% of
    vorticity eleven cores away."""
    d = [x[:, i:i + 1] - a[None, :, i] for i in range(3)]  # r1 = x - a
    r0v = b - a
    r0 = [r0v[None, :, i] for i in range(3)]
    l2 = jnp.sum(r0v * r0v, -1)[None, :]
    e = [d[i] - r0[i] for i in range(3)]  # r2 = x - b
    cx = r0[1] * d[2] - r0[2] * d[1]  # r1 x r2 = r0 x r1
    cy = r0[2] * d[0] - r0[0] * d[2]
    cz = r0[0] * d[1] - r0[1] * d[0]
    c2 = cx * cx + cy * cy + cz * cz  # |r1 x r2|^2 = h^2 l^2
    width2 = (core * core)[None, :] * l2  # c2 at h = core
    # t = min(h^2 / core^2, 1); inside, (1 - (1 - t)^3) / c2 = (3 - 3 t + t^2) / width2,
    # outside 1 / c2: one expression, (3 - 3 t + t^2) / max(c2, width2), no 0 / 0
    t = jnp.minimum(c2, width2) / width2
    along = r0[0] * d[0] + r0[1] * d[1] + r0[2] * d[2]  # r0 . r1
    # r0 . (r1 / |r1| - r2 / |r2|)
    dot = along * jax.lax.rsqrt(jnp.maximum(d[0] * d[0] + d[1] * d[1] + d[2] * d[2],
                                            _NEAR_END2)) \
        - (along - l2) * jax.lax.rsqrt(jnp.maximum(e[0] * e[0] + e[1] * e[1] + e[2] * e[2],
                                                   _NEAR_END2))
    f = INV_4PI * dot * (3.0 + t * (t - 3.0)) / jnp.maximum(c2, width2)
    return f * cx, f * cy, f * cz


def sheet_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unique edges (E, 2) of a triangle mesh and the incidence (E, F) of its faces'
    vortex rings: +1 where a face runs along the edge as stored, -1 against it. A ring of
    doublet strength mu round each face puts circulation D mu on the edges."""
    index: dict[tuple[int, int], int] = {}
    edges, rows, cols, signs = [], [], [], []
    for j, tri in enumerate(np.asarray(faces)):
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            key = (min(a, b), max(a, b))
            if key not in index:
                index[key] = len(edges)
                edges.append((a, b))
            e = index[key]
            rows.append(e)
            cols.append(j)
            signs.append(1.0 if edges[e] == (a, b) else -1.0)
    incidence = np.zeros((len(edges), len(faces)))
    np.add.at(incidence, (rows, cols), signs)
    return np.asarray(edges, np.int64), incidence


def sheet_velocity(vertices: Array, edges: np.ndarray, circulation: Array, core: Array,
                   x: Array) -> Array:
    """The velocity (P, 3) at points x (P, 3) of a doublet sheet: vortex segments along
    ``edges`` (E, 2) of ``vertices`` (V, 3) with ``circulation`` (E,) m^2/s, in blocks of
    POINT_BLOCK points."""
    a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]

    def block(xb):
        u, v, w = segment_kernels(a, b, xb, core)
        return jnp.stack([u @ circulation, v @ circulation, w @ circulation], -1)

    return _in_blocks(block, x)
