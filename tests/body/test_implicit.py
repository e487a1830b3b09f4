"""Leaves with implicit springs (``spring_integration="implicit"``, issue 13): the rest shape,
the decay of a plucked leaf, a falling and a blown leaf against the explicit integrator with
many substeps, gradients against float64 finite differences, one step per 1/240 s in a
strong vortex core, and the stability check."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff import sim

DT = 1 / 240
STILL = ad.Flow(still=ad.Uniform(velocity=[0.0, 0.0, 0.0]))
K, C = 30.0, 0.01  # the built-in scenes' leaf springs: stiffness N/m, damping N s/m


def _leaves(mode, n=3, seed=0, region=None, **kw):
    region = region or ad.Box(lo=[-0.5, -0.5, 1.0], hi=[0.5, 0.5, 2.0])
    return ad.Leaves.random(n, jax.random.key(seed), region, spring_integration=mode,
                            stiffness=K, damping=C, **kw)


def _lengths(positions, leaves):
    spr = np.asarray(leaves.springs)
    p = np.asarray(positions)
    return np.linalg.norm(p[..., spr[:, 1], :] - p[..., spr[:, 0], :], axis=-1)


def test_spring_integration_is_checked():
    verts, tris = ad.leaf_template()
    with pytest.raises(ValueError,
                       match="spring_integration must be 'explicit', 'implicit' or 'xpbd'"):
        ad.Leaves(verts[None], tris, 1e-4,
                  spring_integration="backward")  # pyright: ignore[reportArgumentType]


def test_rest_shape_is_kept():
    """At rest without forces nothing moves; falling under gravity through still air the
    leaf keeps its edge lengths within 1% (the aerodynamic load strains it a little)."""
    leaves = _leaves("implicit")
    scene = ad.Scene(STILL, {"leaves": leaves}, gravity=(0.0, 0.0, 0.0))
    traj = ad.simulate(scene, 0.5, DT, save_every=30, check_stability=False)
    np.testing.assert_allclose(traj["leaves"].positions[-1], leaves.positions, atol=1e-7)
    falling = ad.simulate(ad.Scene(STILL, {"leaves": leaves}), 0.5, DT, save_every=30,
                          check_stability=False)
    strain = _lengths(falling["leaves"].positions, leaves) / np.asarray(leaves.rest_lengths) - 1
    assert np.all(np.isfinite(strain)) and np.abs(strain).max() < 0.01


def test_plucked_leaf_rings_down():
    """A leaf with its centre pulled 5 mm off the rim, no gravity and no air: the elastic plus
    kinetic energy never grows and falls below 2% within 0.5 s (spring damping; backward
    Euler damps the stiff modes further, never amplifies them)."""
    verts, tris = ad.leaf_template(0.07, 0.05, 0.003)
    plucked = verts.copy()
    plucked[0, 2] += 0.005
    rest = ad.Leaves(verts[None], tris, 2e-4, stiffness=K, damping=C)
    leaves = ad.Leaves(plucked[None], tris, 2e-4, rest_lengths=rest.rest_lengths, stiffness=K,
                       damping=C, normal_drag=0.0, tangential_drag=0.0,
                       spring_integration="implicit")
    scene = ad.Scene(STILL, {"leaves": leaves}, gravity=(0.0, 0.0, 0.0))
    traj = ad.simulate(scene, 0.5, DT, check_stability=False)
    stretch = _lengths(traj["leaves"].positions, leaves) - np.asarray(leaves.rest_lengths)
    elastic = 0.5 * (np.asarray(leaves.stiffness) * stretch**2).sum(-1)[:, 0]
    v = np.asarray(traj["leaves"].velocities)
    kinetic = 0.5 * (np.asarray(leaves.masses)[None, :, :, None] * v**2).sum((-1, -2, -3))
    energy = elastic + kinetic
    assert energy[0] > 1e-6
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])
    assert energy[-1] < 0.02 * energy[0]


def _centroids(flow, mode, substeps, t1=0.25, seed=0):
    scene = ad.Scene(flow, {"leaves": _leaves(mode, n=4, seed=seed)})
    traj = ad.simulate(scene, t1, DT, save_every=6, substeps=substeps, check_stability=False)
    return np.asarray(traj["leaves"].centroids)


@pytest.mark.parametrize(("flow", "tolerance"), [
    (STILL, DT * 9.81 * 0.25),
    (ad.Flow(wind=ad.Uniform(velocity=[4.0, 0.0, 2.5])), 0.03)], ids=["falling", "blown"])
def test_matches_the_explicit_reference(flow, tolerance):
    """Centroids over 0.25 s (four leaves, random orientations, in still air and in a
    4 m/s wind with an updraft) against explicit springs at 32 substeps: within
    ``tolerance`` at one step per 1/240 s, and converging at first order (half the step,
    half the difference).

    Tolerances: falling, h g t (10 mm): semi-implicit Euler's position lags free fall by
    h g t / 2 (5.1 mm at h = 1/240 s after 0.25 s; measured 4.7-4.9 mm, and 0.85 mm for the
    explicit integrator at its five substeps); blown, 30 mm (measured 9-24 mm, leaves
    travelling 0.16-0.40 m): the tumbling leaves' orientation, on which the aerodynamic
    forces depend, picks up the step's first-order error (2-4x the explicit integrator's
    per unit step). Beyond a fraction of a second single tumbling flights diverge in either
    integrator; benchmarks/bench_implicit.py compares the statistics of many leaves.
    """
    ref = _centroids(flow, "explicit", 32)
    assert np.linalg.norm(ref[-1] - ref[0], axis=-1).min() > 0.15
    dev1, dev2 = (np.linalg.norm(_centroids(flow, "implicit", n) - ref, axis=-1).max(0)
                  for n in (1, 2))
    assert np.all(dev1 < tolerance), dev1
    np.testing.assert_allclose(dev1 / dev2, 2.0, rtol=0.25)


def test_free_spin_keeps_its_angular_momentum():
    """A leaf spinning freely (no air, no gravity) at one step per 1/240 s keeps its angular
    momentum: the springs' transverse stiffness that turns their tension is explicit while
    an explicit step can follow it (implicit, it spun the leaf down by 70% in 0.5 s)."""
    verts, tris = ad.leaf_template(0.07, 0.05, 0.003)
    vel = np.cross([3.0, 20.0, 8.0], verts - verts.mean(0))
    leaves = ad.Leaves(verts[None], tris, 2e-4, velocities=vel[None], stiffness=K, damping=C,
                       normal_drag=0.0, tangential_drag=0.0, spring_integration="implicit")
    traj = ad.simulate(ad.Scene(STILL, {"leaves": leaves}, gravity=(0.0, 0.0, 0.0)), 0.5, DT,
                       save_every=120, check_stability=False)
    p, v = (np.asarray(a, np.float64)[:, 0] for a in (traj["leaves"].positions,
                                                       traj["leaves"].velocities))
    momentum = np.cross(p - p.mean(1, keepdims=True), v).sum(1)
    np.testing.assert_allclose(momentum[-1], momentum[0], rtol=1e-3)


def test_one_step_stays_finite_in_a_strong_vortex_core():
    """Leaves stretched to twice their rest lengths, released in a spiral vortex's 3 cm core
    (8 m^2/s swirl, -6 m^2/s sink): implicit springs at one step per 1/240 s stay finite
    and pull the leaves back to within 5% of their rest lengths; the explicit integrator
    at that step does not stay finite."""
    core = ad.Flow(core=ad.SpiralVortex(centre=[[0.0, 0.0, 0.0]], strength=[8.0],
                                        source_strength=[-6.0], core_radius=0.03))
    rest = _leaves("explicit", n=3, region=ad.Box(lo=[-0.02, -0.02, 1.0], hi=[0.02, 0.02, 1.1]))
    centre = rest.positions.mean(1, keepdims=True)
    stretched = centre + 2.0 * (rest.positions - centre)

    def run(mode):
        leaves = dataclasses.replace(rest, positions=stretched, spring_integration=mode)
        traj = ad.simulate(ad.Scene(core, {"leaves": leaves}), 0.5, DT, save_every=30,
                           check_stability=False, throw=False)
        return leaves, traj

    leaves, traj = run("implicit")
    assert bool(np.all(traj.finite))
    ratio = _lengths(traj["leaves"].positions, leaves) / np.asarray(leaves.rest_lengths)
    assert ratio[0].max() > 1.9
    assert np.abs(ratio[-1] - 1).max() < 0.05
    assert not bool(np.all(run("explicit")[1].finite))


def test_stability_check_drops_the_springs():
    """Implicit springs leave the aerodynamic drag, its pull by the flow's gradient and the
    ground to limit the step, and the refusal names them."""
    scene, _ = ad.scenes.get("cyclone_bin", n=4)
    implicit = eqx.tree_at(lambda s: s.bodies["leaves"], scene,
                           dataclasses.replace(scene["leaves"], spring_integration="implicit"))
    explicit_dt = sim.max_stable_dt(sim.stability_rates(scene))
    rates = sim.stability_rates(implicit)
    assert sim.max_stable_dt(rates) > 2.5 * explicit_dt
    names = [name for name, _, _ in rates.parts]
    assert not any("springs" in name for name in names)
    assert any("aerodynamic drag" in name for name in names)
    assert sum(w2 for _, w2, _ in rates.parts) == pytest.approx(rates.omega2)
    with pytest.raises(ValueError, match="limited by 'leaves' aerodynamic drag") as err:
        ad.simulate(implicit, 4.0, DT)
    assert "spring_integration" not in str(err.value)
    with pytest.raises(ValueError, match=r"limited by 'leaves' springs \(explicit\)") as err:
        ad.simulate(scene, 4.0, DT)
    assert "spring_integration='implicit'" in str(err.value)


@pytest.mark.parametrize("mode", ["implicit", "xpbd"])
def test_gradients_match_finite_differences(x64, mode):
    """d(final centroid and a vertex) / d(wind, stiffness) through 12 steps of 1/240 s
    (implicit springs; xpbd's constraints), in float64, against central differences."""
    leaves = _leaves(mode, n=1)

    def loss(theta):
        wind, stiffness = theta[0], theta[1]
        flow = ad.Flow(wind=ad.Uniform(velocity=jnp.stack([wind, 0.0 * wind, 2.0 + 0 * wind])))
        body = eqx.tree_at(lambda b: b.stiffness, leaves, stiffness * leaves.stiffness / 30.0)
        traj = ad.simulate(ad.Scene(flow, {"leaves": body}), 12 * DT, DT, save_every=12,
                           check_stability=False, checkpoint="none")
        c = traj["leaves"].centroids[-1]
        return jnp.sum(c[:, 0] * c[:, 2]) + jnp.sum(traj["leaves"].positions[-1, :, 0, 1])

    theta = jnp.asarray([3.0, 30.0])
    value_and_grad = jax.jit(jax.value_and_grad(loss))
    _, grad = value_and_grad(theta)
    for i, eps in enumerate((1e-4, 1e-2)):
        e = jnp.zeros(2).at[i].set(eps)
        fd = (value_and_grad(theta + e)[0] - value_and_grad(theta - e)[0]) / (2 * eps)
        np.testing.assert_allclose(grad[i], fd, rtol=1e-5, atol=1e-9)


# --- spring_integration="xpbd": compliant constraints and implicit drag ---------------------


def test_xpbd_rest_shape_is_kept():
    """At rest without forces nothing moves; falling through still air at one step per
    1/240 s the edge lengths stay within 1%."""
    leaves = _leaves("xpbd")
    scene = ad.Scene(STILL, {"leaves": leaves}, gravity=(0.0, 0.0, 0.0))
    traj = ad.simulate(scene, 0.5, DT, save_every=30)
    np.testing.assert_allclose(traj["leaves"].positions[-1], leaves.positions, atol=1e-7)
    falling = ad.simulate(ad.Scene(STILL, {"leaves": leaves}), 0.5, DT, save_every=30)
    strain = _lengths(falling["leaves"].positions, leaves) / np.asarray(leaves.rest_lengths) - 1
    assert np.all(np.isfinite(strain)) and np.abs(strain).max() < 0.01


def test_xpbd_plucked_leaf_rings_down():
    """The plucked leaf of test_plucked_leaf_rings_down with constraints: its elastic plus
    kinetic energy falls below 2% within 0.5 s and never rises by more than 2% of its start
    in a step (the mass-spring energy measured here is not what the constraint step keeps:
    measured up to 1%)."""
    verts, tris = ad.leaf_template(0.07, 0.05, 0.003)
    plucked = verts.copy()
    plucked[0, 2] += 0.005
    rest = ad.Leaves(verts[None], tris, 2e-4, stiffness=K, damping=C)
    leaves = ad.Leaves(plucked[None], tris, 2e-4, rest_lengths=rest.rest_lengths, stiffness=K,
                       damping=C, normal_drag=0.0, tangential_drag=0.0,
                       spring_integration="xpbd")
    scene = ad.Scene(STILL, {"leaves": leaves}, gravity=(0.0, 0.0, 0.0))
    traj = ad.simulate(scene, 0.5, DT)
    stretch = _lengths(traj["leaves"].positions, leaves) - np.asarray(leaves.rest_lengths)
    elastic = 0.5 * (np.asarray(leaves.stiffness) * stretch**2).sum(-1)[:, 0]
    v = np.asarray(traj["leaves"].velocities)
    kinetic = 0.5 * (np.asarray(leaves.masses)[None, :, :, None] * v**2).sum((-1, -2, -3))
    energy = elastic + kinetic
    assert energy[0] > 1e-6
    assert np.all(np.diff(energy) <= 0.02 * energy[0])
    assert energy[-1] < 0.02 * energy[0]


@pytest.mark.parametrize(("flow", "tolerance"), [
    (STILL, 0.02),
    (ad.Flow(wind=ad.Uniform(velocity=[4.0, 0.0, 2.5])), 0.05)], ids=["falling", "blown"])
def test_xpbd_matches_the_explicit_reference(flow, tolerance):
    """Centroids over 0.25 s (as test_matches_the_explicit_reference) against explicit springs
    at 32 substeps, at one step per 1/240 s."""
    ref = _centroids(flow, "explicit", 32)
    dev = np.linalg.norm(_centroids(flow, "xpbd", 1) - ref, axis=-1).max(0)
    assert np.all(dev < tolerance), dev


def test_xpbd_free_spin_keeps_its_angular_momentum():
    """A leaf spinning freely at one step per 1/240 s keeps its angular momentum to float
    rounding: the constraints' angular impulse is given back as a rigid spin (without it
    the leaf lost 37% in 0.5 s)."""
    verts, tris = ad.leaf_template(0.07, 0.05, 0.003)
    vel = np.cross([3.0, 20.0, 8.0], verts - verts.mean(0))
    leaves = ad.Leaves(verts[None], tris, 2e-4, velocities=vel[None], stiffness=K, damping=C,
                       normal_drag=0.0, tangential_drag=0.0, spring_integration="xpbd")
    traj = ad.simulate(ad.Scene(STILL, {"leaves": leaves}, gravity=(0.0, 0.0, 0.0)), 0.5, DT,
                       save_every=120)
    p, v = (np.asarray(a, np.float64)[:, 0] for a in (traj["leaves"].positions,
                                                       traj["leaves"].velocities))
    m = np.asarray(leaves.masses, np.float64)[0][:, None]
    centre = (m * p).sum(1, keepdims=True) / m.sum()
    momentum = np.cross(p - centre, m * v).sum(1)
    np.testing.assert_allclose(momentum[-1], momentum[0], rtol=1e-5)
    np.testing.assert_allclose((m * v).sum(1)[-1], (m * v).sum(1)[0], atol=1e-7)


def test_xpbd_one_step_stays_finite_in_a_strong_vortex_core():
    """The stretched leaves of test_one_step_stays_finite_in_a_strong_vortex_core with
    constraints and implicit drag: finite at one step per 1/240 s and pulled back from twice
    their rest lengths to within 50% (measured 39%: in the core the drag, at rates far
    above 1/h, holds them stretched against four constraint passes; the implicit springs
    reach 5% there, with the drag explicit)."""
    core = ad.Flow(core=ad.SpiralVortex(centre=[[0.0, 0.0, 0.0]], strength=[8.0],
                                        source_strength=[-6.0], core_radius=0.03))
    rest = _leaves("xpbd", n=3, region=ad.Box(lo=[-0.02, -0.02, 1.0], hi=[0.02, 0.02, 1.1]))
    centre = rest.positions.mean(1, keepdims=True)
    leaves = dataclasses.replace(rest, positions=centre + 2.0 * (rest.positions - centre))
    traj = ad.simulate(ad.Scene(core, {"leaves": leaves}), 0.5, DT, save_every=30,
                       check_stability=False, throw=False)
    assert bool(np.all(traj.finite))
    ratio = _lengths(traj["leaves"].positions, leaves) / np.asarray(leaves.rest_lengths)
    assert np.abs(ratio[-1] - 1).max() < 0.5


def test_xpbd_stability_check():
    """With constraints and implicit drag the cyclone bin passes at one step per 1/240 s
    (explicit: 5); the check then names the implicit drag against the flow's gradient and
    the ground, and is checked at both ends of the drag's rates (sim.max_stable_dt)."""
    scene, _ = ad.scenes.get("cyclone_bin", n=4)
    xpbd = eqx.tree_at(lambda s: s.bodies["leaves"], scene,
                       dataclasses.replace(scene["leaves"], spring_integration="xpbd"))
    rates = sim.stability_rates(xpbd)
    assert ad.scenes.stable_substeps(xpbd, DT) == 1
    names = [name for name, _, _ in rates.parts]
    assert names == ["'leaves' drag (implicit) x the flow's gradient", "ground contact"]
    ground = sim.max_stable_dt(sim.StabilityRates(*rates.parts[1][1:]))
    assert sim.max_stable_dt(rates) == pytest.approx(min(ground, sim.max_stable_dt(
        sim.StabilityRates(rates.omega2, rates.damping))))
    with pytest.raises(ValueError, match=r"limited by .*'leaves' drag \(implicit\) x the"):
        ad.simulate(xpbd, 4.0, 2 * DT)
