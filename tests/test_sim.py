"""The simulator's contracts: no retrace on new values, vmap, jvp/vjp, checkpoint modes,
the stability check, non-finite runs, and bad input refused before tracing."""

import math
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff import sim
from aerodiff._tracing import TRACES
from aerodiff.body.base import StabilityRates

X0 = np.array([[0.3, 0.0, 0.1], [0.0, -0.4, 0.2], [-0.2, 0.2, 0.05], [0.5, 0.5, 0.3]])
REGION = ad.Box(lo=[-0.5, -0.5, 0.3], hi=[0.5, 0.5, 0.5])


def _flow(strength=2.0, centre=(0.0, 0.0, 0.0), wind=(1.0, 0.0, 0.0)):
    return ad.Flow(wind=ad.Uniform(jnp.asarray(wind)),
                   cyclone=ad.LineVortex(jnp.reshape(jnp.asarray(centre), (1, 3)),
                                         strength=jnp.reshape(jnp.asarray(strength), (1,)),
                                         core_radius=0.1))


def _dust(**kw):
    return ad.Particles(X0, mass=1e-3, drag=kw.pop("drag", 5e-3), **kw)


# --- parameter values never recompile -----------------------------------------------------------
def test_new_values_do_not_retrace():
    leaves = ad.Leaves.random(2, jax.random.key(0), REGION)
    scene = ad.Scene(_flow(), {"dust": _dust(), "leaves": leaves}, ground=ad.Ground())
    first = ad.simulate(scene, t1=0.1, dt=0.004, save_every=5)
    count = TRACES["simulate"]
    heavier = eqx.tree_at(lambda s: s.bodies["leaves"].masses, scene, leaves.masses * 1.5)
    changed = eqx.tree_at(lambda s: s.flow.groups["cyclone"].strength, heavier,
                          jnp.array([-3.0]))
    second = ad.simulate(changed, t1=0.1, dt=0.004, save_every=5)
    rebuilt = ad.Scene(_flow(strength=4.0, centre=(0.1, 0.2, 0.0)),
                       {"dust": _dust(drag=3e-3), "leaves": ad.Leaves.random(
                           2, jax.random.key(1), REGION)}, ground=ad.Ground(friction=0.3))
    ad.simulate(rebuilt, t1=0.1, dt=0.004, save_every=5)
    assert TRACES["simulate"] == count
    # the new values took effect
    assert not np.allclose(first["dust"].positions[-1], second["dust"].positions[-1])
    assert not np.allclose(first["leaves"].centroids[-1], second["leaves"].centroids[-1])
    # shapes and names of what comes back
    f = 6
    assert first.times.shape == (f,)
    assert first["leaves"].positions.shape == (f, 2, 7, 3)
    assert first["leaves"].velocities.shape == (f, 2, 7, 3)
    assert first["leaves"].centroids.shape == (f, 2, 3)
    assert first["leaves"].orientations.shape == (f, 2, 4)
    assert first["dust"].positions.shape == (f, 4, 3)
    np.testing.assert_allclose(first.times, np.arange(f) * 0.02, rtol=1e-6)
    np.testing.assert_array_equal(first["dust"].positions[0], X0.astype(np.float32))
    with pytest.raises(KeyError, match="dust"):
        first["smoke"]


# --- vmap over scene variations -----------------------------------------------------------------
def _final(strength):
    scene = ad.Scene(_flow(strength=strength), {"dust": _dust()}, gravity=[0.0, 0.0, -1.0])
    return ad.simulate(scene, t1=0.2, dt=0.01, save_every=10)["dust"].positions[-1]


def test_vmap_over_strengths_matches_single_runs():
    strengths = jnp.array([-2.0, 0.5, 3.0])
    batched = jax.vmap(_final)(strengths)
    single = jnp.stack([_final(s) for s in strengths])
    np.testing.assert_allclose(batched, single, rtol=1e-5, atol=1e-6)
    assert np.ptp(np.asarray(batched)[:, 0, 1]) > 1e-3  # the strength mattered


def test_filter_vmap_over_stacked_scenes():
    scenes = [ad.Scene(_flow(strength=s), {"dust": _dust()}, gravity=[0.0, 0.0, -1.0])
              for s in (-2.0, 3.0)]
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *scenes)
    run = eqx.filter_vmap(lambda s: ad.simulate(s, t1=0.2, dt=0.01, save_every=10))
    batched = run(stacked)["dust"].positions[:, -1]
    np.testing.assert_allclose(batched, jnp.stack([_final(-2.0), _final(3.0)]), rtol=1e-5,
                               atol=1e-6)


# --- jvp and vjp, every checkpoint mode ---------------------------------------------------------
CONFIGS = [("nested", 2), ("nested", 10), ("step", 2), ("none", 2)]  # (checkpoint, save_every)
THETA = {"strength": jnp.array(2.0), "centre": jnp.array([0.05, -0.1, 0.0]),
         "wind": jnp.array([1.0, 0.2, 0.0])}


