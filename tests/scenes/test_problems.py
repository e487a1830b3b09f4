"""The built-in design scenes of issue 3 (cyclone bin, slide, path): their flows against
closed forms, their settings and free parameters, the problem registry, and small solves
against measured bars (full-size figures are the benchmark's)."""

import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import aerodiff as ad
from aerodiff import scenes, sim
from aerodiff.design import solve
from aerodiff.design.targets import Avoid, Capture, Keyframe, Path

INV_2PI, INV_4PI = 1 / (2 * math.pi), 1 / (4 * math.pi)


def _line_field(x, centre, axis_dir, source, vortex):
    """Singular line source (flux a) plus vortex (circulation b) at x (3,): exact outside
    the core. v = (a d + b axis x d) / (2 pi |d|^2), d the offset perpendicular to the axis."""
    e = np.asarray(axis_dir, float) / np.linalg.norm(axis_dir)
    d = np.asarray(x) - np.asarray(centre)
    d = d - np.dot(d, e) * e
    return (source * d + vortex * np.cross(e, d)) * INV_2PI / np.dot(d, d)


def _point_sink(x, centre, strength):
    d = np.asarray(x) - np.asarray(centre)
    return strength * INV_4PI * d / np.linalg.norm(d) ** 3


def _solved(name, **size):
    p = scenes.problem(name, **size)
    return p, solve(p.scene, p.targets, p.free, **p.solve_kwargs(), verbose=False)


_SOLVE_ELSEWHERE = """
import json, warnings
warnings.simplefilter("ignore")
from aerodiff import scenes
from aerodiff.design import solve
p = scenes.problem("cyclone_bin", small=True, body="particles")
r = solve(p.scene, p.targets, p.free, **p.solve_kwargs(), verbose=False)
print(json.dumps([r.report[0]["met"], r.holdout_report[0]["met"]]))
"""


# Module-scoped: every compiled simulation is shared by the tests that read it.
@pytest.fixture(scope="module")
def cyclone_leaves():
    scene, settings = scenes.get("cyclone_bin", small=True)
    return scene, settings, ad.simulate(scene, **settings.simulate_kwargs())


