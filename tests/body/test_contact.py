"""Ground contact: resting, sliding to a stop under friction, lifting off in an upward flow.

The contact is a penalty on the softplus-smoothed depth: with stiffness k (per unit mass) and
width w, a point at rest sits where k w softplus(d / w) = g, at depth d = w ln(e^{g/(k w)} - 1)
(about g / k). Friction is Coulomb with coefficient mu, regularised below ``slip_speed``.
"""

import numpy as np
import pytest

import aerodiff as ad

G = 9.81
GROUND = ad.Ground()
K, W, MU = float(GROUND.stiffness), float(GROUND.softness), float(GROUND.friction)
Z_REST = -W * np.log(np.expm1(G / (K * W)))
DT = 1 / 240
V_SLIDE = 1.0
UPDRAFT, RATE = 10.0, 2.0  # upward flow (m/s) and alpha / m (1/s) of the lifted particles


@pytest.fixture(scope="module")
def runs():
    """One particle resting at the contact's equilibrium, one dropped from 2 cm, one sliding;
    the same three in still air without air drag (friction alone) and in an updraft."""
    x0 = np.array([[0.0, 0.0, Z_REST], [1.0, 0.0, 0.02], [2.0, 0.0, Z_REST]])
    v0 = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [V_SLIDE, 0.0, 0.0]])
    out = {}
    for name, wind, drag in (("still", 0.0, 0.0), ("updraft", UPDRAFT, RATE * 1e-3)):
        scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, wind])),
                         {"p": ad.Particles(x0, v0, mass=1e-3, drag=drag)}, ground=GROUND)
        traj = ad.simulate(scene, t1=1.0, dt=DT, save_every=4)
        out[name] = (np.asarray(traj.times), np.asarray(traj["p"].positions, np.float64),
                     np.asarray(traj["p"].velocities, np.float64))
    return out


def test_resting_particle_stays_at_the_contact_equilibrium(runs):
    _, x, v = runs["still"]
    assert 0.3 * G / K < -Z_REST < G / K  # the sag is about g / stiffness
    np.testing.assert_allclose(x[:, 0, 2], Z_REST, atol=1e-6)
    assert np.abs(v[:, 0]).max() < 1e-4
    np.testing.assert_allclose(x[:, 0, :2], 0.0, atol=1e-7)


def test_dropped_particle_settles(runs):
    t, x, v = runs["still"]
    settled = t > 0.3
    np.testing.assert_allclose(x[settled, 1, 2], Z_REST, atol=2e-5)
    assert np.abs(v[settled, 1]).max() < 1e-2
    # it did not bounce back up: dropping 2 cm gives 0.63 m/s at contact, well damped
    landed = np.argmax(x[:, 1, 2] < 0)
    assert x[landed:, 1, 2].max() < 0.005


def test_sliding_particle_stops_by_friction(runs):
    """Coulomb friction decelerates at mu g: it stops after v^2 / (2 mu g) without reversing.
    The friction rate is treated implicitly (v / (1 + h rate)), which weakens it by about
    h mu g / v: the stopping distance is right within a few h mu g / v0."""
    t, x, v = runs["still"]
    vx = v[:, 2, 0]
    assert vx.min() >= 0.0  # never reverses
    stop_time = V_SLIDE / (MU * G)
    stopped = t > 1.5 * stop_time
    assert np.abs(v[stopped, 2]).max() < 1e-3
    distance = x[-1, 2, 0] - 2.0
    expected = V_SLIDE**2 / (2 * MU * G)
    assert abs(distance / expected - 1) < 3 * DT * MU * G / V_SLIDE + 0.01
    # and while fast it decelerates at mu g
    fast = vx > 0.5 * V_SLIDE
    np.testing.assert_allclose(vx[fast], V_SLIDE - MU * G * t[fast], atol=0.05 * V_SLIDE)
    np.testing.assert_allclose(x[:, 2, 2], Z_REST, atol=1e-5)  # it stays on the ground


def test_updraft_lifts_particles_off_the_ground(runs):
    """Above the ground a particle relaxes to the flow less its terminal speed:
    v(t) = v_inf (1 - e^{-rt}) with v_inf = U - g / r, z(t) = v_inf (t - (1 - e^{-rt}) / r).
    The contact pushes for a few steps at the start, hence the looser height tolerance."""
    t, x, v = runs["updraft"]
    v_inf = UPDRAFT - G / RATE
    vz = v_inf * (1 - np.exp(-RATE * t))
    z = Z_REST + v_inf * (t - (1 - np.exp(-RATE * t)) / RATE)
    late = t > 0.5
    for i in (0, 2):  # the two that started on the ground
        np.testing.assert_allclose(v[late, i, 2], vz[late], rtol=0.01)
        np.testing.assert_allclose(x[late, i, 2], z[late], rtol=0.03)
    assert np.all(x[-1, :, 2] > 2.0)


@pytest.mark.parametrize("name, value", [("stiffness", 0.0), ("damping", -1.0),
                                         ("friction", -0.1), ("softness", 0.0),
                                         ("slip_speed", -1.0), ("height", [0.0, 1.0])])
def test_bad_input(name, value):
    with pytest.raises(ValueError, match=f"Ground.{name}"):
        ad.Ground(**{name: value})
