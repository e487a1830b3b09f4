"""Source panels (aerodiff.flow.panels): the wind that a closed mesh deflects.

One panel's field is the exact one of a uniform source triangle (against quadrature); the
solved panels cancel the normal velocity at the collocation points, in a uniform wind and
with a vortex beside the body, on a sphere mesh and a box; between them the error is that
of constant-strength flat panels, measured and bounded here (it shrinks with the panels'
size); the field is divergence- and curl-free off the surface, the flow itself far away,
close to the sphere theorem on a sphere mesh, re-solved in time for a Track wind, finite
everywhere, and its gradients (a vertex, a flow parameter) match central differences.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.flow.images import SphereDeflected
from aerodiff.flow.panels import PanelDeflected, box_surface, icosphere, influence_matrix

U = np.array([2.0, 0.5, 0.3])
SPHERE = icosphere(2)  # 320 faces, radius 1 m
BOX = box_surface((1.0, 0.6, 0.4), divisions=3)  # 108 faces


def uniform():
    return ad.Flow(wind=ad.Uniform(U))


def with_vortex():
    """A uniform wind and a vertical line vortex 2.5 m from the body's centre."""
    return ad.Flow(wind=ad.Uniform(U),
                   vortex=ad.LineVortex([[0.0, 2.5, 0.0]], 3.0, core_radius=0.3))


WINDS = {"uniform": uniform, "vortex": with_vortex}


