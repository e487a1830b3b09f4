"""Solid obstacles: signed distances against closed forms, gradients finite everywhere and
against float64 central differences, bodies resting on them, and nothing passing through.

At rest on a surface a point sits where k w softplus(-d / w) = g (stiffness k per unit mass,
softness w), at d = -w ln(e^{g/(k w)} - 1), as on the ground. A crossing is a mass point that
changes side of a wall's mid-surface between two saved steps while within the wall's extent.
"""

import inspect

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.obstacles import (
    Bin,
    BoxObstacle,
    Contact,
    CylinderObstacle,
    MeshObstacle,
    PlaneObstacle,
    SphereObstacle,
)
from aerodiff.scenes import stable_substeps
from tests.shots import fire

G = 9.81
CONTACT = Contact()
K, W = float(CONTACT.stiffness), float(CONTACT.softness)
D_REST = -W * np.log(np.expm1(G / (K * W)))  # > 0: the softplus onset holds a point above

# the open-top bin: floor underside at the origin, inner radius 0.5 m, 0.6 m high
BIN = Bin([0.0, 0.0, 0.0], radius=0.5, height=0.6, thickness=0.04)
R_MID = 0.5 + 0.02  # the wall's mid-surface
# an open pyramid (no base): apex (0, 0, 0.3) over the square [-0.5, 0.5]^2 at z = 0
PYRAMID_V = np.array([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0],
                      [0.0, 0.0, 0.3]])
PYRAMID_F = [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]
TETRA_V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TETRA_F = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]


# one compiled program per shape: faster than evaluating its formula op by op
_distance = eqx.filter_jit(lambda obstacle, points: obstacle.signed_distance(points))
_normals = eqx.filter_jit(lambda obstacle, points: obstacle.outward_normal(points))


def _sd(obstacle, points):
    return np.asarray(_distance(obstacle, jnp.asarray(points, jnp.float32)), np.float64)


def _normal(obstacle, points):
    return np.asarray(_normals(obstacle, jnp.asarray(points, jnp.float32)))


# ---------------------------------------------------------------- signed distances


def test_plane_sphere_box_cylinder_distances_match_closed_forms():
    plane = PlaneObstacle([0.0, 0.0, 1.0], [0.0, 0.0, 2.0])
    np.testing.assert_allclose(_sd(plane, [[3.0, -2.0, 1.5], [0.0, 0.0, 0.0]]), [0.5, -1.0])
    sphere = SphereObstacle([1.0, 0.0, 0.0], 0.5)
    np.testing.assert_allclose(_sd(sphere, [[1.0, 0.0, 2.0], [1.0, 0.0, 0.0]]), [1.5, -0.5])
    box = BoxObstacle([0.0, 0.0, 0.0], [2.0, 4.0, 6.0], rounding=0.2)
    pts = [[2.0, 0.0, 0.0],  # off a face
           [2.0, 3.0, 0.0],  # off an edge: the rounded edge's centre line is at (0.8, 1.8)
           [2.0, 3.0, 4.0],  # off a corner
           [0.0, 0.0, 0.0], [0.9, 0.0, 0.0]]  # inside
    want = [1.0, np.hypot(1.2, 1.2) - 0.2, np.sqrt(3 * 1.2**2) - 0.2, -1.0, -0.1]
    np.testing.assert_allclose(_sd(box, pts), want, rtol=1e-6, atol=1e-6)
    cyl = CylinderObstacle([0.0, 0.0, 0.0], [0.0, 0.0, 2.0], 1.0)
    pts = [[3.0, 0.0, 1.0], [0.0, 0.0, 3.0], [0.0, 0.0, 0.5], [4.0, 0.0, 6.0], [0.0, 0.9, 1.0]]
    np.testing.assert_allclose(_sd(cyl, pts), [2.0, 1.0, -0.5, 5.0, -0.1], rtol=1e-6,
                               atol=1e-6)


