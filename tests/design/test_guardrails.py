"""Guardrails: each warning fires on a case built to trip it, and stays quiet on the built-in
design problems (numpy only: no simulation, no solve)."""

import inspect
import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.design.guardrails import (
    DesignWarning,
    after_solve,
    before_solve,
    far_moves,
    far_targets,
    region_distance,
    unbounded_positions,
    unreachable_deadlines,
    warn,
)

# a cluster of five particles within 0.5 m of (0, 0, 1)
CLUSTER = np.array([[0.0, 0.0, 1.0], [0.3, 0.1, 1.2], [-0.2, 0.2, 0.9], [0.1, -0.3, 1.1],
                    [0.2, 0.2, 1.3]])


def make_scene(**groups):
    """The cluster as particles "dust" in a 2 m/s wind and a point sink near it."""
    flow = ad.Flow(wind=ad.Uniform([2.0, 0.0, 0.0]),
                   sink=ad.PointSource([[1.0, 0.0, 1.0]], strength=-0.5, core_radius=0.3),
                   **groups)
    return ad.Scene(flow, {"dust": ad.Particles(CLUSTER)}, ground=ad.Ground(height=0.0))


def plain(msg: str) -> bool:
    """A message is a sentence with short numbers, no array repr."""
    return "array" not in msg and "[[" not in msg and msg.endswith((".", "?"))


def test_far_keyframe_is_named():
    scene = make_scene()
    far = ad.Keyframe("dust", 2.0, ad.Sphere([100.0, 0.0, 1.0], 0.5))
    near = ad.Keyframe("dust", 2.0, ad.Sphere([3.0, 0.0, 1.0], 0.5), name="landing")
    avoid = ad.Avoid("dust", ad.Sphere([100.0, 0.0, 1.0], 0.5))  # a region to stay out of
    msgs = far_targets(scene, [near, far, avoid])
    assert len(msgs) == 1 and far.label in msgs[0] and plain(msgs[0])
    assert "99.2 m" in msgs[0]  # from the nearest body, (0.3, 0.1, 1.2), to the sphere
    fp = ad.free(scene, "flow.sink.strength")
    assert any(far.label in m and "wrong place" in m
               for m in before_solve(scene, [near, far], fp, t1=2.0))


def test_far_path_and_mouth():
    scene = make_scene()
    path = ad.Path("dust", [[1.0, 0.0, 1.0], [60.0, 0.0, 1.0]], [1.0, 2.0])  # starts near
    mouth = ad.Capture("dust", ad.Disk([0.0, 0.0, -40.0], [0.0, 0.0, 1.0], 0.3), by=2.0)
    msgs = far_targets(scene, [path, mouth])
    assert len(msgs) == 1 and mouth.label in msgs[0]


def test_unbounded_free_positions():
    track = ad.Track([0.0, 1.0], [[[0.0, 0.0, 1.0]], [[1.0, 0.0, 1.0]]])
    scene = make_scene(
        walk=ad.PointSource(track, strength=0.4),
        other=ad.PointSource([[1.0, 0.0, 1.0]], strength=-0.1),
        gust=ad.Uniform([0.0, 1.0, 0.0],
                        window=ad.Window(ad.Box([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0]))),
    )
    fp = ad.free(scene, "flow.sink.centre", "flow.sink.strength", "flow.walk.centre.times",
                 "flow.gust.window.region.hi", "bodies.dust.velocities")
    msgs = unbounded_positions(scene, fp)
    assert len(msgs) == 2 and all(plain(m) for m in msgs)
    assert msgs[0].startswith("flow.sink.centre is a free position without bounds")
    assert msgs[1].startswith("flow.gust.window.region.hi ")
    assert any("flow.sink.centre" in m for m in before_solve(scene, [], fp, t1=1.0))

    bounded = ad.free(scene, "flow.sink.centre", "flow.walk.centre", "bodies.dust.positions",
                      bounds={"flow.sink.centre": ([0.0, -1.0, 0.0], [2.0, 1.0, 2.0]),
                              "flow.walk.centre": (None, 5.0)})
    msgs = unbounded_positions(scene, bounded)
    assert len(msgs) == 2
    assert msgs[0].startswith("flow.walk.centre is a free position without a lower bound")
    assert msgs[1].startswith("bodies.dust.positions ")

    # a tie: the follower takes the leader's value, so the leader's bounds are what count
    tied = ad.free(scene, ties=[("flow.sink.centre", "flow.other.centre")])
    (msg,) = unbounded_positions(scene, tied)
    assert msg.startswith("flow.sink.centre (tied: flow.other.centre) is a free position")
    held = ad.free(scene, ties=[("flow.sink.centre", "flow.other.centre")],
                   bounds={"flow.sink.centre": (-2.0, 2.0)})
    assert unbounded_positions(scene, held) == []


