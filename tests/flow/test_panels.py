"""Source panels (aerodiff.flow.panels): the wind that a closed mesh deflects.

One panel's field is the exact one of a uniform source triangle (against quadrature); the
solved panels cancel the normal velocity at the collocation points, in a uniform wind and
with a vortex beside the body, on a sphere mesh and a box; between them the error is that
of constant-strength flat panels, measured and bounded here; the field is divergence- and
curl-free off the surface, finite on it, the flow itself far away, close to the sphere
theorem on a sphere mesh, re-solved in time for a Track wind, and its gradients (a vertex,
flow parameters) match central differences.

Each compile costs about a second here, so every test of a mesh reads one evaluation of
one set of points (:func:`evaluated`), and the compiled panel kernel is shared by winds.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.flow.images import SphereDeflected
from aerodiff.flow.panels import (
    PanelDeflected,
    box_surface,
    factored_solve,
    icosphere,
    influence_matrix,
    lu_factors,
)

U = np.array([2.0, 0.5, 0.3])
MESHES = {"sphere": icosphere(2),  # 320 faces, radius 1 m
          "box": box_surface((1.0, 0.6, 0.4), divisions=3)}  # 108 faces


def uniform():
    return ad.Flow(wind=ad.Uniform(U))


def with_vortex():
    """A uniform wind and a vertical line vortex 2.5 m from the body's centre."""
    return ad.Flow(wind=ad.Uniform(U),
                   vortex=ad.LineVortex([[0.0, 2.5, 0.0]], 3.0, core_radius=0.3))


WINDS = {"uniform": uniform, "vortex": with_vortex}


