"""Particles (eqs 5-6): relaxation to the flow, terminal speed, the paper's figure 3, bad input.

Semi-implicit Euler on dv/dt = r (u - v) + g with r = alpha / m has the exact discrete solution
(q = 1 - h r, w = u + g / r the velocity the particle relaxes to)

    v_n = w - q^n (w - v_0),
    x_n = x_0 + h sum_{k=1..n} v_k = x_0 + n h w - h (w - v_0) q (1 - q^n) / (1 - q),

and the continuous one v(t) = w - e^{-rt} (w - v_0), x(t) = x_0 + w t - (w - v_0)(1 - e^{-rt}) / r.
"""

import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad

DT = 0.01
T1 = 1.0
RATES = np.array([2.0, 5.0, 10.0, 20.0])  # alpha / m in 1/s; h r <= 0.2
MASS = np.array([1e-3, 2e-3, 5e-4, 1e-3])


def _discrete(w, v0, x0, r, n, h):
    q = 1.0 - h * r
    v = w - q**n * (w - v0)
    x = x0 + n * h * w - h * (w - v0) * q * (1.0 - q**n) / (1.0 - q)
    return x, v


def _continuous(w, v0, x0, r, t):
    e = np.exp(-r * t)
    return x0 + w * t - (w - v0) * (1.0 - e) / r, w - e * (w - v0)


@pytest.fixture(scope="module")
def runs():
    """Two scenes of one structure (one compile): a breeze without gravity, still air with it."""
    x0 = np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 3.0], [-1.0, 0.5, 0.0], [0.0, -1.0, 2.0]])
    v0 = np.array([[0.0, 0.0, 0.0], [1.0, -1.0, 0.5], [-2.0, 0.0, 1.0], [0.0, 3.0, 0.0]])
    particles = ad.Particles(x0, v0, mass=MASS, drag=MASS * RATES)
    out = {}
    for name, wind, gravity in (("breeze", [1.5, -0.5, 0.25], [0.0, 0.0, 0.0]),
                                ("still", [0.0, 0.0, 0.0], [0.0, 0.0, -9.81])):
        scene = ad.Scene(ad.Flow(wind=ad.Uniform(wind)), {"dust": particles}, gravity=gravity)
        traj = ad.simulate(scene, t1=T1, dt=DT, save_every=10)
        w = np.asarray(wind)[None] + np.asarray(gravity)[None] / RATES[:, None]
        out[name] = (traj, w, x0, v0)
    return out


@pytest.mark.parametrize("name", ["breeze", "still"])
def test_matches_exact_discrete_recurrence(runs, name):
    traj, w, x0, v0 = runs[name]
    t = np.asarray(traj.times)
    n = np.round(t / DT)[:, None, None]
    x, v = _discrete(w[None], v0[None], x0[None], RATES[None, :, None], n, DT)
    pos, vel = np.asarray(traj["dust"].positions), np.asarray(traj["dust"].velocities)
    scale_v = np.abs(w - v0).max()
    np.testing.assert_allclose(vel, v, atol=2e-6 * (scale_v + np.abs(w).max()), rtol=0)
    np.testing.assert_allclose(pos, x, atol=1e-5 * (np.abs(x).max() + 1), rtol=0)
    assert traj.result == ad.RESULTS.successful
    assert bool(np.all(np.asarray(traj.finite)))


@pytest.mark.parametrize("name", ["breeze", "still"])
def test_matches_continuous_solution_within_dt_error(runs, name):
    """With q = e^{-hr - d}, d = -ln(1 - hr) - hr ~ (hr)^2 / 2, |q^n - e^{-rnh}| <= n d e^{-rnh}
    <= d / (e h r) for every n; the Riemann sum behind x_n is off by at most h |w - v0| (the
    q^n error adds less): the tolerances follow from dt."""
    traj, w, x0, v0 = runs[name]
    t = np.asarray(traj.times)[:, None, None]
    x, v = _continuous(w[None], v0[None], x0[None], RATES[None, :, None], t)
    dv = np.abs(w - v0)[None]
    r = RATES[None, :, None]
    d = -np.log1p(-DT * r) - DT * r
    vel, pos = np.asarray(traj["dust"].velocities), np.asarray(traj["dust"].positions)
    assert np.all(np.abs(vel - v) <= d / (np.e * DT * r) * dv + 1e-5)
    assert np.all(np.abs(pos - x) <= 2 * DT * dv + 1e-5)
    # and the error is really first order, not zero: the recurrence is not the closed form
    assert np.abs(vel - v).max() > 1e-3 * DT * dv.max()