def test_bin_distances_inside_outside_in_the_wall_and_at_the_mouth():
    pts = [[0.2, 0.0, 0.3],  # in the cavity: 0.3 to the wall, 0.26 above the floor
           [0.3, 0.0, 0.3],  # 0.2 from the wall's inner face
           [0.51, 0.0, 0.3],  # in the wall, 0.01 from the inner face
           [0.0, 0.8, 0.3],  # outside, 0.26 from the outer face
           [0.0, 0.0, 0.02],  # in the floor, at its middle
           [0.0, -0.3, -0.1],  # under the floor, below the solid's reach (0.04 under it)
           [0.0, -0.3, -0.01],  # just under the base: in the solid, 0.03 from its bottom
           [0.0, 0.0, 0.9],  # above the open mouth: 0.3 to the rim's edge line
           [0.0, 0.52, 0.7],  # above the rim
           [0.4, 0.0, 0.6]]  # in the mouth's plane, 0.1 from the rim's inner edge
    want = [0.26, 0.2, -0.01, 0.26, -0.02, 0.06, -0.03, np.hypot(0.5, 0.3), 0.1, 0.1]
    np.testing.assert_allclose(_sd(BIN, pts), want, rtol=1e-5, atol=1e-6)


def test_a_square_bin_is_a_square_frame_on_a_floor():
    square = Bin([0.0, 0.0, 0.0], radius=0.5, height=0.6, thickness=0.04, shape="square")
    pts = [[0.2, 0.1, 0.3],  # in the cavity: 0.26 above the floor
           [0.52, 0.0, 0.3],  # in the wall, at its middle
           [0.64, 0.64, 0.3],  # off the outer corner, diagonally
           [0.0, 0.0, 0.9],  # above the mouth: to the nearest point of the rim's inner edge
           [0.64, 0.0, -0.1],  # below and beside the solid's reach under the base
           [0.6, 0.0, -0.01]]  # beside the wall, just under the base: 0.06 from its face
    want = [0.26, -0.02, np.hypot(0.1, 0.1), np.hypot(0.5, 0.3), np.hypot(0.1, 0.06), 0.06]
    np.testing.assert_allclose(_sd(square, pts), want, rtol=1e-5, atol=1e-6)


def test_open_mesh_distance_to_a_triangles_face_edge_and_vertex():
    mesh = MeshObstacle([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[0, 1, 2]],
                        thickness=0.1)
    pts = [[0.2, 0.3, -0.7],  # over the face
           [0.5, -0.4, 0.3],  # beside the edge (0,0)-(1,0)
           [2.0, 2.0, 0.0],  # beside the hypotenuse
           [-0.3, -0.4, 0.0],  # nearest the vertex (0, 0, 0)
           [0.2, 0.2, 0.02]]  # inside the sheet
    want = np.array([0.7, 0.5, 3 / np.sqrt(2), 0.5, 0.02]) - 0.05
    np.testing.assert_allclose(_sd(mesh, pts), want, rtol=1e-5, atol=1e-6)


def test_closed_mesh_is_signed_by_its_winding_number_either_orientation():
    pts = [[0.1, 0.1, 0.1], [1.0, 1.0, 1.0], [-1.0, 0.1, 0.1], [0.2, 0.2, -0.3]]
    want = [-0.1, 2 / np.sqrt(3), 1.0, 0.3]
    for faces in (TETRA_F, [f[::-1] for f in TETRA_F]):
        tetra = MeshObstacle(TETRA_V, faces, closed=True)
        np.testing.assert_allclose(_sd(tetra, pts), want, rtol=1e-5, atol=1e-6)


def _wavy_sheet(n=4):
    """An open 1.2 m square sheet of 2 n^2 triangles at z = 0.5 m with 5 cm waves."""
    u = np.linspace(-0.6, 0.6, n + 1)
    xx, yy = np.meshgrid(u, u, indexing="ij")
    v = np.stack([xx, yy, 0.5 + 0.05 * np.sin(4.0 * xx) * np.cos(3.0 * yy)], -1)
    quads = [(i * (n + 1) + j, (i + 1) * (n + 1) + j) for i in range(n) for j in range(n)]
    return v.reshape(-1, 3), [f for a, b in quads for f in ([a, b, b + 1], [a, b + 1, a + 1])]


@eqx.filter_jit
def _contact_both_ways(mesh, x, v, dv):
    """The mesh's contact accelerations (3, P) through its grid and by every triangle, and
    their derivatives along the vertices' direction ``dv`` (V, 3) (forward mode: it
    compiles faster than the reverse pass)."""
    def contact(vertices, through_grid):
        m = eqx.tree_at(lambda m: m.vertices, mesh, vertices)
        a = m.accelerations(x, v, 1e-4) if through_grid else \
            ad.obstacles.AbstractObstacle.accelerations(m, x, v, 1e-4)
        return jnp.stack(a)

    return (*jax.jvp(lambda w: contact(w, True), (mesh.vertices,), (dv,)),
            *jax.jvp(lambda w: contact(w, False), (mesh.vertices,), (dv,)))


