"""The solve's program: solvers by name, the relaxed trust region of shadow gradients, the
frame stride and the ensemble's stacking."""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import aerodiff as ad
from aerodiff.design.program import SOLVERS, frame_stride, make_solver, stack_members


def _noisy(y, args):
    """A residual with a smooth slope (the identity) whose values jump by +4.6 away from
    y = 0: Levenberg-Marquardt's first trial from 0 (y = 1.5) raises the loss from 4.5 to
    4.805, by less than the predicted decrease (3.375)."""
    noise = jnp.where(jnp.abs(y) > 0, 4.6, 0.0)
    return y - 3.0 + jax.lax.stop_gradient(noise), None


def _after_two_steps(solver) -> float:
    y = jnp.zeros(1)
    state = solver.init(_noisy, y, None, {}, jax.eval_shape(lambda: _noisy(y, None)[0]), None,
                        frozenset())
    for _ in range(2):  # the first step evaluates y0, the second takes the trial or not
        y, state, _ = solver.step(_noisy, y, None, {}, state, frozenset())
    return float(y[0])


def test_the_noisy_trust_region_accepts_a_step_the_classical_one_rejects():
    plain = make_solver("levenberg_marquardt", 1e-4, 1e-6)
    noisy = make_solver("levenberg_marquardt", 1e-4, 1e-6, noisy=True)
    assert _after_two_steps(plain) == 0.0
    np.testing.assert_allclose(_after_two_steps(noisy), 1.5, rtol=1e-6)


def test_named_solvers_and_instances():
    for name in SOLVERS:
        assert isinstance(make_solver(name, 1e-3, 1e-5, noisy=True),
                          optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser)
    mine = optx.LevenbergMarquardt(rtol=1e-3, atol=1e-5)
    assert make_solver(mine, 1e-4, 1e-6, noisy=True) is mine  # a user's solver is kept
    with pytest.raises(ValueError, match="unknown solver 'newton'"):
        make_solver("newton", 1e-4, 1e-6)
    with pytest.raises(TypeError, match="solver must be a name or an optimistix solver"):
        make_solver(3, 1e-4, 1e-6)


@pytest.mark.parametrize(("n_steps", "dt", "rate", "stride"), [
    (60, 1 / 120, 60.0, 2),    # exactly 60 frames per second
    (60, 1 / 120, 50.0, 2),    # at least 50: every other step
    (63, 1 / 120, 60.0, 1),    # 2 does not divide 63: every step
    (480, 1 / 240, 60.0, 4),
    (10, 0.1, 60.0, 1),        # steps longer than a frame: every step
])
def test_frame_stride_is_the_largest_divisor_at_the_frame_rate(n_steps, dt, rate, stride):
    assert frame_stride(n_steps, dt, rate) == stride


def test_stack_members_refuses_members_of_other_sizes():
    a = {"dust": ad.Particles(jnp.zeros((3, 3)))}
    stacked = stack_members([a, {"dust": ad.Particles(jnp.ones((3, 3)))}])
    assert stacked["dust"].positions.shape == (2, 3, 3)
    with pytest.raises(ValueError, match="ensemble member 1 differs"):
        stack_members([a, {"dust": ad.Particles(jnp.zeros((5, 3)))}])
