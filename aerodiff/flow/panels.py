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
(lineax) once, when the field is built. A flow without Tracks is solved then too; a flow
with Tracks is re-solved (one back-substitution, O(F^2)) at every time it is evaluated.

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

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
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


def _check_geometry(name: str, vertices: np.ndarray, faces: np.ndarray) -> None:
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


class _Geometry(eqx.Module):
    """Per-face and per-edge quantities from the vertices (differentiable)."""

    corners: Array  # (F, 3, 3) corner positions
    normals: Array  # (F, 3) outward unit normals
    area2: Array  # (F,) twice the areas (|N|)
    edge_normals: Array  # (F, 3, 3) in-plane outward normal of edge k of each face
    side2: Array  # (F, 3) squared length of edge k (corner k to k + 1)

    @property
    def centroids(self) -> Array:
        return jnp.mean(self.corners, axis=1)


def _geometry(vertices: Array, faces: np.ndarray) -> _Geometry:
    p = vertices[faces]
    big_n = jnp.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = jnp.sqrt(jnp.sum(big_n * big_n, -1))
    n = big_n / area2[:, None]
    d = jnp.roll(p, -1, axis=1) - p  # edge k: corner k -> k + 1
    side2 = jnp.sum(d * d, -1)
    m = jnp.cross(d, jnp.broadcast_to(n[:, None, :], d.shape)) / jnp.sqrt(side2)[..., None]
    return _Geometry(p, n, area2, m, side2)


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


def _kernels(g: _Geometry, x: Array) -> tuple[tuple[Array, Array, Array], Array]:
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


# jitted: built eagerly, the matrix's few dozen small operations each compile on first use
@eqx.filter_jit
def _factorised(vertices: Array, faces: tuple[tuple[int, int, int], ...]):
    """The influence matrix (F, F) and its LU factorisation (a lineax state)."""
    matrix = _matrix(vertices, np.asarray(faces, np.int64))
    # lineax stops the state's gradient (it differentiates through the matrix): stopping it
    # here keeps the factorisation's derivative out of compiled gradients
    stopped = lx.MatrixLinearOperator(jax.lax.stop_gradient(matrix))
    return matrix, lx.LU().init(stopped, {})


def _matrix(vertices: Array, faces: np.ndarray) -> Array:
    g = _geometry(vertices, faces)
    logs, omega = _kernels(g, g.centroids)
    omega = jnp.where(np.eye(faces.shape[0], dtype=bool), 2.0 * math.pi, omega)
    n = g.normals
    edge_part = sum((n @ g.edge_normals[:, k].T) * logs[k] for k in range(3))  # n_i . m_jk
    return (edge_part + (n @ n.T) * omega) * INV_4PI


def _has_tracks(tree) -> bool:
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
            _check_geometry("PanelDeflected", np.asarray(v), f)
        self.flow = flow
        self.vertices = v
        self.faces = _as_tuple(f)
        self.matrix, self.lu = _factorised(v, self.faces)
        self.strengths = None
        if not _has_tracks(flow):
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
        v = _panel_velocity(self.vertices, self.faces, self.panel_strengths(t), x)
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
    g = _geometry(vertices, np.asarray(faces, np.int64))
    return g.centroids, g.normals


@eqx.filter_jit
def _solve(field: PanelDeflected, t) -> Array:
    c, n = field.collocation()
    u = jnp.stack(field.flow.velocity_components(split(c), t), axis=-1)
    rhs = -jnp.sum(u * n, axis=-1)
    solution = lx.linear_solve(lx.MatrixLinearOperator(field.matrix), rhs, lx.LU(),
                               state=field.lu)
    return solution.value


@eqx.filter_jit
def _panel_velocity(vertices: Array, faces: tuple[tuple[int, int, int], ...], sigma: Array,
                    x: Array) -> Array:
    """The panels' velocity (P, 3) at points x (P, 3) for densities sigma (F,), in blocks of
    POINT_BLOCK points (compiled once per mesh and number of points, whatever the flow)."""
    g = _geometry(vertices, np.asarray(faces, np.int64))
    sm = [sigma[:, None] * g.edge_normals[:, k] for k in range(3)]
    sn = sigma[:, None] * g.normals

    def block(xb):
        logs, omega = _kernels(g, xb)
        return (logs[0] @ sm[0] + logs[1] @ sm[1] + logs[2] @ sm[2] + omega @ sn) * INV_4PI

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