def test_a_large_open_meshs_contact_through_its_grid_is_the_contact_by_every_triangle(x64):
    """Each point measures only the triangles its cell lists: the same accelerations and
    vertex gradients as measuring all (points in the sheet, near it, far and off the grid),
    and when the vertices have moved past the grid's slack, every triangle is measured."""
    vertices, faces = _wavy_sheet()
    mesh = MeshObstacle(jnp.asarray(vertices, jnp.float64), faces)
    assert mesh.grid is not None and mesh.grid.candidates < len(faces) // 4
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform([-0.7, -0.7, 0.45], [0.7, 0.7, 0.55], (300, 3)),
                        rng.uniform(-2.0, 2.0, (50, 3))])
    xs, vs = (tuple(jnp.asarray(a[:, i], jnp.float64) for i in range(3))
              for a in (x, rng.normal(size=x.shape)))
    for shift in (0.0, 0.05):  # within the slack, then past it
        moved = eqx.tree_at(lambda m: m.vertices, mesh, mesh.vertices + shift)
        dv = jnp.asarray(rng.normal(size=vertices.shape))
        a, g, b, h = (np.asarray(r) for r in _contact_both_ways(moved, xs, vs, dv))
        assert np.all(np.isfinite(a)) and np.all(np.isfinite(g))
        assert np.max(np.abs(b)) > 100.0  # some points are in contact
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(b)))
        np.testing.assert_allclose(g, h, rtol=1e-9, atol=1e-9 * np.max(np.abs(h)))


# ---------------------------------------------------------------- gradients


def _shapes():
    """Each shape (float64) with points where norms vanish or branches meet."""
    return {
        "plane": (PlaneObstacle([0.0, 0.0, 0.1], [0.3, 0.0, 1.0]), [[0.0, 0.0, 0.1]]),
        "sphere": (SphereObstacle([0.1, 0.2, 0.3], 0.5), [[0.1, 0.2, 0.3]]),
        "box": (BoxObstacle([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0.1),
                [[0.0, 0.0, 0.0], [0.4, 0.4, 0.4], [0.5, 0.5, 0.5], [0.5, 0.0, 0.0],
                 [0.4, 0.4, 0.0]]),
        "cylinder": (CylinderObstacle([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.5),
                     [[0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.5, 0.0, 1.0]]),
        "bin": (Bin([0.0, 0.0, 0.0], 0.5, 0.6, 0.04),
                [[0.0, 0.0, 0.0], [0.0, 0.0, 0.3], [0.5, 0.0, 0.6], [0.54, 0.0, 0.0],
                 [0.0, 0.0, 0.02]]),
        "mesh": (MeshObstacle(PYRAMID_V, PYRAMID_F, thickness=0.04),
                 [[0.0, 0.0, 0.3], [0.5, 0.5, 0.0], [0.25, 0.25, 0.15], [0.0, 0.2, 0.18]]),
        "closed mesh": (MeshObstacle(TETRA_V, TETRA_F, closed=True),
                        [[0.0, 0.0, 0.0], [0.25, 0.25, 0.25], [0.5, 0.0, 0.5]]),
    }


def _geometry(shape):
    """(the shape's geometric array leaves, the rest): the contact's leaves are not varied."""
    params, static = eqx.partition(shape, eqx.is_inexact_array)
    return eqx.tree_at(lambda s: s.contact, params, None), static


@eqx.filter_jit
def _point_derivatives(shape, pts, dx, eps):
    """The distance's gradient (P, 3) at ``pts`` (P, 3), its projection on the directions
    ``dx`` (P, 3) and the central difference along them with step ``eps`` (one traced
    program per shape: compiling is most of these tests' time)."""
    # one evaluation of the points and their shifts: one traced program
    n = pts.shape[0]
    d, g = shape.distance_and_gradient(jnp.concatenate([pts, pts + eps * dx, pts - eps * dx]))
    g = g[:n]
    return g, jnp.sum(g * dx, -1), (d[n:2 * n] - d[2 * n:]) / (2 * eps)


@eqx.filter_jit
def _parameter_derivatives(shape, pts, weight, dp, eps):
    """The gradient of ``sum(weight * sd(pts))`` in the shape's geometry (its leaves
    flattened), its projection on the direction ``dp`` and the central difference along it
    (a zero weight at a point keeps a NaN there visible)."""
    params, static = _geometry(shape)
    flat, unravel = jax.flatten_util.ravel_pytree(params)

    def loss(f):
        return jnp.sum(weight * eqx.combine(unravel(f), static).signed_distance(pts))

    gp = jax.grad(loss)(flat)
    fd = jax.vmap(lambda h: loss(flat + h * dp))(jnp.array([eps, -eps]))
    return gp, jnp.sum(gp * dp), (fd[0] - fd[1]) / (2 * eps)


def test_gradients_are_finite_everywhere_and_match_central_differences(x64):
    rng = np.random.default_rng(0)
    for name, (shape, special) in _shapes().items():
        n = len(special)
        pts = np.concatenate([special, rng.uniform(-0.8, 0.8, (6, 3)) + [0.0, 0.0, 0.3]])
        pts = jnp.asarray(pts, jnp.float64)
        dx = jnp.asarray(rng.normal(size=pts.shape))
        g, gx, fd_x = _point_derivatives(shape, pts, dx, 1e-6)
        # where norms vanish or branches meet: finite; elsewhere: the central differences
        assert np.all(np.isfinite(np.asarray(g))), name
        np.testing.assert_allclose(np.asarray(gx)[n:], np.asarray(fd_x)[n:], atol=1e-6,
                                   err_msg=name)
        if name in ("box", "bin", "mesh"):  # pose and size; the others' are alike
            weight = jnp.asarray(np.arange(len(pts)) >= n, jnp.float64)
            n_params = jax.flatten_util.ravel_pytree(_geometry(shape)[0])[0].shape[0]
            dp = jnp.asarray(rng.normal(size=n_params))
            gp, gp_dir, fd_p = _parameter_derivatives(shape, pts, weight, dp, 1e-6)
            assert np.all(np.isfinite(np.asarray(gp))), name
            np.testing.assert_allclose(float(gp_dir), float(fd_p), atol=1e-5, err_msg=name)


def test_contact_is_finite_at_a_spheres_centre():
    sphere = SphereObstacle([0.0, 0.0, 0.0], 0.5)
    a = jax.jit(jax.jacobian(lambda x: jnp.stack(sphere.accelerations(
        tuple(x[:, None]), (jnp.ones(1),) * 3, 1e-3))))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(a)))


