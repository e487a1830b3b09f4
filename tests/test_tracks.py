"""Keyframed tracks: interpolation, smoothness, monotonicity, gradients, moving primitives."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad

TIMES = np.array([0.0, 1.0, 3.0, 3.5])
_rng = np.random.default_rng(11)
VALUES = _rng.normal(size=(4, 2, 3))

# one compile per track structure, shared by the tests
at_times = eqx.filter_jit(lambda track, ts: jax.vmap(track)(ts))
_velocity_at = eqx.filter_jit(lambda prim, x, t: prim(x, t))


def velocity_at(prim, x, t):
    return _velocity_at(prim, x, jnp.asarray(t, jnp.float32))  # a Python float would be static


def interp(times, values, t):
    """Piecewise-linear interpolation held constant outside, per component (numpy)."""
    flat = values.reshape(len(times), -1)
    cols = [np.interp(t, times, flat[:, j]) for j in range(flat.shape[1])]
    return np.stack(cols, -1).reshape(np.shape(t) + values.shape[1:])


def test_linear_exact_at_between_and_outside_keyframes():
    track = ad.Track(TIMES, VALUES)
    ts = np.concatenate([TIMES, [0.25, 0.5, 2.2, 3.4], [-2.0, -1e-3, 3.5 + 1e-3, 40.0]])
    got = np.asarray(at_times(track, jnp.asarray(ts, jnp.float32)))
    np.testing.assert_allclose(got[:4], VALUES, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got, interp(TIMES, VALUES, ts), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(got[-4:-2], VALUES[[0, 0]], rtol=1e-6)  # held before
    np.testing.assert_allclose(got[-2:], VALUES[[-1, -1]], rtol=1e-6)  # held after
    assert track.shape == (2, 3)
    assert ad.Track([2.0], VALUES[:1])(7.0).shape == (2, 3)  # one keyframe: a constant


MONO_TIMES = np.array([0.0, 0.3, 1.0, 1.1, 2.5, 4.0])
MONO_VALUES = np.array([0.0, 0.1, 2.0, 2.05, 2.05, 5.0])  # increasing, with a flat and a jump
WIGGLE = np.array([0.0, 1.0, -0.5, -0.4, 2.0, 1.9])  # local extrema


def test_monotone_passes_through_keyframes_and_never_overshoots():
    values = np.stack([MONO_VALUES, WIGGLE], -1)  # two primitives (K = 2)
    track = ad.Track(MONO_TIMES, values, interpolation="monotone")
    ts = np.linspace(-0.5, 4.5, 2001)
    got = np.asarray(at_times(track, jnp.asarray(ts, jnp.float32)), np.float64)
    knots = np.asarray(at_times(track, jnp.asarray(MONO_TIMES, jnp.float32)))
    np.testing.assert_allclose(knots, values, rtol=1e-6, atol=1e-6)
    # monotone data stay monotone
    assert np.all(np.diff(got[:, 0]) >= -1e-6)
    # on every segment the curve stays between its two keyframe values (no overshoot, also
    # at the local extrema of the second column)
    seg = np.clip(np.searchsorted(MONO_TIMES, ts, side="right") - 1, 0, len(MONO_TIMES) - 2)
    lo = np.minimum(values[seg], values[seg + 1])
    hi = np.maximum(values[seg], values[seg + 1])
    inside = (ts >= MONO_TIMES[0]) & (ts <= MONO_TIMES[-1])
    assert np.all(got[inside] >= lo[inside] - 1e-6) and np.all(got[inside] <= hi[inside] + 1e-6)
    # held outside, and really not the linear interpolant in between
    np.testing.assert_allclose(got[ts < 0], values[[0]].repeat((ts < 0).sum(), 0), rtol=1e-6)
    np.testing.assert_allclose(got[ts > 4], values[[-1]].repeat((ts > 4).sum(), 0), rtol=1e-6)
    assert np.max(np.abs(got - interp(MONO_TIMES, values, ts))) > 0.05


def test_monotone_is_c1_at_keyframes(x64):
    values = np.stack([MONO_VALUES, WIGGLE], -1)
    track = ad.Track(MONO_TIMES, values, interpolation="monotone")
    slope = eqx.filter_jit(lambda tr, ts: jax.vmap(jax.jacfwd(tr))(ts))
    inner = MONO_TIMES[1:-1]
    eps = 1e-7
    left = np.asarray(slope(track, jnp.asarray(inner - eps)))
    right = np.asarray(slope(track, jnp.asarray(inner + eps)))
    np.testing.assert_allclose(left, right, rtol=1e-5, atol=1e-5)
    # the derivative also agrees with a centred difference of the values (a real slope)
    fd = (np.asarray(at_times(track, jnp.asarray(inner + 1e-6)))
          - np.asarray(at_times(track, jnp.asarray(inner - 1e-6)))) / 2e-6
    # (both straddle a jump of the second derivative: agreement to O(h y''))
    np.testing.assert_allclose(left, fd, rtol=1e-4, atol=2e-5)
    # zero slope at the local extrema (the keyframes where the secants change sign)
    secants = np.diff(WIGGLE) / np.diff(MONO_TIMES)
    extrema = secants[:-1] * secants[1:] <= 0
    assert extrema.sum() >= 2
    exact = np.asarray(slope(track, jnp.asarray(inner)))
    np.testing.assert_allclose(exact[extrema, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(exact, left, rtol=1e-5, atol=1e-5)
    # while the linear interpolant is not C1 there (the test can tell the difference)
    lin = ad.Track(MONO_TIMES, values)
    assert np.max(np.abs(np.asarray(slope(lin, jnp.asarray(inner - eps)))
                         - np.asarray(slope(lin, jnp.asarray(inner + eps))))) > 0.5


@pytest.mark.parametrize("interpolation", ["linear", "monotone"])
def test_gradients_wrt_keyframe_values_and_times_match_fd(interpolation, x64):
    times = jnp.asarray(MONO_TIMES)
    # no secant exactly zero: there the monotone slope (a harmonic mean of the secants) has a
    # kink in the values and no derivative
    values = jnp.asarray(np.stack([MONO_VALUES + [0, 0, 0, 0, 0.25, 0], WIGGLE], -1))
    ts = jnp.asarray([0.1, 0.7, 1.05, 1.8, 3.3])  # between keyframes
    w = jnp.asarray(np.random.default_rng(2).normal(size=(5, 2)))

    @jax.jit
    def loss(times, values):
        track = ad.Track(times, values, interpolation=interpolation)
        return jnp.sum(jax.vmap(track)(ts) * w)

    g_times, g_values = jax.grad(loss, argnums=(0, 1))(times, values)
    h = 1e-6

    def fd(arr, which):
        out = np.zeros(arr.shape)
        for idx in np.ndindex(arr.shape):
            e = jnp.zeros(arr.shape).at[idx].set(h)
            args_p = (times + e, values) if which == 0 else (times, values + e)
            args_m = (times - e, values) if which == 0 else (times, values - e)
            out[idx] = (loss(*args_p) - loss(*args_m)) / (2 * h)
        return out

    for g, ref in ((g_times, fd(times, 0)), (g_values, fd(values, 1))):
        g = np.asarray(g)
        assert np.all(np.isfinite(g))
        assert np.max(np.abs(g - ref)) / np.max(np.abs(ref)) < 1e-6
    assert np.max(np.abs(np.asarray(g_times))) > 0.1  # the times really are differentiable


def test_primitive_with_tracks_moves_in_time():
    """Each parameter a track: the velocity is that of the constant primitive at that time."""
    times = np.array([0.0, 2.0, 3.0])
    centres = np.array([[[0.0, 0, 0], [1.0, 1, 0]], [[1.0, 0, 0.5], [1.0, 2, 0]],
                        [[1.5, -0.5, 0], [0.0, 1, 0]]])
    strengths = np.array([[1.0, -2.0], [3.0, -1.0], [0.5, 0.5]])
    axes = np.array([[[0.0, 0, 1], [0.0, 1, 1]], [[1.0, 0, 1], [0.0, 2, 2]],
                     [[1.0, 0, 0], [0.0, 1, 0]]])
    cores = np.array([[0.1, 0.2], [0.3, 0.1], [0.2, 0.2]])
    moving = ad.LineVortex(ad.Track(times, centres), ad.Track(times, strengths),
                           axis=ad.Track(times, axes), core_radius=ad.Track(times, cores))
    x = jnp.asarray(np.random.default_rng(5).uniform(-1, 2, size=(16, 3)), jnp.float32)
    seen = []
    for t in (-1.0, 0.0, 0.7, 2.0, 2.6, 9.0):
        const = ad.LineVortex(interp(times, centres, t), interp(times, strengths, t),
                              axis=interp(times, axes, t), core_radius=interp(times, cores, t))
        v = np.asarray(velocity_at(moving, x, t))
        np.testing.assert_allclose(v, np.asarray(velocity_at(const, x, t)), rtol=1e-5,
                                   atol=1e-6)
        seen.append(v)
    assert not np.allclose(seen[1], seen[3])  # it does move
    np.testing.assert_allclose(seen[0], seen[1], rtol=1e-6)  # held before the first keyframe

    # a shared axis track (M, 3), a monotone centre of a point source, a uniform gust
    flow_t = ad.Flow(
        line=ad.LineSource(centres[0], [1.0, 2.0], axis=ad.Track(times, axes[:, 0])),
        point=ad.PointSource(ad.Track(times, centres, "monotone"), [0.5, -0.3]),
        gust=ad.Uniform(ad.Track(times, [[0.0, 0, 0], [4.0, 0, 0], [0.0, 1, 0]])),
    )
    for t in (0.4, 2.5):
        point_c = at_times(ad.Track(times, centres, "monotone"), jnp.asarray([t]))[0]
        flow_c = ad.Flow(
            line=ad.LineSource(centres[0], [1.0, 2.0], axis=interp(times, axes[:, 0], t)),
            point=ad.PointSource(point_c, [0.5, -0.3]),
            gust=ad.Uniform(interp(times, np.array([[0.0, 0, 0], [4.0, 0, 0], [0.0, 1, 0]]), t)),
        )
        np.testing.assert_allclose(np.asarray(velocity_at(flow_t, x, t)),
                                   np.asarray(velocity_at(flow_c, x, t)), rtol=1e-5, atol=1e-6)


def test_gradient_through_a_moving_primitive_matches_fd(x64):
    """d v / d (keyframe values and times) of a vortex whose centre is a track."""
    x = jnp.asarray([[0.3, 0.4, 0.0], [-0.2, 0.1, 0.5]])

    @jax.jit
    def loss(times, values):
        vortex = ad.LineVortex(ad.Track(times, values, "monotone"), strength=1.5,
                               core_radius=0.1)
        return jnp.sum(vortex(x, 0.8) ** 2)

    times = jnp.asarray([0.0, 0.5, 1.5])
    values = jnp.asarray([[[0.0, 0.0, 0.0]], [[0.2, -0.1, 0.0]], [[0.1, 0.3, 0.2]]])
    g_t, g_v = jax.grad(loss, argnums=(0, 1))(times, values)
    h = 1e-6
    for arr, g, which in ((times, g_t, 0), (values, g_v, 1)):
        ref = np.zeros(arr.shape)
        for idx in np.ndindex(arr.shape):
            e = jnp.zeros(arr.shape).at[idx].set(h)
            plus = loss(times + e, values) if which == 0 else loss(times, values + e)
            minus = loss(times - e, values) if which == 0 else loss(times, values - e)
            ref[idx] = (plus - minus) / (2 * h)
        assert np.max(np.abs(np.asarray(g) - ref)) / np.max(np.abs(ref)) < 1e-6


def test_changing_keyframes_does_not_retrace():
    traces = {"n": 0}

    @jax.jit
    def v(flow, x, t):
        traces["n"] += 1
        return flow.velocity(x, t)

    def make(s):
        return ad.Flow(c=ad.LineVortex(ad.Track([0.0, s], [[[0.0, 0, 0]], [[s, 0, 0]]]),
                                       ad.Track([0.0, 1.0], [[1.0], [2.0 * s]])))

    x = jnp.ones((3, 3))
    a, b = v(make(1.0), x, 0.5), v(make(2.0), x, 0.7)
    assert traces["n"] == 1 and not np.allclose(a, b)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: ad.Track([0.0, 1.0, 1.0], np.zeros((3, 2))),
         r"Track\.times must be strictly increasing"),
        (lambda: ad.Track([0.0, 2.0, 1.0], np.zeros((3, 2))),
         r"Track\.times must be strictly increasing"),
        (lambda: ad.Track([0.0, 1.0], np.zeros((3, 2))), r"Track\.values.*M = 2"),
        (lambda: ad.Track([[0.0, 1.0]], np.zeros((1, 2))), r"Track\.times must have shape"),
        (lambda: ad.Track([0.0, np.nan], np.zeros((2, 2))), r"Track\.times must be finite"),
        (lambda: ad.Track([0.0, 1.0], [[0.0], [np.inf]]), r"Track\.values must be finite"),
        (lambda: ad.Track([0.0, 1.0], np.zeros((2, 2)), interpolation="cubic"),
         r"Track\.interpolation"),
        (lambda: ad.LineVortex(ad.Track([0.0, 1.0], np.zeros((2, 3))), 1.0),
         r"LineVortex\.centre"),
        (lambda: ad.LineVortex([[0.0, 0, 0]], ad.Track([0.0, 1.0], np.ones((2, 2)))),
         r"strength: 2"),
        (lambda: ad.PointSource([[0.0, 0, 0]], 1.0, core_radius=ad.Track([0.0, 1.0],
                                                                         [[0.1], [-0.1]])),
         r"PointSource\.core_radius must be positive"),
        (lambda: ad.LineSource([[0.0, 0, 0]], 1.0, axis=ad.Track([0.0, 1.0],
                                                                 [[0.0, 0, 1], [0.0, 0, 0]])),
         r"LineSource\.axis must not contain zero-length"),
        (lambda: ad.Uniform(ad.Track([0.0, 1.0], np.zeros((2, 2)))),
         r"Uniform\.velocity is a Track whose values must have shape \(M, 3\)"),
    ],
)
def test_bad_tracks_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()