def test_terminal_and_relaxation_rates(runs):
    """Terminal speed m g / alpha in still air; the flow velocity after many 1/r in a breeze."""
    traj, w, _, v0 = runs["still"]
    vz = np.asarray(traj["dust"].velocities)[-1, :, 2]
    expected = -MASS * 9.81 / (MASS * RATES)
    # after T1 = 1 s the slowest particle (r = 2/s) is still a fraction q^n short of it
    q_n = (1 - DT * RATES) ** round(T1 / DT)
    np.testing.assert_allclose(vz, expected - q_n * (expected - v0[:, 2]), rtol=1e-5)
    np.testing.assert_allclose(vz[2:], expected[2:], rtol=1e-3)
    traj, w, _, _ = runs["breeze"]
    np.testing.assert_allclose(np.asarray(traj["dust"].velocities)[-1, 2:], w[2:], atol=1e-3)
    # centroids of particles are their positions
    np.testing.assert_array_equal(np.asarray(traj["dust"].centroids),
                                  np.asarray(traj["dust"].positions))
    assert traj["dust"].orientations is None


# --- the paper's figure 3: uniform flow past a line source, the Rankine half-body ------------
U, A_SRC = 1.0, 1.0
NOSE = A_SRC / (2 * np.pi * U)  # stagnation point upstream of the source


def _intrusion(positions):
    """How far (m) points are inside the half-body, measured by the stream function.

    psi = U |y| + a theta / (2 pi) with theta = atan2(|y|, x); the half-body is psi < a / 2,
    and (a / 2 - psi) / U is the depth below its surface in units of a far-downstream width.
    """
    x, y = positions[..., 0], np.abs(positions[..., 1])
    psi = U * y + A_SRC * np.arctan2(y, x) / (2 * np.pi)
    return np.maximum(0.0, A_SRC / 2 - psi) / U


def _radial_intrusion(positions):
    """Radial depth inside r(theta) = a (pi - theta) / (2 pi U sin theta)."""
    x, y = positions[..., 0], np.abs(positions[..., 1])
    theta = np.arctan2(y, x)
    r_body = A_SRC * (np.pi - theta) / (2 * np.pi * U * np.maximum(np.sin(theta), 1e-12))
    return np.maximum(0.0, r_body - np.hypot(x, y))


@pytest.fixture(scope="module")
def half_body():
    flow = ad.Flow(wind=ad.Uniform([U, 0.0, 0.0]),
                   source=ad.LineSource([[0.0, 0.0, 0.0]], A_SRC))
    y0 = np.array([0.001, 0.003, 0.01, 0.03, 0.1, 0.3, -0.001, -0.01])
    x0 = np.stack([np.full_like(y0, -1.5), y0, np.zeros_like(y0)], -1)
    v0 = np.asarray(flow.velocity(jnp.asarray(x0, jnp.float32)))
    out = {}
    # rates r = alpha / m below and above 4 k = 8 pi U^2 / a: near the stagnation point the
    # flow decelerates as -k (x - x_s) with k = 2 pi U^2 / a, and a particle relaxing at rate r
    # overshoots into the body only when underdamped, r < 4 k
    for rate in (4.0, 12.0, 100.0):
        scene = ad.Scene(flow, {"p": ad.Particles(x0, v0, mass=1e-3, drag=1e-3 * rate)},
                         gravity=[0.0, 0.0, 0.0])
        # two substeps: the fastest particles feel the source's core gradient as a stiffness
        traj = ad.simulate(scene, t1=4.0, dt=0.01, save_every=5, substeps=2)
        out[rate] = np.asarray(traj["p"].positions, np.float64)
    return out


def test_stagnation_point_and_width_of_the_flow():
    """Closed forms the particle test relies on: v = 0 at x = -a / (2 pi U), and the body's
    far-downstream full width a / U (the flow there is U again)."""
    flow = ad.Flow(wind=ad.Uniform([U, 0.0, 0.0]),
                   source=ad.LineSource([[0.0, 0.0, 0.0]], A_SRC))
    v = np.asarray(flow.velocity(jnp.array([[-NOSE, 0.0, 0.0], [1e4, 0.0, 0.0]])))
    assert np.abs(v[0]).max() < 1e-6
    np.testing.assert_allclose(v[1], [U + A_SRC / (2 * np.pi * 1e4), 0, 0], rtol=1e-6)