def test_normal_points_outward():
    box = BoxObstacle([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0.1)
    n = _normal(box, [[0.0, 0.0, 2.0], [2.0, 0.0, 0.0]])
    np.testing.assert_allclose(n, [[0, 0, 1], [1, 0, 0]], atol=1e-6)
    wall = _normal(BIN, [[0.3, 0.0, 0.3], [0.9, 0.0, 0.3]])
    np.testing.assert_allclose(wall, [[-1, 0, 0], [1, 0, 0]], atol=1e-6)


# ---------------------------------------------------------------- bodies at rest


@pytest.fixture(scope="module")
def resting():
    """Particles dropped 1 cm onto a box's top and a sphere's top, and two leaves dropped
    flat onto the box (bodies do not meet each other), for 2 s: one simulation, one
    compilation."""
    box = BoxObstacle([0.0, 0.0, 0.5], [0.4, 0.4, 1.0], rounding=0.02)
    ball = SphereObstacle([2.0, 0.0, 0.5], 0.5)
    x0 = np.array([[0.0, 0.0, 1.01], [0.1, -0.1, 1.01], [2.0, 0.0, 1.01]])
    leaves = ad.Leaves.random(2, jax.random.key(0), ad.Box([-0.1, -0.1, 1.02], [0.1, 0.1, 1.03]),
                              flat=True)
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"p": ad.Particles(x0, drag=0.0), "leaves": leaves},
                     obstacles={"box": box, "ball": ball})
    dt = 0.01
    traj = ad.simulate(scene, 2.0, dt, substeps=stable_substeps(scene, dt), save_every=200)
    return {name: (np.asarray(b.positions[-1], np.float64),
                   np.asarray(b.velocities[-1], np.float64)) for name, b in traj.bodies.items()}


def test_particles_rest_on_a_box_top_and_a_sphere(resting):
    x, v = resting["p"]
    np.testing.assert_allclose(x[:, 2], 1.0 + D_REST, atol=2e-5)
    np.testing.assert_allclose(x[:, :2], [[0, 0], [0.1, -0.1], [2.0, 0.0]], atol=1e-6)
    assert np.max(np.abs(v)) < 1e-3


