"""Wind around deflecting obstacles: the joint panel system (aerodiff.flow.deflection).

Closed forms: no flow through the surfaces (at the collocation points, to the solve's
rounding), none through a deflecting ground (exactly, by symmetry), a moving surface's
normal velocity its own, a sink inside a bin fed through the mouth (its whole flux).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.flow.deflection import ObstacleDeflected
from aerodiff.sim import max_stable_dt, stability_rates

SINK = -1.0


def _flow(**extra):
    return ad.Flow(wind=ad.Uniform([2.0, 0.0, 0.0]), **extra)


@eqx.filter_jit
def _normal_speed(field, t=0.0):
    """v . n (F,) at the collocation points (F, 3), their normals (F, 3), at time t."""
    field = field.at(t)
    c, n = field.collocation(t)
    return jnp.sum(field(c, t) * n, -1), c, n


@pytest.fixture(scope="module")
def bin_on_ground():
    flow = _flow(sink=ad.PointSource(centre=[[0.0, 0.0, 0.5]], strength=[SINK],
                                     core_radius=0.05))
    bin_ = ad.Bin(centre=[0.0, 0.0, 0.0], radius=0.35, height=0.8, deflect=True)
    return flow.deflected({"bin": bin_}, ground=ad.Ground(deflect=True))


def test_a_bin_on_the_ground_lets_no_air_through_its_wall_or_the_ground(bin_on_ground):
    field = bin_on_ground
    assert isinstance(field, ObstacleDeflected) and field.mirror is not None
    vn, _, _ = _normal_speed(field)
    assert float(jnp.max(jnp.abs(vn))) < 1e-4 * 2.0
    rng = np.random.default_rng(0)
    ground = jnp.asarray(rng.uniform([-2, -2, 0], [2, 2, 0], (400, 3)), jnp.float32)
    assert float(jnp.max(jnp.abs(field(ground)[:, 2]))) == 0.0
    # the sink's whole flux comes in through the mouth: across the cavity above the sink
    # (a grid over the disk 10 cm below the rim, out to the wall's mid-surface, where the
    # doublet sheet stands)
    middle = 0.35 + 0.02
    xs = np.linspace(-middle, middle, 90)
    gx, gy = np.meshgrid(xs, xs)
    inside = gx**2 + gy**2 < middle**2
    disk = np.stack([gx[inside], gy[inside], np.full(inside.sum(), 0.7)], -1)
    flux = -float(jnp.sum(field(jnp.asarray(disk, jnp.float32))[:, 2])) * (xs[1] - xs[0])**2
    assert flux == pytest.approx(-SINK, rel=0.1)
    # without the deflecting bin, most of it would come from the sides and below
    free = -float(jnp.sum(_flow(sink=ad.PointSource(centre=[[0.0, 0.0, 0.5]], strength=[SINK],
                                                     core_radius=0.05))(
        jnp.asarray(disk, jnp.float32))[:, 2])) * (xs[1] - xs[0])**2
    assert free < 0.5 * -SINK


def test_two_obstacles_deflect_each_other_and_far_away_the_wind_is_unchanged():
    box = ad.BoxObstacle(centre=[0.0, 0.0, 0.0], size=[0.6, 0.6, 0.6], deflect=True,
                         panel_size=0.3)
    ball = ad.SphereObstacle(centre=[1.0, 0.0, 0.0], radius=0.3, deflect=True, panel_size=0.3)
    flow = _flow(swirl=ad.LineVortex(centre=[[0.5, 1.0, 0.0]], strength=[1.0]))
    field = flow.deflected({"box": box, "ball": ball})
    assert isinstance(field, ObstacleDeflected) and len(field.surfaces) == 2
    vn, _, _ = _normal_speed(field)
    assert float(jnp.max(jnp.abs(vn))) < 1e-4 * 2.0
    far = jnp.array([[40.0, 0.0, 0.0], [0.0, 0.0, 40.0]])
    assert np.allclose(field(far), flow(far), atol=2e-4)


def test_a_sphere_alone_in_a_uniform_wind_keeps_the_sphere_theorem():
    ball = ad.SphereObstacle(centre=[0.0, 0.0, 0.0], radius=0.5, deflect=True)
    assert isinstance(_flow().deflected([ball]), ad.SphereDeflected)
    # a vortex is not covered by the theorem here: the panels take over
    vortex = _flow(swirl=ad.LineVortex(centre=[[2.0, 0.0, 0.0]], strength=[1.0]))
    assert isinstance(vortex.deflected([ball]), ObstacleDeflected)


def test_a_moving_surface_carries_its_own_normal_velocity():
    track = ad.Track(times=[0.0, 2.0], values=[[0.0, 0.0, 0.0], [2.0, 1.0, 0.0]],
                     interpolation="linear")
    box = ad.BoxObstacle(centre=track, size=[0.5, 0.5, 0.5], deflect=True, panel_size=0.5)
    field = _flow().deflected([box])
    assert field.moving and field.fixed_matrix and not field.steady
    for t in (0.5, 1.5):
        vn, _, n = _normal_speed(field, jnp.asarray(t))
        assert np.allclose(vn, n @ jnp.array([1.0, 0.5, 0.0]), atol=2e-4)
    # carried by a turning rig: the surface's velocity is the rig's material velocity
    rig = ad.Rig(position=[1.0, 0.0, 0.0],
                 heading=ad.Track(times=[0.0, 1.0], values=[0.0, 1.0], interpolation="linear"),
                 carries=("obstacles.box",))
    still = ad.BoxObstacle(centre=[0.5, 0.0, 0.0], size=[0.4, 0.4, 0.4], deflect=True,
                           panel_size=0.4)
    field = _flow().deflected({"box": still}, rigs={"cart": rig})
    vn, c, n = _normal_speed(field, jnp.asarray(0.5))
    material = jnp.stack(rig.point_velocity((c[:, 0], c[:, 1], c[:, 2]), 0.5), -1)
    assert np.allclose(vn, jnp.sum(material * n, -1), atol=2e-4)


def test_bad_deflections_are_refused_by_name():
    ground = ad.Ground(deflect=True)
    sunk = ad.BoxObstacle(centre=[0.0, 0.0, 0.1], size=[0.5, 0.5, 0.5], deflect=True)
    dust = {"dust": ad.Particles(np.array([[0.0, 0.0, 2.0]]))}
    with pytest.raises(ValueError, match=r"obstacles.box reaches .* below the deflecting plane"):
        ad.Scene(flow=_flow(), bodies=dust, ground=ground, obstacles={"box": sunk})
    plane = ad.PlaneObstacle(point=[0.0, 0.0, 2.0], normal=[0.0, 0.0, -1.0], deflect=True)
    with pytest.raises(ValueError, match=r"the ground and obstacles.roof both deflect"):
        ad.Scene(flow=_flow(), bodies=dust, ground=ground, obstacles={"roof": plane})
    with pytest.raises(ValueError, match=r"BoxObstacle.panel_size .* pass deflect=True"):
        ad.BoxObstacle(centre=[0.0, 0.0, 1.0], size=[1.0, 1.0, 1.0], panel_size=0.1)
    with pytest.raises(ValueError, match=r"Bin.panel_size must be a positive length"):
        ad.Bin(centre=[0.0, 0.0, 0.0], radius=0.3, height=0.8, deflect=True, panel_size=-1.0)


def test_an_open_sheet_deflects_with_doublet_panels():
    plate = ad.MeshObstacle(*_plate(), deflect=True)
    field = _flow().deflected([plate])
    assert field.surfaces[0].kind == "sheet"
    vn, _, _ = _normal_speed(field)
    assert float(jnp.max(jnp.abs(vn))) < 1e-4 * 2.0
    # the plate stalls the wind right behind it
    assert float(field(jnp.array([[0.05, 0.0, 1.0]]))[0, 0]) < 1.0


def test_the_simulator_feels_the_deflected_wind_and_its_gradient_is_finite():
    # a ball of point sources (a far vortex keeps Weiss's theorem out) ahead of two grains
    ball = ad.SphereObstacle(centre=[1.0, 0.0, 0.5], radius=0.25, deflect=True,
                             panel_size=0.3)
    bodies = {"dust": ad.Particles(np.array([[0.0, 0.0, 0.5], [0.0, 0.6, 0.5]]), drag=0.02)}
    far = ad.LineVortex(centre=[[1.0, 5.0, 0.0]], strength=[0.1])

    def scene_of(speed):
        flow = ad.Flow(wind=ad.Uniform(jnp.stack([speed, 0.0, 0.0])), far=far)
        return ad.Scene(flow=flow, bodies=bodies, obstacles={"ball": ball},
                        gravity=[0.0, 0.0, 0.0])

    scene = scene_of(jnp.asarray(2.0))
    assert isinstance(scene.wind, ObstacleDeflected)
    # the stability check sees the sources' speed and gradient
    assert scene.wind.gradient_bound() > scene.flow.gradient_bound()
    assert max_stable_dt(stability_rates(scene)) >= 0.01 / 4

    def x_end(speed):
        final = ad.simulate(scene_of(speed), t1=0.4, dt=0.01, substeps=4,
                            check_stability=False).bodies["dust"].positions[-1]
        return final[1, 0], final

    grad, final = jax.grad(x_end, has_aux=True)(jnp.asarray(2.0))
    ahead, beside = np.asarray(final)
    # the grain on the axis is slowed by the stagnating wind ahead of the ball; the other
    # is not
    assert ahead[0] < beside[0] - 0.02
    assert np.isfinite(float(grad)) and float(grad) > 0


def _plate(z=1.0):
    """A 1 m square plate across the wind at height z: 2 x 2 squares of two triangles."""
    s = np.linspace(-0.5, 0.5, 3)
    gy, gz = np.meshgrid(s, s, indexing="ij")
    vertices = np.stack([np.zeros(9), gy.ravel(), z + gz.ravel()], -1)
    faces = []
    for i in range(2):
        for j in range(2):
            a, b, c, d = 3 * i + j, 3 * (i + 1) + j, 3 * (i + 1) + j + 1, 3 * i + j + 1
            faces += [[a, b, c], [a, c, d]]
    return vertices, faces


def test_gradients_in_the_obstacles_and_the_flow_match_central_differences(x64):
    """Through the solve and the point-source and sheet kernels (the source panels' are
    checked in test_panels.py), in float64."""
    x = jnp.array([[0.9, 0.2, 1.4], [0.3, 0.7, 0.6]])
    vertices, faces = _plate()
    # counted from the sizes they are made with; a solve sets the values later
    ball = ad.SphereObstacle(centre=[1.5, 0.0, 1.0], radius=0.3, deflect=True, panel_size=0.3)
    plate = ad.MeshObstacle(vertices, faces, deflect=True)

    @jax.jit
    def speed(params):
        radius, lift, wind = params
        obstacles = {"ball": eqx.tree_at(lambda b: b.radius, ball, radius),
                     "plate": eqx.tree_at(lambda m: m.vertices, plate,
                                          plate.vertices.at[4, 0].add(lift))}
        field = ad.Flow(wind=ad.Uniform(jnp.stack([wind, 0.3 * wind, 0.0]))).deflected(
            obstacles)
        return jnp.sum(field(x) ** 2)

    p = jnp.array([0.3, 0.1, 2.0])
    grad = jax.jit(jax.grad(speed))(p)
    eps = 1e-6
    for i in range(p.shape[0]):
        e = jnp.zeros_like(p).at[i].set(eps)
        fd = (speed(p + e) - speed(p - e)) / (2 * eps)
        assert float(grad[i]) == pytest.approx(float(fd), rel=1e-5, abs=1e-8)
    # off the surfaces (beyond the sheet's Lamb-Oseen cores) a potential flow: divergence-
    # and curl-free
    wind = ad.Flow(wind=ad.Uniform([2.0, 0.6, 0.0]))
    for obstacles, far in (({"ball": ball}, x), ({"plate": plate}, jnp.array([[4.0, 1.0, 2.0]]))):
        field = wind.deflected(obstacles)
        jac = np.asarray(jax.jit(jax.vmap(jax.jacfwd(lambda y, f=field: f(y[None])[0])))(far))
        scale = float(np.max(np.abs(jac)))
        assert np.max(np.abs(np.trace(jac, axis1=1, axis2=2))) < 1e-9 * scale
        curl = np.max(np.abs(jac - np.swapaxes(jac, 1, 2)))
        assert curl < 1e-9 * scale, (list(obstacles), curl / scale)


def test_scene_files_keep_deflect_and_panel_size_and_streamlines_draw_the_scenes_wind():
    import matplotlib

    matplotlib.use("Agg")
    box = ad.BoxObstacle(centre=[0.0, 0.0, 0.5], size=[0.8, 0.5, 1.0], deflect=True,
                         panel_size=0.5)
    scene = ad.Scene(flow=_flow(), bodies={"p": ad.Particles(np.array([[-1.0, 0.0, 0.5]]))},
                     obstacles={"box": box})
    spec = ad.io.to_spec(scene, settings={"t1": 1.0, "dt": 0.01})
    back = ad.io.loads(ad.io.dumps(spec)).scene
    assert back.obstacles["box"].deflect and back.obstacles["box"].panel_size == 0.5
    ax = ad.plot.streamlines(scene.wind, (np.array([0.0, 0.0, 0.5]), [1.0, 0, 0], [0, 1.0, 0]),
                             extent=(-2.0, 2.0, -1.0, 1.0), resolution=48, stagnation=False)
    assert ax.findobj(lambda a: a.get_gid() == "streamlines")


def test_an_infinite_post_deflects_by_the_circle_theorem_over_the_ground():
    """Exact: no normal velocity on the post, 2 U at its sides in a cross wind, nothing
    through the ground, the axial part of the wind untouched."""
    post = ad.CylinderObstacle(centre=[0.0, 0.0, 0.0], axis=[0.0, 0.0, 1.0], radius=0.5,
                               deflect=True, capped=False)
    flow = ad.Flow(wind=ad.Uniform([2.0, 0.0, 0.7]),
                   swirl=ad.LineVortex(centre=[[0.0, 2.0, 0.0]], strength=[1.5],
                                       core_radius=0.2))
    field = flow.deflected({"post": post}, ground=ad.Ground(deflect=True))
    assert isinstance(field, ad.CircleDeflected)
    theta = np.linspace(0.0, 2 * np.pi, 64)
    ring = np.stack([0.5 * np.cos(theta), 0.5 * np.sin(theta), np.linspace(0.0, 3.0, 64)], -1)
    v = np.asarray(field(jnp.asarray(ring)))
    assert np.max(np.abs(v[:, 0] * np.cos(theta) + v[:, 1] * np.sin(theta))) < 1e-5
    assert np.max(np.abs(np.asarray(field(jnp.asarray(ring * [3.0, 3.0, 0.0])))[:, 2])) < 1e-6
    alone = ad.Flow(wind=ad.Uniform([2.0, 0.0, 0.0])).deflected([post])
    assert np.allclose(alone(jnp.array([[0.0, 0.5, 1.0]])), [[4.0, 0.0, 0.0]], atol=1e-5)
    with pytest.raises(ValueError, match=r"flow.up is windowed"):
        ad.Flow(up=ad.Uniform([0.0, 0.0, 1.0], window=ad.Window(ad.Sphere([0.0, 0, 0], 1.0)))
                ).deflected([post])
    with pytest.raises(ValueError, match=r"not perpendicular to the ground"):
        tilted = ad.CylinderObstacle([0.0, 0.0, 0.0], [1.0, 0.0, 1.0], 0.5, deflect=True,
                                     capped=False)
        ad.Scene(flow=flow, bodies={"p": ad.Particles(np.array([[2.0, 0.0, 1.0]]))},
                 ground=ad.Ground(deflect=True), obstacles={"post": tilted})