def test_tracers_stay_outside_the_half_body(half_body):
    depth = {rate: _intrusion(pos).max() for rate, pos in half_body.items()}
    for rate, d in depth.items():
        # an inertial particle lags the flow by about U / r: the tolerance shrinks with m/alpha
        assert d <= 0.2 * U / rate, (rate, d)
    assert depth[4.0] > depth[12.0] > 0.0  # slow particles do cut in, and less as r grows
    assert depth[100.0] <= 1e-4
    assert _radial_intrusion(half_body[100.0]).max() <= 1e-3 * NOSE
    # and they really went past the nose: downstream of the source at the end
    assert np.all(half_body[100.0][-1, :, 0] > 0.5)
    # off-axis particles followed the body's surface outwards (width a / U far downstream)
    assert np.abs(half_body[100.0][-1, :, 1]).min() > 0.2 * A_SRC / U


# --- bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, exc, words",
    [
        ({"positions": np.zeros((3,))}, ValueError, "Particles.positions"),
        ({"positions": np.zeros((2, 2))}, ValueError, "Particles.positions"),
        ({"positions": np.zeros((0, 3))}, ValueError, "Particles.positions"),
        ({"positions": "here"}, TypeError, "Particles.positions"),
        ({"positions": [[0.0, np.nan, 0.0]]}, ValueError, "Particles.positions"),
        ({"positions": np.zeros((2, 3)), "velocities": np.zeros((3, 3))}, ValueError,
         "Particles.velocities"),
        ({"positions": np.zeros((2, 3)), "mass": -1.0}, ValueError, "Particles.mass"),
        ({"positions": np.zeros((2, 3)), "mass": 0.0}, ValueError, "Particles.mass"),
        ({"positions": np.zeros((2, 3)), "mass": [1.0, 2.0, 3.0]}, ValueError, "Particles.mass"),
        ({"positions": np.zeros((2, 3)), "drag": [1.0, -1.0]}, ValueError, "Particles.drag"),
    ],
)
def test_bad_input(kwargs, exc, words):
    with pytest.raises(exc, match=words):
        ad.Particles(**kwargs)


def test_defaults_fall_like_a_light_leaf():
    """The default particle (1 g) falls at m g / alpha, 1-2 m/s, not like a stone."""
    p = ad.Particles([[0.0, 0.0, 1.0]])
    assert 1.0 <= p.terminal_speed(9.81) <= 2.0
    assert p.terminal_speed(9.81) == pytest.approx(1.5, rel=0.01)


def test_random_places_n_particles_in_the_region():
    import jax

    box = ad.Box(lo=[-3.0, -1.0, 0.5], hi=[-1.0, 1.0, 1.5])
    p = ad.Particles.random(40, jax.random.key(0), box, mass=2e-3, drag=[4e-3] * 40)
    x = np.asarray(p.positions)
    assert x.shape == (40, 3) and np.all(x >= [-3, -1, 0.5]) and np.all(x <= [-1, 1, 1.5])
    np.testing.assert_array_equal(x, np.asarray(box.sample(jax.random.key(0), 40)))
    assert np.all(np.asarray(p.mass) == 2e-3) and np.all(np.asarray(p.velocities) == 0)
    default = ad.Particles.random(3, jax.random.key(1), ad.Sphere([0.0, 0.0, 1.0], 0.2),
                                  velocities=np.ones((3, 3)))
    assert default.terminal_speed(9.81) == ad.Particles([[0.0, 0, 0]]).terminal_speed(9.81)
    assert np.all(np.asarray(default.velocities) == 1)


@pytest.mark.parametrize(("args", "kwargs", "exc", "words"), [
    ((0, "key", "box"), {}, ValueError, "Particles.random: n must be a positive integer"),
    ((2.0, "key", "box"), {}, ValueError, "Particles.random: n must be"),
    ((3, 0, "box"), {}, TypeError, "Particles.random: key must be a JAX random key"),
    ((3, "key", [0.0, 0.0, 0.0]), {}, TypeError, "Particles.random: region must be a region"),
    ((3, "key", "box"), {"mass": -1.0}, ValueError, "Particles.mass"),
    ((3, "key", "box"), {"drag": [1e-3, 2e-3]}, ValueError, "Particles.drag"),
    ((3, "key", "box"), {"velocities": np.zeros((2, 3))}, ValueError, "Particles.velocities"),
])
def test_random_bad_input(args, kwargs, exc, words):
    import jax

    stand_in = {"key": jax.random.key(0), "box": ad.Box(lo=[0.0, 0, 0], hi=[1.0, 1, 1])}
    args = [stand_in.get(a, a) if isinstance(a, str) else a for a in args]
    with pytest.raises(exc, match=words):
        ad.Particles.random(*args, **kwargs)