def test_a_leaf_rests_on_a_box(resting):
    x, v = resting["leaves"]
    # every vertex on the top (a domed leaf's centre a little above it), none through
    assert np.all(x[..., 2] > 1.0) and np.all(x[..., 2] < 1.0 + 0.01)
    assert np.max(np.abs(v)) < 0.01


def test_a_resting_particle_moves_with_the_obstacle():
    x0 = jnp.array([[0.0, 0.0, 1.0 + D_REST]])

    def height(z):
        box = BoxObstacle(jnp.stack([0.0, 0.0, z]), [0.4, 0.4, 1.0])
        scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                         {"p": ad.Particles(x0, drag=0.0)}, obstacles={"box": box})
        return ad.simulate(scene, 0.5, 0.01, substeps=5, save_every=50)["p"].positions[-1, 0, 2]

    # a slow sag onto the new top: the derivative of the height is the box's, 1 (forward
    # mode: it compiles faster than the reverse pass)
    _, slope = jax.jvp(height, (jnp.float32(0.5),), (jnp.float32(1.0),))
    np.testing.assert_allclose(float(slope), 1.0, atol=0.02)


def test_a_lifting_box_carries_and_a_moving_belt_drags_what_rests_on_them():
    """Keyframed positions: the contact sees velocities relative to the solid. On a belt
    moving at u a particle at rest slips at friction's deceleration mu g until it moves
    with the belt, lagging u^2 / (2 mu g) behind it."""
    lift = BoxObstacle(ad.Track([0.0, 1.0], [[0.0, 0.0, 0.5], [0.0, 0.0, 0.7]]),
                       [0.4, 0.4, 1.0])
    u, mu = 0.5, float(CONTACT.friction)
    belt = BoxObstacle(ad.Track([0.0, 1.0], [[2.0, 0.0, 0.5], [2.0 + u, 0.0, 0.5]]),
                       [2.0, 0.4, 1.0])
    x0 = np.array([[0.0, 0.0, 1.0 + D_REST], [2.0, 0.0, 1.0 + D_REST]])
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"p": ad.Particles(x0, drag=0.0)},
                     obstacles={"lift": lift, "belt": belt})
    traj = ad.simulate(scene, 0.5, 0.01, substeps=stable_substeps(scene, 0.01), save_every=50)
    x, v = (np.asarray(a[-1], np.float64) for a in (traj["p"].positions,
                                                     traj["p"].velocities))
    np.testing.assert_allclose(x[0], [0.0, 0.0, 1.1 + D_REST], atol=2e-4)  # lifted 0.1 m
    np.testing.assert_allclose(v[:, :], [[0.0, 0.0, 0.2], [u, 0.0, 0.0]], atol=1e-3)
    np.testing.assert_allclose(x[1, 0], 2.0 + 0.5 * u - u**2 / (2 * mu * G), atol=1e-3)
    np.testing.assert_allclose(_sd(lift.at(0.5), [[0.0, 0.0, 2.0]]), [0.9], atol=1e-6)
    np.testing.assert_allclose(np.asarray(lift.velocity(0.5)), [0.0, 0.0, 0.2], atol=1e-6)


# ---------------------------------------------------------------- nothing passes through


SPEEDS = (1.0, 3.0, 10.0)
MESH_AT = np.array([10.0, 0.0, 0.0])  # the pyramid, well away from the bin


def _bin_shots(rng):
    th = rng.uniform(0, 2 * np.pi, 64)
    z = rng.uniform(0.1, 0.5, 64)
    radial = np.stack([np.cos(th), np.sin(th), 0 * th], -1)
    inner = np.stack([0.5 * np.cos(th), 0.5 * np.sin(th), z], -1)
    outer = np.stack([0.54 * np.cos(th), 0.54 * np.sin(th), z], -1)
    floor_top = np.stack([0.3 * np.cos(th), 0.3 * np.sin(th), 0.04 + 0 * th], -1)
    floor_under = floor_top * [1, 1, 0]
    up = np.array([[0.0, 0.0, 1.0]])
    return [fire(rng, 128, inner, -radial, SPEEDS, 1.3),  # from inside at the wall
            fire(rng, 128, outer, radial, SPEEDS, 1.3),  # from outside
            fire(rng, 64, floor_top, up, SPEEDS, 1.3),  # down onto the floor
            fire(rng, 64, floor_under, -up, SPEEDS, 1.3)]  # up at its underside