def face_points(vertices, faces, count, seed=0, lift=1e-3, inner=0.0):
    """``count`` random points per face (F * count, 3), their barycentric coordinates at
    least ``inner``, lifted ``lift`` panel sizes along the face's normal; their normals."""
    p = np.asarray(vertices, float)[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.linalg.norm(cross, axis=-1)
    n = cross / area2[:, None]
    b = np.random.default_rng(seed).dirichlet([1.0, 1.0, 1.0], (len(faces), count))
    b = inner + (1.0 - 3.0 * inner) * b
    x = np.einsum("fkc,fcd->fkd", b, p) + lift * np.sqrt(area2)[:, None, None] * n[:, None]
    return x.reshape(-1, 3), np.repeat(n, count, 0)


def unit_normal(a, b, c):
    n = np.cross(b - a, c - a)
    return n / np.linalg.norm(n)


DIRECTIONS = np.random.default_rng(1).normal(size=(64, 3))
DIRECTIONS /= np.linalg.norm(DIRECTIONS, axis=-1, keepdims=True)
OFF = np.random.default_rng(3).normal(size=(12, 3))
OFF *= 0.9 / np.linalg.norm(OFF, axis=-1, keepdims=True)  # 0.9 m from the centre
STEP = 1e-3  # m, the central differences' step


@functools.cache
def point_sets(mesh: str) -> dict:
    """Named point sets (x, normals or None) on and around a mesh."""
    vertices, faces = MESHES[mesh]
    p = vertices[faces]
    n = np.stack([unit_normal(*t) for t in p])
    out = {"centroids": (p.mean(1), n),
           "random": face_points(vertices, faces, 8),
           "near_centroids": face_points(vertices, faces, 4, inner=0.2),
           "corners_and_edges": (np.concatenate(
               [vertices, ((p + np.roll(p, -1, axis=1)) / 2).reshape(-1, 3)]), None)}
    if mesh == "sphere":
        for r in (1.2, 2.0, 10.0, 100.0):
            out[f"r={r}"] = (r * DIRECTIONS, None)
    else:
        out["off"] = (OFF, None)
        out["shifted"] = (np.concatenate([OFF + sign * STEP * e for sign in (1.0, -1.0)
                                          for e in np.eye(3)]), None)
        a, b, c = p[0]
        m = unit_normal(a, b, c)
        g = p[0].mean(0)
        out["one_panel"] = (np.array([g + 0.3 * m, g - 0.4 * m, a + 0.2 * (b - a) + 0.05 * m,
                                      2.0 * b - g + 0.1 * m, g + 5.0 * m + 2.0 * (c - a),
                                      g]), None)
    return out


@functools.cache
def solved(mesh: str, wind: str) -> PanelDeflected:
    """One field per mesh and wind, shared by the tests (each build compiles)."""
    return PanelDeflected(WINDS[wind](), *MESHES[mesh])


@functools.cache
def evaluated(mesh: str, wind: str) -> dict:
    """{name: (panels' velocity, free velocity, normals)} over :func:`point_sets`, from one
    call of the panel kernel (compiled once per mesh: the strengths are an argument)."""
    sets = point_sets(mesh)
    x = jnp.asarray(np.concatenate([x for x, _ in sets.values()]), jnp.float32)
    field = solved(mesh, wind)
    panels = np.asarray(field.panel_velocity(x), float)
    free = np.asarray(field.flow(x), float)
    out, start = {}, 0
    for name, (points, normals) in sets.items():
        end = start + len(points)
        out[name] = (panels[start:end], free[start:end], normals)
        start = end
    return out


def relative_normal(mesh, wind, name):
    """|v . n| / |v_free| over a point set with normals."""
    panels, free, n = evaluated(mesh, wind)[name]
    return np.abs(np.sum((panels + free) * n, -1)) / np.linalg.norm(free, axis=-1)


def test_one_panel_is_a_uniform_source_triangle():
    """A face of the box at unit density, the others at zero, against Dunavant's degree-5
    rule on a 64 x 64 split of the triangle, above, below, beside and far from it."""
    vertices, faces = MESHES["box"]
    field = eqx.tree_at(lambda f: f.strengths, solved("box", "uniform"),
                        jnp.zeros(len(faces)).at[0].set(1.0))
    sets = point_sets("box")
    x = jnp.asarray(np.concatenate([x for x, _ in sets.values()]), jnp.float32)
    start = sum(len(v[0]) for k, v in sets.items() if k != "one_panel")
    got = np.asarray(field.panel_velocity(x))[start:]  # the same shapes: no new compile
    points = sets["one_panel"][0]
    a, b, c = (np.asarray(vertices, float)[i] for i in faces[0])
    n = unit_normal(a, b, c)
    # the reference: subtriangles of a 64 x 64 split, Dunavant's degree-5 rule on each
    m = 64
    w = np.array([0.225] + [0.125939180544827] * 3 + [0.132394152788506] * 3)
    p1, q1, p2, q2 = 0.797426985353087, 0.101286507323456, 0.059715871789770, 0.470142064105115
    bary = np.array([[1 / 3, 1 / 3], [p1, q1], [q1, p1], [q1, q1], [p2, q2], [q2, p2],
                     [q2, q2]])
    cells = []
    for i in range(m):
        for j in range(m - i):
            cells.append(((i, j), (i + 1, j), (i, j + 1)))
            if i + j < m - 1:
                cells.append(((i + 1, j), (i + 1, j + 1), (i, j + 1)))
    corners = np.array(cells, float) / m  # (cells, 3, 2) in (s, t)
    s = corners[:, None, 0] + np.einsum("qk,ckd->cqd", bary, corners[:, 1:] - corners[:, :1])
    y = a + s[..., :1] * (b - a) + s[..., 1:] * (c - a)  # (cells, 7, 3)
    area = np.linalg.norm(np.cross(b - a, c - a)) / 2 / m**2
    d = points[:5, None, None] - y[None]
    r = np.linalg.norm(d, axis=-1)
    want = np.einsum("q,pcqd->pd", w, d / r[..., None] ** 3) * area / (4 * np.pi)
    np.testing.assert_allclose(got[:5], want, rtol=0, atol=2e-4 * np.abs(want).max())
    # on the face: its own normal velocity is sigma / 2
    assert abs(got[5] @ n - 0.5) < 1e-6


@pytest.mark.parametrize(("mesh", "wind"),
                         [("sphere", "uniform"), ("box", "uniform"), ("box", "vortex")])
def test_no_normal_velocity_at_the_collocation_points(mesh, wind):
    """At the centroids to float precision; between them (random points on every face,
    1e-3 panel sizes off it) the first-order error of constant strengths on flat faces,
    largest beside the edges (a log there), a few percent near the centroids; finite on
    the corners and edges."""
    assert relative_normal(mesh, wind, "centroids").max() < 2e-5  # measured 4e-7 to 2e-6
    between = relative_normal(mesh, wind, "random")
    near = relative_normal(mesh, wind, "near_centroids")
    # measured: sphere median 0.032, max 0.54, near the centroids 0.053; box 0.04, 1.7 to
    # 2.3, 0.17 to 0.2 (the exact flow is singular at a box's edges); the vortex wind on
    # the sphere (bench_panels.py): 0.033, 0.44, 0.047
    bounds = (0.035, 0.6, 0.07) if mesh == "sphere" else (0.05, 2.5, 0.25)
    assert np.median(between) < bounds[0] and between.max() < bounds[1]
    assert near.max() < bounds[2]
    panels, _, _ = evaluated(mesh, wind)["corners_and_edges"]
    assert np.all(np.isfinite(panels))


def test_divergence_and_curl_free_off_the_surface_and_finite_on_it():
    """Off the surface (0.9 m from the box's centre) the Jacobian is traceless, symmetric
    and matches central differences; on it (corners, edges, centroids) finite. vmapped:
    the values agree with the batched evaluation."""
    field = solved("box", "vortex")
    sets = point_sets("box")
    on = np.concatenate([sets["corners_and_edges"][0], sets["centroids"][0]])
    points = jnp.asarray(np.concatenate([OFF, on]), jnp.float32)
    value, jac = jax.vmap(lambda x: (field.panel_velocity(x),
                                     jax.jacfwd(field.panel_velocity)(x)))(points)
    value, jac = np.asarray(value), np.asarray(jac)
    assert np.all(np.isfinite(jac))
    evaluation = evaluated("box", "vortex")
    np.testing.assert_allclose(value[:12], evaluation["off"][0], atol=1e-6)
    jac = jac[:12]
    scale = np.abs(jac).max()
    assert np.abs(np.trace(jac, axis1=1, axis2=2)).max() < 1e-4 * scale
    assert np.abs(jac - np.swapaxes(jac, 1, 2)).max() < 1e-4 * scale
    # central differences agree with the Jacobian (the custom arctan's derivative)
    v = evaluation["shifted"][0].reshape(2, 3, 12, 3)
    fd = np.moveaxis((v[0] - v[1]) / (2 * STEP), 0, -1)
    assert np.abs(fd - jac).max() < 2e-3 * scale


def test_far_away_the_flow_is_unchanged_and_a_sphere_mesh_matches_the_sphere_theorem():
    vertices, faces = MESHES["sphere"]
    field = solved("sphere", "uniform")
    exact = SphereDeflected(field.flow, [0.0, 0.0, 0.0], 1.0)
    speed = np.linalg.norm(U)
    evaluation = evaluated("sphere", "uniform")
    error = {}
    for r in (1.2, 2.0, 10.0):
        panels, free, _ = evaluation[f"r={r}"]
        want = np.asarray(exact(jnp.asarray(r * DIRECTIONS, jnp.float32)))
        error[r] = np.linalg.norm(panels + free - want, axis=-1).max() / speed
    # the inscribed polyhedron is not the sphere (and flat panels miss its curvature, a
    # first-order error): measured 1.9e-2, 4.0e-3, 3.2e-5
    assert error[1.2] < 0.025 and error[2.0] < 0.006 and error[10.0] < 5e-5
    assert np.abs(evaluation["r=100.0"][0]).max() < 1e-5 * speed
    # a closed body in a uniform wind has no net source
    areas = np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                    vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=-1)
    assert abs(float(np.asarray(field.strengths) @ areas)) < 1e-4 * speed * areas.sum()


