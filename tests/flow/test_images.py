"""Ground images (aerodiff.flow.images): the wind a deflecting plane turns along itself.

Every kind and profile meets v . n = 0 on the plane; the images are the closed-form ones
(a source's and a roller's on the ground); the deflected field stays potential off the
plane; gradients match central differences; the simulator feels the images near the
ground only, and scenes without a deflecting plane run the flow itself.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.flow.images import Deflected, SphereDeflected, plane_image


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


# an oblique plane, so that every component takes part, and a frame along it
NORMAL = _unit([0.3, -0.2, 0.9])
POINT = np.array([0.1, 0.2, -0.3])
T1 = _unit(np.cross(NORMAL, [1.0, 0.0, 0.0]))
T2 = np.cross(NORMAL, T1)
UP = POINT + 0.7 * NORMAL  # where the singularities sit, 0.7 m into the fluid


def plane_points(n=64, seed=0, height=0.0, reach=2.0):
    """Points ``height`` m above the plane, within ``reach`` m of POINT along it, (n, 3)."""
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-reach, reach, (2, n, 1))
    return POINT + a * T1 + b * T2 + height * NORMAL


def groups(windowed=True):
    """Every kind x profile (lines parallel to the plane, along T1, T2 or both; one group
    perpendicular to it), keyframed groups and, with ``windowed``, windowed ones."""
    out = {"uniform": ad.Uniform(2.0 * T1 + 0.5 * T2 + 1.5 * NORMAL)}
    for profile in ("compact", "softened"):
        out[f"source_{profile}"] = ad.PointSource([UP, UP + 0.4 * T1], [1.0, -0.6],
                                                  profile=profile)
        out[f"doublet_{profile}"] = ad.PointDoublet([UP + 0.2 * T2], [[0.3, 0.2, -0.1]],
                                                    profile=profile)
    for profile in ("compact", "lamb_oseen", "softened"):
        out[f"line_source_{profile}"] = ad.LineSource([UP], 1.0, axis=T1, profile=profile)
        out[f"vortex_{profile}"] = ad.LineVortex([UP, UP + 0.3 * NORMAL], [2.0, -1.0],
                                                 axis=[T1, T2], profile=profile)
        out[f"spiral_{profile}"] = ad.SpiralVortex([UP], 1.5, -0.8, axis=T1 + T2,
                                                   profile=profile)
        out[f"line_doublet_{profile}"] = ad.LineDoublet([UP], [[0.1, 0.3, 0.2]], axis=T2,
                                                        profile=profile)
    # perpendicular lines pierce the plane, 3 m aside: their own image
    out["perpendicular"] = ad.SpiralVortex([POINT + 3 * T1], 2.0, -1.0, axis=NORMAL)
    out["keyframed"] = ad.PointSource(
        ad.Track([0.0, 1.0], [[UP], [UP + 0.3 * T1 + 0.2 * NORMAL]]),
        ad.Track([0.0, 1.0], [[1.0], [2.0]]))
    out["keyframed_roller"] = ad.LineVortex(
        ad.Track([0.0, 1.0], [[UP], [UP + 0.2 * NORMAL]]), 2.0,
        axis=ad.Track([0.0, 1.0], [T1, T2]))
    if windowed:
        window = ad.Window(ad.Sphere(UP, 0.8), falloff=0.5)
        out["windowed_source"] = ad.PointSource([UP], 1.0, window=window)
        out["windowed_vortex"] = ad.LineVortex([UP], 2.0, axis=T1, window=window)
        out["windowed_uniform"] = ad.Uniform([1.0, -2.0, 0.5], window=window)
    return out


def normal_errors(t=0.4, names=None):
    """{group: max |v . n| on the plane / max |v| there} of each group's deflected field
    (evaluated op by op: one compiled function per group would cost more)."""
    x = jnp.asarray(plane_points())
    n = jnp.asarray(NORMAL, x.dtype)
    out = {}
    for name, group in groups().items():
        if names is not None and name not in names:
            continue
        flow = ad.Flow(**{name: group})
        v = Deflected(flow, POINT, NORMAL)(x, t)
        scale = float(jnp.max(jnp.linalg.norm(flow(x, t), axis=-1)))
        out[name] = float(jnp.max(jnp.abs(v @ n))) / scale
    return out


def test_every_kind_and_profile_is_tangent_to_the_plane_in_float32():
    errors = normal_errors()
    assert len(errors) == 23
    worst = max(errors, key=errors.get)
    assert errors[worst] < 2e-6, (worst, errors[worst])


def test_the_images_by_kind_are_the_mirrored_fields():
    """plane_image's parameters (mirrored centres and axes, negated circulation, reflected
    moments) give the image that Deflected computes as R v(M x), at a time within the
    keyframes."""
    x = jnp.asarray(plane_points(height=0.5))
    t = 0.4
    for name, group in groups(windowed=False).items():
        flow = ad.Flow(**{name: group})
        image = plane_image(group, POINT, NORMAL, t)
        assert type(image) is type(group)
        expected = Deflected(flow, POINT, NORMAL)(x, t) - flow(x, t)
        np.testing.assert_allclose(image(x), expected, atol=1e-6, err_msg=name)


def test_a_source_above_the_ground_blows_along_it_with_the_closed_form_speed():
    """A source of q m^3/s at height h over a deflecting ground: on the ground the wind is
    radial, 2 q r / (4 pi (r^2 + h^2)^1.5) (source and image), and nothing goes down."""
    q, h = 1.0, 0.3
    flow = ad.Flow(s=ad.PointSource([[0.0, 0.0, h]], q, core_radius=0.01))
    scene = ad.Scene(flow, {"p": ad.Particles([[0.0, 0.0, 1.0]])},
                     ground=ad.Ground(deflect=True))
    r = np.linspace(0.05, 3.0, 40)
    x = np.stack([r * 0.6, r * 0.8, 0 * r], -1)
    v = np.asarray(scene.wind(x))
    assert float(np.asarray(flow(x))[:, 2].min()) < -0.5  # 0.51 m/s into the ground without
    np.testing.assert_allclose(v[:, 2], 0.0, atol=1e-7)
    speed = 2 * q * r / (4 * math.pi * (r * r + h * h) ** 1.5)
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), speed, rtol=5e-6)
    np.testing.assert_allclose(v[:, :2] / np.linalg.norm(v[:, :2], axis=-1, keepdims=True),
                               np.stack([0.6 + 0 * r, 0.8 + 0 * r], -1), atol=1e-6)


def test_a_roller_over_the_ground_and_its_image():
    """A horizontal vortex (axis +y, circulation b, height h) over the ground: on it the
    wind is along x, -b h / (pi (x^2 + h^2)) (the vortex and its counter-rotating image);
    a vertical vortex is its own image and keeps its field."""
    b, h = 3.0, 0.5
    roller = ad.LineVortex([[0.0, 0.0, h]], b, axis=[0.0, 1.0, 0.0])
    cyclone = ad.LineVortex([[2.0, 0.0, 0.0]], 4.0)
    wind = Deflected(ad.Flow(roller=roller, cyclone=cyclone), [0.0, 0.0, 0.0], vertical=True)
    xs = np.linspace(-3.0, -0.5, 30)
    x = np.stack([xs, 0.3 + 0 * xs, 0 * xs], -1)
    v = np.asarray(wind(x)) - np.asarray(cyclone(x))
    np.testing.assert_allclose(v[:, 0], -b * h / (math.pi * (xs * xs + h * h)), rtol=2e-6)
    np.testing.assert_allclose(v[:, 1:], 0.0, atol=1e-7)
    assert plane_image(cyclone, [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]).strength[0] == 0.0


def jacobians(field, x, t=0.0, eps=1e-5):
    """dv_i/dx_j (N, 3, 3) at points x (N, 3) by central differences, in one evaluation."""
    steps = eps * np.eye(3)
    probes = np.concatenate([x[:, None, :] + steps, x[:, None, :] - steps], axis=1)
    v = np.asarray(field(jnp.asarray(probes), t))  # (N, 6, 3)
    return (v[:, :3] - v[:, 3:]).transpose(0, 2, 1) / (2 * eps)


def test_in_float64_tangent_to_the_plane_and_potential_off_it(x64):
    """Point doublets, spirals (a source and a vortex in one), line doublets (compact
    cores), a uniform stream, perpendicular lines and a windowed vortex: |v . n| on the
    plane within 1e-14 of the speed there; the Jacobian at points 0.1 to 0.4 m above the
    plane, outside every core, symmetric and traceless (central differences: to their
    truncation error, about 1e-10)."""
    every = groups()
    flow = ad.Flow(**{name: every[name] for name in (
        "uniform", "doublet_compact", "spiral_compact", "line_doublet_compact",
        "perpendicular")})
    wind = Deflected(flow, POINT, NORMAL)
    windowed = ad.Flow(w=every["windowed_vortex"])
    on = plane_points(48)
    rng = np.random.default_rng(2)
    off = plane_points(16, seed=3) + rng.uniform(0.1, 0.4, (16, 1)) * NORMAL
    eps = 1e-5
    steps = eps * np.eye(3)
    probes = np.concatenate([off[:, None, :] + steps, off[:, None, :] - steps], 1).reshape(-1, 3)
    # one evaluation per field, of every point at once (op by op, each shape compiles anew)
    x = jnp.asarray(np.concatenate([on, probes]))
    for field, free in ((Deflected(windowed, POINT, NORMAL), windowed), (wind, flow)):
        v, v_free = np.asarray(field(x)), np.asarray(free(x))
        speed = np.max(np.linalg.norm(v_free[:48], axis=-1))
        assert np.max(np.abs(v[:48] @ NORMAL)) < 1e-14 * speed
    jacs = []
    for values in (v, v_free):  # the last pair: the deflected flow and the flow
        pm = values[48:].reshape(16, 6, 3)
        jacs.append((pm[:, :3] - pm[:, 3:]).transpose(0, 2, 1) / (2 * eps))
    jac, free_jac = jacs
    scale = np.max(np.abs(jac))
    for j in (jac, free_jac):  # the unbounded field is as symmetric and traceless
        assert np.max(np.abs(np.trace(j, axis1=1, axis2=2))) < 1e-8 * scale
        assert np.max(np.abs(j - j.transpose(0, 2, 1))) < 1e-8 * scale
    # and the images are really there: the field differs from the unbounded one
    assert np.max(np.abs(jac - free_jac)) > 0.1


def test_gradients_match_central_differences(x64):
    """d/d(strength, centre, core radius, ground height) of the deflected roller's wind at a
    few points, against float64 central differences."""
    x = jnp.asarray([[0.3, 0.0, 0.1], [-0.4, 0.2, 0.05], [1.0, -0.3, 0.6]])

    def loss(p):
        roller = ad.LineVortex(p[None, 1:4], p[0], axis=[0.0, 1.0, 0.0], core_radius=p[4])
        wind = Deflected(ad.Flow(roller=roller), jnp.stack([0.0, 0.0, p[5]]), vertical=True)
        return jnp.sum(jnp.sin(3.0 * wind(x)))

    loss = jax.jit(loss)
    p = jnp.asarray([2.0, 0.1, 0.0, 0.5, 0.2, -0.05])
    grad = np.asarray(jax.jit(jax.grad(loss))(p))
    eps = 1e-6
    fd = np.array([(loss(p.at[i].add(eps)) - loss(p.at[i].add(-eps))) / (2 * eps)
                   for i in range(p.shape[0])])
    assert np.all(np.isfinite(grad))
    np.testing.assert_allclose(grad, fd, rtol=1e-7, atol=1e-9)
    assert abs(grad[5]) > 1e-3  # the ground's height moves the wind


def test_bounds_hold_for_the_deflected_field():
    """speed_bound and gradient_bound bound the deflected field, cores and images included
    (the simulator's stability check reads them)."""
    every = groups()
    flow = ad.Flow(**{name: every[name] for name in ("source_compact", "vortex_compact",
                                                     "windowed_vortex")})
    wind = Deflected(flow, POINT, NORMAL)
    x = np.concatenate([plane_points(16, seed=4, height=h) for h in (0.0, 0.68, 0.72, 1.0)])
    speed = float(jnp.max(jnp.linalg.norm(wind(jnp.asarray(x), 0.3), axis=-1)))
    gradient = float(np.max(np.linalg.norm(jacobians(wind, x, 0.3, eps=1e-4), ord=2,
                                           axis=(1, 2))))
    assert speed <= wind.speed_bound() and gradient <= wind.gradient_bound()
    assert wind.speed_bound() > flow.speed_bound()  # the images count


def test_a_moving_plane_pushes_the_wind_with_it():
    """A plane whose point is a Track moving along its normal at u: v . n = u on it."""
    track = ad.Track([0.0, 2.0], [POINT, POINT + 0.5 * NORMAL])  # 0.25 m/s
    plane = ad.PlaneObstacle(track, NORMAL, deflect=True)
    flow = ad.Flow(s=ad.PointSource([UP + 0.8 * NORMAL], 1.0), w=ad.Uniform(T1))
    wind = flow.deflected({"plane": plane})
    assert isinstance(wind, Deflected)
    x = jnp.asarray(plane_points(16) + 0.25 * NORMAL)  # where the plane is at t = 1
    np.testing.assert_allclose(np.asarray(wind(x, 1.0)) @ NORMAL, 0.25, atol=1e-6)
    assert wind.speed_bound() >= flow.speed_bound() + 0.25


def test_what_cannot_be_mirrored_is_named():
    plane = {"ground": ad.PlaneObstacle(POINT, NORMAL, deflect=True)}
    oblique = ad.Flow(roller=ad.LineVortex([UP], 1.0, axis=T1 + NORMAL))
    with pytest.raises(ValueError, match="45 degrees with the deflecting plane"):
        oblique.deflected(plane)
    below = ad.Flow(s=ad.PointSource([POINT - 0.2 * NORMAL], 1.0))
    with pytest.raises(ValueError, match=r"flow.s.centre\[0\] is 0.2 m below"):
        below.deflected(plane)
    two = {**plane, "wall": ad.PlaneObstacle([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], deflect=True)}
    with pytest.raises(ValueError, match="one deflecting plane is supported"):
        ad.Flow(w=ad.Uniform(T1)).deflected(two)
    with pytest.raises(ValueError, match="one deflecting plane"):
        ad.Scene(ad.Flow(w=ad.Uniform([1.0, 0, 0])), {"p": ad.Particles([[0.0, 0, 1]])},
                 ground=ad.Ground(deflect=True),
                 obstacles={"floor": ad.PlaneObstacle([0.0, 0, 0], deflect=True)})
    with pytest.raises(ValueError, match="below the deflecting plane"):
        ad.Scene(ad.Flow(s=ad.PointSource([[0.0, 0, -1]], 1.0)), {"p": ad.Particles([[0.0, 0, 1]])},
                 ground=ad.Ground(deflect=True))
    with pytest.raises(TypeError, match="windowed"):
        plane_image(groups()["windowed_source"], POINT, NORMAL)
    with pytest.raises(TypeError, match=r"Ground\.deflect must be True or False"):
        ad.Ground(deflect=1)  # type: ignore[arg-type]


def test_the_simulator_feels_the_images_near_the_ground_only():
    """Particles in a source's wind with a deflecting ground and without: near the ground
    they go other ways (the image blows them along it), 3 m up nearly the same; a scene
    without a deflecting plane runs its flow itself (the same program, bit for bit)."""
    flow = ad.Flow(s=ad.PointSource([[0.0, 0.0, 0.3]], 1.0, core_radius=0.1))
    bodies = {"p": ad.Particles([[0.3, 0.0, 0.05], [-0.2, 0.2, 0.05], [0.3, 0.0, 3.0]])}
    plain = ad.Scene(flow, bodies, ground=ad.Ground())
    assert plain.wind is plain.flow
    beside = ad.Scene(flow, bodies, obstacles={"floor": ad.PlaneObstacle([0.0, 0, -1.0])})
    assert beside.wind is beside.flow
    deflected = ad.Scene(flow, bodies, ground=ad.Ground(deflect=True))
    a = ad.simulate(plain, 0.2, 0.005)["p"].positions[-1]
    b = ad.simulate(deflected, 0.2, 0.005)["p"].positions[-1]
    moved = np.linalg.norm(np.asarray(a - b), axis=-1)
    assert moved[:2].min() > 10 * moved[2] and moved[:2].min() > 0.01


def test_scene_files_keep_the_deflection():
    """``deflect = true`` on a [ground], a plane or a sphere reads back as written; an
    undeflecting one writes no key."""
    flow, bodies = ad.Flow(w=ad.Uniform([1.0, 0.0, 0.0])), {"p": ad.Particles([[0.0, 0, 1]])}
    settings = ad.io.SolveSettings(t1=1.0, dt=0.01)
    def wall(deflect):
        return {"wall": ad.PlaneObstacle([5.0, 0, 0], [-1.0, 0, 0], deflect=deflect)}

    ball = {"ball": ad.SphereObstacle([0.0, 0.0, 3.0], 0.5, deflect=True)}
    for ground, obstacles in ((ad.Ground(deflect=True), wall(False)), (ad.Ground(), wall(True)),
                              (ad.Ground(), {**wall(False), **ball})):
        scene = ad.Scene(flow, bodies, ground=ground, obstacles=obstacles)
        text = ad.io.dumps(ad.io.to_spec(scene, settings=settings))
        assert text.count("deflect = true") == 1
        back = ad.io.loads(text).scene
        assert eqx.tree_equal(back, scene) and isinstance(back.wind, Deflected | SphereDeflected)


SPHERE_CENTRE, SPHERE_RADIUS = np.array([0.5, -0.2, 1.0]), 0.6


def sphere_flow():
    """A uniform stream and a source and a sink outside the sphere."""
    o = SPHERE_CENTRE
    return ad.Flow(w=ad.Uniform([2.0, 0.5, -0.3]),
                   s=ad.PointSource([o + [1.0, 0.3, 0.2], o + [-0.2, -0.9, 0.4]], [1.5, -0.7]))


def sphere_points(n=64, seed=5):
    dirs = np.random.default_rng(seed).normal(size=(n, 3))
    return dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_a_sphere_turns_a_stream_and_sources_around_it(dtype):
    """Weiss's images: v . n = 0 on the sphere (to 1e-6 of the speed in float32, 1e-14 in
    float64), the flow unchanged far away, finite inside (to the centre) with finite
    gradients, and within the bounds."""
    with jax.enable_x64(dtype == "float64"):
        flow = sphere_flow()
        scene = ad.Scene(flow, {"p": ad.Particles([[0.0, 0, 3.0]])}, obstacles={
            "ball": ad.SphereObstacle(SPHERE_CENTRE, SPHERE_RADIUS, deflect=True)})
        wind = scene.wind
        assert isinstance(wind, SphereDeflected)
        dirs = sphere_points()
        depth = np.random.default_rng(6).uniform(0.0, 1.0, (64, 1))
        x = SPHERE_CENTRE + np.concatenate([SPHERE_RADIUS * dirs, 60.0 * dirs,
                                            SPHERE_RADIUS * depth * dirs, 0 * dirs[:1]])
        v, v_free = np.asarray(wind(jnp.asarray(x))), np.asarray(flow(jnp.asarray(x)))
        surface = np.max(np.linalg.norm(v_free[:64], axis=-1))
        tolerance = 1e-6 if dtype == "float32" else 1e-14
        assert np.max(np.abs(np.sum(v[:64] * dirs, -1))) < tolerance * surface
        assert np.max(np.abs(v[64:128] - v_free[64:128])) < 1e-5  # a doublet's 1/r^3 at 100 a
        assert np.all(np.isfinite(v)) and np.max(np.linalg.norm(v, axis=-1)) <= wind.speed_bound()
        if dtype == "float32":  # finite derivatives inside, to the centre
            grad = jax.jit(jax.grad(lambda p: jnp.sum(wind(p))))(jnp.asarray(x[128:]))
            assert np.all(np.isfinite(np.asarray(grad)))


def test_a_sphere_keeps_the_wind_potential_outside_it(x64):
    """Central differences of the sphere-deflected wind 5 % to 2 radii off the surface:
    symmetric, traceless Jacobians (to their truncation error)."""
    wind = SphereDeflected(sphere_flow(), SPHERE_CENTRE, SPHERE_RADIUS)
    dirs = sphere_points(16, seed=7)
    x = SPHERE_CENTRE + np.random.default_rng(8).uniform(1.05, 2.0, (16, 1)) * SPHERE_RADIUS * dirs
    jac = jacobians(wind, x)
    scale = np.max(np.abs(jac))
    assert np.max(np.abs(np.trace(jac, axis1=1, axis2=2))) < 1e-7 * scale
    assert np.max(np.abs(jac - jac.transpose(0, 2, 1))) < 1e-7 * scale


def test_what_the_sphere_theorem_cannot_take_goes_to_point_sources_and_is_named():
    """SphereDeflected refuses by name; a deflecting sphere then takes the desingularised
    sources of aerodiff.flow.deflection (a primitive inside the sphere is refused)."""
    from aerodiff.flow.deflection import ObstacleDeflected

    centre, radius = SPHERE_CENTRE, SPHERE_RADIUS
    with pytest.raises(ValueError, match="no image in a sphere for a LineVortex"):
        SphereDeflected(ad.Flow(v=ad.LineVortex([[3.0, 0, 0]], 1.0)), centre, radius)
    with pytest.raises(ValueError, match="windowed"):
        SphereDeflected(ad.Flow(w=ad.Uniform([1.0, 0, 0], window=ad.Window(
            ad.Sphere([0.0, 0, 0], 1.0)))), centre, radius)
    with pytest.raises(ValueError, match="within its core radius of the deflecting sphere"):
        SphereDeflected(ad.Flow(s=ad.PointSource([centre + [0.62, 0, 0]], 1.0)), centre, radius)
    ball = {"ball": ad.SphereObstacle(centre, radius, deflect=True)}
    vortex = ad.Flow(v=ad.LineVortex([[3.0, 0, 0]], 1.0))
    assert isinstance(vortex.deflected(ball), ObstacleDeflected)
    with pytest.raises(ValueError, match=r"flow.s.centre\[0\] .* inside obstacles.ball"):
        ad.Flow(s=ad.PointSource([centre + [0.1, 0, 0]], 1.0)).deflected(ball)


def test_a_windowed_updraft_is_mirrored_with_its_window():
    """An updraft in a box standing on a deflecting ground: no vertical speed at the ground,
    unchanged beyond the mirrored window's reach (a local feature stays local, where an
    unwindowed stream would lose its normal part everywhere)."""
    window = ad.Window(ad.Box([-1.0, -1.0, 0.0], [1.0, 1.0, 3.0]), falloff=0.5)
    flow = ad.Flow(up=ad.Uniform([0.0, 0.0, 2.0], window=window))
    wind = Deflected(flow, [0.0, 0.0, 0.0], vertical=True)
    z = np.array([0.0, 0.25, 0.5, 1.0, 2.0])
    x = np.stack([0 * z + 0.3, 0 * z - 0.2, z], -1)
    v = np.asarray(wind(x))
    np.testing.assert_allclose(v[0], 0.0, atol=1e-7)
    assert 0.0 < v[1, 2] < 2.0
    np.testing.assert_allclose(v[2:], np.asarray(flow(x))[2:], atol=1e-7)
