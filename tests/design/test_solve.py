"""solve(): converges on problems with a known answer, keeps its best design, refuses bad input."""

import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.design.free import free
from aerodiff.design.solve import Outcome, solve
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


def test_history_and_stats(wind_solve):
    _, _, result = wind_solve
    losses = [h["best_loss"] for h in result.history]
    assert losses == sorted(losses, reverse=True)
    assert result.history[-1]["best_loss"] < result.history[0]["loss"]
    for key in ("iterations", "seconds", "first_step_s", "jac", "residuals", "free_values"):
        assert key in result.stats
    assert result.stats["free_values"] == 3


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
    with pytest.raises(ValueError, match="ensemble member"):
        solve(scene, [target], fp, T1, DT,
              ensemble=[{"dust": ad.Particles(jnp.zeros((5, 3)))}])
