"""Design targets against closed forms: distances outside regions, path residuals, mouth
capture from the front only, avoidance, reports, gradients, bad input, and one real run."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.design.targets import (
    HINGE_WIDTH,
    Avoid,
    Capture,
    Keyframe,
    Path,
    report,
    residual_vector,
    smooth_hinge,
)
from aerodiff.sim import RESULTS, BodyTrajectory, Trajectory

W = HINGE_WIDTH
MOUTH = ad.Disk(centre=[0.0, 0.0, 0.0], normal=[0.0, 0.0, 1.0], radius=0.3)


def traj(times, centroids, name="leaves"):
    """A hand-made trajectory: centroids (F, B, 3) at times (F,), one body group."""
    c = jnp.asarray(centroids, dtype=jnp.result_type(float))
    bt = BodyTrajectory(positions=c, velocities=jnp.zeros_like(c), centroids=c)
    t = jnp.asarray(times, dtype=c.dtype)
    return Trajectory(t, {name: bt}, jnp.ones(t.shape, bool), RESULTS.successful)


@eqx.filter_jit
def _evaluate(target, tr):
    return target.residuals(tr), target.met(tr)


def res(target, tr):
    """The target's residuals (compiled: one compile per kind of target, shared)."""
    return np.asarray(_evaluate(target, tr)[0])


def met(target, tr):
    return np.asarray(_evaluate(target, tr)[1])


def goal(s):
    """Reference of targets.goal_hinge: the hinge of s + W (goals aim W inside)."""
    return hinge(np.asarray(s) + W)


def hinge(s):
    """The smooth hinge's closed form (numpy)."""
    s = np.asarray(s, float)
    return np.where(s <= 0, 0.0, np.where(s < W, s * s / (2 * W), s - W / 2))


def line(p0, p1, times, t0, t1):
    """Positions (F, 3) moving uniformly from p0 at t0 to p1 at t1."""
    u = (np.asarray(times) - t0) / (t1 - t0)
    return np.asarray(p0, float) + u[:, None] * (np.subtract(p1, p0))


# --- the hinge ---------------------------------------------------------------------------------
def test_smooth_hinge_closed_form_and_c1():
    s = np.array([-1.0, 0.0, W / 2, W, 1.0])
    np.testing.assert_allclose(smooth_hinge(s), [0, 0, W / 8, W / 2, 1 - W / 2], rtol=1e-6)
    slope = jax.vmap(jax.grad(smooth_hinge))
    np.testing.assert_allclose(slope(jnp.array([-1.0, 0.0, W / 2, W * (1 - 1e-4), W, 1.0])),
                               [0, 0, 0.5, 1, 1, 1], atol=1e-3)


# --- Keyframe: signed distances of every region ------------------------------------------------
REGIONS = [
    # region, a point outside, its distance, a point inside
    (ad.Point([0.0, 0.0, 0.0], tolerance=0.1), [1.0, 0.0, 0.0], 0.9, [0.05, 0.0, 0.0]),
    (ad.Sphere([1.0, 1.0, 1.0], 0.5), [1.0, 1.0, 3.0], 1.5, [1.2, 1.0, 1.0]),
    (ad.Box([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]), [3.0, 4.0, 0.0], math.sqrt(13), [0.9, 0, 0]),
    (ad.Cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 2.0], 0.5), [3.0, 4.0, 1.0], 4.5, [0.2, 0, 1.9]),
    (ad.Cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 2.0], 0.5), [0.0, 0.0, 5.0], 3.0, [0, 0, 0.1]),
    (ad.Disk([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 1.0), [3.0, 0.0, 4.0], math.sqrt(20), [0.5, 0, 0]),
]


@pytest.mark.parametrize(("region", "outside", "distance", "inside"), REGIONS,
                         ids=["point", "sphere", "box", "cylinder-side", "cylinder-end", "disk"])
def test_keyframe_distance_between_frames(region, outside, distance, inside):
    # Frames at 0 and 2 s: at t = 0.5 s the bodies are a quarter of the way, exactly at the
    # chosen points (no frame there: interpolated).
    d = np.array([0.2, -0.1, 0.3])
    target = np.array([outside, inside])
    c = np.stack([target - d, target + 3 * d])
    k = Keyframe("leaves", 0.5, region)
    tr = traj([0.0, 2.0], c)
    # goals aim HINGE_WIDTH inside (+W/2 far away); a flat Disk has no inside (-W/2)
    offset = -W / 2 if isinstance(region, ad.Disk) else W / 2
    np.testing.assert_allclose(res(k, tr), [distance + offset, 0.0], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(met(k, tr), [False, True])


def test_keyframe_indices_and_weight():
    c = np.array([[[0.0, 0, 2], [0.0, 0, 3], [0.0, 0, 5]]] * 2)
    k = Keyframe("leaves", 1.0, ad.Sphere([0.0, 0, 0], 1.0), indices=(2, 0), weight=3.0)
    tr = traj([0.0, 1.0], c)
    np.testing.assert_allclose(res(k, tr), 3.0 * np.array([4 + W / 2, 1 + W / 2]), rtol=1e-6)
    assert met(k, tr).shape == (2,)
    assert k.label == "Keyframe(leaves[2, 0], Sphere, t=1.0 s)"


# --- Path ------------------------------------------------------------------------------------
def test_polyline_path_per_body_with_tolerance():
    pts = np.array([[0.0, 0, 0], [2.0, 0, 0], [2.0, 2, 0]])
    times = np.arange(9) * 0.5  # 0 .. 4 s; the path spans 1 .. 3 s (5 frames)
    on = np.array([line(pts[0], pts[1], [t], 1, 2)[0] if t <= 2 else
                   line(pts[1], pts[2], [t], 2, 3)[0] for t in times])
    far = (times < 1) | (times > 3)
    on[far] = [10.0, 10.0, 10.0]  # outside the path's window: not counted
    up = np.array([0.0, 0.0, 1.0])
    c = np.stack([on, on + 0.5 * up, on + 0.2 * up], 1)
    p = Path("leaves", pts, [1.0, 2.0, 3.0], tolerance=0.25)
    tr = traj(times, c)
    r = np.asarray(res(p, tr))
    assert r.shape == (9 * 3 + 3 * 3,)
    frames, keys = r[:27].reshape(9, 3), r[27:].reshape(3, 3)
    expect = np.zeros((9, 3))
    expect[~far, 1] = goal(0.25) * math.sqrt(3 / 5)
    np.testing.assert_allclose(frames, expect, atol=1e-6)
    np.testing.assert_allclose(keys, np.tile([0.0, goal(0.25), 0.0], (3, 1)), atol=1e-6)
    np.testing.assert_array_equal(met(p, tr), [True, False, True])


def test_spline_path_is_catmull_rom():
    # Key points at 1, 2, 3, 4 s; frames at the key times and at 2.5 s. Catmull-Rom at the
    # middle of the second segment: (p1 + p2)/2 + h (m1 - m2)/8 with m1 = (p2 - p0)/2,
    # m2 = (p3 - p1)/2 (h = 1 s): (1.125, 0.5, 0).
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1, 0], [0.0, 1, 0]])
    times = np.array([1.0, 2.0, 2.5, 3.0, 4.0])
    spline_mid, polyline_mid = np.array([1.125, 0.5, 0.0]), np.array([1.0, 0.5, 0.0])
    base = np.stack([pts[0], pts[1], spline_mid, pts[2], pts[3]])
    c = np.stack([base, base], 1)
    c[2, 1] = polyline_mid
    tr = traj(times, c)
    expected_mid = goal(0.125 - 0.01) * math.sqrt(4 / 5)
    for spline, off_path in ((True, 1), (False, 0)):
        p = Path("leaves", pts, [1.0, 2.0, 3.0, 4.0], tolerance=0.01, spline=spline)
        frames = np.asarray(res(p, tr))[:10].reshape(5, 2)
        expect = np.zeros((5, 2))
        expect[2, off_path] = expected_mid
        np.testing.assert_allclose(frames, expect, atol=1e-6)
        np.testing.assert_array_equal(met(p, tr), [True, True])  # key points are hit


