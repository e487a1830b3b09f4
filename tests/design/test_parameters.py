"""Free parameters: name resolution, reparametrisations and their bounds, ties, gradients."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.design import free


def make_scene():
    """One group of every primitive kind, a track, a window, particles, a leaf, a ground."""
    verts, tris = ad.leaf_template()
    flow = ad.Flow(
        wind=ad.Uniform([2.0, 0.0, 0.0]),
        cyclone=ad.LineVortex([[4.0, 0.0, 0.8], [0.0, 0.0, 0.0]], strength=[6.0, 0.06],
                              axis=[0.0, 0.0, 1.0]),
        upright=ad.LineVortex([[1.0, 2.0, 0.0]], strength=3.0),  # axis None: fixed vertical
        inhale=ad.PointSource([[4.0, 0.0, 0.8], [0.0, 0.0, 0.0]], strength=[-20.0, -1.0]),
        line=ad.LineSource([[-1.0, 1.0, 0.0]], strength=0.5),
        spiral=ad.SpiralVortex([[2.0, -1.0, 0.0]], strength=2.0, source_strength=-1.0),
        post=ad.LineDoublet([[0.0, 3.0, 0.0]], moment=[[0.3, 0.1, 0.0]]),
        ball=ad.PointDoublet([[3.0, 3.0, 1.0]], moment=[[0.0, 0.2, 0.1]]),
        gust=ad.LineSource([[0.0, -2.0, 0.0]],
                           strength=ad.Track([0.0, 0.5, 1.5], [[1.0], [3.0], [2.0]])),
        walk=ad.PointSource(ad.Track([0.0, 1.0], [[[0.0, 0.0, 1.0]], [[1.0, 0.0, 1.0]]]),
                            strength=0.4),
        local=ad.Uniform([0.0, 1.0, 0.0],
                         window=ad.Window(ad.Sphere([0.0, 0.0, 1.0], 0.5), falloff=0.25)),
    )
    bodies = {
        "dust": ad.Particles([[0.0, 0.0, 0.5], [1.0, 0.5, 0.3]], mass=1e-3, drag=[2e-3, 3e-3]),
        "leaves": ad.Leaves(np.asarray(verts)[None] + np.array([0.0, 0.0, 0.2]), tris, 2e-4),
    }
    return ad.Scene(flow, bodies, ground=ad.Ground(height=0.0))


@pytest.fixture(scope="module")
def scene():
    return make_scene()


# dotted name -> how to read the same array straight from the scene
NAMES = {
    "flow.wind.velocity": lambda s: s.flow["wind"].velocity,
    "flow.cyclone.centre": lambda s: s.flow["cyclone"].centre,
    "flow.cyclone.strength": lambda s: s.flow["cyclone"].strength,
    "flow.cyclone.axis": lambda s: s.flow["cyclone"].axis,
    "flow.cyclone.core_radius": lambda s: s.flow["cyclone"].core_radius,
    "flow.upright.strength": lambda s: s.flow["upright"].strength,
    "flow.inhale.strength": lambda s: s.flow["inhale"].strength,
    "flow.line.strength": lambda s: s.flow["line"].strength,
    "flow.spiral.source_strength": lambda s: s.flow["spiral"].source_strength,
    "flow.post.moment": lambda s: s.flow["post"].moment,
    "flow.ball.moment": lambda s: s.flow["ball"].moment,
    "flow.gust.strength": lambda s: s.flow["gust"].strength.values,
    "flow.gust.strength.values": lambda s: s.flow["gust"].strength.values,
    "flow.gust.strength.times": lambda s: s.flow["gust"].strength.times,
    "flow.walk.centre.times": lambda s: s.flow["walk"].centre.times,
    "flow.local.window.falloff": lambda s: s.flow["local"].window.falloff,
    "flow.local.window.region.radius": lambda s: s.flow["local"].window.region.radius,
    "bodies.dust.drag": lambda s: s.bodies["dust"].drag,
    "bodies.leaves.normal_drag": lambda s: s.bodies["leaves"].normal_drag,
    "bodies.leaves.positions": lambda s: s.bodies["leaves"].positions,
    "gravity": lambda s: s.gravity,
    "ground.friction": lambda s: s.ground.friction,
}


def shifted(fp, y, delta):
    return {k: v + delta for k, v in y.items()}


@pytest.mark.parametrize("name", sorted(NAMES))
def test_names_resolve_to_the_scene_arrays(scene, name):
    fp = free(scene, name)
    got = fp.values(fp.initial())[name]
    want = np.asarray(NAMES[name](scene))
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6, atol=1e-7)
    assert fp.size == want.size
    # a changed value lands exactly there and nowhere else
    moved = fp.apply(scene, shifted(fp, fp.initial(), 0.3))
    assert not np.allclose(np.asarray(NAMES[name](moved)), want)
    changed = [n for n, get in NAMES.items()
               if not np.array_equal(np.asarray(get(moved)), np.asarray(get(scene)))]
    aliases = {name, name + ".values", name.removesuffix(".values")}
    assert set(changed) <= aliases


def test_unknown_names_suggest_the_closest_or_name_the_owners(scene):
    with pytest.raises(ValueError, match=r"no parameter 'flow.cyclone.strenght'") as e:
        free(scene, "flow.cyclone.strenght")
    text = str(e.value)
    assert "Did you mean 'flow.cyclone.strength'" in text
    assert text.endswith("?") and "bodies.dust.drag" not in text  # not a list of dozens
    with pytest.raises(ValueError, match=r"no parameter 'xyz'") as e:
        free(scene, "xyz")
    text = str(e.value)
    for owner in ("flow.wind", "flow.gust", "bodies.dust", "gravity", "ground.height"):
        assert owner in text
    assert "flow.gust.strength.times" not in text
    with pytest.raises(ValueError, match="fixed vertical"):
        free(scene, "flow.upright.axis")
    with pytest.raises(ValueError, match=r"its parameters are: flow.cyclone.axis"):
        free(scene, "flow.cyclone")
    with pytest.raises(ValueError, match=r"no parameter 'flow.nothing.strength'"):
        free(scene, "flow.nothing.strength")
    with pytest.raises(ValueError, match="given twice"):
        free(scene, "flow.gust.strength", "flow.gust.strength.values")
    with pytest.raises(ValueError, match="at least one"):
        free(scene)
    with pytest.raises(ValueError, match="not free"):
        free(scene, "flow.wind.velocity", bounds={"flow.inhale.strength": (None, 0.0)})
    no_ground = ad.Scene(scene.flow, scene.bodies)
    with pytest.raises(ValueError, match="ground is None"):
        free(no_ground, "ground.height")


BOUNDS = {
    "flow.cyclone.strength": (0.0, 50.0),              # logistic
    "flow.inhale.strength": (None, 0.0),               # a sink stays a sink
    "flow.cyclone.core_radius": (0.01, None),          # one-sided below
    "flow.cyclone.centre": ([-5.0, -5.0, -1.0], [5.0, 5.0, 2.0]),  # inside a box, per axis
    "flow.gust.strength.times": (-0.5, 2.0),           # ordered inside an interval
    "flow.walk.centre.times": (-1.0, None),
    "bodies.dust.drag": (None, 1.0),
}
FREE = (*BOUNDS, "flow.wind.velocity", "flow.post.moment", "flow.gust.strength")


@pytest.fixture(scope="module")
def designed(scene):
    return free(scene, *FREE, bounds=BOUNDS)


def test_initial_reproduces_the_scene(scene, designed):
    again = designed.apply(scene, designed.initial())
    flat, flat2 = jax.tree.leaves(scene), jax.tree.leaves(again)
    assert len(flat) == len(flat2)
    for a, b in zip(flat, flat2, strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-6, atol=0)
    assert jax.tree.structure(scene) == jax.tree.structure(again)
    assert designed.size == 2 + 2 + 2 + 6 + 3 + 2 + 2 + 3 + 3 + 3
    reg = designed.regularisation(designed.initial())
    assert reg.shape == (designed.size,)
    assert float(jnp.max(jnp.abs(reg))) == 0.0


@pytest.mark.parametrize("delta", [-50.0, -5.0, 5.0, 50.0, "random"])
def test_bounds_hold_for_any_y(designed, delta):
    y0 = designed.initial()
    if delta == "random":
        keys = jax.random.split(jax.random.key(3), len(y0))
        y = {n: y0[n] + 20.0 * jax.random.normal(k, y0[n].shape)
             for k, n in zip(keys, sorted(y0), strict=True)}
    else:
        y = shifted(designed, y0, delta)
    vals = {n: np.asarray(v) for n, v in designed.values(y).items()}
    for n, v in vals.items():
        assert np.all(np.isfinite(v)), n
    for n, (lo, hi) in BOUNDS.items():
        if lo is not None:
            assert np.all(vals[n] >= np.asarray(lo)), (n, vals[n])
        if hi is not None:
            assert np.all(vals[n] <= np.asarray(hi)), (n, vals[n])
    for n in ("flow.gust.strength.times", "flow.walk.centre.times"):
        assert np.all(np.diff(vals[n]) > 0), (n, vals[n])  # keyframes stay ordered
    # the track built from them is still a valid track
    ad.Track(vals["flow.gust.strength.times"], vals["flow.gust.strength"])


def test_reparametrisations_follow_the_documented_formulas(scene):
    """p(y) against the closed forms of the module docstring, with the automatic scales."""
    fp = free(scene, "flow.cyclone.strength", "flow.inhale.strength", "flow.cyclone.centre",
              "flow.cyclone.core_radius", "flow.wind.velocity",
              bounds={"flow.cyclone.strength": (-10.0, 30.0),
                      "flow.inhale.strength": (None, 0.0),
                      "flow.cyclone.core_radius": (0.01, None)})
    y = shifted(fp, fp.initial(), 1.0)
    p = {n: np.asarray(v, float) for n, v in fp.values(y).items()}
    y = {n: np.asarray(v, float) for n, v in y.items()}

    def sigmoid(z):
        return 1.0 / (1.0 + np.exp(-z))

    def softplus(z):
        return np.log1p(np.exp(z))

    np.testing.assert_allclose(p["flow.cyclone.strength"],
                               -10.0 + 40.0 * sigmoid(y["flow.cyclone.strength"]), rtol=1e-5)
    # strengths are scaled by their own magnitude: -20 and -1 both move by the same factor
    np.testing.assert_allclose(p["flow.inhale.strength"],
                               -np.array([20.0, 1.0]) * softplus(y["flow.inhale.strength"]),
                               rtol=1e-5)
    np.testing.assert_allclose(p["flow.inhale.strength"] / [-20.0, -1.0],
                               softplus(math.log(math.e - 1) + 1.0), rtol=1e-5)
    np.testing.assert_allclose(p["flow.cyclone.core_radius"],
                               0.01 + 0.05 * softplus(y["flow.cyclone.core_radius"]), rtol=1e-5)
    # vectors: one scale per parameter, the largest norm (here |(4, 0, 0.8)|), for every
    # component of every centre, the one at the origin included
    np.testing.assert_allclose(p["flow.cyclone.centre"],
                               [[4.0, 0.0, 0.8], [0.0, 0.0, 0.0]] + np.hypot(4.0, 0.8),
                               rtol=1e-5)
    np.testing.assert_allclose(p["flow.wind.velocity"], [4.0, 2.0, 2.0], rtol=1e-6)
    # a user scale overrides the automatic one
    fp2 = free(scene, "flow.wind.velocity", scale={"flow.wind.velocity": 0.5})
    moved = fp2.values(shifted(fp2, fp2.initial(), 1.0))["flow.wind.velocity"]
    np.testing.assert_allclose(np.asarray(moved), [2.5, 0.5, 0.5], rtol=1e-6)


def test_keyframe_times_formulas(scene):
    """Gaps never shrink below 1e-3 of the smallest gap; stick breaking inside bounds."""
    fp = free(scene, "flow.gust.strength.times")  # (0, 0.5, 1.5), unbounded
    t = np.asarray(fp.values(shifted(fp, fp.initial(), -60.0))["flow.gust.strength.times"])
    # the first keyframe moves by the mean gap (0.75 s) per unit of y; gaps shrink to 5e-4 s
    np.testing.assert_allclose(t, -45.0 + np.array([0.0, 5e-4, 1e-3]), rtol=1e-6, atol=1e-5)
    fb = free(scene, "flow.gust.strength.times", bounds={"flow.gust.strength.times": (-1, 3)})
    y = {"flow.gust.strength.times": jnp.zeros(3)}  # sigmoid = 1/2: halve what is left
    t = np.asarray(fb.values(y)["flow.gust.strength.times"])
    span = 4.0 - 2 * 5e-4
    r = span * (1 - 0.5 ** np.arange(1, 4))
    np.testing.assert_allclose(t, -1.0 + np.arange(3) * 5e-4 + r, rtol=1e-6)
    # bounded above only: anchored at the last keyframe, which moves by the mean gap
    fu = free(scene, "flow.gust.strength.times", bounds={"flow.gust.strength.times": (None, 2)})
    y0 = fu.initial()
    np.testing.assert_array_equal(np.asarray(fu.values(y0)["flow.gust.strength.times"]),
                                  [0.0, 0.5, 1.5])
    for delta in (-50.0, 50.0):
        t = np.asarray(fu.values(shifted(fu, y0, delta))["flow.gust.strength.times"])
        assert np.all(np.diff(t) >= 4e-4) and t[-1] <= 2.0, t
    t = np.asarray(fu.values(shifted(fu, y0, 50.0))["flow.gust.strength.times"])
    y_last = float(y0["flow.gust.strength.times"][-1])  # softplus^-1((2 - 1.5) / 0.75)
    np.testing.assert_allclose(y_last, np.log(np.expm1(0.5 / 0.75)), rtol=1e-6)
    np.testing.assert_allclose(t[-1], 2.0 - 0.75 * np.logaddexp(0.0, y_last + 50.0), rtol=1e-5)


def test_bounds_that_exclude_the_initial_value_are_refused(scene):
    with pytest.raises(ValueError, match=r"flow.inhale.strength.*strictly below.*\[-1\.\]"):
        free(scene, "flow.inhale.strength", bounds={"flow.inhale.strength": (None, -5.0)})
    with pytest.raises(ValueError, match=r"flow.cyclone.strength.*strictly above"):
        free(scene, "flow.cyclone.strength", bounds={"flow.cyclone.strength": (0.06, 10.0)})
    with pytest.raises(ValueError, match="empty"):
        free(scene, "flow.cyclone.strength", bounds={"flow.cyclone.strength": (10.0, 0.0)})
    with pytest.raises(ValueError, match=r"flow.gust.strength.times.*strictly above"):
        free(scene, "flow.gust.strength.times", bounds={"flow.gust.strength.times": (0.0, 2)})
    with pytest.raises(ValueError, match="one number for all keyframe times"):
        free(scene, "flow.gust.strength.times",
             bounds={"flow.gust.strength.times": ([-1, 0, 1], None)})
    with pytest.raises(ValueError, match="does not broadcast"):
        free(scene, "flow.cyclone.centre", bounds={"flow.cyclone.centre": ([0, 0], None)})
    with pytest.raises(ValueError, match="positive"):
        free(scene, "flow.wind.velocity", scale={"flow.wind.velocity": 0.0})


def test_bounds_and_scales_of_the_wrong_kind_are_named(scene):
    """No numpy or dict internals leak: the table and the name are in the message."""
    with pytest.raises(TypeError, match="bounds must be a dict keyed by the free names"):
        free(scene, "flow.cyclone.strength", bounds="0..3")
    with pytest.raises(TypeError, match="scale must be a dict"):
        free(scene, "flow.cyclone.strength", scale=2.0)
    with pytest.raises(ValueError, match=r"bounds\['flow.cyclone.strength'\] must be a pair"):
        free(scene, "flow.cyclone.strength", bounds={"flow.cyclone.strength": "0..3"})
    with pytest.raises(TypeError, match=r"bounds\['flow.cyclone.strength'\] lo must be a number"):
        free(scene, "flow.cyclone.strength", bounds={"flow.cyclone.strength": ("low", None)})
    with pytest.raises(TypeError, match=r"scale\['flow.cyclone.strength'\] must be a number"):
        free(scene, "flow.cyclone.strength", scale={"flow.cyclone.strength": "big"})


def test_ties_move_together(scene):
    tie = ("flow.inhale.centre", "flow.cyclone.centre")
    fp = free(scene, "flow.wind.velocity", ties=[tie],
              bounds={"flow.inhale.centre": (-10.0, 10.0)})
    assert fp.names == ("flow.wind.velocity", "flow.inhale.centre")
    assert fp.size == 3 + 6
    y = fp.initial()
    y["flow.inhale.centre"] = y["flow.inhale.centre"] + jnp.array([[0.3, -0.2, 0.1]] * 2)
    moved = fp.apply(scene, y)
    a, b = moved.flow["inhale"].centre, moved.flow["cyclone"].centre
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.allclose(np.asarray(a), np.asarray(scene.flow["inhale"].centre))
    vals = fp.values(y)
    np.testing.assert_array_equal(np.asarray(vals["flow.cyclone.centre"]), np.asarray(a))
    # the head of a tie may also be listed; nothing changes
    assert free(scene, "flow.inhale.centre", ties=[tie]).size == 6


def test_bad_ties_are_refused(scene):
    with pytest.raises(ValueError, match="same shape"):
        free(scene, ties=[("flow.cyclone.centre", "flow.line.centre")])
    with pytest.raises(ValueError, match="also listed"):
        free(scene, "flow.cyclone.centre", ties=[("flow.inhale.centre", "flow.cyclone.centre")])
    with pytest.raises(ValueError, match="two ties"):
        free(scene, ties=[("flow.inhale.centre", "flow.cyclone.centre"),
                          ("flow.inhale.centre", "flow.cyclone.strength")])
    with pytest.raises(ValueError, match=r"tied to 'flow.inhale.centre'"):
        free(scene, ties=[("flow.inhale.centre", "flow.cyclone.centre")],
             bounds={"flow.cyclone.centre": (-9.0, 9.0)})
    with pytest.raises(ValueError, match="keyframe times may only be tied"):
        free(scene, ties=[("flow.walk.centre.times", "bodies.dust.drag")])
    with pytest.warns(UserWarning, match="differs from it initially"):
        free(scene, ties=[("flow.cyclone.strength", "flow.inhale.strength")])


def test_apply_traces_once_and_supports_jvp(scene, designed):
    traces = {"n": 0}

    @jax.jit
    def speed(y):
        traces["n"] += 1
        s = designed.apply(scene, y)
        x = jnp.array([[1.0, 0.5, 0.4]])
        v = s.flow["cyclone"](x, 0.7) + s.flow["gust"](x, 0.7) + s.flow["inhale"](x, 0.7)
        return jnp.sum(v**2) + jnp.sum(s.bodies["dust"].drag)

    y0 = designed.initial()
    a = speed(y0)
    b = speed(shifted(designed, y0, 0.1))
    c = speed(shifted(designed, y0, -2.0))
    assert traces["n"] == 1
    assert len({float(a), float(b), float(c)}) == 3
    tangent = jax.tree.map(jnp.ones_like, y0)
    _, dv = jax.jvp(speed, (y0,), (tangent,))
    g = jax.grad(speed)(y0)
    vjp_dot = sum(float(jnp.sum(g[n] * tangent[n])) for n in g)
    np.testing.assert_allclose(float(dv), vjp_dot, rtol=1e-4)


def _fd_check(f, y, eps=1e-6):
    """max|g - g_fd| / max|g_fd| of jax.grad against central differences, all entries."""
    g = jax.grad(f)(y)
    err, scale = 0.0, 0.0
    for n in sorted(y):
        flat = np.asarray(y[n]).ravel()
        for i in range(flat.size):
            e = np.zeros_like(flat)
            e[i] = eps
            up = {**y, n: jnp.asarray((flat + e).reshape(y[n].shape))}
            dn = {**y, n: jnp.asarray((flat - e).reshape(y[n].shape))}
            fd = (float(f(up)) - float(f(dn))) / (2 * eps)
            err = max(err, abs(float(np.asarray(g[n]).ravel()[i]) - fd))
            scale = max(scale, abs(fd))
    return err / scale, scale


def test_gradients_of_the_flow_match_finite_differences(x64):
    scene = make_scene()
    with pytest.warns(UserWarning, match="differs from it initially"):
        fp = free(scene, *FREE, bounds=BOUNDS, ties=[("flow.post.centre", "flow.spiral.centre")])
    pts = jnp.array([[1.0, 0.5, 0.4], [3.0, -0.5, 0.9], [0.5, -1.5, 0.2]])

    @jax.jit
    def f(y):
        s = fp.apply(scene, y)
        groups = [s.flow[g] for g in ("wind", "cyclone", "inhale", "post", "spiral", "gust",
                                      "walk")]  # the groups with free parameters
        v = jax.vmap(lambda t: sum(g(pts, t) for g in groups))(jnp.array([0.25, 0.8, 1.2]))
        return jnp.sum(jnp.tanh(v)) + jnp.sum(s.bodies["dust"].drag)

    y = jax.tree.map(lambda a: a + 0.3, fp.initial())
    rel, scale = _fd_check(f, y)
    assert scale > 1e-3
    assert rel < 1e-6


def test_simulation_gradient_through_apply(x64):
    """jax.grad of a short particle simulation's loss w.r.t. y, against central FD."""
    flow = ad.Flow(
        wind=ad.Uniform([1.0, 0.0, 0.2]),
        cyclone=ad.LineVortex([[0.5, 0.0, 0.5]], strength=[1.5], axis=[0.0, 0.0, 1.0],
                              core_radius=0.3),
        pulse=ad.PointSource([[0.5, 0.0, 0.5]],
                             strength=ad.Track([0.0, 0.05, 0.1], [[0.5], [-1.0], [0.2]])),
    )
    dust = ad.Particles([[0.0, 0.0, 0.3], [0.3, -0.2, 0.4], [-0.2, 0.2, 0.6]],
                        mass=1e-3, drag=5e-3)
    scene = ad.Scene(flow, {"dust": dust})
    fp = free(scene, "flow.wind.velocity", "flow.cyclone.strength", "flow.pulse.strength.times",
              bounds={"flow.cyclone.strength": (0.0, 10.0),
                      "flow.pulse.strength.times": (-0.1, 0.2)},
              ties=[("flow.cyclone.centre", "flow.pulse.centre")])
    target = jnp.array([0.3, 0.1, 0.2])

    def loss(y):
        traj = ad.simulate(fp.apply(scene, y), t1=0.1, dt=0.005, save_every=5)
        d = traj["dust"].centroids - target[None, None]
        return jnp.sum(d * d)

    y = jax.tree.map(lambda a: a + 0.1, fp.initial())
    rel, scale = _fd_check(jax.jit(loss), y, eps=1e-6)
    assert scale > 1e-4
    assert rel < 1e-5