def _mesh_shots(rng, mesh):
    apex, corners = PYRAMID_V[4], PYRAMID_V[:4]
    ridges = 0.5 * (corners + apex)  # the middles of the sloping edges
    rims = 0.5 * (corners + np.roll(corners, -1, 0))  # the middles of the open base's edges
    faces = (corners + np.roll(corners, -1, 0) + apex) / 3
    targets = np.concatenate([apex[None], corners, ridges, rims, faces])
    normals = _normal(mesh, targets + [0.0, 0.0, 1e-3]).astype(float)
    normals[5:9] = ridges + [0.0, 0.0, 0.3]  # ridges from outside, away from the axis
    normals[5:9] /= np.linalg.norm(normals[5:9], axis=-1, keepdims=True)
    return [fire(rng, 192, targets, normals, SPEEDS, 1.3),  # from above / outside
            fire(rng, 192, targets, -normals, SPEEDS, 1.3)]  # from below / inside


@pytest.fixture(scope="module")
def fired():
    """384 particles fired at the bin and 384 at an open pyramid (moved to MESH_AT), in one
    simulation of 0.15 s with a frame every step, at the substeps the check chooses; the
    positions (F, N, 3) of each set, the pyramid's in its own frame."""
    rng = np.random.default_rng(1)
    mesh = MeshObstacle(PYRAMID_V, PYRAMID_F, thickness=0.04)
    at_bin, at_mesh = _bin_shots(rng), _mesh_shots(rng, mesh)
    x0 = np.concatenate([s[0] for s in at_bin] + [s[0] + MESH_AT for s in at_mesh])
    v0 = np.concatenate([s[1] for s in at_bin + at_mesh])
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"p": ad.Particles(x0, v0, drag=0.0)},
                     obstacles={"bin": BIN, "mesh": MeshObstacle(PYRAMID_V + MESH_AT, PYRAMID_F)})
    dt = 0.002
    traj = ad.simulate(scene, 0.15, dt, substeps=stable_substeps(scene, dt))
    x = np.asarray(traj["p"].positions, np.float64)
    return x[:, :384], x[:, 384:] - MESH_AT


def test_nothing_passes_through_a_bin_wall_or_floor_from_either_side(fired):
    x = fired[0]
    rho, height = np.hypot(x[..., 0], x[..., 1]), x[..., 2]
    side = rho < R_MID
    within = (height > 0.0) & (height < 0.6)
    wall_crossings = np.any((side[1:] != side[:-1]) & within[1:] & within[:-1], axis=0)
    below = height < 0.0  # the solid floor's mid-plane (it reaches 0.04 under the base)
    under = rho < 0.5
    floor_crossings = np.any((below[1:] != below[:-1]) & under[1:] & under[:-1], axis=0)
    assert int(np.sum(wall_crossings | floor_crossings)) == 0
    # and they did reach it: most were turned back (a particle's speed along the normal)
    assert np.mean(np.any(_sd(BIN, x.reshape(-1, 3)).reshape(x.shape[:2]) < 0.0, 0)) > 0.9


def test_bodies_sliding_on_the_ground_do_not_slip_under_a_bin_standing_on_it():
    """Pressed by gravity a little into the ground (about g / stiffness), points sliding at
    3 m/s at a bin standing on the ground meet its wall, below the base too: none ends under
    its floor or inside it."""
    angles = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    x0 = np.stack([0.8 * np.cos(angles), 0.8 * np.sin(angles), 0.0 * angles], -1)
    v0 = -3.0 * x0 / 0.8
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"p": ad.Particles(x0, v0, drag=0.0)}, ground=ad.Ground(),
                     obstacles={"bin": BIN})
    dt = 0.002
    traj = ad.simulate(scene, 0.2, dt, substeps=stable_substeps(scene, dt))
    x = np.asarray(traj["p"].positions, np.float64)
    assert np.min(x[..., 2]) < 0.0  # they were in the ground
    assert np.min(np.hypot(x[-1, :, 0], x[-1, :, 1])) > 0.5 + 0.04 - 0.005


