"""Shadow particles: exact values, a point particle's derivatives (design/shadow.py)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff import scenes
from aerodiff.design.shadow import shadow_trajectory

DT, T1 = 0.01, 0.5


def _final_centroids(scene, shadow_rate=None, save_every=1):
    """Final centroids (B, 3) of ``scene``, through its shadow particles when given a rate."""
    traj = ad.simulate(scene if shadow_rate is None else jax.lax.stop_gradient(scene), T1, DT,
                       save_every=save_every, check_stability=False, throw=False)
    if shadow_rate is not None:
        traj = shadow_trajectory(traj, scene.flow, scene.gravity, shadow_rate)
    return traj["dust"].centroids[-1]


def _swirl_scene(rate):
    flow = ad.Flow(wind=ad.Uniform([0.6, 0.1, 0.0]),
                   cyclone=ad.LineVortex([[0.2, 0.1, 0.0]], [1.5], core_radius=0.15),
                   drain=ad.PointSource([[0.3, -0.2, 0.4]], [-0.3], core_radius=0.1))
    x0 = np.array([[0.0, 0.0, 0.5], [0.3, 0.2, 0.2], [-0.2, 0.3, 0.6]])
    mass = np.array([1e-3, 2e-3, 1.5e-3])
    return ad.Scene(flow, {"dust": ad.Particles(x0, mass=mass, drag=rate * mass)})


def test_shadow_of_a_particle_is_the_particle(x64):
    """Particles with drag / mass = rate, frames at every step: the shadow's derivatives are
    the simulator's own (the same semi-implicit Euler recurrence), and so are its values."""
    rate = 3.0
    scene = _swirl_scene(rate)
    params, static = eqx.partition(scene.flow, eqx.is_inexact_array)
    direction = jax.tree.map(lambda a: jnp.cos(jnp.arange(a.size, dtype=a.dtype)).reshape(a.shape),
                             params)

    def along(shadow_rate):
        def f(p):
            return _final_centroids(eqx.tree_at(lambda s: s.flow, scene,
                                                eqx.combine(p, static)), shadow_rate)
        return jax.jvp(f, (params,), (direction,))

    exact, d_exact = along(None)
    shadow, d_shadow = along(rate)
    np.testing.assert_allclose(shadow, exact, rtol=1e-12)
    np.testing.assert_allclose(d_shadow, d_exact, rtol=1e-9, atol=1e-12)
    assert float(jnp.abs(d_exact).max()) > 1e-3
    # a different rate gives different (smoothed) derivatives but the same values
    other, d_other = along(0.5)
    np.testing.assert_allclose(other, exact, rtol=1e-12)
    assert not np.allclose(d_other, d_exact, rtol=1e-2)


def test_shadow_leaf_follows_its_centroid_with_a_relaxing_particle_slope(x64):
    """Leaves in a uniform wind U: the values are the leaves' own centroids; the derivative of
    a centroid w.r.t. U is the discrete exponential relaxation of a particle at the shadow's
    rate r, the same for every leaf whatever it does: dv_k/dU = 1 - (1 - h r)^k,
    dx_k/dU = h sum_{j<=k} dv_j (identity in x, y, z)."""
    leaves = ad.Leaves.random(3, jax.random.key(0), ad.Box(lo=[-0.3, -0.3, 0.5],
                                                           hi=[0.3, 0.3, 0.8]))
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.3])), {"leaves": leaves},
                     ground=ad.Ground())
    rate, save_every, t1, dt = 0.8, 4, 0.4, 1 / 240

    def centroids(wind, shadow):
        s = eqx.tree_at(lambda q: q.flow["wind"].velocity, scene, wind)
        tr = ad.simulate(jax.lax.stop_gradient(s) if shadow else s, t1, dt,
                         save_every=save_every, substeps=2, throw=False)
        if shadow:
            tr = shadow_trajectory(tr, s.flow, s.gravity, rate)
        return tr["leaves"].centroids

    wind = scene.flow["wind"].velocity
    jac = jax.jacfwd(lambda w: centroids(w, True))(wind)  # (F, L, 3, 3)
    np.testing.assert_allclose(centroids(wind, True), centroids(wind, False), rtol=1e-12)
    h = dt * save_every
    k = np.arange(jac.shape[0])
    dv = 1.0 - (1.0 - h * rate) ** k
    dx = h * np.concatenate([[0.0], np.cumsum(dv[1:])])
    expected = dx[:, None, None, None] * np.eye(3)[None, None]
    np.testing.assert_allclose(jac, np.broadcast_to(expected, jac.shape), rtol=1e-10,
                               atol=1e-14)


def test_shadow_is_finite_at_rest_and_keeps_other_fields():
    scene = _swirl_scene(2.0)
    still = eqx.tree_at(lambda s: s.flow, scene, ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])))
    traj = ad.simulate(still, T1, DT, save_every=5)
    shadow = shadow_trajectory(traj, still.flow, still.gravity, 0.5)
    for a, b in zip(jax.tree.leaves(shadow), jax.tree.leaves(traj), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    g = jax.grad(lambda f: jnp.sum(shadow_trajectory(traj, f, still.gravity, 0.5)["dust"]
                                   .centroids[-1]))(still.flow)
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(g))


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), "fast", True])
def test_bad_shadow_rate(rate):
    scene = _swirl_scene(2.0)
    traj = ad.simulate(scene, 0.05, DT)
    with pytest.raises(ValueError, match="shadow_rate must be a positive number"):
        shadow_trajectory(traj, scene.flow, scene.gravity, rate)


def test_solve_rejects_bad_gradients_before_tracing():
    p = scenes.problem("cyclone_bin", small=True)
    kwargs = {**p.solve_kwargs(), "verbose": False}
    with pytest.raises(ValueError, match="solve: gradients must be 'exact' or 'shadow'"):
        ad.solve(p.scene, p.targets, p.free, **{**kwargs, "gradients": "smooth"})
    with pytest.raises(ValueError, match="solve: shadow_rate must be a positive number"):
        ad.solve(p.scene, p.targets, p.free, **{**kwargs, "gradients": "shadow",
                                                "shadow_rate": 0.0})
    bodies_free = ad.free(p.scene, "flow.wind.velocity", "bodies.leaves.normal_drag")
    with pytest.raises(ValueError, match=r"gravity only; free bodies\.leaves\.normal_drag"):
        ad.solve(p.scene, p.targets, bodies_free, **{**kwargs, "gradients": "shadow"})


def test_shadow_solve_catches_more_six_triangle_leaves():
    """The cyclone bin with 30 six-triangle leaves: the shadow-gradient solve the problem sets
    up catches clearly more of them than the rough design (13 -> 25 here; with 12 leaves a
    few flips of chaotic flights hide the trend). Without the problem's second draw, which
    would double the test's time."""
    p = scenes.problem("cyclone_bin", small=True, n=30, body="leaves", max_steps=12)
    assert p.settings.gradients == "shadow" and len(p.ensemble) == scenes.LEAF_ENSEMBLE
    kwargs = {**p.solve_kwargs(), "verbose": False}
    del kwargs["ensemble"]
    res = ad.solve(p.scene, p.targets, p.free, **kwargs)
    before, after = res.initial_report[0]["met"], res.report[0]["met"]
    assert after >= before + 5, (before, after, res.message)
    assert res.stats["gradients"] == "shadow"
    assert res.history[-1]["best_loss"] < res.history[0]["loss"]