def test_a_track_wind_is_resolved_at_each_time_and_a_static_one_once():
    track = ad.Track([0.0, 1.0], [[1.0, 0.0, 0.0], [0.0, 2.0, 1.0]])
    flow = ad.Flow(wind=ad.Uniform(track),
                   vortex=ad.LineVortex([[0.0, 2.5, 0.0]], 3.0, core_radius=0.3))
    vertices, faces = MESHES["box"]
    field = PanelDeflected(flow, vertices, faces)
    assert field.time_dependent and field.strengths is None
    static = solved("box", "uniform")
    assert not static.time_dependent and static.at(0.5) is static
    c, n = (np.asarray(a) for a in field.collocation())
    step = jax.jit(lambda t: (jnp.sum(field.at(t)(c, t) * n, -1), field.panel_strengths(t)))
    for t in (0.0, 0.4, 1.0):
        normal, strengths = (np.asarray(a) for a in step(t))
        free = np.linalg.norm(np.asarray(flow(c, t)), axis=-1)
        assert np.abs(normal).max() < 2e-5 * free.min()
        frozen = ad.Flow(wind=ad.Uniform(np.asarray(track(t))), vortex=flow["vortex"])
        np.testing.assert_allclose(strengths,
                                   np.asarray(PanelDeflected(frozen, vertices, faces).strengths),
                                   rtol=0, atol=1e-5)


