"""Rigs: keyframed frames that carry flow groups, windows, obstacles and a bin's mouth.

Closed forms: a carried primitive is the same primitive placed by hand at the rig's pose
(centre p + R c, its vectors turned by R), at every time; a carried obstacle's distance is
its own at the point brought into the rig's frame. Gradients with respect to a rig's
keyframe values and times agree with float64 central differences."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff import io as scene_io

POSITION = ad.Track([0.0, 1.0, 2.0], [[0.0, 0.0, 0.0], [1.0, 0.5, 0.0], [1.5, 1.5, 0.2]])
HEADING = ad.Track([0.0, 2.0], [0.0, 1.2])
PROBE = np.array([[1.7, 0.9, 0.4], [0.0, 2.0, 1.0], [-1.0, 0.3, 0.2]])


def _turn(psi, v):
    c, s = np.cos(psi), np.sin(psi)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def _rig(*carries):
    return ad.Rig(POSITION, HEADING, carries=carries)


def test_a_carried_group_is_the_group_placed_by_hand_at_every_time():
    window = ad.Window(ad.Sphere([0.4, 0.0, 0.3], 0.8), falloff=0.3)
    local = dict(
        sink=ad.PointSource([[0.4, 0.0, 0.3]], strength=-0.8, window=window),
        fan=ad.Uniform([1.0, 0.0, 0.0]),
        spin=ad.LineVortex([[0.2, -0.1, 0.0]], strength=1.5, axis=[1.0, 0.0, 0.0]),
    )
    still = ad.Uniform([0.0, 0.3, 0.0])
    rig = _rig("flow.sink", "flow.fan", "flow.spin")
    scene = ad.Scene(ad.Flow(still=still, **local),
                     {"p": ad.Particles(jnp.zeros((1, 3)))}, rigs={"cart": rig})
    for t in (0.0, 0.4, 1.0, 1.7, 2.5):
        p, psi = (np.asarray(a, float) for a in rig.pose(t))
        moved_window = ad.Window(ad.Sphere(p + _turn(psi, [0.4, 0.0, 0.3]), 0.8), falloff=0.3)
        by_hand = ad.Flow(
            still=still,
            sink=ad.PointSource([p + _turn(psi, [0.4, 0.0, 0.3])], strength=-0.8,
                                window=moved_window),
            fan=ad.Uniform(_turn(psi, [1.0, 0.0, 0.0])),
            spin=ad.LineVortex([p + _turn(psi, [0.2, -0.1, 0.0])], strength=1.5,
                               axis=_turn(psi, [1.0, 0.0, 0.0])))
        np.testing.assert_allclose(scene.wind.velocity(PROBE, t), by_hand.velocity(PROBE, t),
                                   rtol=2e-5, atol=1e-6)


def test_the_potential_is_the_placed_groups_and_the_bounds_are_kept():
    flow = ad.Flow(src=ad.PointSource([[0.5, 0.0, 0.2]], strength=0.6),
                   fan=ad.Uniform([0.5, 0.2, 0.0]))
    scene = ad.Scene(flow, {"p": ad.Particles(jnp.zeros((1, 3)))},
                     rigs={"cart": _rig("flow.src", "flow.fan")})
    t = 1.3
    x = jnp.asarray(PROBE)
    grad = jax.vmap(jax.grad(lambda y: scene.wind.potential(y[None], t)[0]))(x)
    np.testing.assert_allclose(grad, scene.wind.velocity(x, t), rtol=1e-5, atol=1e-6)
    assert scene.wind.speed_bound() == flow.speed_bound()
    assert scene.wind.gradient_bound() == flow.gradient_bound()


def test_a_carried_obstacle_is_the_obstacle_in_the_rig_frame():
    box = ad.BoxObstacle([0.3, 0.0, 0.2], [0.6, 0.2, 0.4])
    rig = _rig("obstacles.box")
    scene = ad.Scene(ad.Flow(), {"p": ad.Particles(jnp.zeros((1, 3)))},
                     obstacles={"box": box}, rigs={"cart": rig})
    placed = scene.placed_obstacles["box"]
    t = 1.5
    p, psi = (np.asarray(a, float) for a in rig.pose(t))
    local = np.stack([_turn(-psi, x - p) for x in PROBE])
    d, g = placed.distance_and_gradient(PROBE, t)
    d0, g0 = box.distance_and_gradient(local)
    np.testing.assert_allclose(d, d0, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(g, np.stack([_turn(psi, gi) for gi in np.asarray(g0)]),
                               rtol=1e-5, atol=1e-6)
    lo, hi = placed.extent()  # holds the box wherever the rig takes it, at any heading
    for tk in np.linspace(0.0, 2.0, 9):
        corners = np.asarray(rig.to_world(jnp.asarray(np.stack(np.meshgrid(
            [0.0, 0.6], [-0.1, 0.1], [0.0, 0.4], indexing="ij"), -1).reshape(-1, 3)), tk))
        assert np.all(corners >= lo - 1e-6) and np.all(corners <= hi + 1e-6)


def test_a_turning_floor_carries_what_rests_on_it():
    """A particle resting on a carried plate turning at omega about the rig's origin
    is carried round with it by friction: at the end it moves at the plate's material
    velocity omega x r (closed form)."""
    omega = 1.0
    rig = ad.Rig([0.0, 0.0, 0.0], ad.Track([0.0, 2.0], [0.0, 2.0 * omega]),
                 carries=("obstacles.plate",))
    plate = ad.BoxObstacle([0.0, 0.0, -0.05], [2.0, 2.0, 0.1])
    grain = ad.Particles(jnp.array([[0.5, 0.0, 0.0005]]), mass=1e-3, drag=1e-6)
    scene = ad.Scene(ad.Flow(), {"p": grain}, obstacles={"plate": plate},
                     rigs={"turn": rig})
    traj = ad.simulate(scene, 1.5, 1 / 480, save_every=24,
                       substeps=ad.scenes.stable_substeps(scene, 1 / 480))
    x, v = (np.asarray(a[-1, 0], float) for a in (traj["p"].positions, traj["p"].velocities))
    np.testing.assert_allclose(v[:2], [-omega * x[1], omega * x[0]], atol=0.01)
    assert np.hypot(*x[:2]) == pytest.approx(0.5, abs=0.01)


def test_a_capture_follows_the_rig_that_carries_its_bin():
    bin_ = ad.Bin([0.0, 0.0, 0.0], 0.3, 0.5)
    rig = ad.Rig(ad.Track([0.0, 1.0], [[2.0, 0.0, 0.0], [3.0, 0.0, 0.0]]), heading=0.7,
                 carries=("obstacles.bin",))
    # bodies held still (no gravity, no flow): one in the bin, which moves 0.2 m by t = 0.2
    # s, one where the bin would be were its rig ignored
    body = ad.Particles(jnp.array([[2.0, 0.0, 0.3], [0.0, 0.0, 0.3]]))
    scene = ad.Scene(ad.Flow(), {"p": body}, gravity=(0.0, 0.0, 0.0),
                     obstacles={"bin": bin_}, rigs={"cart": rig})
    with pytest.raises(ValueError, match="rides on rig 'cart': pass rig='cart'"):
        ad.Capture("p", bin_, by=0.2).validate(scene, 0.2)
    with pytest.raises(ValueError, match="not a rig of the scene"):
        ad.Capture("p", bin_, by=0.2, rig="cat").validate(scene, 0.2)
    cap = ad.Capture("p", bin_, by=0.2, rig="cart")
    cap.validate(scene, 0.2)
    traj = ad.simulate(scene, 0.2, 1 / 100, save_every=5, check_stability=False)
    np.testing.assert_array_equal(np.asarray(cap.met(traj)), [True, False])
    residuals = np.asarray(cap.residuals(traj))
    assert residuals[0] == 0.0 and residuals[1] > 1.0
    np.testing.assert_allclose(cap.mouth(scene.rigs).centre, [2.2, 0.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(traj.rigs["cart"].positions[-1], [2.2, 0.0, 0.0], atol=1e-6)
    with pytest.raises(ValueError, match="pass the scene's rigs"):
        cap.mouth()


def test_scene_checks_name_the_rig():
    flow = ad.Flow(src=ad.PointSource([[0.0, 0.0, 0.5]], strength=0.1))
    body = {"p": ad.Particles(jnp.zeros((1, 3)))}
    with pytest.raises(ValueError, match=r"rigs\.cart\.carries names 'flow\.sink'"):
        ad.Scene(flow, body, rigs={"cart": ad.Rig(carries=("flow.sink",))})
    with pytest.raises(ValueError, match="carried by two rigs"):
        ad.Scene(flow, body, rigs={"a": ad.Rig(carries=("flow.src",)),
                                   "b": ad.Rig(carries=("flow.src",))})
    with pytest.raises(ValueError, match="images of carried groups are not built"):
        ad.Scene(flow, body, ground=ad.Ground(deflect=True),
                 rigs={"a": ad.Rig(carries=("flow.src",))})
    with pytest.raises(ValueError, match=r"Rig\.carries names 'flow\.<group>'"):
        ad.Rig(carries=("bodies.p",))
    with pytest.raises(ValueError, match=r"Rig\.position"):
        ad.Rig([0.0, 1.0])


def test_scene_files_round_trip_rigs(tmp_path):
    flow = ad.Flow(sink=ad.PointSource([[0.0, 0.0, 0.6]], strength=-0.3))
    bin_ = ad.Bin([0.0, 0.0, 0.0], 0.3, 0.5)
    scene = ad.Scene(flow, {"p": ad.Particles(jnp.array([[0.5, 0.0, 1.0]]))},
                     obstacles={"bin": bin_},
                     rigs={"cart": _rig("flow.sink", "obstacles.bin")})
    targets = [ad.Capture("p", bin_, by=1.0, rig="cart")]
    free = ad.free(scene, "rigs.cart.position", "rigs.cart.heading.times")
    spec = scene_io.to_spec(scene, targets, free, scene_io.Settings(t1=1.0, dt=0.01))
    assert spec["rigs"]["cart"]["carries"] == ["flow.sink", "obstacles.bin"]
    problem = scene_io.loads(scene_io.dumps(spec))
    assert eqx.tree_equal(problem.scene.rigs["cart"], scene.rigs["cart"])
    assert problem.targets[0].rig == "cart"
    bad = scene_io.dumps(spec).replace('rig = "cart"', 'rig = "cat"')
    with pytest.raises(scene_io.SceneFileError, match="rig"):
        scene_io.loads(bad)


def test_gradients_in_the_rig_keyframes_match_finite_differences(x64):
    """d/d(keyframe values and times) of the particles' final positions under a sink
    carried by a rig, against float64 central differences."""
    rig = ad.Rig(ad.Track([0.0, 0.3], [[0.0, 0.0, 0.0], [0.2, 0.1, 0.0]]),
                 ad.Track([0.0, 0.3], [0.0, 0.5]), carries=("flow.sink",))
    flow = ad.Flow(sink=ad.PointSource([[0.3, 0.0, 0.4]], strength=-0.2, core_radius=0.2))
    body = ad.Particles(jnp.array([[0.6, 0.2, 0.5], [0.1, -0.3, 0.3]]), drag=0.05)
    scene = ad.Scene(flow, {"p": body}, gravity=(0.0, 0.0, 0.0), rigs={"cart": rig})

    def loss(values, times, heading):
        r = ad.Rig(ad.Track(times, values), ad.Track(times, heading), carries=("flow.sink",))
        s = eqx.tree_at(lambda s: s.rigs["cart"], scene, r)
        c = ad.simulate(s, 0.4, 0.02, save_every=5)["p"].centroids[-1]
        return jnp.sum(c * jnp.array([[1.0, 0.7, -0.4]]))

    args = (rig.position.values, rig.position.times, rig.heading.values)
    grads = jax.grad(loss, argnums=(0, 1, 2))(*args)
    loss = jax.jit(loss)
    eps = 1e-6
    # the second keyframe's x and y, both times, the second heading
    for k, entries in ((0, (3, 4)), (1, (0, 1)), (2, (1,))):
        a, g = args[k], grads[k]
        flat = np.asarray(a).ravel()
        for i in entries:
            up, down = flat.copy(), flat.copy()
            up[i] += eps
            down[i] -= eps
            bump = [list(args), list(args)]
            bump[0][k] = jnp.asarray(up.reshape(a.shape))
            bump[1][k] = jnp.asarray(down.reshape(a.shape))
            fd = (float(loss(*bump[0])) - float(loss(*bump[1]))) / (2 * eps)
            assert np.isfinite(np.asarray(g).ravel()[i])
            assert np.asarray(g).ravel()[i] == pytest.approx(fd, rel=1e-5, abs=1e-8), (k, i)


def test_plots_draw_the_rig_path():
    import matplotlib

    matplotlib.use("Agg")
    from aerodiff import plot

    bin_ = ad.Bin([0.0, 0.0, 0.0], 0.3, 0.5)
    rig = ad.Rig(ad.Track([0.0, 1.0], [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),
                 carries=("obstacles.bin",))
    scene = ad.Scene(ad.Flow(), {"p": ad.Particles(jnp.array([[2.0, 0.0, 0.3]]))},
                     gravity=(0.0, 0.0, 0.0), obstacles={"bin": bin_}, rigs={"cart": rig})
    traj = ad.simulate(scene, 1.0, 1 / 100, save_every=10, check_stability=False)
    cap = ad.Capture("p", bin_, by=1.0, rig="cart")
    ax = plot.trajectories(traj, "p", projection="xy", targets=[cap])
    path = [a for a in ax.get_lines() if a.get_gid() == "rig:cart"]
    assert len(path) == 1
    np.testing.assert_allclose(path[0].get_xdata()[[0, -1]], [0.0, 2.0], atol=1e-6)
    assert "rig cart" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_the_animation_moves_a_carried_bin(tmp_path):
    """Frame by frame the bin's section is drawn where its rig is: its x-extent at the last
    frame is shifted by the rig's travel from the first (2 m)."""
    import matplotlib

    matplotlib.use("Agg")
    from aerodiff.plot import animation

    bin_ = ad.Bin([0.0, 0.0, 0.0], 0.3, 0.5)
    rig = ad.Rig(ad.Track([0.0, 1.0], [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),
                 carries=("obstacles.bin",))
    scene = ad.Scene(ad.Flow(), {"p": ad.Particles(jnp.array([[1.0, 1.0, 1.0]]))},
                     gravity=(0.0, 0.0, 0.0), obstacles={"bin": bin_}, rigs={"cart": rig})
    traj = ad.simulate(scene, 1.0, 1 / 100, save_every=10, check_stability=False)
    still, moving = animation._split_moving(scene.placed_obstacles)
    assert not still and list(moving) == ["bin"]
    shots = animation._shots(traj, "p", None, None)
    _, ax = animation._figure(shots, "xz", (6, 4), 50, None, still, True, traj, moving)
    drawer = animation._Drawer(ax, shots, "xz", "p", "k", None, 1.0, False, None, moving)
    spans = []
    for n in (0, len(shots.times) - 1):
        drawer(n)
        xs = np.concatenate([a.get_path().vertices[:, 0] for a in drawer.drawn
                             if (a.get_gid() or "").startswith(f"frame:{n}:obstacle")])
        spans.append((xs.min(), xs.max()))
    np.testing.assert_allclose(np.subtract(spans[1], spans[0]), [2.0, 2.0], atol=0.08)
    # a see-through bin's mouth on the rig is drawn where the rig is at each frame
    mouth = ad.Capture("p", ad.Disk([0.0, 0.0, 0.5], [0.0, 0.0, 1.0], 0.3), by=1.0, rig="cart")
    still, moving = animation._split_moving([mouth])
    assert not still and list(moving) == ["mouth (bin)"]
    rims = [animation._draw_moving(ax, mouth, "xz", t, animation.rigs_of(traj), "m")
            for t in (0.0, 1.0)]
    centre = [np.mean(np.concatenate([np.asarray(a.get_xdata()) for a in r
                                      if hasattr(a, "get_xdata")])) for r in rims]
    assert centre[1] - centre[0] == pytest.approx(2.0, abs=0.05)
    path = animation.animate(traj, "p", tmp_path / "a.gif", frames=3,
                             targets=[mouth, *scene.placed_obstacles.values()])
    assert path.stat().st_size > 0


def test_a_mouth_and_a_keep_out_zone_ride_on_a_rig():
    """Regions in a rig's coordinates: two particles fall from 1 m; the one above the rig's
    origin passes the mouth there (and stays out of nothing), the other, above the world's
    origin, does neither."""
    rig = ad.Rig([2.0, 0.0, 0.0], heading=0.7)
    body = ad.Particles(jnp.array([[2.0, 0.0, 1.0], [0.0, 0.0, 1.0]]))
    scene = ad.Scene(ad.Flow(), {"p": body}, rigs={"cart": rig})
    mouth = ad.Capture("p", ad.Disk([0.0, 0.0, 0.5], [0.0, 0.0, 1.0], 0.3), by=0.6,
                       rig="cart")
    zone = ad.Avoid("p", ad.Box([-0.2, -0.2, 0.0], [0.2, 0.2, 0.6]), rig="cart")
    for target in (mouth, zone):
        target.validate(scene, 0.6)
    traj = ad.simulate(scene, 0.6, 1 / 100, save_every=2)
    np.testing.assert_array_equal(np.asarray(mouth.met(traj)), [True, False])
    np.testing.assert_array_equal(np.asarray(zone.met(traj)), [False, True])
    with pytest.raises(ValueError, match="not a rig of the scene"):
        ad.Avoid("p", ad.Box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]), rig="x").validate(scene, 0.6)


def test_guardrails_place_a_rigged_mouth_where_its_rig_takes_it():
    """The far-target and deadline checks measure a rigged Capture's mouth where the rig is
    at the deadline: near bodies no warning, 40 m away both warnings."""
    from aerodiff.design import guardrails

    body = ad.Particles(jnp.array([[30.0, 0.0, 1.0]]))
    mouth = ad.Disk([0.0, 0.0, 0.9], [0.0, 0.0, 1.0], 0.3)
    for end, warned in ((30.0, False), (70.0, True)):
        rig = ad.Rig(ad.Track([0.0, 1.0], [[30.0, 0.0, 0.0], [end, 0.0, 0.0]]))
        scene = ad.Scene(ad.Flow(), {"p": body}, rigs={"cart": rig})
        cap = ad.Capture("p", mouth, by=1.0, rig="cart")
        far = guardrails.far_targets(scene, [cap]) + guardrails.unreachable_deadlines(
            scene, [cap], 1.0)
        assert bool(far) == warned, far