def test_early_capture_cannot_be_reached():
    scene = make_scene()
    # U = 2 m/s wind + the sink's bound; in 0.1 s no body travels more than about a metre
    early = ad.Capture("dust", ad.Sphere([10.0, 0.0, 1.0], 0.5), by=0.1)
    late = ad.Capture("dust", ad.Sphere([10.0, 0.0, 1.0], 0.5), by=4.0)
    msgs = unreachable_deadlines(scene, [early, late], t1=4.0)
    assert len(msgs) == 1 and early.label in msgs[0] and plain(msgs[0])
    speed = scene.flow.speed_bound()
    assert f"{speed:.3g} m/s" in msgs[0] and "9.2 m" in msgs[0]
    fp = ad.free(scene, "flow.sink.strength")
    assert any(early.label in m for m in before_solve(scene, [early], fp, t1=4.0))

    # a path is checked key point by key point, reported once
    path = ad.Path("dust", [[0.5, 0.0, 1.0], [15.0, 0.0, 1.0], [30.0, 0.0, 1.0]],
                   [1.0, 1.1, 1.2])
    (msg,) = unreachable_deadlines(scene, [path], t1=4.0)
    assert "key point 1 (t = 1.1 s)" in msg

    # a landing pad too far to reach by its deadline, and one near enough
    far_pad = ad.Land("dust", ad.Box([10.0, -1.0, 0.0], [11.0, 1.0, 0.1]), by=0.5)
    near_pad = ad.Land("dust", ad.Box([1.0, -1.0, 0.0], [2.0, 1.0, 0.1]), by=3.0)
    (msg,) = unreachable_deadlines(scene, [far_pad, near_pad], t1=4.0)
    assert far_pad.label in msg and plain(msg)


def test_no_deadline_check_without_a_finite_speed_bound(monkeypatch):
    scene = make_scene()
    early = ad.Capture("dust", ad.Sphere([10.0, 0.0, 1.0], 0.5), by=0.1)
    monkeypatch.setattr(ad.Flow, "speed_bound", lambda self: math.inf)
    assert unreachable_deadlines(scene, [early], t1=4.0) == []


def test_far_move_after_solve():
    scene = make_scene()
    targets = [ad.Keyframe("dust", 2.0, ad.Sphere([3.0, 0.0, 1.0], 0.5))]
    fp = ad.free(scene, "flow.sink.centre", "flow.sink.strength",
                 bounds={"flow.sink.centre": (-100.0, 100.0)})

    def moved(dx, strength=-0.5):
        sink = scene.flow.groups["sink"]
        return eqx.tree_at(lambda s: (s.flow.groups["sink"].centre,
                                      s.flow.groups["sink"].strength), scene,
                           (sink.centre + jnp.array([[dx, 0.0, 0.0]]), jnp.array([strength])))

    (msg,) = after_solve(scene, moved(47.0), targets, fp)
    assert msg.startswith("flow.sink.centre moved 47 m in the solve") and plain(msg)
    assert far_moves(scene, moved(2.0, strength=-1e3), targets, fp) == []  # not metres


# each problem with its default bodies, and the cyclone bin with particle leaves too (the
# slide and the path with six-triangle leaves would compile two more leaf draws)
@pytest.fixture(scope="module", params=[("cyclone_bin", "leaves"), ("cyclone_bin", "particles"),
                                        ("slide", "particles"), ("path", "particles")],
                ids=lambda p: "-".join(p))
def builtin(request):
    name, body = request.param
    return ad.scenes.problem(name, small=True, body=body, n=6)  # one leaf compile for all


def test_builtin_problems_are_quiet(builtin):
    p = builtin
    assert before_solve(p.scene, p.targets, p.free, p.settings.t1) == []
    assert after_solve(p.scene, p.scene, p.targets, p.free) == []


def test_region_distances_match_closed_forms():
    x = np.array([[0.0, 0.0, 3.0], [2.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    disk = ad.Disk([0.0, 0.0, 0.0], [0.0, 0.0, 2.0], 0.5)
    np.testing.assert_allclose(region_distance(disk, x), [3.0, 1.5, 0.0], atol=1e-6)
    box = ad.Box([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(region_distance(box, x), [2.0, 1.0, -0.9], atol=1e-6)
    cyl = ad.Cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 2.0], 0.5)  # z from 0 to 2
    np.testing.assert_allclose(region_distance(cyl, x + [0.0, 0.0, 1.0]), [2.0, 1.5, -0.4],
                               atol=1e-6)
    np.testing.assert_allclose(region_distance(ad.Point([0.0, 0.0, 0.0], 0.1), x),
                               [2.9, 1.9, 0.0], atol=1e-6)


def test_warn_issues_design_warnings_at_the_callers_caller():
    def solve_like():
        warn(["a problem, probably.", "another one."])

    with pytest.warns(DesignWarning) as caught:
        solve_like()
    line = inspect.currentframe().f_lineno - 1  # the line that called solve_like
    assert [str(w.message) for w in caught] == ["a problem, probably.", "another one."]
    assert all(w.filename == __file__ and w.lineno == line for w in caught)
    # a UserWarning: shown once per place by default, and filterable by its own class
    import warnings

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("ignore", DesignWarning)
        solve_like()
    assert seen == []