@pytest.fixture(scope="module")
def cyclone_solve():
    """The small particle solve here, and the same solve compiled for SSE4.2 (another CPU's
    rounding) in a fresh process running alongside it on the other core."""
    env = dict(os.environ, XLA_FLAGS="--xla_cpu_max_isa=SSE4_2")
    elsewhere = subprocess.Popen([sys.executable, "-c", _SOLVE_ELSEWHERE], env=env, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p, result = _solved("cyclone_bin", small=True, body="particles")
    return p, result, elsewhere


@pytest.fixture(scope="module")
def slide_solve():
    return _solved("slide", small=True)


@pytest.fixture(scope="module")
def path_solve():
    return _solved("path", small=True)


# --- registry and the Problem object -------------------------------------------------------


def test_the_scenes_and_problems_are_registered():
    for name in ("cyclone_bin", "slide", "path"):
        assert name in scenes.names()
        assert name in scenes.problem_names()
    assert "leaves" in scenes.names() and "leaves" not in scenes.problem_names()
    assert "figs 5-7" in scenes.describe("cyclone_bin")
    assert "fig 8" in scenes.describe("slide")


def test_bad_problem_requests_are_refused():
    with pytest.raises(ValueError, match=r"no design problem 'leaves'.*cyclone_bin, slide, path"):
        scenes.problem("leaves")
    with pytest.raises(ValueError, match=r"takes no argument 'size'.*n, seed, small, body"):
        scenes.problem("slide", size=3)
    with pytest.raises(ValueError, match=r"body must be one of \('leaves', 'particles'\)"):
        scenes.get("cyclone_bin", body="dust")
    with pytest.raises(ValueError, match="no built-in scene 'nope'"):
        scenes.register_problem("nope")
    with pytest.raises(ValueError, match="already registered"):
        scenes.register_problem("path")(lambda: None)


def test_a_problem_unpacks_and_gives_solve_its_arguments():
    p = scenes.problem("path", small=True)
    scene, targets, fp, settings = p
    assert scene is p.scene and targets == p.targets and fp is p.free
    kwargs = p.solve_kwargs()
    assert (kwargs["t1"], kwargs["dt"], kwargs["substeps"]) == (3.0, 1 / 240, settings.substeps)
    assert kwargs["max_steps"] == 20
    # the held-out bodies: same group and size, another seed
    held = kwargs["holdout"]["leaves"]
    assert held.count == scene["leaves"].count == 6
    assert not np.allclose(np.asarray(held.positions), np.asarray(scene["leaves"].positions))


# --- the cyclone bin ----------------------------------------------------------------------


def test_cyclone_bodies_start_on_the_ground_2_to_6_m_from_the_bin(cyclone_leaves):
    scene = cyclone_leaves[0]
    x = np.asarray(scene["leaves"].positions)  # (12, 7, 3)
    c = x.mean(1)
    distance = np.hypot(c[:, 0], c[:, 1])
    assert np.all((distance > 2.0 - 0.05) & (distance < 6.0 + 0.05))
    assert np.all((x[..., 2] > 0.0) & (x[..., 2] < 0.03))
    particles, _ = scenes.get("cyclone_bin", small=True, body="particles")
    p = np.asarray(particles["leaves"].positions)
    assert p.shape == (30, 3) and np.all(np.hypot(p[:, 0], p[:, 1]) > 1.95)
    # particle leaves fall through still air at 1.4-2.6 m/s, the leaves' range (m g / alpha)
    fall = np.asarray(particles["leaves"].mass * 9.81 / particles["leaves"].drag)
    assert fall.min() >= 1.4 - 1e-4 and fall.max() <= 2.6 + 1e-4


def test_full_size_cyclone_bin_draws_300_particles_and_100_leaves():
    """Particles are cheap, and a solve on 100 of them fits one draw's chance flights: the
    full-size problem draws PARTICLE_COUNT (held out alike), leaves stay at 100."""
    from aerodiff.scenes import PARTICLE_COUNT

    particles, _ = scenes.get("cyclone_bin", body="particles")
    assert particles["leaves"].count == PARTICLE_COUNT == 300
    assert scenes.get("cyclone_bin", n=7, body="particles")[0]["leaves"].count == 7
    assert scenes.get("cyclone_bin", small=True, body="particles")[0]["leaves"].count == 30


def test_cyclone_flow_is_its_primitives_closed_forms(cyclone_leaves):
    """Wind 3 m/s; updraft 3.5 m/s inside its box (x < -1.5 m, z < 1.5 m) and none 0.5 m
    beyond; a spiral (line sink -46 m^2/s, circulation 2 m^2/s) on the z axis above the
    mouth only (none 0.3 m below it); a point sink -25 m^3/s at (0, 0, 0.5) m. All points
    are outside the 0.5 m cores, where the fields are exactly singular."""
    flow = cyclone_leaves[0].flow
    sink_at = [0.0, 0.0, 0.5]
    low = np.array([-3.0, 0.2, 0.3])  # in the updraft, below the cyclone's window
    want = np.array([3.0, 0.0, 3.5]) + _point_sink(low, sink_at, -25.0)
    np.testing.assert_allclose(np.asarray(flow.velocity(low)), want, rtol=1e-5, atol=1e-6)
    high = np.array([0.8, 0.6, 1.6])  # above the mouth, beyond the updraft's falloff
    want = (np.array([3.0, 0.0, 0.0]) + _line_field(high, sink_at, [0, 0, 1], -46.0, 2.0)
            + _point_sink(high, sink_at, -25.0))
    np.testing.assert_allclose(np.asarray(flow.velocity(high)), want, rtol=1e-5, atol=1e-6)
    assert want[0] < 0 and want[2] < 0  # drawn in toward the axis and down to the mouth


def test_cyclone_free_parameters_tie_the_sink_to_the_cyclone_and_respect_bounds():
    p = scenes.problem("cyclone_bin", small=True)
    fp = p.free
    assert fp.size == 15
    # the initial values reproduce the scene
    again = fp.apply(p.scene, fp.initial())
    for a, b in zip(jax.tree.leaves(again), jax.tree.leaves(p.scene), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    y0, unravel = ravel_pytree(fp.initial())
    for k in range(3):
        y = unravel(y0 + 3.0 * jax.random.normal(jax.random.key(k), y0.shape))
        flow = fp.apply(p.scene, y).flow
        sink, cyclone = np.asarray(flow["inhale"].centre), np.asarray(flow["cyclone"].centre)
        np.testing.assert_array_equal(sink, cyclone)
        # the sink stays in the bin, 0.3-0.7 m below the mouth; sinks stay sinks; the wind
        # stays horizontal and the updraft vertical
        assert np.all(np.abs(sink[0, :2]) <= 0.3) and 0.2 <= sink[0, 2] <= 0.6
        assert float(flow["inhale"].strength[0]) <= 0.0
        assert float(flow["cyclone"].source_strength[0]) <= 0.0
        assert abs(float(flow["wind"].velocity[2])) <= 1e-3
        assert np.all(np.abs(np.asarray(flow["updraft"].velocity[:2])) <= 1e-3)


def test_problem_substeps_are_stable_at_the_corners_of_the_bounds():
    """The problem's substeps hold for any design the bounds allow: checked at the corner
    of every free value at its bound (y = +-30 saturates the logistic reparametrisation),
    for six-triangle leaves, whose drag stiffens with the flow's speed."""
    for name in ("cyclone_bin", "slide", "path"):
        p = scenes.problem(name, small=True, body="leaves")
        h = p.settings.dt / p.settings.substeps
        y0, unravel = ravel_pytree(p.free.initial())
        for k in range(4):
            signs = jnp.sign(jax.random.normal(jax.random.key(k), y0.shape))
            corner = p.free.apply(p.scene, unravel(30.0 * signs))
            assert h <= sim.max_stable_dt(sim.stability_rates(corner)) * (1 + 1e-9), name


def test_cyclone_rough_design_catches_some_leaves_but_not_most(cyclone_leaves):
    """Measured at seed 0: 8 of 12 leaves captured (seeds 1, 2: 2 and 4; 38 of 100 at full
    size), all through the mouth (none had been inside the bin before). The flat leaves are
    lifted by the updraft, not blown along the ground."""
    _, settings, traj = cyclone_leaves
    assert bool(np.all(np.asarray(traj.finite)))
    assert settings.substeps > 1 and settings.t1 == 4.0
    met = np.asarray(Capture("leaves", scenes.BIN_MOUTH, by=4.0).met(traj))
    assert 1 <= met.sum() <= 10
    z = np.asarray(traj["leaves"].centroids)[..., 2]
    assert np.sum(z.max(0) > 0.9) >= 4  # measured 8 rise above the mouth
    assert _through_the_wall(traj, met) == 0


def _through_the_wall(traj, met) -> int:
    """How many captured bodies were inside the bin (below the mouth, within its radius)
    before they crossed the mouth: leaves pass through walls, the target cannot tell."""
    c = np.asarray(traj["leaves"].centroids)
    h, r = c[..., 2] - 0.9, np.hypot(c[..., 0], c[..., 1])
    inside = (r < 0.3) & (h < -0.02)
    down = (h[:-1] > 0) & (h[1:] <= 0)
    s = h[:-1] / np.where(down, h[:-1] - h[1:], 1.0)
    through = down & (r[:-1] + s * (r[1:] - r[:-1]) <= 0.3)  # the capturing crossings
    return sum(bool(inside[: np.argmax(through[:, i]) + 1, i].any()) for i in np.flatnonzero(met))


def test_solid_bin_and_slide_name_their_obstacles():
    """With ``solid=True`` the bin and the slide are the scene's obstacles, the bin's goal
    counts who is inside it (its contact is tested in tests/test_obstacles.py; at seed 0 the
    rough design's 30 particle leaves stop within 1.05 cm of the 4 cm wall's surface, 9 of
    them inside the bin at 4 s, the 9 that crossed its mouth)."""
    scene, _ = scenes.get("cyclone_bin", small=True, body="particles", solid=True)
    assert scene.obstacles["bin"] is scenes.BIN
    p = scenes.problem("cyclone_bin", small=True, body="particles", solid=True)
    assert p.targets[0].region is scenes.BIN and p.goals == (0,)
    assert p.targets[0].entry_penalty == 0.0
    assert [t.name for t in p.targets[1:]] == list(scenes.BIN_WALL_NAMES)
    assert all(float(t.region.lo[0]) >= 0.34 or float(t.region.hi[0]) <= -0.34
               or min(abs(float(t.region.lo[1])), abs(float(t.region.hi[1]))) >= 0.34
               for t in p.targets[1:])  # the air outside the wall, not in it
    deflecting = scenes.get("cyclone_bin", small=True, body="particles", deflect=True)[0]
    assert deflecting.obstacles["bin"].deflect and not deflecting.ground.deflect
    assert float(deflecting.obstacles["bin"].height) == float(scenes.BIN.height)
    slide = scenes.problem("slide", small=True, solid=True)
    assert slide.scene.obstacles["slide"] is scenes.SLIDE_MESH
    assert slide.targets[0].region is scenes.SLIDE_MESH


def test_cyclone_solve_holds_under_another_instruction_set(cyclone_solve):
    """The same small solve compiled for SSE4.2 (another CPU's float rounding, in a fresh
    process): within 2 bodies of 30 of this process's, caught and held out. Measured
    2026-12-21 (caught / held out of 30): SSE4_2 27/30, AVX2 27/28, AVX-512 27/28, but AVX
    17/22: this small solve does not hold under every instruction set (issue 10; the
    protocol in benchmarks/bench_robust.py measures the built-in size)."""
    _, result, elsewhere = cyclone_solve
    stdout, stderr = elsewhere.communicate(timeout=600)
    assert elsewhere.returncode == 0, stderr[-2000:]
    caught, held = json.loads(stdout.strip().splitlines()[-1])
    assert abs(caught - result.report[0]["met"]) <= 2
    assert abs(held - result.holdout_report[0]["met"]) <= 2


def test_cyclone_solve_captures_most_particle_leaves(cyclone_solve):
    """30 particle leaves, 25 Levenberg-Marquardt steps, with the weak wall targets. Measured
    at seed 0: 7 -> 27 of 30 captured, 29 of 30 held-out (seed 1) bodies (without the walls:
    28 and 27). Full size (100, 40 steps, about 25 s here): 33 -> 96, held out 98."""
    p, result, _ = cyclone_solve
    assert [type(t).__name__ for t in p.targets] == ["Capture"] + ["Avoid"] * 4
    assert p.goals == (0,) and p.success(result.report) == result.report[0]["fraction"]
    assert result.initial_report[0]["met"] <= 12
    assert result.report[0]["met"] >= 24
    assert result.report[0]["met"] >= result.initial_report[0]["met"] + 12
    assert result.holdout_report[0]["met"] >= 22
    met = np.asarray(p.targets[0].met(result.trajectory))
    assert _through_the_wall(result.trajectory, met) <= 3
    losses = [h["best_loss"] for h in result.history]
    assert losses[-1] < 0.5 * result.history[0]["loss"]


# --- the slide ----------------------------------------------------------------------------


def test_slide_flow_is_a_wind_and_a_rankine_pair():
    """Wind 5 m/s plus a line source (10 m^2/s) and sink (-10 m^2/s) along y at x = -0.3 m
    and 1.8 m on the ground: the potential flow past a Rankine oval."""
    scene, settings = scenes.get("slide", small=True, body="particles")
    assert (settings.t1, scene["leaves"].count) == (2.0, 10)
    x = np.array([0.75, 0.3, 1.2])
    want = (np.array([5.0, 0.0, 0.0]) + _line_field(x, [-0.3, 0, 0], [0, 1, 0], 10.0, 0.0)
            + _line_field(x, [1.8, 0, 0], [0, 1, 0], -10.0, 0.0))
    np.testing.assert_allclose(np.asarray(scene.flow.velocity(x)), want, rtol=1e-5)
    # ahead of the source the flow is slowed (toward a stagnation point on the ground in
    # front of the oval); above the oval's middle it is faster than the wind
    ahead = np.array([-0.9, 0.0, 0.0])
    slow = (np.array([5.0, 0.0, 0.0]) + _line_field(ahead, [-0.3, 0, 0], [0, 1, 0], 10.0, 0.0)
            + _line_field(ahead, [1.8, 0, 0], [0, 1, 0], -10.0, 0.0))
    np.testing.assert_allclose(np.asarray(scene.flow.velocity(ahead)), slow, rtol=1e-5, atol=1e-6)
    assert slow[0] < 3.0 and want[0] > 5.0
    start = np.asarray(scene["leaves"].positions)
    assert np.all(np.asarray(scenes.SLIDE.signed_distance(start)) > 1.0)


def test_slide_solve_clears_the_slide_and_lands_the_leaves(slide_solve):
    """10 particle leaves. Measured at seed 0: Avoid 2 -> 10 of 10, landing 0 -> 10 of 10
    (held out: 10 and 10) in 9 steps; full size (30): 5, 0 -> 30, 30 (held out 29, 28).
    The wedge must grow: the rough one is too weak to lift the leaves over."""
    p, result = slide_solve
    avoid, land = result.report
    assert isinstance(p.targets[0], Avoid) and isinstance(p.targets[1], Keyframe)
    assert result.initial_report[0]["met"] <= 4 and result.initial_report[1]["met"] <= 2
    assert avoid["met"] >= 8 and land["met"] >= 8
    assert min(r["met"] for r in result.holdout_report) >= 7
    source, sink = result.parameters["flow.wedge.strength"]
    assert source > 10.0 and sink < -10.0
    # every body meeting Avoid is outside the slide at every frame
    c = np.asarray(result.trajectory["leaves"].centroids)
    ok = np.asarray(p.targets[0].met(result.trajectory))
    assert np.all(np.asarray(scenes.SLIDE.signed_distance(c[:, ok])) > 0.0)


# --- the path -----------------------------------------------------------------------------


def test_path_attractor_follows_its_track_and_pulls_like_a_point_sink():
    """The attractor's keyframes are the key points raised 0.15 m, evenly spaced over 3 s;
    between keyframes it moves linearly, and its field is a point sink of -8 m^3/s."""
    scene, settings = scenes.get("path", small=True)
    assert settings.t1 == 3.0 and len(scenes.PATH_POINTS) >= 5
    group = scene.flow["attractor"]
    t = 1.1  # between keyframes 2 (t = 0.75 s) and 3 (t = 1.5 s)
    u = (t - 0.75) / 0.75
    centre = (1 - u) * scenes.PATH_POINTS[1] + u * scenes.PATH_POINTS[2] + [0.0, 0.0, 0.15]
    np.testing.assert_allclose(np.asarray(group.centre(t))[0], centre, rtol=1e-6)
    x = centre + np.array([0.6, -0.5, 0.4])
    np.testing.assert_allclose(np.asarray(scene.flow.velocity(x, t)),
                               _point_sink(x, centre, -8.0), rtol=1e-5)
    start = np.asarray(scene["leaves"].positions)
    assert np.all(np.linalg.norm(start - scenes.PATH_POINTS[0], axis=-1) <= 0.1 + 1e-6)


def test_path_solve_retimes_the_attractor(path_solve):
    """6 particle leaves, four timed key points within 0.25 m. Measured at seed 0: 0 -> 6
    of 6 on the path in 13 steps (held out: 4 of 6); full size (12): 0 -> 12 in 12 steps
    (held out 9). The solve moves the attractor's second and fourth keyframes earlier,
    toward the animator's 0.5 s and 2.0 s (from 0.75 s and 2.25 s)."""
    p, result = path_solve
    assert isinstance(p.targets[0], Path) and p.targets[0].tolerance == 0.25
    assert result.initial_report[0]["met"] == 0
    assert result.report[0]["met"] >= 5
    times = np.asarray(result.parameters["flow.attractor.centre.times"])
    assert np.all(np.diff(times) > 0)
    assert -0.25 <= times[0] and times[-1] <= p.settings.t1 + 0.25  # the bounds hold
    start = np.asarray(result.initial_parameters["flow.attractor.centre.times"])
    for k in (1, 3):
        assert abs(times[k] - scenes.PATH_TIMES[k]) < abs(start[k] - scenes.PATH_TIMES[k]) - 0.05
    # every body that meets the path is within 0.25 m of each key point at its time
    c = np.asarray(result.trajectory["leaves"].centroids)
    frames = np.rint(scenes.PATH_TIMES[1:] / (result.trajectory.times[1] - 0.0)).astype(int)
    ok = np.asarray(p.targets[0].met(result.trajectory))
    d = np.linalg.norm(c[frames][:, ok] - scenes.PATH_POINTS[1:, None], axis=-1)
    assert np.all(d <= 0.25 + 1e-3)