def test_shapes_and_the_influence_matrix():
    field = solved("box", "vortex")
    sets = point_sets("box")
    x = jnp.asarray(np.concatenate([x for x, _ in sets.values()]), jnp.float32)
    v = np.asarray(field.velocity(x))  # the points of evaluated(): no new compile
    panels = np.concatenate([panels for panels, _, _ in evaluated("box", "vortex").values()])
    np.testing.assert_allclose(v, panels + np.asarray(field.flow(x)), atol=1e-5)
    np.testing.assert_allclose(np.asarray(field(x.reshape(2, -1, 3))), v.reshape(2, -1, 3),
                               atol=1e-6)
    a = np.asarray(influence_matrix(*MESHES["box"]))
    np.testing.assert_allclose(a, np.asarray(field.matrix), atol=1e-7)
    assert np.allclose(np.diag(a), 0.5)


def test_gradients_match_central_differences(x64):
    """d/d(a vertex) and d/d(the wind, the vortex's strength) of a scalar of the deflected
    velocity at probe points, the field built inside the differentiated function."""
    vertices, faces = icosphere(1)
    vertices = jnp.asarray(vertices)
    probes = jnp.asarray([[1.3, 0.2, 0.1], [0.1, -1.1, 0.4], [-0.5, 0.6, 1.2]])

    def scalar(vertex, wind, strength):
        flow = ad.Flow(wind=ad.Uniform(wind),
                       vortex=ad.LineVortex([[0.0, 2.5, 0.0]], strength, core_radius=0.3))
        field = PanelDeflected(flow, vertices.at[7].set(vertex), faces)
        v = field(probes)
        return jnp.sum(v * v) + jnp.sum(v[:, 2])

    # one compile, unoptimised (it runs 15 times: compiling dominates), and the differences
    # reuse its value (arguments of the same types)
    value_and_grad = jax.jit(jax.value_and_grad(scalar, argnums=(0, 1, 2)),
                             compiler_options={"xla_backend_optimization_level": 0})
    args = (vertices[7] * 1.05, jnp.array(U), jnp.array(3.0))
    grads = value_and_grad(*args)[1]
    for i, g in enumerate(grads):
        fd = []
        for k in range(np.size(g)):
            step = np.zeros(np.shape(g))
            step.flat[k] = 1e-6
            values = [float(value_and_grad(*(a + sign * step if j == i else a
                                             for j, a in enumerate(args)))[0])
                      for sign in (1.0, -1.0)]
            fd.append((values[0] - values[1]) / 2e-6)
        np.testing.assert_allclose(np.ravel(g), fd, rtol=1e-6, atol=1e-7 * np.abs(fd).max())