# --- Capture through a mouth -------------------------------------------------------------------
TIMES = np.arange(5) * 0.5  # 0 .. 2 s


def test_capture_from_front_only_and_within_radius():
    down = line([0.1, 0.0, 1.0], [0.1, 0.0, -1.0], TIMES, 0, 2)  # front to back through it
    up = line([0.1, 0.0, -1.0], [0.1, 0.0, 1.0], TIMES, 0, 2)  # from behind
    beside = line([1.0, 0.0, 1.0], [1.0, 0.0, -1.0], TIMES, 0, 2)  # through the plane at 1 m
    tr = traj(TIMES, np.stack([down, up, beside], 1))
    cap = Capture("leaves", MOUTH, by=2.0, softness=1e-4)
    np.testing.assert_array_equal(met(cap, tr), [True, False, False])
    # From behind: the segments on either side of the crossing rise 0.5 m (gap 0.5);
    # beside: 0.7 m outside the rim. Soft minimum of two equal gaps: gap - tau log 2.
    np.testing.assert_allclose(
        res(cap, tr), [goal(gap - 1e-4 * math.log(2)) for gap in (0.0, 0.5, 0.7)],
        atol=2e-6)


def test_capture_charges_entering_through_the_wall():
    # Level at 0.2 m below the mouth's plane, straight through the bin's side and out the
    # other: never captured. Frames every 0.1 m from x = -1 m. Its nearest segment is the
    # one that goes in, from the rim (x = -0.3 m) to x = -0.2 m: no radial excess, 0.2 m
    # behind the plane (gap FRONT_PENALTY * 0.2). It also pays entry_penalty (2) times the
    # 0.2 m depth at which it went in; later segments (inside, then out) do not count.
    times = np.linspace(0.0, 2.0, 21)
    side = line([-1.0, 0.0, -0.2], [1.0, 0.0, -0.2], times, 0, 2)
    above = line([-1.0, 0.0, 0.2], [1.0, 0.0, 0.2], times, 0, 2)  # never enters: no charge
    cap = Capture("leaves", MOUTH, by=2.0, softness=1e-4, entry_penalty=2.0)
    tr = traj(times, np.stack([side, above], 1))
    assert not np.any(met(cap, tr))
    r = np.asarray(res(cap, tr))
    expected_side = goal((ad.design.targets.FRONT_PENALTY + 2.0) * 0.2)
    np.testing.assert_allclose(r[0], expected_side, atol=1e-3)
    # above: it passes 0.2 m over the mouth without crossing: the nearest end is 0.2 m up
    np.testing.assert_allclose(r[1], goal(0.2), atol=1e-3)


def test_capture_entry_penalty_is_off_by_default_and_checked():
    times = np.linspace(0.0, 2.0, 21)
    side = line([-1.0, 0.0, -0.2], [1.0, 0.0, -0.2], times, 0, 2)[:, None]
    plain = Capture("leaves", MOUTH, by=2.0, softness=1e-4)
    # default: every segment counts, the nearest (inside the bin) has gap 0.2 behind the plane
    np.testing.assert_allclose(np.asarray(res(plain, traj(times, side)))[0],
                               goal(0.2 - 1e-4 * np.log(5)), atol=1e-3)
    with pytest.raises(ValueError, match=r"Capture\(leaves\): entry_penalty must be >= 0"):
        Capture("leaves", MOUTH, by=2.0, entry_penalty=-1.0)


def test_capture_does_not_count_a_body_that_was_already_inside():
    # In through the bin's wall (behind the mouth, within the radius), up through the mouth
    # and back down: that second crossing is from the front but does not capture it.
    times = np.array([0.0, 1.0, 2.0])
    c = np.array([[0.1, 0.0, -0.5], [0.1, 0.0, 0.5], [0.1, 0.0, -0.5]])[:, None]
    assert not bool(met(Capture("leaves", MOUTH, by=2.0), traj(times, c))[0])
    # the same last crossing, for a body that came from the front, captures it
    c_front = np.array([[0.1, 0.0, 1.5], [0.1, 0.0, 0.5], [0.1, 0.0, -0.5]])[:, None]
    assert bool(met(Capture("leaves", MOUTH, by=2.0), traj(times, c_front))[0])


def test_capture_deadline_between_frames():
    # z = 0.75 - t crosses the mouth at t = 0.75 s, between the frames at 0 and 1 s.
    times = np.array([0.0, 1.0, 2.0])
    tr = traj(times, line([0.0, 0.1, 0.75], [0.0, 0.1, -1.25], times, 0, 2)[:, None])
    assert bool(met(Capture("leaves", MOUTH, by=0.8), tr)[0])
    early = Capture("leaves", MOUTH, by=0.7)
    assert not bool(met(early, tr)[0])
    # Only the first segment counts, cut at 0.7 s where the body is still 5 cm in front.
    np.testing.assert_allclose(res(early, tr), [goal(0.05)], rtol=1e-5)
    assert early.label == "Capture(leaves, Disk, by=0.7 s)"