def test_nothing_passes_through_an_open_meshs_faces_edges_and_corners(fired):
    x = fired[1]
    surface = 0.3 * (1.0 - 2.0 * np.maximum(np.abs(x[..., 0]), np.abs(x[..., 1])))
    above = x[..., 2] > surface
    over = np.maximum(np.abs(x[..., 0]), np.abs(x[..., 1])) < 0.5
    crossings = np.any((above[1:] != above[:-1]) & over[1:] & over[:-1], axis=0)
    assert int(np.sum(crossings)) == 0
    # and most did reach it (a grazing shot at a corner or a rim may pass beside it)
    mesh = MeshObstacle(PYRAMID_V, PYRAMID_F)
    assert np.mean(np.any(_sd(mesh, x.reshape(-1, 3)).reshape(x.shape[:2]) < 0.0, 0)) > 0.8


# ---------------------------------------------------------------- the scene and the check


def test_a_far_obstacle_adds_exact_zeros():
    """The step adds each obstacle's acceleration: exact zeros leave a trajectory bit for
    bit the same (and with no obstacles the step adds nothing)."""
    far = SphereObstacle([1e3, 0.0, 0.0], 1.0)
    x = tuple(jnp.asarray(c) for c in np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 0.2]]).T)
    a = eqx.filter_jit(far.accelerations)(x, (jnp.ones(2),) * 3, 1e-3)
    assert all(np.array_equal(np.asarray(c), np.zeros(2)) for c in a)


def test_a_refused_step_names_the_obstacle_that_limits_it():
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"p": ad.Particles([[0.0, 0.0, 1.0]])}, obstacles={"bin": BIN})
    with pytest.raises(ValueError, match=r"limited by obstacles\.bin contact 100%"):
        ad.simulate(scene, 0.1, 0.01)
    rates = ad.sim.stability_rates(scene)
    assert rates.parts[-1] == ("obstacles.bin contact", K, float(CONTACT.damping))


def test_obstacle_parameters_are_free_by_dotted_names():
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"p": ad.Particles([[0.0, 0.0, 1.0]])}, obstacles={"bin": BIN})
    free = ad.free(scene, "obstacles.bin.centre", "obstacles.bin.contact.friction")
    assert free.names == ("obstacles.bin.centre", "obstacles.bin.contact.friction")
    with pytest.raises(ValueError, match=r"obstacles\.bin\.radius"):
        ad.free(scene, "obstacles.bin.radiu")


@pytest.mark.parametrize("make, match", [
    (lambda: Bin([0, 0, 0], -1.0, 1.0), "Bin.radius must be positive"),
    (lambda: Bin([0, 0, 0], 1.0, 1.0, floor=1.0), "Bin.floor"),
    (lambda: Bin([0, 0], 1.0, 1.0), r"Bin.centre must have shape \(3,\)"),
    (lambda: Bin([0, 0, 0], 1.0, 1.0, shape="oval"), "Bin.shape must be 'round' or 'square'"),
    (lambda: BoxObstacle([0, 0, 0], [1, 1, 1], rounding=0.6), "BoxObstacle.rounding"),
    (lambda: BoxObstacle(ad.Track([0.0], [[0.0, 0.0]]), [1, 1, 1]),
     r"BoxObstacle.centre as a Track must have values of shape \(M, 3\)"),
    (lambda: CylinderObstacle([0, 0, 0], [0, 0, 0], 1.0), "CylinderObstacle.axis"),
    (lambda: MeshObstacle(TETRA_V, [[0, 1, 4]]), "MeshObstacle.faces must index"),
    (lambda: MeshObstacle(TETRA_V, [[0, 1, 1]]), r"MeshObstacle.faces\[0\] is a degenerate"),
    (lambda: MeshObstacle(TETRA_V, TETRA_F[:3], closed=True), "do not bound a volume"),
    (lambda: MeshObstacle(TETRA_V, TETRA_F, thickness=0.0), "MeshObstacle.thickness"),
    (lambda: Contact(stiffness=0.0), "Contact.stiffness must be positive"),
    (lambda: ad.Scene(ad.Flow(), {"p": ad.Particles([[0, 0, 0]])}, obstacles={"1x": BIN}),
     "obstacle names"),
    (lambda: ad.Scene(ad.Flow(), {"p": ad.Particles([[0, 0, 0]])},
                      obstacles={"b": ad.Box([0, 0, 0], [1, 1, 1])}),
     r"Scene.obstacles\['b'\] must be an obstacle"),
])
def test_bad_input_is_refused_by_name(make, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make()


def _every_kind():
    return {"wall": PlaneObstacle([0.0, 0.0, 0.1], [0.0, 1.0, 1.0]),
            "ball": SphereObstacle(ad.Track([0.0, 1.0], [[1.0, 1.0, 1.0], [1.0, 2.0, 1.0]]),
                                   0.3),
            "box": BoxObstacle([0.0, 0.0, 0.0], [1.0, 2.0, 3.0], 0.1),
            "post": CylinderObstacle([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.2),
            "bin": Bin([4.0, 0.0, 0.0], 0.5, 0.6, floor=0.03),
            "crate": Bin([6.0, 0.0, 0.0], 0.5, 0.6, shape="square"),
            "slide": MeshObstacle(PYRAMID_V, PYRAMID_F, contact=Contact(friction=0.2)),
            "tetra": MeshObstacle(TETRA_V, TETRA_F, closed=True)}


def test_scene_files_hold_every_kind_of_obstacle_and_read_back_exactly():
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"p": ad.Particles([[0.0, 0.0, 1.0]])}, obstacles=_every_kind())
    text = ad.io.dumps(ad.io.to_spec(scene, settings=ad.io.SolveSettings(t1=1.0, dt=0.01)))
    assert '[obstacles.bin]\nkind = "bin"' in text and "contact = { friction = 0.2 }" in text
    assert eqx.tree_equal(ad.io.loads(text).scene, scene)


