"""The compiled program of a solve: the solver, the residuals of a design, and one step.

The optimiser is optimistix's. One ``optx.least_squares`` call is a single compiled loop that
an interrupt cannot split, so :func:`~aerodiff.solve` drives the solver's ``init`` / ``step``
/ ``terminate`` from Python with one compiled step (:class:`StepProgram`): progress is shown
between iterations, and an interrupt (or a failure) lands between two of them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, PyTree

from ..scene import Scene
from ..sim import Checkpoint, Trajectory, simulate
from .parameters import FreeParameters
from .shadow import shadow_trajectory
from .targets import AbstractTarget, residual_vector

NONFINITE_RESIDUAL = 1e3
"""A non-finite design (the simulation blew up) is scored as if every residual were this
large, so that trust-region solvers reject the step instead of failing."""

Solver = optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser

SOLVERS: dict[str, Callable[[float, float], Solver]] = {
    "levenberg_marquardt": lambda rtol, atol: optx.LevenbergMarquardt(rtol=rtol, atol=atol),
    "gauss_newton": lambda rtol, atol: optx.GaussNewton(rtol=rtol, atol=atol),
    "dogleg": lambda rtol, atol: optx.Dogleg(rtol=rtol, atol=atol),
    "bfgs": lambda rtol, atol: optx.BFGS(rtol=rtol, atol=atol),
    "nonlinear_cg": lambda rtol, atol: optx.NonlinearCG(rtol=rtol, atol=atol),
}
"""The optimistix solvers :func:`~aerodiff.solve` knows by name: (rtol, atol) -> solver."""

NOISY_TRUST_REGION = {"low_cutoff": -1.0, "low_constant": 0.5}
"""The trust region of the named trust-region solvers under shadow gradients. The loss of
tumbling leaves is noisy at every scale (a change of the design by 1e-6 in its dimensionless
variables sends some leaves elsewhere), so a step is accepted when it raises the loss by up
to its predicted decrease, and a rejection halves the region (optimistix's default: a cutoff
of 0.01, a factor of 0.25). The solve keeps the best design it has seen either way."""


def make_solver(solver: str | Solver, rtol: float, atol: float, noisy: bool = False) -> Solver:
    """The optimistix solver named ``solver`` (a :data:`SOLVERS` key) with the tolerances, a
    trust-region one with :data:`NOISY_TRUST_REGION` when ``noisy``; a solver instance is
    returned as it is."""
    if isinstance(solver, str):
        try:
            made = SOLVERS[solver](rtol, atol)
        except KeyError:
            raise ValueError(
                f"solve: unknown solver {solver!r}; choose one of {sorted(SOLVERS)} "
                "or pass an optimistix least-squares solver or minimiser"
            ) from None
        if noisy and isinstance(getattr(made, "search", None), optx.ClassicalTrustRegion):
            made = eqx.tree_at(lambda s: s.search, made,
                               optx.ClassicalTrustRegion(**NOISY_TRUST_REGION))
        return made
    if isinstance(solver, optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser):
        return solver
    raise TypeError(f"solve: solver must be a name or an optimistix solver, got {solver!r}")


def frame_stride(n_steps: int, dt: float, frame_rate: float) -> int:
    """The largest divisor of n_steps whose frames are at least ``frame_rate`` per second."""
    want = max(1, int(1.0 / (frame_rate * dt)))
    return max(d for d in range(1, want + 1) if n_steps % d == 0)


def stack_members(members: Sequence[dict[str, Any]]) -> PyTree:
    """Body sets of identical structure stacked on a leading axis, for vmap."""
    leaves0, treedef0 = jax.tree.flatten(members[0])
    for i, m in enumerate(members[1:], 1):
        leaves, treedef = jax.tree.flatten(m)
        if treedef != treedef0 or any(
            jnp.shape(a) != jnp.shape(b) for a, b in zip(leaves, leaves0, strict=True)
        ):
            raise ValueError(
                f"solve: ensemble member {i} differs in structure or sizes from member 0; "
                "members must be the same body groups with the same numbers of bodies"
            )
    return jax.tree.map(lambda *xs: jnp.stack(xs), *members)


@dataclasses.dataclass(frozen=True)
class Simulation:
    """How a solve simulates a design: span ``t1`` and step ``dt`` (s), frames every
    ``save_every`` steps, and the body draws it is solved over (``members``, stacked by
    :func:`stack_members`; None: the scene's own bodies)."""

    t1: float
    dt: float
    save_every: int
    substeps: int
    checkpoint: Checkpoint
    members: PyTree | None = None

    @property
    def count(self) -> int:
        """The number of body draws a design is solved over."""
        return 1 if self.members is None else int(jax.tree.leaves(self.members)[0].shape[0])

    def during(self, scene: Scene) -> list[Trajectory]:
        """The trajectories inside the solve, one per draw: checkpointed for the gradients,
        unchecked (a non-finite design is scored, not refused)."""
        def one(s: Scene) -> Trajectory:
            return simulate(s, self.t1, self.dt, save_every=self.save_every,
                            substeps=self.substeps, checkpoint=self.checkpoint,
                            check_stability=False, throw=False)

        if self.members is None:
            return [one(scene)]
        batched = eqx.filter_vmap(lambda b: one(with_bodies(scene, b)))(self.members)
        return [jax.tree.map(lambda a, i=i: a[i], batched) for i in range(self.count)]

    def judged(self, scene: Scene, first: bool = False) -> Trajectory:
        """The trajectory a design is judged by. The initial and the solved design are
        judged by this same program (a chaotic flight can go another way in a program
        compiled differently); with ``first`` (the initial design) an unstable step or a
        failed simulation is refused with the simulator's message."""
        return simulate(scene, self.t1, self.dt, save_every=self.save_every,
                        substeps=self.substeps, checkpoint="none", check_stability=first,
                        throw=first)


def with_bodies(scene: Scene, bodies: dict[str, Any]) -> Scene:
    """``scene`` with its body groups replaced by ``bodies``."""
    return eqx.tree_at(lambda q: q.bodies, scene, dict(bodies))


Residuals = Callable[[PyTree, Scene], tuple[Array, tuple[Array, Array, Array]]]


def residual_function(targets: Sequence[AbstractTarget], free: FreeParameters,
                      sim: Simulation, gradients: str, shadow_rate: float,
                      regularisation: float) -> Residuals:
    """``residuals(y, scene) -> (r, (loss, met, finite))``: the targets' residuals of the
    design ``free.apply(scene, y)`` over every draw, non-finite ones replaced by
    :data:`NONFINITE_RESIDUAL`, then the regularisation's; the loss 0.5 |r|^2, per target
    the bodies meeting it within its margin, and whether every residual was finite."""
    reg_weight = math.sqrt(regularisation)

    def residuals(y: PyTree, base: Scene) -> tuple[Array, tuple[Array, Array, Array]]:
        s = free.apply(base, y)
        if gradients == "shadow":
            trajs = [shadow_trajectory(tr, s.wind, s.gravity, shadow_rate)
                     for tr in sim.during(jax.lax.stop_gradient(s))]
        else:
            trajs = sim.during(s)
        r = jnp.concatenate([residual_vector(targets, tr) for tr in trajs])
        finite = jnp.all(jnp.isfinite(r))
        r = jnp.where(jnp.isfinite(r), r, NONFINITE_RESIDUAL)
        if reg_weight:
            r = jnp.concatenate([r, reg_weight * free.regularisation(y)])
        met = jnp.stack([jnp.sum(jnp.stack([jnp.sum(t.met_with_margin(tr)) for tr in trajs]))
                         for t in targets])
        return r, (0.5 * jnp.sum(r * r), met, finite)

    return residuals


Step = Callable[[PyTree, PyTree, Scene], tuple[PyTree, PyTree, Any, Array, Any]]


@dataclasses.dataclass(frozen=True)
class StepProgram:
    """One compiled solver step and what it starts from.

    Attributes:
        step: ``step(y, state, scene) -> (y, state, aux, terminate, result)``: the next
            iterate, the solver's state (its arrays), the auxiliary output (loss, met,
            finite) of that iterate, and the solver's verdict.
        state0: the solver's initial state (its arrays).
        y0: the variables it starts from (``free.initial()`` unless told).
        n_residuals: the length of the residual vector.
        jac_mode: ``"fwd"`` or ``"bwd"`` (least squares), as chosen.
    """

    step: Step
    state0: PyTree
    y0: PyTree
    n_residuals: int
    jac_mode: str


def step_program(opt: Solver, residuals: Residuals, free: FreeParameters, scene: Scene,
                 jac: str, y0: PyTree | None = None) -> StepProgram:
    """The compiled step of ``opt`` on ``residuals`` (a minimiser sees the loss) from ``y0``
    (None: ``free.initial()``); ``jac`` ``"auto"`` takes forward mode when there are no more
    free values than residuals."""
    is_minimiser = isinstance(opt, optx.AbstractMinimiser)

    def fn(y: PyTree, base: Scene) -> tuple[Array, tuple[Array, Array, Array]]:
        r, aux = residuals(y, base)
        return (aux[0], aux) if is_minimiser else (r, aux)

    y0 = free.initial() if y0 is None else y0
    f_struct, aux_struct = eqx.filter_eval_shape(fn, y0, scene)
    n_residuals = int(np.prod(jax.eval_shape(lambda: residuals(y0, scene)[0]).shape))
    jac_mode = jac if jac != "auto" else ("fwd" if free.size <= n_residuals else "bwd")
    options = {} if is_minimiser else {"jac": jac_mode}
    tags = frozenset()
    state0 = opt.init(fn, y0, scene, options, f_struct, aux_struct, tags)
    dynamic0, static_state = eqx.partition(state0, eqx.is_array)

    @eqx.filter_jit
    def step(y: PyTree, dynamic: PyTree, base: Scene
             ) -> tuple[PyTree, PyTree, Any, Array, Any]:
        state = eqx.combine(static_state, dynamic)
        new_y, new_state, _ = opt.step(fn, y, base, options, state, tags)
        terminate, result = opt.terminate(fn, new_y, base, options, new_state, tags)
        new_dynamic, _ = eqx.partition(new_state, eqx.is_array)
        # optimistix keeps the auxiliary output of the accepted iterate new_y in its state
        return new_y, new_dynamic, new_state.aux, terminate, result

    return StepProgram(step, dynamic0, y0, n_residuals, jac_mode)
