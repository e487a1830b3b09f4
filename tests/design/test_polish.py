"""The polishing stage of a solve: the fair mouth residual (no credit for a flight inside the
bin, Cauchy's robust loss) against closed forms, and solve() going on with it after its steps."""

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff.design import free, solve
from aerodiff.design.targets import FRONT_PENALTY, Capture, fair_capture
from aerodiff.sim import RESULTS, BodyTrajectory, Trajectory

MOUTH = ad.Disk(centre=[0.0, 0.0, 0.0], normal=[0.0, 0.0, 1.0], radius=0.3)


def traj(times, centroids):
    c = jnp.asarray(centroids, dtype=jnp.result_type(float))
    bt = BodyTrajectory(positions=c, velocities=jnp.zeros_like(c), centroids=c)
    t = jnp.asarray(times, dtype=c.dtype)
    return Trajectory(t, {"leaves": bt}, jnp.ones(t.shape, bool), RESULTS.successful)


def test_fair_residual_takes_back_the_credit_of_a_flight_inside_the_bin():
    times = np.linspace(0.0, 2.0, 41)
    # in through the wall 0.2 m below the mouth, then up inside to 1 cm under it, held there
    x = np.clip(np.linspace(-1.0, 1.0, 41), None, 0.0)
    z = np.where(x < 0.0, -0.2, np.maximum(-0.2, -0.2 + (np.arange(41) - 20) * 0.05))
    z = np.minimum(z, -0.01)
    wall = np.stack([x, 0 * x, z], -1)
    # through the mouth from above, and one far away above the ground
    down = np.stack([0 * x + 0.1, 0 * x, np.linspace(1.0, -1.0, 41)], -1)
    far = np.stack([0 * x + 5.0, 0 * x, 0 * x + 1.0], -1)
    tr = traj(times, np.stack([wall, down, far], 1))
    plain = Capture("leaves", MOUTH, by=2.0, softness=1e-4)
    fair = fair_capture(plain, inside_rate=60.0, robust_scale=None)
    robust = fair_capture(plain, inside_rate=0.0, robust_scale=0.1)
    r_plain, r_fair, r_robust, *mets = (np.asarray(a) for a in eqx.filter_jit(
        lambda tr: (*(t.residuals(tr) for t in (plain, fair, robust)), fair.met(tr),
                    robust.met(tr)))(tr))
    # plain: the segments under the mouth from inside make it look nearly caught
    assert r_plain[0] < FRONT_PENALTY * 0.02
    # fair: the flight inside costs, so the nearest is the way in (0.2 m behind the plane)
    assert r_fair[0] > 0.5 * FRONT_PENALTY * 0.2 > 5 * r_plain[0]
    np.testing.assert_allclose(r_fair[1:], r_plain[1:], atol=1e-6)  # caught, and outside
    np.testing.assert_allclose(r_robust[2], 0.1 * math.sqrt(math.log1p((r_plain[2] / 0.1)**2)),
                               rtol=1e-5)
    np.testing.assert_allclose(r_robust[:2], r_plain[:2], rtol=0.01, atol=1e-6)  # about r
    for m in mets:
        np.testing.assert_array_equal(m, [False, True, False])


def test_polish_and_fair_capture_check_their_input():
    cap = Capture("leaves", MOUTH, by=0.1)
    with pytest.raises(ValueError, match="a Capture of a mouth"):
        fair_capture(Capture("leaves", ad.Sphere([0.0, 0.0, 0.0], 0.3), by=2.0))
    with pytest.raises(ValueError, match="robust_scale must be positive"):
        fair_capture(cap, robust_scale=0.0)
    scene = ad.Scene(ad.Flow(wind=ad.Uniform((1.0, 0.0, 0.0))),
                     {"leaves": ad.Particles(np.zeros((1, 3)), mass=1e-3, drag=1e-2)})
    fp = free(scene, "flow.wind.velocity")
    for polish, match in ((-1, "polish must be a whole number of steps >= 0, got -1"),
                          (True, "polish must be a whole number"),
                          (3, "polish = 3 polishes a goal Capture through a mouth")):
        ball = Capture("leaves", ad.Sphere([0.0, 0.0, 0.0], 0.3), by=0.1)
        with pytest.raises(ValueError, match=match):
            solve(scene, [ball], fp, 0.1, 0.05, polish=polish, verbose=False)
    with pytest.raises(ValueError, match="polish = 3 polishes"):  # the mouth is no goal
        solve(scene, [ball, cap], fp, 0.1, 0.05, polish=3, goals=[0], verbose=False)


@pytest.mark.filterwarnings("ignore::aerodiff.design.DesignWarning")  # the deadline is far
def test_solve_goes_on_polishing_after_its_steps(capsys):
    """A uniform wind cannot carry a body 1 m off the others' line through the mouth too, so
    the goal is never met by all: after the steps the solve polishes, numbering on, and
    returns the best design of both stages (3 of 4: the initial one here)."""
    x0 = np.array([[0.0, 0.0, 1.0], [0.0, 0.2, 1.0], [0.0, -0.2, 1.0], [0.0, 1.0, 1.0]])
    dust = ad.Particles(x0, mass=1e-3, drag=1e-2)
    scene = ad.Scene(ad.Flow(wind=ad.Uniform((1.2, 0.0, 0.0))), {"dust": dust},
                     gravity=(0.0, 0.0, 0.0))
    mouth = ad.Disk(centre=[0.5, 0.0, 1.0], normal=[-1.0, 0.0, 0.0], radius=0.3)
    goal = Capture("dust", mouth, by=0.5, name="mouth")
    result = solve(scene, [goal], free(scene, "flow.wind.velocity"), 0.5, 1 / 30,
                   max_steps=2, polish=2, verbose=True, checkpoint="none")
    out = capsys.readouterr().out
    assert "then up to 2 polishing ones" in out and "solve: polishing (mouth" in out
    main = [e for e in result.history if not e.get("polish")]
    more = [e for e in result.history if e.get("polish")]
    assert 1 <= len(more) <= 2 and [e["step"] for e in result.history] == \
        list(range(1, len(result.history) + 1))
    assert len(main) + len(more) == result.stats["iterations"]
    best = max(e["met"][0] for e in [*result.history, {"met": [0]}])
    assert result.report[0]["met"] == max(best, result.initial_report[0]["met"]) == 3