def test_a_solved_obstacle_is_written_back():
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"p": ad.Particles([[0.0, 0.0, 1.0]])}, obstacles={"bin": BIN})
    problem = ad.io.from_spec(ad.io.to_spec(
        scene, free={"names": ["obstacles.bin.centre", "obstacles.bin.contact.friction"]},
        settings=ad.io.SolveSettings(t1=1.0, dt=0.01)))
    solved = eqx.tree_at(lambda s: (s.obstacles["bin"].centre,
                                    s.obstacles["bin"].contact.friction), problem.scene,
                         (jnp.array([1.0, 2.0, 0.0]), jnp.float32(0.25)))
    written = ad.io.with_solution(problem, solved)
    assert eqx.tree_equal(written.scene, solved)
    assert written.free is not None and written.free.names == problem.free.names


@pytest.mark.parametrize("table, match", [
    ('kind = "bin"\ncentre = [0.0, 0.0, 0.0]\nheight = 1.0',
     r"\[obstacles.it\] radius: missing"),
    ('kind = "bins"', r"kind: unknown obstacle \"bins\" \(did you mean 'bin'\?\)"),
    ('kind = "sphere"\ncentre = [0.0, 0.0, 0.0]\nradius = -1.0',
     r"\[obstacles.it\] radius: SphereObstacle.radius must be positive"),
    ('kind = "sphere"\ncentre = [0.0, 0.0, 0.0]\nradius = 1.0\ncontact = {stifness = 1.0}',
     r"contact.stifness: unknown key \(did you mean 'stiffness'\?\)"),
    ('kind = "mesh"\nvertices = [[0.0, 0.0, 0.0]]\nfaces = [[0.5, 0, 0]]',
     "faces: expected integer vertex indices"),
])
def test_bad_obstacle_tables_are_refused_by_file_table_and_key(table, match):
    text = ('[bodies.b]\nkind = "particles"\npositions = [[0.0, 0.0, 1.0]]\n'
            f"[obstacles.it]\n{table}\n[solve]\nt1 = 1.0\ndt = 0.5\n")
    with pytest.raises(ad.io.SceneFileError, match=match):
        ad.io.loads(text)


def test_the_scene_file_reference_lists_each_obstacle_kinds_keys():
    from aerodiff.io import _schema
    from tests.io.test_scene_file_reference import TABLES, check_default, check_table, defaults

    rows = TABLES["obstacles"]
    taken: dict[str, dict[str, object]] = {}
    for kind, cls in _schema.OBSTACLE_KINDS.items():
        for key, default in {"kind": inspect.Parameter.empty, **defaults(cls)}.items():
            named = {k.strip() for k in rows[key]["kinds"].split(",")}
            assert named == {"all"} or kind in named, f"obstacles: {key}: {kind} not named"
            taken.setdefault(key, {})[kind] = default
    assert set(rows) == set(taken)
    for key, by_kind in taken.items():
        if len({repr(d) for d in by_kind.values()}) == 1:  # one default: the cell says it
            check_default("obstacles", key, next(iter(by_kind.values())),
                          rows[key]["default"])
    check_table("contact", defaults(Contact))