def _positions(theta, checkpoint, save_every):
    scene = ad.Scene(_flow(**theta), {"dust": _dust()}, ground=ad.Ground())
    traj = ad.simulate(scene, t1=0.4, dt=0.01, save_every=save_every, checkpoint=checkpoint)
    return traj["dust"].positions[-1]


@pytest.fixture(scope="module")
def derivatives():
    rng = np.random.default_rng(0)
    tangent = jax.tree.map(lambda a: jnp.asarray(rng.standard_normal(a.shape), a.dtype), THETA)
    cotangent = jnp.asarray(rng.standard_normal(X0.shape), jnp.float32)
    out = {}
    for checkpoint, save_every in CONFIGS:
        f = lambda th, c=checkpoint, s=save_every: _positions(th, c, s)  # noqa: E731
        value, jv = jax.jvp(f, (THETA,), (tangent,))
        value2, pullback = jax.vjp(f, THETA)
        (ju,) = pullback(cotangent)
        out[checkpoint, save_every] = (value, value2, jv, ju)
    return tangent, cotangent, out


@pytest.mark.parametrize("config", CONFIGS)
def test_jvp_and_vjp_agree(derivatives, config):
    tangent, cotangent, out = derivatives
    value, value2, jv, ju = out[config]
    np.testing.assert_array_equal(value, value2)
    u_jv = float(jnp.sum(cotangent * jv))
    jtu_v = float(sum(jnp.sum(a * b) for a, b in zip(jax.tree.leaves(ju),
                                                      jax.tree.leaves(tangent), strict=True)))
    assert abs(u_jv - jtu_v) <= 1e-4 * max(abs(u_jv), 1e-3 * float(jnp.abs(jv).max()))
    assert float(jnp.abs(jv).max()) > 1e-3  # a real derivative


def test_checkpoint_modes_give_the_same_derivatives(derivatives):
    _, _, out = derivatives
    ref_value, _, ref_jv, ref_ju = out[CONFIGS[-1]]
    for config in CONFIGS[:-1]:
        value, _, jv, ju = out[config]
        np.testing.assert_allclose(value, ref_value, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(jv, ref_jv, rtol=1e-5, atol=1e-5 * jnp.abs(ref_jv).max())
        for a, b in zip(jax.tree.leaves(ju), jax.tree.leaves(ref_ju), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5 * float(jnp.abs(b).max()))


# --- stability check and non-finite runs --------------------------------------------------------
RATE = 1000.0  # alpha / m in 1/s: stable for h <= 2 * 0.9 / RATE (semi-implicit Euler)


def _stiff_scene(rate=RATE):
    return ad.Scene(ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0])),
                    {"dust": ad.Particles([[0.0, 0.0, 0.0]], mass=1e-3, drag=rate * 1e-3)},
                    gravity=[0.0, 0.0, 0.0])


def test_stability_check_gives_the_stable_step_and_substeps():
    dt = 0.01
    h_max = 4 * sim.STABILITY_MARGIN / (2 * RATE)
    need = math.ceil(dt / h_max)
    with pytest.raises(ValueError, match="too stiff") as info:
        ad.simulate(_stiff_scene(), t1=0.1, dt=dt)
    message = str(info.value)
    stated = float(re.search(r"largest stable step ([0-9.e+-]+) s", message).group(1))
    assert stated == pytest.approx(h_max, rel=2e-3)
    assert f"substeps={need}" in message
    traj = ad.simulate(_stiff_scene(), t1=0.1, dt=dt, substeps=need)
    # relaxed to the flow at once (it's fast), and stable
    np.testing.assert_allclose(traj["dust"].velocities[-1, 0], [1.0, 0.0, 0.0], atol=1e-5)
    with pytest.raises(ValueError, match="too stiff"):
        ad.simulate(_stiff_scene(), t1=0.1, dt=dt, substeps=need - 1)


def test_stability_check_covers_springs_and_ground():
    dt = 1 / 60
    ground = ad.Ground(stiffness=1e5, damping=50.0)
    w2, c = 1e5, 50.0
    limit = 4 * sim.STABILITY_MARGIN
    h_max = (-2 * c + math.sqrt(4 * c * c + 4 * w2 * limit)) / (2 * w2)
    scene = ad.Scene(_flow(), {"dust": _dust(drag=0.0)}, ground=ground)
    with pytest.raises(ValueError, match=f"substeps={math.ceil(dt / h_max)}"):
        ad.simulate(scene, t1=dt, dt=dt)
    stiff_leaves = ad.Leaves.random(1, jax.random.key(0), REGION, stiffness=1e3)
    scene = ad.Scene(_flow(), {"leaves": stiff_leaves})
    with pytest.raises(ValueError, match="stiffness omega"):
        ad.simulate(scene, t1=dt, dt=dt)