def test_capture_slope_far_away():
    # Bodies resting far from the mouth: the residual is their distance (in front) or their
    # depth (behind the plane), so moving a body as a whole changes it at unit rate.
    cases = [
        ([0.0, 0.0, 5.0], [0.0, 0.0, 1.0], 5.0),
        ([4.0, 3.0, 2.0], np.array([0.8 * 4.7, 0.6 * 4.7, 2.0]) / math.hypot(4.7, 2.0),
         math.hypot(4.7, 2.0)),
        ([0.0, 0.0, -3.0], [0.0, 0.0, -1.0], 3.0),
    ]
    cap = Capture("leaves", MOUTH, by=2.0)
    value_and_grad = jax.jit(jax.value_and_grad(lambda cc: cap.residuals(traj(TIMES, cc))[0]))
    for x, slope, gap in cases:
        c = np.tile(np.asarray(x, float), (5, 1, 1))
        r, g = value_and_grad(jnp.asarray(c))
        # 4 equal segments: soft minimum = gap - tau log 4
        np.testing.assert_allclose(r, gap - cap.softness * math.log(4) + W / 2, rtol=1e-5)
        np.testing.assert_allclose(jnp.sum(g, axis=(0, 1)), slope, atol=1e-5)


def test_capture_margin_asks_for_the_inner_disk_and_met_stays_exact():
    """Straight down through the mouth (radius 0.3 m) at 0.1 m and at 0.25 m from its axis:
    both are captured; with a 0.1 m margin only the first is within the margin, the second's
    residual is its 0.05 m outside the inner disk's rim, and the ranking sees the same."""
    near = line([0.1, 0.0, 1.0], [0.1, 0.0, -1.0], TIMES, 0, 2)
    rim = line([0.25, 0.0, 1.0], [0.25, 0.0, -1.0], TIMES, 0, 2)
    tr = traj(TIMES, np.stack([near, rim], 1))
    cap = Capture("leaves", MOUTH, by=2.0, softness=1e-4, margin=0.1)
    np.testing.assert_array_equal(met(cap, tr), [True, True])
    np.testing.assert_array_equal(np.asarray(cap.met_with_margin(tr)), [True, False])
    # the rim's body: its crossing segment is 0.05 m out, its next one below the plane
    np.testing.assert_allclose(res(cap, tr), [goal(0.0), goal(0.05)], atol=2e-4)
    assert cap.label == "Capture(leaves, Disk, by=2.0 s, margin=0.1 m)"
    box = ad.Box([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0])
    inside = np.tile([0.0, 0.0, 0.95], (5, 1, 1))  # 5 cm inside the box's top
    vol = Capture("leaves", box, by=2.0, margin=0.1)
    assert bool(met(vol, traj(TIMES, inside))[0])
    assert not bool(np.asarray(vol.met_with_margin(traj(TIMES, inside)))[0])
    np.testing.assert_allclose(res(vol, traj(TIMES, inside)), [goal(0.05)], atol=1e-5)
    with pytest.raises(ValueError, match=r"margin = 0.3 m must be less than the mouth's radius"):
        Capture("leaves", MOUTH, by=2.0, margin=0.3)


def test_capture_volume_inside_at_deadline():
    box = ad.Box([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0])
    stays = line([0.0, 0.0, 3.0], [0.0, 0.0, 0.5], TIMES, 0, 2)
    leaves = line([0.0, 0.0, 0.5], [0.0, 0.0, 3.0], TIMES, 0, 2)
    tr = traj(TIMES, np.stack([stays, leaves], 1))
    cap = Capture("leaves", box, by=2.0)
    np.testing.assert_array_equal(met(cap, tr), [True, False])
    np.testing.assert_allclose(res(cap, tr), [0.0, goal(2.0)], rtol=1e-5)
    # at 1.5 s the first body is at z = 1.125: 0.125 m above the box
    np.testing.assert_allclose(res(Capture("leaves", box, by=1.5), tr)[0], goal(0.125),
                               rtol=1e-5)


BIN = ad.Bin([2.0, 0.0, 0.0], radius=0.3, height=0.9, thickness=0.04)


def test_capture_in_a_bin_counts_who_is_inside_at_the_deadline():
    """A bin at (2, 0, 0), mouth 0.9 m up, floor 4 cm: in through the mouth and staying
    (met, residual 0); in and out again (not met, drawn back: 0.6 m above the rim at 2 s);
    passing beside it (not met, guided by its gap to the mouth: 0.7 m outside the rim);
    resting inside from the start (met, residual 0)."""
    times = np.linspace(0.0, 2.0, 9)
    stays = line([2.1, 0.0, 2.0], [2.1, 0.0, 0.5], times, 0, 2)
    out = np.concatenate([line([2.1, 0.0, 2.0], [2.1, 0.0, 0.5], times[:5], 0, 1),
                          line([2.1, 0.0, 0.5], [2.1, 0.0, 1.5], times[5:], 1, 2)])
    beside = line([3.0, 0.0, 2.0], [3.0, 0.0, 0.1], times, 0, 2)
    resting = np.broadcast_to([2.0, 0.1, 0.3], (times.size, 3))
    tr = traj(times, np.stack([stays, out, beside, resting], 1))
    cap = Capture("leaves", BIN, by=2.0, softness=1e-4)
    np.testing.assert_array_equal(met(cap, tr), [True, False, False, True])
    r = res(cap, tr)
    np.testing.assert_allclose(r[[0, 3]], 0.0, atol=0.0)
    np.testing.assert_allclose(r[1], goal(0.6), rtol=1e-5)
    np.testing.assert_allclose(r[2], goal(0.7), rtol=1e-3)
    # a margin asks the centroid 0.1 m inside: the resting one is 0.26 m above the floor's
    # top and 0.2 m from the wall, so it stays met; the residual of the one that came out
    # grows by the margin
    near = Capture("leaves", BIN, by=2.0, softness=1e-4, margin=0.1)
    np.testing.assert_array_equal(np.asarray(near.met_with_margin(tr)), [True, False, False, True])
    np.testing.assert_allclose(res(near, tr)[1], goal(0.7), rtol=1e-5)
    assert near.mouth() is not None
    np.testing.assert_allclose(np.asarray(near.mouth().centre), [2.0, 0.0, 0.9])
    # finite gradients everywhere: on the axis, on the rim's circle, at the floor's centre
    probe = np.array(tr.times.shape[0] * [[[2.0, 0.0, 0.9], [2.3, 0.0, 0.9], [2.0, 0.0, 0.04]]])
    g = jax.grad(lambda c: jnp.sum(near.residuals(traj(times, c)) ** 2))(jnp.asarray(probe))
    assert np.all(np.isfinite(np.asarray(g)))


