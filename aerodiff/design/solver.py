"""solve(): find the free flow parameters that put the bodies on their targets.

A solve checks its arguments (:mod:`~aerodiff.design.arguments`), warns about a problem that
is probably set up wrong (:mod:`~aerodiff.design.guardrails`), compiles one solver step on
the targets' residuals (:mod:`~aerodiff.design.program`), takes steps while keeping the best
design (:mod:`~aerodiff.design.loop`) and judges that design against the initial one by
simulating both with the same program (:mod:`~aerodiff.design.outcome`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np
import optimistix as optx

from .._output import say
from ..scene import Scene
from ..sim import Checkpoint, Trajectory
from . import guardrails
from .arguments import check_arguments, polished_goals
from .loop import Goals, Steps, run_steps
from .outcome import DesignResult, Outcome, judge, outcome_lines, success, target_name
from .parameters import FreeParameters
from .program import (
    Simulation,
    StepProgram,
    frame_stride,
    make_solver,
    residual_function,
    stack_members,
    step_program,
    with_bodies,
)
from .shadow import DEFAULT_SHADOW_RATE
from .targets import AbstractTarget, Avoid, Capture, fair_capture, report


def solve(
    scene: Scene,
    targets: Sequence[AbstractTarget],
    free: FreeParameters,
    t1: float,
    dt: float,
    *,
    solver: str | optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser = "levenberg_marquardt",
    rtol: float = 1e-4,
    atol: float = 1e-6,
    max_steps: int = 40,
    substeps: int = 1,
    frame_rate: float = 60.0,
    checkpoint: str = "nested",
    regularisation: float = 0.0,
    jac: str = "auto",
    gradients: str = "exact",
    shadow_rate: float = DEFAULT_SHADOW_RATE,
    ensemble: Sequence[dict] | None = None,
    holdout: dict | None = None,
    patience: int = 8,
    polish: int = 0,
    goals: Sequence[int] | None = None,
    goal_fraction: float = 1.0,
    verbose: bool = True,
    callback: Callable[..., Any] | None = None,
) -> DesignResult:
    """Solve for the free parameters so that the bodies meet their targets.

    Arguments:
        scene: the initial design (:class:`~aerodiff.Scene`).
        targets: :mod:`~aerodiff.design.targets` (Keyframe, Path, Capture, Avoid, Orient,
            Velocity, Land).
        free: which parameters may change, from :func:`~aerodiff.free`.
        t1, dt: simulated span and step in s (as for :func:`~aerodiff.simulate`).
        solver: ``"levenberg_marquardt"`` (default), ``"gauss_newton"``, ``"dogleg"``
            (least squares), ``"bfgs"``, ``"nonlinear_cg"`` (minimise 0.5 |r|^2), or an
            optimistix solver instance.
        rtol, atol: the solver's tolerances; max_steps: its iteration limit.
        substeps, checkpoint: as for :func:`~aerodiff.simulate`.
        frame_rate: frames per second at which targets see the bodies.
        regularisation: weight of the pull toward the initial design (dimensionless).
        jac: ``"fwd"``, ``"bwd"`` or ``"auto"`` (forward mode when there are fewer free
            parameters than residuals) for least-squares solvers.
        gradients: ``"exact"`` (default): the derivatives of the simulation itself;
            ``"shadow"``: each body's centroid keeps its simulated value but takes the
            derivatives of a point particle with drag rate ``shadow_rate`` (1/s) moving along
            its path (:mod:`~aerodiff.design.shadow`). Use it for six-triangle leaves, whose
            tumbling flight makes exact derivatives grow by orders of magnitude over
            seconds (chaos) and useless to the solver; particles rarely need it. The loss
            of such bodies is noisy at every scale, so with shadow gradients the named
            trust-region solvers (``"levenberg_marquardt"``, ``"dogleg"``) accept steps
            that raise it by up to their predicted decrease
            (:data:`~aerodiff.design.program.NOISY_TRUST_REGION`). Shadow particles see the
            flow and gravity, so only those may be free.
        shadow_rate: the shadow particles' drag rate in 1/s (> 0), default 1.
        ensemble: optional list of alternative ``bodies`` dicts (same groups and sizes as
            ``scene.bodies``); the design is optimised over all of them at once.
        holdout: an optional ``bodies`` dict not optimised on; the result reports how the
            solved design does on it.
        patience: stop as stalled after this many iterations without a better design.
        polish: polishing steps after the solver's (>= 0; default 0, none). Unless every goal
            was met, the solve goes on from its best design for up to ``polish`` more steps
            with each goal mouth's fair residual
            (:func:`~aerodiff.design.targets.fair_capture`: no credit for a body drawn in
            through the bin's wall that rises inside it to just under the mouth, a barrier
            in Capture's own residual on the way to designs that catch more), and returns
            the better stage's design by the goals (the history's entries of that stage
            have ``polish``). Needs a goal that is a :class:`~aerodiff.design.targets.Capture`
            through a mouth (a :class:`~aerodiff.Disk` region). The fair residual solves
            worse from the start, hence a second stage.
        goals: indices into ``targets`` of the targets that say whether a design succeeds
            (None: all). Designs are ranked by the bodies meeting the goals, then by the
            loss; the others only shape the solve (e.g. a bin's wall).
        goal_fraction: the fraction of bodies (0 < f <= 1) that must meet each goal for the
            design to count as solved (``result.successful``); default 1, every body.
        verbose: print one line per iteration.
        callback: called after every iteration with keyword arguments ``step``, ``loss``,
            ``best_loss``, ``met``, ``parameters`` (e.g. a notebook progress bar).

    Returns:
        A :class:`~aerodiff.DesignResult`. Never raises for a failed or interrupted solve:
        the best design evaluated so far is returned with an honest ``result``. The best
        design is never worse on the goals than the initial one: when no evaluated design
        beats it, the initial design comes back as :attr:`~aerodiff.Outcome.no_improvement`.
    """
    args = check_arguments(
        scene, targets, free, t1, jac=jac, gradients=gradients, shadow_rate=shadow_rate,
        max_steps=max_steps, rtol=rtol, atol=atol, regularisation=regularisation, goals=goals,
        goal_fraction=goal_fraction, patience=patience, polish=polish, callback=callback,
        frame_rate=frame_rate, holdout=holdout, ensemble=ensemble)
    opt = make_solver(solver, rtol, atol, noisy=gradients == "shadow")
    warned = guardrails.before_solve(scene, args.targets, free, t1)
    guardrails.warn(warned, stacklevel=2)
    sim = Simulation(t1, dt, frame_stride(round(t1 / dt), dt, args.frame_rate), substeps,
                     cast(Checkpoint, checkpoint),  # the simulator checks it
                     stack_members([scene.bodies, *args.ensemble]) if args.ensemble else None)
    # the initial design must be simulable at this step: it is refused early with the
    # simulator's message
    initial = sim.judged(scene, first=True)
    problem = _Problem(scene, args.targets, free, sim, initial, report(args.targets, initial),
                       args.goals, goal_fraction, type(opt).__name__, gradients, polish)
    residuals = residual_function(args.targets, free, sim, gradients, args.shadow_rate,
                                  regularisation)
    program = step_program(opt, residuals, free, scene, jac)
    ranked = Goals(args.goals, [t.met(initial).shape[0] * sim.count for t in args.targets],
                   [target_name(t) for t in args.targets])
    if verbose:
        say(_opening_line(problem, program, ranked, max_steps))
    steps = run_steps(program, scene, free, ranked, max_steps=max_steps, patience=patience,
                      verbose=verbose, callback=callback)
    if polish and steps.outcome in _POLISHED_AFTER:
        steps = _polish(steps, opt, args.targets, free, sim, scene, ranked, polish, jac=jac,
                        gradients=gradients, shadow_rate=args.shadow_rate,
                        regularisation=regularisation, verbose=verbose, callback=callback)
    result = _result(problem, program, steps, args.holdout, args.ensemble, warned)
    if verbose:
        _closing_lines(result)
    return result


_POLISHED_AFTER = (Outcome.max_steps, Outcome.stalled, Outcome.converged)
"""How the steps may end for a polishing stage to follow (not with every goal met, not
interrupted, failed or diverged)."""


def _polish(steps: Steps, opt, targets: list[AbstractTarget], free: FreeParameters,
            sim: Simulation, scene: Scene, goals: Goals, n: int, *, jac: str, gradients: str,
            shadow_rate: float, regularisation: float, verbose: bool,
            callback: Callable[..., Any] | None) -> Steps:
    """Go on from the best design with the polished goals' fair residual
    (:func:`~aerodiff.design.targets.fair_capture`) for up to ``n`` steps; the better of the
    two stages' best designs, ranked by the goals' bodies met (the stages' losses are of
    different residuals), is the solve's."""
    mouths = polished_goals(targets, goals.indices)
    fair = [fair_capture(t) if i in mouths and isinstance(t, Capture) else t
            for i, t in enumerate(targets)]
    if verbose:
        names = ", ".join(goals.names[i] for i in mouths)
        say(f"solve: polishing ({names}: a residual that does not credit a flight inside "
            f"the bin) for up to {n} steps; compiling ...")
    residuals = residual_function(fair, free, sim, gradients, shadow_rate, regularisation)
    program = step_program(opt, residuals, free, scene, jac, y0=steps.best_y)
    more = run_steps(program, scene, free, goals, max_steps=n, patience=n, verbose=verbose,
                     callback=callback, first=len(steps.history) + 1)
    history = steps.history + [dict(entry, polish=True) for entry in more.history]
    seconds = steps.seconds + more.seconds
    better = more.best_met is not None and (steps.best_met is None
                                            or more.best_met > steps.best_met)
    if better or more.outcome in (Outcome.interrupted, Outcome.callback_failed):
        outcome = more.outcome
    else:
        outcome = steps.outcome
    if not better:
        return dataclasses.replace(steps, history=history, seconds=seconds, outcome=outcome)
    return dataclasses.replace(steps, history=history, seconds=seconds, outcome=outcome,
                               best_y=more.best_y, best_loss=more.best_loss,
                               best_met=more.best_met)


@dataclasses.dataclass(frozen=True)
class _Problem:
    """A solve's problem: the initial design, how it is simulated, solved and judged."""

    scene: Scene
    targets: list[AbstractTarget]
    free: FreeParameters
    sim: Simulation
    initial: Trajectory
    initial_report: list[dict[str, Any]]
    goals: list[int]
    goal_fraction: float
    solver: str
    gradients: str
    polish: int

    def report_on(self, scene: Scene, bodies: dict[str, Any]) -> list[dict[str, Any]]:
        """The report of ``scene`` with other ``bodies``, judged like the design."""
        return report(self.targets, self.sim.judged(with_bodies(scene, bodies)))


def _opening_line(problem: _Problem, program: StepProgram, goals: Goals,
                  max_steps: int) -> str:
    free = problem.free
    margined = any(getattr(t, "margin", 0.0) and not isinstance(t, Avoid)
                   for t in problem.targets)
    polish = problem.polish
    return (f"solve: {free.size} free values ({', '.join(free.names)}), "
            f"{program.n_residuals} residuals, {problem.solver} (jac={program.jac_mode}, "
            f"{problem.gradients} gradients), up to {max_steps} steps"
            + (f" (then up to {polish} polishing ones)" if polish else "") + "; goals: "
            + ", ".join(goals.names[i] for i in goals.indices)
            + ("; the steps count bodies within each target's margin" if margined else "")
            + "; compiling the first step ...")


@dataclasses.dataclass(frozen=True)
class _Verdict:
    """The design a solve returns, judged against the initial one on the goals."""

    outcome: Outcome
    y: Any
    scene: Scene
    trajectory: Trajectory
    report: list[dict[str, Any]]
    before: float
    after: float


def _verdict(p: _Problem, steps: Steps) -> _Verdict:
    """The best design simulated again and judged against the initial one; the initial
    design itself when it is no improvement."""
    solved = p.free.apply(p.scene, steps.best_y)
    final = p.sim.judged(solved)
    final_report = report(p.targets, final)
    before = success(p.initial_report, p.goals)
    # the solve's best can do worse than the initial design when simulated again (a chaotic
    # flight going another way): it is then no improvement
    after = max(success(final_report, p.goals), before)
    outcome = judge(steps.outcome, after > before, after, p.goal_fraction)
    if outcome is Outcome.no_improvement:
        return _Verdict(outcome, p.free.initial(), p.scene, p.initial, p.initial_report,
                        before, after)
    return _Verdict(outcome, steps.best_y, solved, final, final_report, before, after)


def _result(problem: _Problem, program: StepProgram, steps: Steps,
            holdout: dict[str, Any] | None, ensemble: list[dict[str, Any]],
            warned: list[str]) -> DesignResult:
    """The result of the steps: the judged design, its reports on the held-out bodies and
    on each draw, the guardrails' warnings after the solve, the statistics."""
    p = problem
    v = _verdict(p, steps)
    moved = guardrails.after_solve(p.scene, v.scene, p.targets, p.free)
    guardrails.warn(moved, stacklevel=3)  # at the line that called solve()
    holdout_report = p.report_on(v.scene, holdout) if holdout is not None else None
    # the spread over the draws the design was solved on, where there are several
    members_after = [success(p.report_on(v.scene, m), p.goals) for m in ensemble]
    fractions = {"required": p.goal_fraction, "before": v.before, "after": v.after,
                 "held_out": (success(holdout_report, p.goals)
                              if holdout_report is not None else None),
                 "ensemble": members_after}
    return DesignResult(
        scene=v.scene,
        parameters={k: np.asarray(a) for k, a in p.free.values(v.y).items()},
        initial_parameters={k: np.asarray(a) for k, a in p.free.values(p.free.initial()).items()},
        history=steps.history,
        report=v.report,
        initial_report=p.initial_report,
        holdout_report=holdout_report,
        result=v.outcome,
        stats=_stats(p, program, steps, warned + moved, fractions),
        trajectory=v.trajectory,
        initial_trajectory=p.initial,
    )


def _stats(p: _Problem, program: StepProgram, steps: Steps, warnings: list[str],
           fractions: dict[str, Any]) -> dict[str, Any]:
    history, first = steps.history, steps.first_step_s
    iterations = len(history)
    return {
        "iterations": iterations,
        "free_values": p.free.size,
        "residuals": program.n_residuals,
        "jac": program.jac_mode,
        "gradients": p.gradients,
        "solver": p.solver,
        "frame_rate": 1.0 / (p.sim.save_every * p.sim.dt),
        "first_step_s": first,
        "seconds": steps.seconds,
        "seconds_per_iteration": ((steps.seconds - first) / (iterations - 1)
                                  if iterations > 1 and first is not None else None),
        "initial_loss": history[0]["loss"] if history else None,
        "best_loss": steps.best_loss if math.isfinite(steps.best_loss) else None,
        "warnings": warnings,
        "goals": p.goals,
        "goal_fraction": fractions,
    }


def _closing_lines(result: DesignResult) -> None:
    stats = result.stats
    say(f"solve: {result.result.message} after {stats['iterations']} steps in "
        f"{stats['seconds']:.1f} s")
    for line in outcome_lines(result):
        say("  " + line)
    members_after = stats["goal_fraction"]["ensemble"]
    if members_after:
        spread = [stats["goal_fraction"]["after"], *members_after]
        say(f"  the goals over the {len(spread)} draws solved on: "
            f"{min(spread):.0%}-{max(spread):.0%} of the bodies")