def test_stability_check_covers_the_flow_gradient():
    """A particle 1 mm from a strong sink's 5 mm core: at one step per frame it was flung
    1.5 m away. The sink pulls it toward the axis like a spring of omega^2 = (drag / mass)
    |grad v|: refused at one substep, and where accepted it stays inside the core."""
    flow = ad.Flow(sink=ad.LineSource([[0.0, 0, 0]], strength=-10.0, core_radius=5e-3))
    scene = ad.Scene(flow, {"p": ad.Particles([[1e-3, 0, 0.5]])}, gravity=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="peak gradient"):
        ad.simulate(scene, t1=0.5, dt=1 / 60)
    need = ad.scenes.stable_substeps(scene, 1 / 60)
    traj = ad.simulate(scene, t1=0.5, dt=1 / 60, substeps=need)
    assert np.abs(np.asarray(traj["p"].positions[:, 0, 0])).max() < 5e-3


def test_max_stable_dt_without_cancellation_or_division_by_zero():
    """The positive root in a form that does not cancel: a 1e22 m/s drag rate gives its
    limit 2 margin / c, and rates that are not finite give 0 (no step passes)."""
    c = 1e22
    assert sim.max_stable_dt(StabilityRates(1.0, c)) == pytest.approx(
        2 * sim.STABILITY_MARGIN / c, rel=1e-12)
    assert sim.max_stable_dt(StabilityRates(0.0, 0.0)) == math.inf
    assert sim.max_stable_dt(StabilityRates(math.inf, 1.0)) == 0.0
    assert sim.max_stable_dt(StabilityRates(1.0, math.nan)) == 0.0
    fast = ad.Flow(v=ad.LineVortex([[0.0, 0, 0]], [1e38], core_radius=1e-3))
    scene = ad.Scene(fast, {"dust": _dust()})
    with pytest.raises(ValueError, match="not finite"):
        ad.simulate(scene, t1=0.1, dt=0.01)


def test_nonfinite_run_is_reported():
    """Unchecked, h r = 5: u - v grows by -4 per step and overflows float32 (3.4e38 = 4^64)
    around step 64 (the drag term r (u - v) overflows first, about 3 steps earlier)."""
    scene = _stiff_scene(rate=500.0)
    with pytest.raises(ad.SimulationError, match=r"frame: (\d+) at t = ") as info:
        ad.simulate(scene, t1=1.0, dt=0.01, check_stability=False)
    k = int(re.search(r"frame: (\d+)", str(info.value)).group(1))
    assert 60 <= k <= 64
    t_stated = float(re.search(r"at t = ([0-9.e+-]+) s", str(info.value)).group(1))
    assert t_stated == pytest.approx(k * 0.01, rel=1e-3)
    traj = ad.simulate(scene, t1=1.0, dt=0.01, check_stability=False, throw=False)
    assert traj.result == ad.RESULTS.nonfinite
    assert "non-finite" in traj.message
    finite = np.asarray(traj.finite)
    assert finite[:k].all() and not finite[k:].any()
    ok = ad.simulate(_stiff_scene(rate=50.0), t1=1.0, dt=0.01, throw=False)
    assert ok.result == ad.RESULTS.successful and ok.message.startswith("successful")
    assert "RESULTS<successful" in repr(ok.result)  # printed by name


# --- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, exc, words",
    [
        ({"t1": 0.105}, ValueError, "t1"),
        ({"t1": 0.0}, ValueError, "t1"),
        ({"t1": -1.0}, ValueError, "t1"),
        ({"t1": float("inf")}, ValueError, "t1"),
        ({"dt": 0.0}, ValueError, "dt"),
        ({"dt": "0.01"}, ValueError, "dt"),
        ({"save_every": 3}, ValueError, "save_every"),
        ({"save_every": 0}, ValueError, "save_every"),
        ({"save_every": 2.0}, ValueError, "save_every"),
        ({"substeps": 0}, ValueError, "substeps"),
        ({"checkpoint": "all"}, ValueError, "checkpoint"),
        ({"scene": "scene"}, TypeError, "scene"),
    ],
)
def test_bad_simulate_input(kwargs, exc, words):
    args = {"scene": ad.Scene(_flow(), {"dust": _dust()}), "t1": 0.1, "dt": 0.01} | kwargs
    with pytest.raises(exc, match=words):
        ad.simulate(**args)


@pytest.mark.parametrize(
    "kwargs, exc, words",
    [
        ({"flow": "wind"}, TypeError, "Scene.flow"),
        ({"bodies": {}}, ValueError, "Scene.bodies"),
        ({"bodies": [1]}, ValueError, "Scene.bodies"),
        ({"bodies": {"my dust": None}}, ValueError, "identifiers"),
        ({"bodies": {"dust": np.zeros((3, 3))}}, TypeError, "Scene.bodies"),
        ({"ground": 0.0}, TypeError, "Scene.ground"),
        ({"gravity": [0.0, -9.81]}, ValueError, "Scene.gravity"),
    ],
)
def test_bad_scene_input(kwargs, exc, words):
    args = {"flow": _flow(), "bodies": {"dust": _dust()}} | kwargs
    with pytest.raises(exc, match=words):
        ad.Scene(**args)