def face_points(vertices, faces, count, seed=0, lift=1e-3, inner=0.0):
    """``count`` random points per face (F, count, 3), their barycentric coordinates at
    least ``inner``, lifted ``lift`` panel sizes along the face's normal; and the normals."""
    p = np.asarray(vertices, float)[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.linalg.norm(cross, axis=-1)
    n = cross / area2[:, None]
    b = np.random.default_rng(seed).dirichlet([1.0, 1.0, 1.0], (len(faces), count))
    b = inner + (1.0 - 3.0 * inner) * b
    x = np.einsum("fkc,fcd->fkd", b, p) + lift * np.sqrt(area2)[:, None, None] * n[:, None]
    return x, n


def relative_normal(field, flow, x, n):
    """|v . n| / |v_free| at points x (..., 3) with normals n (broadcast to x)."""
    v = np.asarray(field(jnp.asarray(x, jnp.float32)), float)
    free = np.linalg.norm(np.asarray(flow(jnp.asarray(x, jnp.float32)), float), axis=-1)
    return np.abs(np.sum(v * np.broadcast_to(n, v.shape), -1)) / free


def test_one_panel_is_a_uniform_source_triangle(x64):
    """A face at unit density, the others at zero, against a 7-point Gauss rule on a
    64 x 64 split of the triangle, above, below, beside and far from it."""
    vertices, faces = icosphere(0)
    field = PanelDeflected(uniform(), vertices, faces)
    field = eqx.tree_at(lambda f: f.strengths, field, jnp.zeros(20).at[0].set(1.0))
    a, b, c = (np.asarray(vertices, float)[i] for i in faces[0])
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    centroid = (a + b + c) / 3
    points = np.array([centroid + 0.3 * n, centroid - 0.4 * n, a + 0.2 * (b - a) + 0.05 * n,
                       2.0 * b - centroid + 0.1 * n, centroid + 5.0 * n + 2.0 * (c - a),
                       centroid + 1e-9 * n])
    got = np.asarray(field.panel_velocity(points))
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
    assert abs(got[5] @ n - 0.5) < 1e-12


@functools.cache
def solved(mesh: str, wind: str) -> PanelDeflected:
    """One field per mesh and wind, shared by the tests (each build compiles)."""
    vertices, faces = SPHERE if mesh == "sphere" else BOX
    return PanelDeflected(WINDS[wind](), vertices, faces)


@pytest.mark.parametrize("mesh", ["sphere", "box"])
@pytest.mark.parametrize("wind", ["uniform", "vortex"])
def test_no_normal_velocity_at_the_collocation_points(mesh, wind):
    """At the centroids to float precision; between them (random points on every face,
    1e-3 panel sizes off it) the first-order error of constant strengths on flat faces,
    largest beside the edges (a log there), a few percent near the centroids."""
    vertices, faces = SPHERE if mesh == "sphere" else BOX
    field = solved(mesh, wind)
    c, n = (np.asarray(a) for a in field.collocation())
    x, nx = face_points(vertices, faces, 8)
    inner, ni = face_points(vertices, faces, 4, inner=0.2)
    error = relative_normal(field, field.flow,
                            np.concatenate([c, x.reshape(-1, 3), inner.reshape(-1, 3)]),
                            np.concatenate([n, np.repeat(nx, 8, 0), np.repeat(ni, 4, 0)]))
    at_c, between, near_c = np.split(error, [len(faces), 9 * len(faces)])
    assert at_c.max() < 2e-4  # measured 2e-5 to 5e-5
    # finite on the surface, its corners and edges too
    edges = (vertices[faces] + np.roll(vertices[faces], -1, axis=1)) / 2
    on = np.asarray(field(jnp.asarray(np.concatenate([vertices, edges.reshape(-1, 3)]),
                                      jnp.float32)))
    assert np.all(np.isfinite(on))
    # measured: sphere median 0.032, max 0.37, near the centroids 0.054; box 0.02 to 0.04,
    # 1.8 and 0.27 (the exact flow is singular at a box's edges)
    median, worst, near = (0.035, 0.4, 0.07) if mesh == "sphere" else (0.05, 2.0, 0.3)
    assert np.median(between) < median and between.max() < worst and near_c.max() < near


def test_divergence_and_curl_free_off_the_surface_and_finite_on_it():
    """Off the surface (0.9 m from the box's centre) the Jacobian is traceless and
    symmetric and matches central differences; on it (corners, edges, centroids) finite."""
    vertices, faces = BOX
    field = solved("box", "vortex")
    d = np.random.default_rng(3).normal(size=(12, 3))
    off = d / np.linalg.norm(d, axis=-1, keepdims=True) * 0.9
    edges = (vertices[faces] + np.roll(vertices[faces], -1, axis=1)) / 2
    on = np.concatenate([vertices, edges.reshape(-1, 3), np.asarray(field.collocation()[0])])
    points = jnp.asarray(np.concatenate([off, on]), jnp.float32)
    jac = np.asarray(jax.vmap(jax.jacfwd(lambda x: field.panel_velocity(x)))(points))
    assert np.all(np.isfinite(jac))
    jac = jac[:12]
    scale = np.abs(jac).max()
    assert np.abs(np.trace(jac, axis1=1, axis2=2)).max() < 1e-4 * scale
    assert np.abs(jac - np.swapaxes(jac, 1, 2)).max() < 1e-4 * scale
    # central differences agree with the Jacobian (the custom arctan's derivative)
    h = 1e-3
    shifted = np.concatenate([off + h * e for e in np.eye(3)] + [off - h * e for e in np.eye(3)])
    v = np.asarray(field.panel_velocity(jnp.asarray(shifted, jnp.float32))).reshape(2, 3, 12, 3)
    fd = np.moveaxis((v[0] - v[1]) / (2 * h), 0, -1)
    assert np.abs(fd - jac).max() < 2e-3 * scale


def test_far_away_the_flow_is_unchanged_and_a_sphere_mesh_matches_the_sphere_theorem():
    vertices, faces = SPHERE
    field = solved("sphere", "uniform")
    exact = SphereDeflected(field.flow, [0.0, 0.0, 0.0], 1.0)
    d = np.random.default_rng(1).normal(size=(64, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    speed = np.linalg.norm(U)
    x = jnp.asarray(np.concatenate([r * d for r in (1.2, 2.0, 10.0, 100.0)]), jnp.float32)
    v = np.asarray(field(x)).reshape(4, 64, 3)
    error = np.linalg.norm(v - np.asarray(exact(x)).reshape(4, 64, 3), axis=-1).max(-1) / speed
    # the inscribed polyhedron is not the sphere: measured 1.9e-2, 4.0e-3, 3.2e-5
    assert error[0] < 0.025 and error[1] < 0.006 and error[2] < 5e-5
    assert np.abs(v[3] - U[None]).max() < 1e-5 * speed
    # a closed body in a uniform wind has no net source
    areas = np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                    vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=-1)
    assert abs(float(np.asarray(field.strengths) @ areas)) < 1e-4 * speed * areas.sum()


def test_a_track_wind_is_resolved_at_each_time_and_a_static_one_once():
    track = ad.Track([0.0, 1.0], [[1.0, 0.0, 0.0], [0.0, 2.0, 1.0]])
    flow = ad.Flow(wind=ad.Uniform(track),
                   vortex=ad.LineVortex([[0.0, 2.5, 0.0]], 3.0, core_radius=0.3))
    vertices, faces = BOX
    field = PanelDeflected(flow, vertices, faces)
    assert field.time_dependent and field.strengths is None
    assert not solved("box", "uniform").time_dependent
    c, n = (np.asarray(a) for a in field.collocation())
    step = jax.jit(lambda t: jnp.sum(field(c, t) * n, -1))
    for t in (0.0, 0.4, 1.0):
        free = np.linalg.norm(np.asarray(flow(c, t)), axis=-1)
        assert np.abs(np.asarray(step(t))).max() < 2e-4 * free.min()
        frozen = ad.Flow(wind=ad.Uniform(np.asarray(track(t))), vortex=flow["vortex"])
        np.testing.assert_allclose(np.asarray(field.panel_strengths(t)),
                                   np.asarray(PanelDeflected(frozen, vertices, faces).strengths),
                                   rtol=0, atol=1e-5)


def test_vmap_shapes_and_the_influence_matrix():
    """(jit: the Track test's step.)"""
    field = solved("box", "vortex")
    x = jnp.asarray(np.random.default_rng(2).uniform(-2, 2, (50, 3)), jnp.float32)
    v = np.asarray(field(x))
    np.testing.assert_allclose(np.asarray(jax.vmap(field)(x)), v, atol=1e-6)
    np.testing.assert_allclose(np.asarray(field.velocity(x.reshape(5, 10, 3))),
                               v.reshape(5, 10, 3), atol=1e-6)
    a = np.asarray(influence_matrix(*BOX))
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

    # one compile: the differences reuse the value (arguments of the same types)
    value_and_grad = jax.jit(jax.value_and_grad(scalar, argnums=(0, 1, 2)))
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
    vertices, faces = BOX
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
