"""solve(): converges on problems with a known answer, keeps its best design, refuses bad input."""

import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.design import Outcome, free, residual_vector, solve
from aerodiff.design.targets import Capture, Keyframe

T1, DT = 0.5, 1 / 120
X0 = np.array([[0.0, 0.0, 1.0], [0.0, 0.2, 1.0], [0.0, -0.2, 1.0]])
GOAL = np.array([1.0, 0.0, 1.0])


def _scene(wind=(0.5, 0.0, 0.0)):
    # drag/mass = 40 /s: the particles follow the wind within 1/40 s, no gravity
    dust = ad.Particles(X0, mass=1e-3, drag=4e-2)
    flow = ad.Flow(wind=ad.Uniform(wind))
    return ad.Scene(flow, {"dust": dust}, gravity=(0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def wind_solve():
    scene = _scene()
    target = Keyframe("dust", time=T1, region=ad.Sphere(GOAL, 0.3))
    result = solve(scene, [target], free(scene, "flow.wind.velocity"), T1, DT,
                   max_steps=20, verbose=False)
    return scene, target, result


def test_solve_reaches_the_keyframe(wind_solve):
    _, _, result = wind_solve
    assert result.result.successful, result.message
    assert result.report[0]["met"] == result.report[0]["total"] == 3
    assert result.initial_report[0]["met"] < 3
    final = np.asarray(result.trajectory["dust"].centroids[-1])
    assert np.all(np.linalg.norm(final - GOAL, axis=-1) <= 0.3 + 1e-3)


def test_solved_wind_is_near_the_closed_form(wind_solve):
    # x(T) = x0 + U (T - tau (1 - exp(-T / tau))) with tau = m / alpha: U that brings the
    # middle particle to the sphere's surface or inside
    _, _, result = wind_solve
    u = result.parameters["flow.wind.velocity"]
    tau = 1e-3 / 4e-2
    travel = u[0] * (T1 - tau * (1 - np.exp(-T1 / tau)))
    assert 0.7 - 0.05 <= travel <= 1.3 + 0.05


def test_the_returned_design_is_the_best_evaluated_one(wind_solve):
    """The design that comes back has the loss of the best iterate in the history (the
    most bodies met, then the lowest loss), no worse than the initial design's."""
    scene, target, result = wind_solve
    traj = ad.simulate(result.scene, T1, DT, save_every=2)  # 60 frames per second
    r = np.asarray(residual_vector([target], traj))
    loss = 0.5 * float(np.sum(r * r))
    best = max(result.history, key=lambda e: (e["met"][0], -e["loss"]))
    np.testing.assert_allclose(loss, best["loss"], rtol=1e-4, atol=1e-9)
    assert result.stats["best_loss"] == best["loss"] == result.history[-1]["best_loss"]
    initial = ad.simulate(scene, T1, DT, save_every=2)
    r0 = np.asarray(residual_vector([target], initial))
    np.testing.assert_allclose(result.history[0]["loss"], 0.5 * float(np.sum(r0 * r0)),
                               rtol=1e-4)
    assert loss < result.history[0]["loss"]


def test_history_and_stats(wind_solve):
    _, _, result = wind_solve
    for key in ("iterations", "seconds", "first_step_s", "jac", "residuals", "free_values"):
        assert key in result.stats
    assert result.stats["free_values"] == 3
    assert result.stats["goal_fraction"] == {"required": 1.0, "before": 0.0, "after": 1.0,
                                             "held_out": None, "ensemble": []}


def test_the_best_design_is_ranked_by_the_goals_then_by_the_loss():
    """Two targets, the second the goal: the design returned is the evaluated one with the
    most bodies meeting the goal, the lowest loss among those, not the lowest loss."""
    scene = _scene()
    near = Keyframe("dust", time=T1, region=ad.Sphere([0.4, 0.0, 1.0], 0.05), weight=0.2,
                    name="near")
    goal = Keyframe("dust", time=T1, region=ad.Sphere(GOAL, 0.3), name="far")
    seen = []
    result = solve(scene, [near, goal], free(scene, "flow.wind.velocity"), T1, DT,
                   max_steps=12, goals=[1], verbose=False,
                   callback=lambda **info: seen.append(info))
    ranks = [(info["met"][1], -info["loss"]) for info in seen]
    best = seen[ranks.index(max(ranks))]
    np.testing.assert_array_equal(result.parameters["flow.wind.velocity"],
                                  best["parameters"]["flow.wind.velocity"])
    assert result.stats["goals"] == [1]


def test_a_solve_that_cannot_improve_returns_the_initial_design(capsys):
    """The only free parameter, a source 1 km away, cannot move the bodies: the initial
    design comes back, and neither the result nor the last line calls it solved."""
    dust = ad.Particles(X0, mass=1e-3, drag=4e-2)
    far = ad.PointSource(centre=[[1000.0, 0.0, 0.0]], strength=[1e-3], core_radius=0.1)
    scene = ad.Scene(ad.Flow(far=far), {"dust": dust}, gravity=(0.0, 0.0, 0.0))
    target = Keyframe("dust", time=T1, region=ad.Sphere(GOAL, 0.1), name="goal")
    fp = free(scene, "flow.far.strength", bounds={"flow.far.strength": (-1.0, 1.0)})
    with pytest.warns(UserWarning):  # the guardrails: this deadline cannot be met
        result = solve(scene, [target], fp, T1, DT, max_steps=6, verbose=True)
    assert result.result is Outcome.no_improvement and not result.result.successful
    assert result.scene is scene
    np.testing.assert_array_equal(result.parameters["flow.far.strength"],
                                  result.initial_parameters["flow.far.strength"])
    assert result.report[0]["met"] == result.initial_report[0]["met"] == 0
    last = capsys.readouterr().out.strip().splitlines()
    assert "no design better than the initial one" in last[-2]
    assert last[-1].strip().startswith("goal: Keyframe(dust") and "0 -> 0 of 3 met" in last[-1]


def test_a_failing_callback_ends_the_solve_with_the_best_design():
    scene = _scene()
    target = Keyframe("dust", time=T1, region=ad.Sphere(GOAL, 0.05))

    def broken(**info):
        if info["step"] == 2:
            raise RuntimeError("the progress bar broke")

    result = solve(scene, [target], free(scene, "flow.wind.velocity"), T1, DT, max_steps=20,
                   verbose=False, callback=broken)
    assert result.result is Outcome.callback_failed and len(result.history) == 2
    assert "callback raised" in result.message


def test_interrupt_keeps_the_best_design():
    scene = _scene()
    target = Keyframe("dust", time=T1, region=ad.Sphere(GOAL, 0.05))
    calls = []

    def stop_after_three(**info):
        calls.append(info["loss"])
        if len(calls) == 3:
            raise KeyboardInterrupt

    result = solve(scene, [target], free(scene, "flow.wind.velocity"), T1, DT, max_steps=20,
                   verbose=False, callback=stop_after_three)
    assert result.result is Outcome.interrupted
    assert len(result.history) == 3
    # the returned design is the best one evaluated, not the start
    assert result.history[-1]["best_loss"] <= min(calls) + 1e-12
    assert result.history[-1]["best_loss"] < calls[0]


def test_minimiser_and_holdout():
    scene = _scene()
    mouth = ad.Disk(centre=[1.0, 0.0, 1.0], normal=[-1.0, 0.0, 0.0], radius=0.4)
    held = {"dust": ad.Particles(X0 + np.array([0.0, 0.05, 0.0]), mass=1e-3, drag=4e-2)}
    result = solve(scene, [Capture("dust", mouth, by=T1)], free(scene, "flow.wind.velocity"),
                   T1, DT, solver="bfgs", max_steps=30, holdout=held, verbose=False)
    assert result.report[0]["met"] == 3, result.message
    assert result.holdout_report is not None and result.holdout_report[0]["met"] == 3


def test_bad_input_is_refused_before_tracing():
    scene = _scene()
    fp = free(scene, "flow.wind.velocity")
    target = Keyframe("dust", time=T1, region=ad.Sphere(GOAL, 0.3))
    with pytest.raises(ValueError, match="at least one target"):
        solve(scene, [], fp, T1, DT)
    with pytest.raises(ValueError, match="unknown solver"):
        solve(scene, [target], fp, T1, DT, solver="newton-raphson-ish")
    with pytest.raises(TypeError, match="free must come from"):
        solve(scene, [target], ["flow.wind.velocity"], T1, DT)
    with pytest.raises(ValueError, match="max_steps"):
        solve(scene, [target], fp, T1, DT, max_steps=0)
    with pytest.raises(ValueError):  # a target after the end of the simulation
        solve(scene, [Keyframe("dust", time=2 * T1, region=ad.Sphere(GOAL, 0.3))], fp, T1, DT)
    with pytest.raises(ValueError, match=r"goals must be distinct indices into the 1 targets"):
        solve(scene, [target], fp, T1, DT, goals=[1])
    with pytest.raises(ValueError, match=r"goal_fraction must be in \(0, 1\]"):
        solve(scene, [target], fp, T1, DT, goal_fraction=1.5)
    with pytest.raises(ValueError, match="patience must be a positive integer"):
        solve(scene, [target], fp, T1, DT, patience=-1)
    with pytest.raises(ValueError, match="frame_rate must be"):
        solve(scene, [target], fp, T1, DT, frame_rate=-60)
    with pytest.raises(TypeError, match="callback must be callable"):
        solve(scene, [target], fp, T1, DT, callback="print")
    with pytest.raises(ValueError, match=r"holdout has the body groups \['p'\]"):
        solve(scene, [target], fp, T1, DT, holdout={"p": scene.bodies["dust"]})
    with pytest.raises(ValueError, match=r"rtol must be a positive number \(a tolerance\)"):
        solve(scene, [target], fp, T1, DT, rtol=float("nan"))
    with pytest.raises(ValueError, match="regularisation must be a number >= 0, got 'a'"):
        solve(scene, [target], fp, T1, DT, regularisation="a")
    other = ad.Scene(ad.Flow(breeze=ad.Uniform([1.0, 0.0, 0.0])), scene.bodies,
                     gravity=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"free names .*which this scene does not have"):
        solve(other, [target], fp, T1, DT)
    with pytest.raises(ValueError, match="ensemble member"):
        solve(scene, [target], fp, T1, DT,
              ensemble=[{"dust": ad.Particles(jnp.zeros((5, 3)))}])


def test_a_track_freed_by_its_plain_name_fits_its_scene():
    """free(scene, "flow.wind.velocity") of a Track frees its values; solve's check that the
    free parameters fit the scene takes that name (it refused it as missing)."""
    from aerodiff.design.arguments import _check_fits

    wind = ad.Track([0.0, T1], [[0.5, 0.0, 0.0], [0.5, 0.0, 0.0]])
    scene = ad.Scene(ad.Flow(wind=ad.Uniform(wind)), _scene().bodies, gravity=(0.0, 0.0, 0.0))
    _check_fits(free(scene, "flow.wind.velocity"), scene)
    _check_fits(free(scene, "flow.wind.velocity.times", bounds={
        "flow.wind.velocity.times": (-1.0, 1.0)}), scene)