def test_bad_meshes_are_refused_by_name():
    vertices, faces = MESHES["box"]
    flow = uniform()
    with pytest.raises(ValueError, match=r"faces must index the 56 vertices"):
        PanelDeflected(flow, vertices, np.where(faces == 3, 56, faces))
    with pytest.raises(TypeError, match=r"faces must be integers"):
        PanelDeflected(flow, vertices, faces.astype(float))
    with pytest.raises(ValueError, match=r"not closed"):
        PanelDeflected(flow, vertices, faces[1:])
    with pytest.raises(ValueError, match=r"not wound consistently"):
        PanelDeflected(flow, vertices, np.concatenate([faces[:1, ::-1], faces[1:]]))
    with pytest.raises(ValueError, match=r"wound inward"):
        PanelDeflected(flow, vertices, faces[:, ::-1])
    with pytest.raises(ValueError, match=r"repeats a vertex"):
        PanelDeflected(flow, vertices, np.concatenate([[[0, 0, 1]], faces[1:]]))
    squashed = np.array(vertices, float)
    a, b, c = faces[0]
    squashed[c] = (squashed[a] + squashed[b]) / 2
    with pytest.raises(ValueError, match=r"faces\[\d+\] is a degenerate triangle"):
        PanelDeflected(flow, squashed, faces)
    with pytest.raises(ValueError, match=r"shape \(F, 3\)"):
        PanelDeflected(flow, vertices, faces[:, :2])
    with pytest.raises(TypeError, match=r"PanelDeflected.flow"):
        PanelDeflected(U, vertices, faces)  # pyright: ignore[reportArgumentType]
    with pytest.raises(ValueError, match=r"PanelDeflected.vertices"):
        PanelDeflected(flow, vertices[:, :2], faces)


def test_factored_solve_and_its_derivative_do_not_raise_on_non_finite_input(x64):
    """The panels' strengths: A^-1 b by LU factors, with x' = A^-1 (b' - A' x) (against
    central differences in float64), and a non-finite right-hand side (a solver's trial
    flow) gives non-finite strengths under jit and jvp, where lineax's derivative raised."""
    rng = np.random.default_rng(0)
    a = jnp.asarray(np.eye(5) + 0.3 * rng.normal(size=(5, 5)))
    b, da, db = jnp.asarray(rng.normal(size=5)), jnp.asarray(rng.normal(size=(5, 5))), \
        jnp.asarray(rng.normal(size=5))

    def solve(s):
        m = a + s * da
        return factored_solve(m, lu_factors(m), b + s * db)

    np.testing.assert_allclose(solve(0.0), np.linalg.solve(a, b), rtol=1e-12)
    _, tangent = jax.jvp(solve, (0.0,), (1.0,))
    h = 1e-6
    np.testing.assert_allclose(tangent, (solve(h) - solve(-h)) / (2 * h), rtol=1e-7)
    np.testing.assert_allclose(jax.grad(lambda s: jnp.sum(solve(s) ** 2))(0.0),
                               2 * jnp.dot(solve(0.0), tangent), rtol=1e-10)
    bad = b.at[2].set(jnp.nan)
    x, dx = jax.jit(lambda v: jax.jvp(lambda w: factored_solve(a, lu_factors(a), w),
                                      (v,), (v,)))(bad)
    assert not np.all(np.isfinite(x)) and not np.all(np.isfinite(dx))
