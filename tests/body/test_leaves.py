"""Leaves (eqs 7-10): triangle forces, springs, free fall, orientations, seeded variations."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.body.leaves import default_springs, quaternion_to_matrix

ALPHA_N, ALPHA_T = 1.5, 0.2


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    return np.asarray(quaternion_to_matrix(jnp.asarray(q, jnp.float32)), np.float64), q


# --- one triangle in a uniform flow (eq 9) -----------------------------------------------------
TRI = np.array([[0.0, 0.0, 0.0], [0.04, 0.0, 0.0], [0.01, 0.03, 0.0]])  # area 6e-4 m^2, +z normal
TRI_AREA = 6e-4
ROTATIONS = [np.eye(3), _rotation([1.0, 2.0, -0.5], 1.1)[0], _rotation([0.0, -1.0, 3.0], 2.5)[0]]


@pytest.fixture(scope="module", params=["paper", "plate"])
def triangles(request):
    """Three copies of one triangle, rotated; unequal vertex masses (the force splits in thirds)."""
    pos = np.stack([TRI @ r.T + [0.1 * i, 0.0, 1.0] for i, r in enumerate(ROTATIONS)])
    masses = np.array([[1e-4, 2e-4, 4e-4]] * 3)
    leaves = ad.Leaves(pos, [(0, 1, 2)], masses, normal_drag=ALPHA_N,
                       tangential_drag=ALPHA_T, normal_force=request.param)
    normals = np.stack([r[:, 2] for r in ROTATIONS])
    accelerate = jax.jit(lambda x, v, vf: leaves.accelerations(x, v, vf, jnp.zeros(3)))
    return leaves, normals, accelerate


def _total_force(leaves, accelerate, fluid, body=None):
    """Sum over vertices of m a (N), per leaf (L, 3), for fluid and body velocities (L, 3)."""
    x = jnp.moveaxis(jnp.asarray(leaves.positions), -1, 0)  # (3, L, V)
    body = np.zeros_like(fluid) if body is None else body
    v = jnp.asarray(np.broadcast_to(body.T[:, :, None], x.shape), jnp.float32)
    vf = jnp.asarray(np.broadcast_to(fluid.T[:, :, None], x.shape), jnp.float32)
    a = np.asarray(accelerate(x, v, vf), np.float64)  # (3, L, V)
    m = np.asarray(leaves.masses, np.float64)
    per_vertex = a * m[None]
    return per_vertex.sum(-1).T, per_vertex


def test_broadside_triangle_gets_alpha_n_a_v_abs_v(triangles):
    leaves, normals, accelerate = triangles
    speeds = np.array([2.0, -3.0, 0.7])
    fluid = normals * speeds[:, None]
    force, per_vertex = _total_force(leaves, accelerate, fluid)
    expected = ALPHA_N * TRI_AREA * np.abs(speeds)[:, None] * fluid
    np.testing.assert_allclose(force, expected, rtol=1e-5, atol=1e-5 * np.abs(expected).max())
    # distributed equally to the three vertices, whatever their masses
    np.testing.assert_allclose(per_vertex, np.repeat(per_vertex[..., :1], 3, -1), rtol=1e-5,
                               atol=1e-9)
    # the body moving through still air feels the opposite
    force_moving, _ = _total_force(leaves, accelerate, np.zeros_like(fluid), body=fluid)
    np.testing.assert_allclose(force_moving, -expected, rtol=1e-5,
                               atol=1e-5 * np.abs(expected).max())


def test_edge_on_triangle_gets_only_shear(triangles):
    leaves, normals, accelerate = triangles
    in_plane = np.stack([r[:, 0] * 2.0 + r[:, 1] * -1.0 for r in ROTATIONS])  # |v| = sqrt 5
    force, _ = _total_force(leaves, accelerate, in_plane)
    expected = ALPHA_T * TRI_AREA * in_plane
    np.testing.assert_allclose(force, expected, rtol=1e-5, atol=2e-5 * np.abs(expected).max())
    assert np.abs(np.sum(force * normals, -1)).max() < 1e-5 * np.abs(expected).max()


def test_oblique_flow_splits_normal_and_tangential(triangles):
    leaves, normals, accelerate = triangles
    fluid = np.array([[1.0, 2.0, 3.0], [-2.0, 0.5, 1.0], [0.3, -0.3, -4.0]])
    force, _ = _total_force(leaves, accelerate, fluid)
    vn = np.sum(fluid * normals, -1, keepdims=True)
    speed = (np.linalg.norm(fluid, axis=-1, keepdims=True) if leaves.normal_force == "paper"
             else np.abs(vn))
    expected = TRI_AREA * (ALPHA_N * speed * vn * normals + ALPHA_T * (fluid - vn * normals))
    np.testing.assert_allclose(force, expected, rtol=1e-5, atol=1e-5 * np.abs(expected).max())


def test_stability_rates_of_an_equilateral_triangle():
    """Three equal masses on three springs k: the breathing mode has omega^2 = 3 k / m."""
    s = 0.05
    tri = np.array([[0.0, 0.0, 0.0], [s, 0.0, 0.0], [s / 2, s * np.sqrt(3) / 2, 0.0]])
    k, c, m = 4.0, 2e-3, 3e-4
    leaves = ad.Leaves(tri[None], [(0, 1, 2)], m, stiffness=k, damping=c,
                       normal_drag=ALPHA_N, tangential_drag=ALPHA_T)
    area = np.sqrt(3) / 4 * s * s
    rates = leaves.stability_rates(0.0)
    np.testing.assert_allclose(rates.omega2, 3 * k / m, rtol=1e-6)
    np.testing.assert_allclose(rates.damping, 3 * c / m + area / 3 * ALPHA_T / m, rtol=1e-6)
    np.testing.assert_allclose(leaves.vertex_areas(), np.full((1, 3), area / 3), rtol=1e-6)


# --- a free leaf: springs conserve momentum and keep the shape ----------------------------------
def _template_leaves(positions, velocities=None, masses=None, **kwargs):
    _, tris = ad.leaf_template()
    if masses is None:  # uniform areal density: a third of each triangle's area per vertex
        va = ad.Leaves(positions, tris, 1.0).vertex_areas()
        masses = 1.4e-3 * va / va.sum(-1, keepdims=True)
    return ad.Leaves(positions, tris, masses, velocities=velocities, **kwargs)


@pytest.fixture(scope="module")
def spinning():
    verts, tris = ad.leaf_template()
    verts = np.asarray(verts)
    rest = ad.Leaves(verts[None], tris, 1.0).rest_lengths
    rng = np.random.default_rng(0)
    strain = rng.standard_normal((3, 3))
    strain = (strain + strain.T) / 2
    strain /= np.abs(np.linalg.eigvalsh(strain)).max()
    x = verts @ (np.eye(3) + 0.004 * strain).T  # at most 0.4 % strain
    probe = _template_leaves(x[None])
    m = np.asarray(probe.masses, np.float64)[0]
    com = (m[:, None] * x).sum(0) / m.sum()
    omega = 10.0 * np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])  # rad/s
    v = np.cross(omega, x - com) + np.array([0.3, 0.1, -0.2])
    # no aerodynamic coupling: springs alone, whose forces are internal and central
    leaves = _template_leaves(x[None], v[None], rest_lengths=rest, normal_drag=0.0,
                              tangential_drag=0.0)
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])), {"leaves": leaves},
                     gravity=[0.0, 0.0, 0.0])
    traj = ad.simulate(scene, t1=300 / 240, dt=1 / 240, save_every=10)
    return leaves, traj


def test_free_leaf_keeps_its_edge_lengths(spinning):
    leaves, traj = spinning
    p = np.asarray(traj["leaves"].positions, np.float64)[:, 0]
    sp = np.asarray(leaves.springs)
    lengths = np.linalg.norm(p[:, sp[:, 1]] - p[:, sp[:, 0]], axis=-1)
    strain = np.abs(lengths / np.asarray(leaves.rest_lengths)[0] - 1)
    assert strain.max() < 0.01
    assert strain.max() > 1e-4  # it did deform and oscillate


def test_free_leaf_conserves_linear_and_angular_momentum(spinning):
    """Pairwise central spring forces: sum m v is constant, and so is sum m x x v (symplectic
    Euler conserves angular momentum exactly for central forces)."""
    leaves, traj = spinning
    m = np.asarray(leaves.masses, np.float64)[0][None, :, None]
    p = np.asarray(traj["leaves"].positions, np.float64)[:, 0]
    v = np.asarray(traj["leaves"].velocities, np.float64)[:, 0]
    momentum = (m * v).sum(1)
    scale = (m * np.abs(v)).sum(1).max()
    assert np.abs(momentum - momentum[0]).max() < 1e-5 * scale
    angular = (m * np.cross(p, v)).sum(1)
    ang_scale = (m * np.linalg.norm(p, axis=-1, keepdims=True) * np.abs(v)).sum(1).max()
    assert np.abs(angular - angular[0]).max() < 1e-4 * ang_scale
    # the centre of mass moves uniformly
    com = np.asarray(traj["leaves"].centroids, np.float64)[:, 0]
    t = np.asarray(traj.times)[:, None]
    np.testing.assert_allclose(com, com[0] + t * momentum[0] / m.sum(), atol=1e-5)
    q = np.asarray(traj["leaves"].orientations)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-6)


# --- a flat leaf falling in still air onto the ground --------------------------------------------
@pytest.fixture(scope="module")
def falling():
    verts, _ = ad.leaf_template(dome=0.0)
    # uniform areal density: each vertex carries as much mass as area, so every vertex feels the
    # same acceleration and the leaf stays exactly flat (equal vertex masses would overload the
    # rim and, on these soft springs, fold the leaf)
    leaves = _template_leaves(np.asarray(verts)[None] + [0.0, 0.0, 2.0], normal_drag=ALPHA_N)
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])), {"leaves": leaves},
                     ground=ad.Ground())
    return leaves, ad.simulate(scene, t1=2.0, dt=1 / 240, save_every=6)


def test_flat_leaf_falls_at_flat_plate_speed_then_rests(falling):
    leaves, traj = falling
    mass = float(np.asarray(leaves.masses).sum())
    area = float(leaves.vertex_areas().sum())
    v_terminal = np.sqrt(mass * 9.81 / (ALPHA_N * area))
    t = np.asarray(traj.times)
    z = np.asarray(traj["leaves"].centroids)[:, 0, 2]
    vz = np.asarray(traj["leaves"].velocities)[:, 0, :, 2]
    # the quadratic drag law's closed form: v(t) = v_T tanh(g t / v_T) while in the air
    airborne = z > 0.05
    np.testing.assert_allclose(-vz[airborne].mean(-1), v_terminal * np.tanh(9.81 * t[airborne]
                               / v_terminal), rtol=0, atol=0.01 * v_terminal)
    assert abs(-vz[airborne][-1].mean() / v_terminal - 1) < 2e-3
    # flat throughout: all vertices at one height, falling alike
    zv = np.asarray(traj["leaves"].positions)[:, 0, :, 2]
    assert np.ptp(zv, axis=-1).max() < 1e-4
    # then on the ground, at rest, within the contact's sag (about g / stiffness)
    rest = t > 1.6
    assert np.abs(np.asarray(traj["leaves"].velocities)[rest]).max() < 1e-3
    assert np.abs(zv[rest]).max() < 2e-3
    # the penalty contact lets a landing at v_T sink at most v_T / omega (undamped bound)
    assert z.min() > -v_terminal / np.sqrt(float(ad.Ground().stiffness))
    # it fell straight down
    x = np.asarray(traj["leaves"].centroids)[:, 0, :2]
    assert np.abs(x - x[0]).max() < 1e-4


# --- orientations -------------------------------------------------------------------------------
def test_orientations_return_the_rotation():
    verts, _ = ad.leaf_template()
    verts = np.asarray(verts)
    rots = [_rotation([0.0, 0.0, 1.0], 0.0), _rotation([1.0, 0.0, 0.0], np.pi),
            _rotation([0.3, -1.0, 0.2], 2.0), _rotation([1.0, 1.0, 1.0], -0.7),
            _rotation([0.0, 1.0, 0.0], np.pi / 2)]
    pos = np.stack([verts @ r.T + [i, 0.5, 1.0] for i, (r, _) in enumerate(rots)])
    leaves = _template_leaves(pos)
    q = np.asarray(eqx.filter_jit(leaves.orientations)(leaves.positions), np.float64)
    expected = np.stack([qe for _, qe in rots])
    np.testing.assert_allclose(np.abs(np.sum(q * expected, -1)), 1.0, atol=1e-6)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-6)


# --- seeded random leaves -----------------------------------------------------------------------
REGION = ad.Box(lo=[-1.0, -0.5, 0.2], hi=[1.0, 0.5, 0.4])


def _random(key, **kw):
    return ad.Leaves.random(8, jax.random.key(key), REGION, **kw)


def test_random_leaves_are_seeded():
    a, b, c = _random(0), _random(0), _random(1)
    for name in ("positions", "masses", "stiffness", "rest_lengths"):
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))
        assert not np.allclose(np.asarray(getattr(a, name)), np.asarray(getattr(c, name)))


def test_random_leaves_respect_their_ranges():
    length, aspect, mass, dome = (0.05, 0.07), (0.6, 0.75), (1e-3, 2e-3), (0.02, 0.05)
    leaves = _random(3, length=length, aspect=aspect, mass=mass, dome=dome, stiffness=2.0,
                     stiffness_jitter=0.1)
    p = np.asarray(leaves.positions, np.float64)  # (L, 7, 3); tip 1, stem 4, sides 2 and 6
    along = p[:, 1] - p[:, 4]
    across = p[:, 2] - p[:, 6]
    lengths = np.linalg.norm(along, axis=-1)
    widths = np.linalg.norm(across, axis=-1)
    normal = np.cross(along, across)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    height = np.sum((p[:, 0] - p[:, 1]) * normal, -1)
    eps = 1e-5
    assert np.all((lengths >= length[0] - eps) & (lengths <= length[1] + eps))
    assert np.all((widths / lengths >= aspect[0] - eps) & (widths / lengths <= aspect[1] + eps))
    assert np.all((height / lengths >= dome[0] - eps) & (height / lengths <= dome[1] + eps))
    total = np.asarray(leaves.masses, np.float64).sum(-1)
    assert np.all((total >= mass[0] * (1 - eps)) & (total <= mass[1] * (1 + eps)))
    k = np.asarray(leaves.stiffness)
    assert np.all((k >= 2.0 * 0.9 - eps) & (k <= 2.0 * 1.1 + eps))
    assert np.ptp(lengths) > 0 and np.ptp(k) > 0
    assert np.all(np.asarray(REGION.contains(jnp.asarray(_centroids(leaves)))))
    # the masses jitter around uniform areal density: within +-25 % of the area shares
    va = leaves.vertex_areas()
    share = np.asarray(leaves.masses) / total[:, None] / (va / va.sum(-1, keepdims=True))
    assert share.min() > 0.75 / 1.25 - eps and share.max() < 1.25 / 0.75 + eps
    assert leaves.springs == default_springs(leaves.triangles)


def _centroids(leaves):
    m = np.asarray(leaves.masses, np.float64)[..., None]
    return (m * np.asarray(leaves.positions)).sum(1) / m.sum(1)


def test_flat_random_leaves_lie_face_up():
    leaves = _random(5, flat=True)
    q = eqx.filter_jit(leaves.orientations)(leaves.positions)
    rot = np.asarray(jax.jit(quaternion_to_matrix)(q))
    np.testing.assert_allclose(rot[:, :, 2], np.broadcast_to([0.0, 0.0, 1.0], (8, 3)), atol=1e-5)


# --- bad input ----------------------------------------------------------------------------------
def _ok():
    return {"positions": TRI[None], "triangles": [(0, 1, 2)], "masses": 1e-4}


@pytest.mark.parametrize(
    "change, exc, words",
    [
        ({"positions": TRI}, ValueError, "Leaves.positions"),
        ({"positions": np.zeros((0, 3, 3))}, ValueError, "Leaves.positions"),
        ({"positions": np.zeros((1, 3, 2))}, ValueError, "Leaves.positions"),
        ({"positions": TRI[None] * [1.0, 0.0, 0.0]}, ValueError, "degenerate"),
        ({"triangles": [(0, 1, 3)]}, ValueError, "Leaves.triangles"),
        ({"triangles": [(0, 1, -1)]}, ValueError, "Leaves.triangles"),
        ({"triangles": [(0, 1)]}, ValueError, "Leaves.triangles"),
        ({"triangles": []}, ValueError, "Leaves.triangles"),
        ({"triangles": [(0.0, 1.0, 2.0)]}, ValueError, "Leaves.triangles"),
        ({"masses": -1e-4}, ValueError, "Leaves.masses"),
        ({"masses": [1e-4, 1e-4]}, ValueError, "Leaves.masses"),
        ({"velocities": np.zeros((1, 2, 3))}, ValueError, "Leaves.velocities"),
        ({"normal_drag": -1.0}, ValueError, "Leaves.normal_drag"),
        ({"tangential_drag": -0.1}, ValueError, "Leaves.tangential_drag"),
        ({"stiffness": -1.0}, ValueError, "Leaves.stiffness"),
        ({"springs": [(0, 5)]}, ValueError, "Leaves.springs"),
        ({"normal_force": "flat"}, ValueError, "Leaves.normal_force"),
        ({"masses": "heavy"}, TypeError, "Leaves.masses"),
    ],
)
def test_bad_input(change, exc, words):
    with pytest.raises(exc, match=words):
        ad.Leaves(**(_ok() | change))


@pytest.mark.parametrize("kw, words", [({"n": 0}, "n must"), ({"n": 2.5}, "n must"),
                                       ({"n": 2, "length": (0.08, 0.06)}, "length"),
                                       ({"n": 2, "mass": (1e-3,)}, "mass")])
def test_bad_random_input(kw, words):
    with pytest.raises(ValueError, match=words):
        ad.Leaves.random(key=jax.random.key(0), region=REGION, **kw)