def test_capture_in_a_moving_bin_reads_the_bin_where_it_is():
    """A bin carried 1 m along x over 2 s (a Track): a body resting at x = 1 is inside it at
    2 s, one resting at x = 0 (inside it at 0 s) is not; its mouth is where the bin is at
    the deadline."""
    moving = ad.Bin(ad.Track([0.0, 2.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), radius=0.3,
                    height=0.9)
    resting = np.broadcast_to([[1.0, 0.0, 0.5], [0.0, 0.0, 0.5]], (TIMES.size, 2, 3))
    cap = Capture("leaves", moving, by=2.0)
    np.testing.assert_array_equal(met(cap, traj(TIMES, resting)), [True, False])
    np.testing.assert_allclose(np.asarray(cap.mouth().centre), [1.0, 0.0, 0.9], atol=1e-6)


def test_capture_in_a_square_bin_uses_its_square_inside():
    square = ad.Bin([0.0, 0.0, 0.0], radius=0.3, height=0.9, shape="square")
    corner = np.broadcast_to([0.28, 0.28, 0.5], (TIMES.size, 3))  # in the square, not the disk
    tr = traj(TIMES, corner[:, None])
    np.testing.assert_array_equal(met(Capture("leaves", square, by=2.0), tr), [True])
    np.testing.assert_array_equal(met(Capture("leaves", BIN, by=2.0), tr), [False])


def test_capture_margin_must_fit_in_the_bin():
    with pytest.raises(ValueError, match=r"margin = 0\.3 m must be less than the mouth's radius"):
        Capture("leaves", BIN, by=1.0, margin=0.3)


def test_capture_gradient_matches_finite_differences(x64):
    # A curved flight past and through the mouth's plane, outside the rim, in float64.
    key = jax.random.key(3)
    times = np.linspace(0.0, 1.0, 7)
    base = np.stack([0.6 - 0.4 * times, 0.2 * times ** 2, 0.9 - 1.6 * times], -1)
    c = jnp.asarray(base[:, None] + 0.05 * np.asarray(jax.random.normal(key, (7, 2, 3))))
    cap = Capture("leaves", MOUTH, by=0.9, softness=0.05)

    @jax.jit
    def loss(cc):
        return jnp.sum(cap.residuals(traj(times, cc)) ** 2)

    g = jax.grad(loss)(c)
    eps = 1e-6
    flat = np.asarray(c).ravel()
    g_fd = np.zeros_like(flat)
    for i in range(flat.size):
        e = np.zeros_like(flat)
        e[i] = eps
        g_fd[i] = (loss(jnp.asarray((flat + e).reshape(c.shape)))
                   - loss(jnp.asarray((flat - e).reshape(c.shape)))) / (2 * eps)
    assert np.sum(np.abs(g_fd) > 1e-3) >= 4  # several frames matter
    assert np.max(np.abs(np.asarray(g).ravel() - g_fd)) / np.max(np.abs(g_fd)) < 1e-6


# --- Avoid -----------------------------------------------------------------------------------
def test_avoid_box_per_frame():
    box = ad.Box([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
    times = np.arange(7) * 0.5
    x = np.arange(7) - 3.0  # -3 .. 3 m along x
    through = np.stack([x, 0 * x, 0 * x], -1)
    beside = np.stack([x, 0 * x + 1.2, 0 * x], -1)
    tr = traj(times, np.stack([through, beside], 1))
    av = Avoid("leaves", box, margin=0.5)
    # through: signed distances 2, 1, 0, -1, 0, 1, 2; beside: 0.2 over the box, more off it
    sd = np.array([[2, 1, 0, -1, 0, 1, 2], [np.hypot(2, 0.2), np.hypot(1, 0.2), 0.2, 0.2, 0.2,
                                            np.hypot(1, 0.2), np.hypot(2, 0.2)]]).T
    np.testing.assert_allclose(np.asarray(res(av, tr)).reshape(7, 2),
                               hinge(0.5 - sd) / math.sqrt(7), atol=1e-6)
    np.testing.assert_array_equal(met(av, tr), [False, True])
    assert av.label == "Avoid(leaves, Box, margin=0.5 m)"


def test_avoid_disk_counts_crossings_between_frames():
    times = np.array([0.0, 1.0])
    c = np.array([[[0.0, 0.0, 0.5], [2.0, 0.0, 0.5]], [[0.0, 0.0, -0.5], [2.0, 0.0, -0.5]]])
    av = Avoid("leaves", MOUTH, margin=0.1)
    tr = traj(times, c)
    np.testing.assert_array_equal(met(av, tr), [False, True])
    np.testing.assert_allclose(res(av, tr), np.zeros(4), atol=1e-7)  # frames are clear


# --- gradients are finite everywhere --------------------------------------------------------
def test_finite_gradients_on_boundaries_and_centres():
    times = np.array([0.0, 1.0, 2.0])
    box = ad.Box([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
    sphere = ad.Sphere([0.0, 0.0, 0.0], 1.0)
    cyl = ad.Cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.5)
    points = np.array([
        [0.0, 0.0, 0.0],  # sphere/box centre, cylinder axis end, disk centre
        [1.0, 0.0, 0.0],  # sphere surface, box face
        [1.0, 1.0, 1.0],  # box corner
        [0.0, 0.0, 0.5],  # cylinder axis
        [0.3, 0.0, 0.0],  # the mouth's rim
    ])
    c = np.stack([points, points, points])
    c[0, :, 2] += 1.0  # every body falls through the mouth's plane, the first at its centre
    c[2, :, 2] -= 1.0
    targets = [
        Keyframe("leaves", 1.0, sphere), Keyframe("leaves", 1.0, box),
        Keyframe("leaves", 1.0, cyl), Keyframe("leaves", 1.0, ad.Point([0.0, 0, 0], 0.1)),
        Keyframe("leaves", 1.0, MOUTH), Capture("leaves", MOUTH, by=2.0),
        Capture("leaves", MOUTH, by=1.0), Capture("leaves", box, by=1.0),
        Avoid("leaves", box), Avoid("leaves", MOUTH, margin=0.1),
        Path("leaves", points[:2], [1.0, 2.0], spline=True),
    ]
    jac = jax.jit(jax.jacrev(lambda cc: [t.residuals(traj(times, cc)) for t in targets]))
    for t, g in zip(targets, jac(jnp.asarray(c)), strict=True):
        assert bool(jnp.all(jnp.isfinite(g))), t.label
        assert g.shape[-3:] == c.shape
    assert bool(met(Capture("leaves", MOUTH, by=2.0), traj(times, c))[0])


# --- reports and the residual vector ---------------------------------------------------------
def test_report_and_residual_vector():
    down = line([0.1, 0.0, 1.0], [0.1, 0.0, -1.0], TIMES, 0, 2)
    beside = line([1.0, 0.0, 1.0], [1.0, 0.0, -1.0], TIMES, 0, 2)
    tr = traj(TIMES, np.stack([down, beside, down], 1))
    cap = Capture("leaves", MOUTH, by=2.0)
    key = Keyframe("leaves", 2.0, ad.Sphere([1.0, 0.0, -1.0], 0.1), indices=[1], weight=2.0)
    rows = report([cap, key], tr)
    assert rows == [
        {"target": "Capture(leaves, Disk, by=2.0 s)", "bodies": "leaves", "met": 2, "total": 3,
         "fraction": 2 / 3},
        {"target": "Keyframe(leaves[1], Sphere, t=2.0 s)", "bodies": "leaves", "met": 1,
         "total": 1, "fraction": 1.0},
    ]
    r = eqx.filter_jit(residual_vector)([cap, key], tr)
    assert r.shape == (4,)
    np.testing.assert_allclose(r, jnp.concatenate([res(cap, tr), res(key, tr)]))
    with pytest.raises(TypeError, match=r"targets\[1\]"):
        residual_vector([cap, "capture"], tr)
    with pytest.raises(TypeError, match=r"the targets come first, report\(targets, traj\)"):
        report(tr, [cap, key])  # type: ignore[arg-type]  # the mistake under test
    with pytest.raises(TypeError, match="traj must be the Trajectory"):
        report([cap], [cap])


# --- bad input -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scene():
    x = np.zeros((5, 3))
    return ad.Scene(ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0])),
                    {"leaves": ad.Particles(x), "dust": ad.Particles(x[:2])})


@pytest.mark.parametrize(("target", "match"), [
    (Keyframe("leafs", 1.0, MOUTH), r"Keyframe\(leafs.*bodies = 'leafs'.*\['dust', 'leaves'\]"),
    (Capture("dust", MOUTH, 1.0, indices=[0, 2]),
     r"Capture\(dust\[0, 2\].*indices \[2\] are out of range.*2 bodies"),
    (Keyframe("leaves", 0.0, MOUTH), r"Keyframe\(leaves.*time = 0.0 s is outside.*\(0, 2.0\]"),
    (Keyframe("leaves", 2.5, MOUTH), r"time = 2.5 s is outside"),
    (Capture("leaves", MOUTH, by=3.0), r"Capture\(leaves, Disk, by=3.0 s\): by = 3.0 s"),
    (Capture("leaves", MOUTH, by=-1.0), r"by = -1.0 s is outside"),
    (Path("leaves", [[0.0, 0, 0], [1.0, 0, 0]], [1.0, 2.5]), r"Path\(leaves.*times\[1\] = 2.5"),
    (Keyframe("leaves", 1.0, ad.Box([0.0, 0, 0], [1.0, 1, 0])), r"Box has zero size along z"),
    (Avoid("leaves", MOUTH), r"Avoid\(leaves, Disk\): region Disk has no volume.*margin"),
])
def test_validate_refuses(scene, target, match):
    with pytest.raises(ValueError, match=match):
        target.validate(scene, 2.0)


def test_validate_accepts(scene):
    for t in (Keyframe("leaves", 2.0, MOUTH), Capture("dust", MOUTH, 0.5, indices=[1]),
              Path("leaves", [[0.0, 0, 0], [1.0, 0, 0]], [0.5, 2.0]),
              Avoid("leaves", MOUTH, margin=0.1)):
        t.validate(scene, 2.0)


@pytest.mark.parametrize(("make", "error", "match"), [
    (lambda: Path("leaves", [[0.0, 0, 0], [1.0, 0, 0]], [2.0, 1.0]), ValueError,
     r"Path\(leaves\): times must be strictly increasing"),
    (lambda: Path("leaves", [[0.0, 0, 0], [1.0, 0, 0]], [1.0, 2.0, 3.0]), ValueError,
     r"2 points and 3 times"),
    (lambda: Path("leaves", [0.0, 0, 0], [1.0]), ValueError, r"points must have shape \(P, 3\)"),
    (lambda: Path("leaves", [[0.0, 0, 0]], [1.0]), ValueError, r"at least 2 key points"),
    (lambda: Path("leaves", [[0.0, 0, 0], [1.0, 0, 0]], [1.0, 2.0], tolerance=0.0), ValueError,
     r"tolerance must be positive"),
    (lambda: Capture("leaves", MOUTH, 1.0, softness=0.0), ValueError, r"softness"),
    (lambda: Keyframe("leaves", 1.0, MOUTH, weight=-1.0), ValueError, r"weight must be >= 0"),
    (lambda: Keyframe("leaves", 1.0, MOUTH, indices=[-1]), ValueError, r"non-negative"),
    (lambda: Keyframe("leaves", 1.0, MOUTH, indices=[1, 1]), ValueError, r"duplicates"),
    (lambda: Keyframe("leaves", 1.0, MOUTH, indices=[0.5]), TypeError, r"integers"),
    (lambda: Keyframe("leaves", 1.0, MOUTH, indices=[]), ValueError, r"empty"),
    (lambda: Keyframe("leaves", 1.0, [0.0, 0, 0]), TypeError, r"region must be"),
    (lambda: Keyframe(3, 1.0, MOUTH), TypeError, r"bodies must be the name"),
    (lambda: Keyframe("leaves", "soon", MOUTH), TypeError, r"time must be a number"),
    (lambda: Avoid("leaves", MOUTH, margin=-0.1), ValueError, r"margin must be >= 0"),
    (lambda: Capture("leaves", ad.Sphere([0.0, 0, 0], 0.0), 1.0), ValueError,
     r"Sphere.radius must be positive"),
    (lambda: Capture("leaves", ad.Disk([0.0, 0, 0], [0, 0, 1.0], 0.0), 1.0), ValueError,
     r"Disk.radius must be positive"),
])
def test_constructors_refuse(make, error, match):
    with pytest.raises(error, match=match):
        make()


# --- a real simulation -------------------------------------------------------------------------
K, U, Z0, ZM, T1, DT = 2.0, -2.0, 1.5, 0.8, 0.6, 0.005  # drag rate 1/s, down-wind m/s, heights m
X_START = np.array([0.0, 0.1, -0.2, 0.5, -0.8])


def _fall_scene(wind_x):
    x0 = np.stack([X_START, np.zeros(5), np.full(5, Z0)], -1)
    flow = ad.Flow(wind=ad.Uniform(jnp.stack([wind_x, 0.0, U])))
    return ad.Scene(flow, {"dust": ad.Particles(x0, mass=1e-3, drag=K * 1e-3)})


def _crossing_time():
    # z(t) = z0 + w t - (w / k)(1 - exp(-k t)), w = u + g / k (drag toward the wind, from rest)
    w = U - 9.81 / K
    lo, hi = 0.0, T1
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        z = Z0 + w * mid - (w / K) * (1 - math.exp(-K * mid))
        lo, hi = (mid, hi) if z > ZM else (lo, mid)
    return lo


def test_simulated_particles_fall_into_the_mouth():
    mouth = ad.Disk([0.0, 0.0, ZM], [0.0, 0.0, 1.0], 0.3)
    tc = _crossing_time()
    scene = _fall_scene(jnp.asarray(0.0))
    late, early = Capture("dust", mouth, by=tc + 0.03), Capture("dust", mouth, by=tc - 0.03)
    for t in (late, early):
        t.validate(scene, T1)
    # A side wind u_x carries a particle by u_x (t - (1 - exp(-k t)) / k) by time t: the
    # residual of the two outside the rim changes at that rate (sign: away from the axis).
    sharp = Capture("dust", mouth, by=T1, indices=[3, 4], softness=1e-3)

    def residual(wind_x):
        tr = ad.simulate(_fall_scene(wind_x), T1, DT, save_every=2)
        return sharp.residuals(tr), tr

    # one compiled simulation gives the trajectory, the residuals and their derivative
    slope, tr = jax.jacrev(residual, has_aux=True)(jnp.asarray(0.0))
    np.testing.assert_array_equal(met(late, tr), [True, True, True, False, False])
    np.testing.assert_array_equal(met(early, tr), [False] * 5)
    assert report([late], tr)[0]["fraction"] == pytest.approx(0.6)
    np.testing.assert_allclose(res(sharp, tr), np.abs(X_START[3:]) - 0.3 + W / 2, rtol=0.02)
    drift = tc - (1 - math.exp(-K * tc)) / K
    np.testing.assert_allclose(slope, [drift, -drift], rtol=0.05)


def test_a_target_s_name_heads_its_label_and_is_checked():
    mouth = Capture("leaves", MOUTH, by=2.0, name="mouth")
    assert mouth.label == "mouth: Capture(leaves, Disk, by=2.0 s)"
    assert Capture("leaves", MOUTH, by=2.0).label == "Capture(leaves, Disk, by=2.0 s)"
    wall = ad.Avoid("leaves", ad.Box(lo=[0, 0, 0], hi=[1, 1, 1]), name="bin wall")
    assert wall.label.startswith("bin wall: Avoid(leaves, Box")
    for bad in ("", "  ", 3):
        with pytest.raises(TypeError, match=r"Keyframe\(leaves\): name must be a non-empty str"):
            ad.Keyframe("leaves", 1.0, MOUTH, name=bad)


# --- Orient, Velocity, Land ----------------------------------------------------------------------
def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


_VERTS, _TRIS = ad.leaf_template()
_LEAVES = ad.Leaves(np.asarray(_VERTS)[None], _TRIS, np.full((1, 7), 1e-4))


def leaf_positions(angles):
    """Template leaves (F, L, 7, 3), leaf l of frame f turned by angles[f][l] about x: its
    normal (0, -sin a, cos a)."""
    v = np.asarray(_VERTS, float)
    return np.stack([[v @ _rot_x(a).T for a in row] for row in angles])


def leaf_traj(times, pos):
    """A hand-made leaf trajectory from vertex positions (F, L, V, 3): centroids the vertices'
    mean, orientations as a simulation saves them."""
    pos = jnp.asarray(pos, dtype=jnp.result_type(float))
    return quat_traj(times, jnp.mean(pos, -2), _orientations(pos), pos)


_orientations = jax.jit(lambda pos: _LEAVES.orientations(pos))


def quat_traj(times, centroids, q, pos=None):
    """A hand-made leaf trajectory from centroids (F, L, 3) and orientations (F, L, 4) (the
    variables of the gradient checks: the saved quaternions' own derivatives cost seconds
    to compile)."""
    c = jnp.asarray(centroids, dtype=jnp.result_type(float))
    pos = c[:, :, None, :] if pos is None else pos
    bt = BodyTrajectory(positions=pos, velocities=jnp.zeros_like(pos), centroids=c,
                        orientations=jnp.asarray(q, c.dtype))
    t = jnp.asarray(times, dtype=c.dtype)
    return Trajectory(t, {"leaves": bt}, jnp.ones(t.shape, bool), RESULTS.successful)


def turned(angles):
    """Unit quaternions (F, L, 4) of turns by ``angles`` (F, L) about x."""
    a = np.asarray(angles, float) / 2
    return np.stack([np.cos(a), np.sin(a), 0 * a, 0 * a], -1)


def test_orient_angle_of_the_leaf_normal():
    tol = 0.2
    angles = [[0.0, 0.5, math.pi, math.pi - 0.3, math.pi / 2],
              [0.0, 0.5, math.pi, math.pi - 0.3, math.pi / 2 + 1.0]]
    tr = leaf_traj([0.0, 1.0], leaf_positions(angles))
    up = ad.Orient("leaves", 0.5, tolerance=tol)
    expected = np.array([0.0, 0.5, math.pi, math.pi - 0.3, math.pi / 2 + 0.5])  # at t = 0.5
    np.testing.assert_allclose(res(up, tr), goal(expected - tol), atol=2e-6)
    np.testing.assert_array_equal(met(up, tr), [True, False, False, False, False])
    flat = ad.Orient("leaves", 0.5, flat=True, tolerance=0.35)  # either side up
    flat_angles = np.array([0, 0.5, 0, 0.3, math.pi / 2 - 0.5])
    np.testing.assert_allclose(res(flat, tr), goal(flat_angles - 0.35), atol=2e-6)
    np.testing.assert_array_equal(met(flat, tr), [True, False, True, True, False])
    # a leaf on its edge faces -y (turned by pi/2 about x)
    side = ad.Orient("leaves", 0.5, normal=[0.0, -2.0, 0.0], indices=[4], tolerance=tol)
    np.testing.assert_allclose(res(side, tr), goal(0.5 - tol), atol=2e-6)
    assert side.label == "Orient(leaves[4], normal [0, -1, 0] within 11.5 deg, t=0.5 s)"
    assert flat.label == "Orient(leaves, flat within 20.1 deg, t=0.5 s)"


def test_velocity_of_the_centroid_path():
    times = np.array([0.0, 1.0, 2.0])
    # body b moves at speeds[b] along x over (0, 1] and at 0.1 m/s along y over (1, 2]
    speeds = np.array([0.3, 1.0, 0.55])
    x1 = np.stack([speeds, np.zeros(3), np.ones(3)], -1)
    c = np.stack([np.zeros((3, 3)) + [0, 0, 1.0], x1, x1 + [0.0, 0.1, 0.0]])
    tr = traj(times, c)
    slow = ad.Velocity("leaves", 1.0, speed=0.5)  # a frame's time: the segment arriving
    np.testing.assert_allclose(res(slow, tr), goal(speeds - 0.5), atol=1e-6)
    np.testing.assert_array_equal(met(slow, tr), [True, False, False])
    assert slow.label == "Velocity(leaves, |v| <= 0.5 m/s, t=1.0 s)"
    later = ad.Velocity("leaves", 1.5, speed=0.05)
    np.testing.assert_allclose(res(later, tr), goal(np.full(3, 0.05)), atol=1e-6)
    aim = ad.Velocity("leaves", 0.4, [1.0, 0.0, 0.0], tolerance=0.2, weight=2.0)
    np.testing.assert_allclose(res(aim, tr), 2.0 * goal(np.abs(speeds - 1.0) - 0.2), atol=1e-6)
    np.testing.assert_array_equal(met(aim, tr), [False, True, False])
    assert ad.Velocity("leaves", 1.0, [1.0, 0.0, 0.0]).tolerance == 0.1


def test_land_in_the_footprint_on_the_ground_and_resting():
    pad = ad.Box([0.0, 0.0, 5.0], [1.0, 1.0, 6.0])  # its heights do not matter
    times = np.array([0.0, 1.0, 2.0])
    end = np.array([[0.5, 0.5, 0.01],  # resting in the pad
                    [0.5, 0.5, 0.0],  # on the ground, still sliding at 0.2 m/s
                    [1.3, 0.5, 0.0],  # resting, 0.3 m beside the pad
                    [0.5, 0.5, 0.4]])  # hovering 0.4 m up
    before = end.copy()
    before[1, 0] -= 0.2
    c = np.stack([end + [0.0, 0.0, 1.0], before, end])
    land = ad.Land("leaves", pad, by=2.0)
    gaps = np.array([[-0.5, -0.5, 0.3, -0.5],
                     [0.01 - 0.02, -0.02, -0.02, 0.4 - 0.02],
                     [-0.05, 0.2 - 0.05, -0.05, -0.05]])
    np.testing.assert_allclose(res(land, traj(times, c)), goal(gaps).ravel(), atol=1e-6)
    np.testing.assert_array_equal(met(land, traj(times, c)), [True, False, False, False])
    assert land.label == "Land(leaves, Box, by=2.0 s, |v| <= 0.05 m/s)"
    assert report([land], traj(times, c))[0]["met"] == 1
    # a round pad on a raised ground: the circle seen from above
    ring = ad.Land("leaves", ad.Cylinder([0.2, 0.5, 0.0], [0.0, 0.0, 1.0], 0.5), by=2.0,
                   ground_height=0.3, height=0.1)
    raised = c + np.array([0.0, 0.0, 0.3])
    np.testing.assert_allclose(res(ring, traj(times, raised))[:4],
                               goal([-0.2, -0.2, 0.6, -0.2]), atol=1e-6)


def test_new_targets_have_finite_gradients_at_their_corners():
    # angle 0 and pi (up and down), a body at rest at the footprint's centre
    c = np.zeros((2, 2, 3))
    q = turned([[0.0, math.pi], [0.0, math.pi]])
    pad = ad.Disk([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.5)
    targets = [ad.Orient("leaves", 1.0, tolerance=1e-3),
               ad.Orient("leaves", 1.0, flat=True, tolerance=1e-3),
               ad.Velocity("leaves", 1.0, [0.0, 0, 0], tolerance=1e-3),
               ad.Land("leaves", pad, by=1.0, tolerance=1e-3)]

    @jax.jit
    def grads(c, q):
        return jax.grad(lambda c, q: sum(jnp.sum(t.residuals(quat_traj([0.0, 1.0], c, q)) ** 2)
                                         for t in targets), (0, 1))(c, q)

    g = grads(jnp.asarray(c, jnp.float32), jnp.asarray(q, jnp.float32))
    assert all(np.all(np.isfinite(x)) for x in g)


def test_new_targets_gradient_matches_finite_differences(x64):
    rng = np.random.default_rng(5)  # (jax.random would compile its float64 kernels: 2 s)
    times = np.array([0.0, 0.5, 1.0])
    c = np.array([[[0.3, 0.0, 0.5], [0.1, 0.1, 0.4]], [[0.32, 0.05, 0.2], [0.2, 0.1, 0.1]],
                  [[0.35, 0.1, 0.08], [0.22, 0.2, 0.05]]])
    c = c + 0.01 * rng.normal(size=c.shape)
    q = turned([[0.2, 2.5], [0.6, 2.9], [0.9, 2.7]])
    q = q + 0.05 * rng.normal(size=q.shape)
    x = jnp.asarray(np.concatenate([c.ravel(), q.ravel()]))
    # (a Land's speed term is a Velocity's speed residual)
    targets = [ad.Orient("leaves", 0.8, normal=[0.0, 0.3, 1.0], flat=True, tolerance=0.1),
               ad.Velocity("leaves", 0.7, [0.3, 0, -0.1]),
               ad.Land("leaves", ad.Sphere([0.0, 0.0, 0.0], 0.2), by=1.0)]

    def loss(x):
        tr = quat_traj(times, x[:c.size].reshape(c.shape), x[c.size:].reshape(q.shape))
        return sum(jnp.sum(t.residuals(tr) ** 2) for t in targets)

    value_and_grad = jax.jit(jax.value_and_grad(loss))  # one compile for both
    g = np.asarray(value_and_grad(x)[1])
    eps, flat = 1e-6, np.asarray(x)
    g_fd = np.zeros_like(flat)
    for i in range(flat.size):
        e = np.zeros_like(flat)
        e[i] = eps
        g_fd[i] = (value_and_grad(jnp.asarray(flat + e))[0]
                   - value_and_grad(jnp.asarray(flat - e))[0]) / (2 * eps)
    assert np.sum(np.abs(g_fd[:c.size]) > 1e-3) >= 6 and np.sum(np.abs(g_fd[c.size:]) > 1e-3) >= 6
    assert np.max(np.abs(g - g_fd)) / np.max(np.abs(g_fd)) < 1e-6


def test_new_targets_validate(scene):
    leaves = ad.Scene(ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0])), {"leaves": _LEAVES},
                      ground=ad.Ground(height=0.2))
    pad = ad.Box([0.0, 0.0, 0.0], [1.0, 1.0, 0.0])  # flat: a footprint is enough
    for t in (ad.Orient("leaves", 2.0), ad.Velocity("leaves", 1.0, speed=0.3),
              ad.Land("leaves", pad, 2.0, ground_height=0.2)):
        t.validate(leaves, 2.0)
    refused = [
        (ad.Orient("leaves", 1.0), scene, r"Orient\(leaves, normal.*are Particles.*no normal"),
        (ad.Orient("leaves", 2.5), leaves, r"time = 2.5 s is outside"),
        (ad.Velocity("leaves", 0.0, speed=1.0), leaves, r"Velocity\(leaves.*time = 0.0 s"),
        (ad.Land("leaves", pad, 3.0, ground_height=0.2), leaves, r"by = 3.0 s is outside"),
        (ad.Land("leaves", pad, 1.0), leaves,
         r"Land\(leaves.*ground_height = 0 m, but the scene's ground is at z = 0.2 m"),
    ]
    for target, where, match in refused:
        with pytest.raises(ValueError, match=match):
            target.validate(where, 2.0)
    with pytest.raises(ValueError, match=r"Orient\(leaves.*has no orientations"):
        ad.Orient("leaves", 1.0).residuals(traj([0.0, 1.0], np.zeros((2, 1, 3))))


@pytest.mark.parametrize(("make", "error", "match"), [
    (lambda: ad.Orient("leaves", 1.0, [0.0, 0.0, 0.0]), ValueError,
     r"Orient\(leaves\): normal must be a non-zero vector"),
    (lambda: ad.Orient("leaves", 1.0, [0.0, 1.0]), ValueError, r"normal must have shape"),
    (lambda: ad.Orient("leaves", 1.0, tolerance=0.0), ValueError, r"tolerance must be positive"),
    (lambda: ad.Orient("leaves", 1.0, tolerance=4.0), ValueError, r"less than pi rad"),
    (lambda: ad.Orient("leaves", 1.0, flat=1),  # pyright: ignore[reportArgumentType]
     TypeError, r"flat must be True or False"),
    (lambda: ad.Orient("leaves", "now"),  # pyright: ignore[reportArgumentType]
     TypeError, r"Orient\(leaves\): time must be a number"),
    (lambda: ad.Velocity("leaves", 1.0), ValueError, r"exactly one of velocity.*and speed"),
    (lambda: ad.Velocity("leaves", 1.0, [1.0, 0, 0], speed=1.0), ValueError, r"exactly one"),
    (lambda: ad.Velocity("leaves", 1.0, speed=0.5, tolerance=0.1), ValueError,
     r"tolerance is for a velocity"),
    (lambda: ad.Velocity("leaves", 1.0, speed=0.0), ValueError, r"speed must be positive"),
    (lambda: ad.Velocity("leaves", 1.0, [1.0, 0.0]), ValueError, r"velocity must have shape"),
    (lambda: ad.Land("leaves", ad.Bin([0.0, 0, 0], 0.3, 0.5), 1.0), TypeError,
     r"Land\(leaves\): region must be a Box, Cylinder, Disk, Sphere or Point"),
    (lambda: ad.Land("leaves", ad.Cylinder([0.0, 0, 0], [1.0, 0, 0], 0.3), 1.0), ValueError,
     r"region Cylinder must have its axis along z"),
    (lambda: ad.Land("leaves", ad.Disk([0.0, 0, 0], [0, 1.0, 1.0], 0.3), 1.0), ValueError,
     r"region Disk must have its normal along z"),
    (lambda: ad.Land("leaves", ad.Box([0.0, 0, 0], [1.0, 0, 1]), 1.0), ValueError,
     r"zero size along y"),
    (lambda: ad.Land("leaves", MOUTH, 1.0, height=0.0), ValueError, r"height must be positive"),
    (lambda: ad.Land("leaves", MOUTH, 1.0, tolerance=-1.0), ValueError,
     r"tolerance must be positive"),
    (lambda: ad.Land("leaves", MOUTH, 1.0, ground_height=None),  # pyright: ignore[reportArgumentType]
     TypeError, r"ground_height must be a number"),
])
def test_new_targets_refuse(make, error, match):
    with pytest.raises(error, match=match):
        make()


def test_new_targets_draw():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    land = ad.Land("leaves", ad.Box([0.0, 0.0, 0.0], [1.0, 1.0, 0.0]), 2.0, name="pad")
    fig, ax = plt.subplots()
    ad.plot.regions([ad.Orient("leaves", 1.0), ad.Velocity("leaves", 1.0, speed=0.1), land], ax)
    gids = {a.get_gid() for a in ax.get_children()}
    assert "region:2:Land" in gids and not any(str(g).startswith("region:0") for g in gids)
    plt.close(fig)
