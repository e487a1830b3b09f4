"""solve(): find the free flow parameters that put the bodies on their targets.

The optimiser is optimistix's. One ``optx.least_squares`` call is a single compiled loop that
an interrupt cannot split, so solve() drives the solver's ``init`` / ``step`` / ``terminate``
from Python with one compiled step: progress is shown between iterations, an interrupt (or a
failure) lands between two of them, and the best design evaluated so far is always returned.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._checks import positive_number
from .._output import say
from ..scene import Scene
from ..sim import Trajectory, simulate
from . import guardrails
from .free import FreeParameters
from .shadow import DEFAULT_SHADOW_RATE, check_shadow_rate, shadow_trajectory
from .targets import AbstractTarget, Avoid, report, residual_vector

# a non-finite design (the simulation blew up) is scored as if every residual were this large,
# so that trust-region solvers reject the step instead of failing
NONFINITE_RESIDUAL = 1e3


class Outcome(enum.Enum):
    """How a solve ended; ``.message`` says it in words, ``.successful`` whether the design
    meets its goals."""

    targets_met = "every goal target is met by every body"
    goals_met = "the goal targets are met by at least goal_fraction of the bodies"
    converged = ("converged: the solver's tolerances are met, but the goal targets are met by "
                 "fewer than goal_fraction of the bodies")
    max_steps = "stopped at max_steps short of the goals; the best design so far is returned"
    stalled = ("stalled short of the goals: no better design over the last iterations; the "
               "best design is returned")
    no_improvement = ("no design better than the initial one was found; the initial design "
                      "is returned")
    diverged = "diverged: the simulation became non-finite; the best finite design is returned"
    interrupted = "interrupted by the user; the best design so far is returned"
    callback_failed = "the callback raised an exception; the best design so far is returned"
    failed = "the solver failed; the best design so far is returned"

    @property
    def message(self) -> str:
        return self.value

    @property
    def successful(self) -> bool:
        return self in (Outcome.targets_met, Outcome.goals_met)


@dataclasses.dataclass
class DesignResult:
    """What :func:`solve` returns.

    Attributes:
        scene: the best design found (the input scene with the free parameters solved).
        parameters: the solved physical values, by dotted name.
        initial_parameters: the same names at the start.
        history: one dict per iteration: ``step``, ``loss`` (0.5 sum of squared residuals),
            ``best_loss``, ``met`` (bodies meeting each target within its margin: what
            designs are ranked by), ``seconds``.
        report: per target, how many bodies meet it in the solved design.
        initial_report: the same for the initial design.
        holdout_report: the same for held-out bodies (``solve(..., holdout=...)``), or None.
        result: an :class:`Outcome`; ``result.message`` says it in words.
        stats: iterations, compile and wall times, the guardrails' ``warnings``, and
            ``goal_fraction``: the fraction of bodies meeting the goals ``before``,
            ``after``, ``held_out`` and on each ``ensemble`` draw (the spread), with the
            ``required`` fraction.
        trajectory, initial_trajectory: simulations of the solved and the initial design.
    """

    scene: Scene
    parameters: dict[str, np.ndarray]
    initial_parameters: dict[str, np.ndarray]
    history: list[dict[str, Any]]
    report: list[dict[str, Any]]
    initial_report: list[dict[str, Any]]
    holdout_report: list[dict[str, Any]] | None
    result: Outcome
    stats: dict[str, Any]
    trajectory: Trajectory
    initial_trajectory: Trajectory

    @property
    def message(self) -> str:
        return self.result.message


# the optimistix solvers solve() knows by name
SOLVERS = {
    "levenberg_marquardt": lambda rtol, atol: optx.LevenbergMarquardt(rtol=rtol, atol=atol),
    "gauss_newton": lambda rtol, atol: optx.GaussNewton(rtol=rtol, atol=atol),
    "dogleg": lambda rtol, atol: optx.Dogleg(rtol=rtol, atol=atol),
    "bfgs": lambda rtol, atol: optx.BFGS(rtol=rtol, atol=atol),
    "nonlinear_cg": lambda rtol, atol: optx.NonlinearCG(rtol=rtol, atol=atol),
}


# With shadow gradients the loss is noisy at every scale (a change of the design by 1e-6 in
# its dimensionless variables sends some leaves elsewhere: the cyclone bin's loss of 100
# leaves moved by 20-35%), so the named trust-region solvers accept a step that raises the
# loss by up to its predicted decrease and halve the region on a rejection (optimistix: cut
# 0.01, factor 0.25). solve() keeps the best design it has seen.
NOISY_TRUST_REGION = {"low_cutoff": -1.0, "low_constant": 0.5}


def _make_solver(solver, rtol, atol, noisy: bool = False):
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


def _check_bodies(what: str, bodies, scene: Scene) -> dict:
    """``bodies`` as a dict with the scene's body groups, or an error naming ``what``."""
    if not isinstance(bodies, dict):
        raise TypeError(f"solve: {what} must be a dict of body groups like scene.bodies, got "
                        f"{type(bodies).__name__}")
    if set(bodies) != set(scene.bodies):
        raise ValueError(f"solve: {what} has the body groups {sorted(bodies)}; the scene's are "
                         f"{sorted(scene.bodies)}")
    return dict(bodies)


def _check_goals(goals, n_targets: int) -> list[int]:
    if goals is None:
        return list(range(n_targets))
    try:
        out = [int(i) for i in goals]
    except TypeError:
        raise TypeError(f"solve: goals must be target indices, got {goals!r}") from None
    if not out or any(i < 0 or i >= n_targets for i in out) or len(set(out)) != len(out):
        raise ValueError(f"solve: goals must be distinct indices into the {n_targets} targets, "
                         f"got {list(goals)!r}")
    return out


def _frame_stride(n_steps: int, dt: float, frame_rate: float) -> int:
    """The largest divisor of n_steps whose frames are at least ``frame_rate`` per second."""
    want = max(1, int(1.0 / (frame_rate * dt)))
    return max(d for d in range(1, want + 1) if n_steps % d == 0)


def _stack_members(members: Sequence[dict]):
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
    goals: Sequence[int] | None = None,
    goal_fraction: float = 1.0,
    verbose: bool = True,
    callback: Callable[..., Any] | None = None,
) -> DesignResult:
    """Solve for the free parameters so that the bodies meet their targets.

    Arguments:
        scene: the initial design (:class:`~aerodiff.Scene`).
        targets: :mod:`~aerodiff.design.targets` (Keyframe, Path, Capture, Avoid).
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
            that raise it by up to their predicted decrease (:data:`NOISY_TRUST_REGION`).
            Shadow particles see the flow and gravity, so only those may be free.
        shadow_rate: the shadow particles' drag rate in 1/s (> 0), default 1.
        ensemble: optional list of alternative ``bodies`` dicts (same groups and sizes as
            ``scene.bodies``); the design is optimised over all of them at once.
        holdout: an optional ``bodies`` dict not optimised on; the result reports how the
            solved design does on it.
        patience: stop as stalled after this many iterations without a better design.
        goals: indices into ``targets`` of the targets that say whether a design succeeds
            (None: all). Designs are ranked by the bodies meeting the goals, then by the
            loss; the others only shape the solve (e.g. a bin's wall).
        goal_fraction: the fraction of bodies (0 < f <= 1) that must meet each goal for the
            design to count as solved (``result.successful``); default 1, every body.
        verbose: print one line per iteration.
        callback: called after every iteration with keyword arguments ``step``, ``loss``,
            ``best_loss``, ``met``, ``parameters`` (e.g. a notebook progress bar).

    Returns:
        A :class:`DesignResult`. Never raises for a failed or interrupted solve: the best
        design evaluated so far is returned with an honest ``result``. The best design is
        never worse on the goals than the initial one: when no evaluated design beats it,
        the initial design comes back as :attr:`Outcome.no_improvement`.
    """
    # ---- checks in plain Python, before tracing ----
    if not isinstance(scene, Scene):
        raise TypeError(f"solve: scene must be an aerodiff.Scene, got {type(scene).__name__}")
    targets = list(targets)
    if not targets:
        raise ValueError("solve: give at least one target")
    for target in targets:
        if not isinstance(target, AbstractTarget):
            raise TypeError(f"solve: targets must be aerodiff targets, got {target!r}")
        target.validate(scene, t1)
    if not isinstance(free, FreeParameters):
        raise TypeError("solve: free must come from aerodiff.free(scene, 'flow.group.field', ...)")
    if free.size == 0:
        raise ValueError("solve: no free parameters")
    if jac not in ("auto", "fwd", "bwd"):
        raise ValueError(f"solve: jac must be 'auto', 'fwd' or 'bwd', got {jac!r}")
    if gradients not in ("exact", "shadow"):
        raise ValueError(f"solve: gradients must be 'exact' or 'shadow', got {gradients!r}")
    shadow_rate = check_shadow_rate(shadow_rate, "solve: shadow_rate")
    if gradients == "shadow" and isinstance(free, FreeParameters):
        # the shadow particles see the flow (and gravity), not the bodies or the ground
        others = [n for n in free.names if not n.startswith("flow.") and n != "gravity"]
        if others:
            raise ValueError(
                f"solve: gradients='shadow' differentiates the flow and gravity only; free "
                f"{', '.join(others)} would get no slope (use gradients='exact')")
    try:
        free.apply(scene, free.initial())
    except (KeyError, ValueError, TypeError, AttributeError) as e:
        raise ValueError(f"solve: free does not fit this scene (was it made from another "
                         f"one?): {e}") from None
    if not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"solve: max_steps must be a positive integer, got {max_steps!r}")
    for name, value in (("rtol", rtol), ("atol", atol)):
        positive_number(f"solve: {name}", value, "(a tolerance)")
    if isinstance(regularisation, bool) or not isinstance(regularisation, int | float) or \
            not math.isfinite(regularisation) or regularisation < 0:
        raise ValueError(f"solve: regularisation must be a number >= 0, got {regularisation!r}")
    goal_list = _check_goals(goals, len(targets))
    if not (isinstance(goal_fraction, int | float) and 0 < goal_fraction <= 1):
        raise ValueError(f"solve: goal_fraction must be in (0, 1], got {goal_fraction!r}")
    if not isinstance(patience, int) or isinstance(patience, bool) or patience < 1:
        raise ValueError(f"solve: patience must be a positive integer, got {patience!r}")
    if callback is not None and not callable(callback):
        raise TypeError(f"solve: callback must be callable, got {type(callback).__name__}")
    frame_rate = positive_number("solve: frame_rate", frame_rate, "(frames per second)")
    if holdout is not None:
        holdout = _check_bodies("holdout", holdout, scene)
    for i, member in enumerate(ensemble or ()):
        _check_bodies(f"ensemble[{i}]", member, scene)
    opt = _make_solver(solver, rtol, atol, noisy=gradients == "shadow")
    warned = guardrails.before_solve(scene, targets, free, t1)
    guardrails.warn(warned, stacklevel=2)
    n_steps = round(t1 / dt)
    save_every = _frame_stride(n_steps, dt, frame_rate)
    sim_kwargs = dict(save_every=save_every, substeps=substeps, checkpoint=checkpoint,
                      check_stability=False, throw=False)
    # the initial and the solved design are judged by the same program (a chaotic flight can
    # go another way in a program compiled differently); the initial one must be simulable
    # at this step: it is refused early with the usual message
    final_kwargs = {**sim_kwargs, "checkpoint": "none"}
    initial = simulate(scene, t1, dt, **{**final_kwargs, "check_stability": True, "throw": True})
    initial_report = report(targets, initial)
    members = _stack_members([scene.bodies, *ensemble]) if ensemble else None

    def simulate_all(s: Scene):
        if members is None:
            return [simulate(s, t1, dt, **sim_kwargs)]

        def one(bodies):
            return simulate(eqx.tree_at(lambda q: q.bodies, s, bodies), t1, dt, **sim_kwargs)

        batched = eqx.filter_vmap(one)(members)
        count = jax.tree.leaves(members)[0].shape[0]
        return [jax.tree.map(lambda a, i=i: a[i], batched) for i in range(count)]

    reg_weight = math.sqrt(regularisation)

    def residual_fn(y, base: Scene):
        s = free.apply(base, y)
        if gradients == "shadow":
            trajs = [shadow_trajectory(tr, s.flow, s.gravity, shadow_rate)
                     for tr in simulate_all(jax.lax.stop_gradient(s))]
        else:
            trajs = simulate_all(s)
        r = jnp.concatenate([residual_vector(targets, tr) for tr in trajs])
        finite = jnp.all(jnp.isfinite(r))
        r = jnp.where(jnp.isfinite(r), r, NONFINITE_RESIDUAL)
        if reg_weight:
            r = jnp.concatenate([r, reg_weight * free.regularisation(y)])
        met = jnp.stack([sum(jnp.sum(t.met_with_margin(tr)) for tr in trajs)
                         for t in targets])
        return r, (0.5 * jnp.sum(r * r), met, finite)

    is_minimiser = isinstance(opt, optx.AbstractMinimiser)

    def fn(y, base):
        r, aux = residual_fn(y, base)
        return (aux[0], aux) if is_minimiser else (r, aux)

    y0 = free.initial()
    f_struct, aux_struct = eqx.filter_eval_shape(fn, y0, scene)
    n_residuals = int(np.prod(jax.eval_shape(lambda: residual_fn(y0, scene)[0]).shape))
    jac_mode = jac if jac != "auto" else ("fwd" if free.size <= n_residuals else "bwd")
    options = {} if is_minimiser else {"jac": jac_mode}
    tags = frozenset()
    state0 = opt.init(fn, y0, scene, options, f_struct, aux_struct, tags)
    dynamic0, static_state = eqx.partition(state0, eqx.is_array)

    @eqx.filter_jit
    def step(y, dynamic, base):
        state = eqx.combine(static_state, dynamic)
        new_y, new_state, _ = opt.step(fn, y, base, options, state, tags)
        terminate, result = opt.terminate(fn, new_y, base, options, new_state, tags)
        new_dynamic, _ = eqx.partition(new_state, eqx.is_array)
        # optimistix keeps the auxiliary output of the accepted iterate new_y in its state
        return new_y, new_dynamic, new_state.aux, terminate, result

    members_count = 1 + len(ensemble or ())
    totals = [t.met(initial).shape[0] * members_count for t in targets]
    names = [target_name(t) for t in targets]
    margined = any(getattr(t, "margin", 0.0) and not isinstance(t, Avoid) for t in targets)
    history: list[dict[str, Any]] = []
    best_y, best_rank, best_loss = y0, None, math.inf
    outcome = Outcome.max_steps
    y, dynamic = y0, dynamic0
    t_start = time.perf_counter()
    first_step_s = None
    since_best = 0
    if verbose:
        say(f"solve: {free.size} free values ({', '.join(free.names)}), {n_residuals} "
            f"residuals, {type(opt).__name__} (jac={jac_mode}, {gradients} gradients), "
            f"up to {max_steps} steps; goals: {', '.join(names[i] for i in goal_list)}"
            + ("; the steps count bodies within each target's margin" if margined else "")
            + "; compiling the first step ...")
    try:
        for k in range(max_steps):
            t0 = time.perf_counter()
            y, dynamic, aux, terminate, result = step(y, dynamic, scene)
            evaluated = y
            loss, met, finite = float(aux[0]), np.asarray(aux[1]), bool(aux[2])
            seconds = time.perf_counter() - t0
            if first_step_s is None:
                first_step_s = seconds
            # Designs are ranked by the bodies meeting the goals, then by the loss: the loss of
            # chaotic bodies can fall while fewer of them are caught.
            rank = (sum(int(met[i]) for i in goal_list), -loss)
            if finite and (best_rank is None or rank > best_rank):
                best_y, best_rank, best_loss, since_best = evaluated, rank, loss, 0
            else:
                since_best += 1
            entry = {"step": k + 1, "loss": loss, "best_loss": best_loss,
                     "met": [int(m) for m in met], "finite": finite, "seconds": seconds}
            history.append(entry)
            if verbose:
                met_text = ", ".join(f"{name} {int(m)}/{n}"
                                     for name, m, n in zip(names, met, totals, strict=True))
                say(f"  step {k + 1:3d}  loss {loss:.4e}  best {best_loss:.4e}  "
                    f"met [{met_text}]  {seconds:.2f} s")
            if callback is not None:
                try:
                    callback(step=k + 1, loss=loss, best_loss=best_loss, met=entry["met"],
                             parameters=free.values(evaluated))
                except Exception as e:  # the user's code must not cost the design
                    outcome = Outcome.callback_failed
                    if verbose:
                        say(f"solve: the callback raised {type(e).__name__}: {e}; keeping the "
                            "best design so far")
                    break
            if finite and all(int(met[i]) == totals[i] for i in goal_list):
                if rank >= best_rank:
                    best_y, best_rank, best_loss = evaluated, rank, loss
                outcome = Outcome.targets_met
                break
            if bool(terminate):
                outcome = (Outcome.converged if result == optx.RESULTS.successful
                           else Outcome.failed)
                break
            if since_best >= patience:
                outcome = Outcome.diverged if not finite else Outcome.stalled
                break
    except KeyboardInterrupt:
        outcome = Outcome.interrupted
        if verbose:
            say("solve: interrupted; keeping the best design so far")
    wall = time.perf_counter() - t_start
    solved = free.apply(scene, best_y)
    final = simulate(solved, t1, dt, **final_kwargs)
    final_report = report(targets, final)
    before = success(initial_report, goal_list)
    after = success(final_report, goal_list)
    if after < before:
        # the solve's best does worse than the initial design when simulated again (a
        # chaotic flight going another way): it is no improvement
        after = before
    improved = after > before
    outcome = _judge(outcome, improved, after, goal_fraction)
    if outcome is Outcome.no_improvement:  # the initial design itself comes back
        best_y, solved, final, final_report = y0, scene, initial, initial_report
    moved = guardrails.after_solve(scene, solved, targets, free)
    guardrails.warn(moved, stacklevel=2)
    def report_on(bodies):
        traj = simulate(eqx.tree_at(lambda q: q.bodies, solved, dict(bodies)), t1, dt,
                        **final_kwargs)
        return report(targets, traj)

    holdout_report = report_on(holdout) if holdout is not None else None
    # the spread over the draws the design was solved on, where there are several
    members_after = [success(report_on(m), goal_list) for m in ensemble or ()]
    iterations = len(history)
    stats = {
        "iterations": iterations,
        "free_values": free.size,
        "residuals": n_residuals,
        "jac": jac_mode,
        "gradients": gradients,
        "solver": type(opt).__name__,
        "frame_rate": 1.0 / (save_every * dt),
        "first_step_s": first_step_s,
        "seconds": wall,
        "seconds_per_iteration": ((wall - first_step_s) / (iterations - 1)
                                  if iterations > 1 and first_step_s is not None else None),
        "initial_loss": history[0]["loss"] if history else None,
        "best_loss": best_loss if math.isfinite(best_loss) else None,
        "warnings": warned + moved,
        "goals": goal_list,
        "goal_fraction": {"required": goal_fraction, "before": before, "after": after,
                          "held_out": (success(holdout_report, goal_list)
                                       if holdout_report is not None else None),
                          "ensemble": members_after},
    }
    result = DesignResult(
        scene=solved,
        parameters={k: np.asarray(v) for k, v in free.values(best_y).items()},
        initial_parameters={k: np.asarray(v) for k, v in free.values(y0).items()},
        history=history,
        report=final_report,
        initial_report=initial_report,
        holdout_report=holdout_report,
        result=outcome,
        stats=stats,
        trajectory=final,
        initial_trajectory=initial,
    )
    if verbose:
        say(f"solve: {outcome.message} after {iterations} steps in {wall:.1f} s")
        for line in outcome_lines(result):
            say("  " + line)
        if members_after:
            spread = [after, *members_after]
            say(f"  the goals over the {len(spread)} draws solved on: "
                f"{min(spread):.0%}-{max(spread):.0%} of the bodies")
    return result


def _judge(outcome: Outcome, improved: bool, fraction: float, goal_fraction: float) -> Outcome:
    """The outcome the user is told: success only where the goals are met, never "converged"
    or "stalled" for a design no better than the initial one."""
    if outcome is Outcome.targets_met:
        return outcome
    if outcome in (Outcome.interrupted, Outcome.callback_failed, Outcome.diverged,
                   Outcome.failed):
        return outcome
    if fraction >= goal_fraction:
        return Outcome.goals_met
    if not improved:
        return Outcome.no_improvement
    return outcome


def target_name(target: AbstractTarget) -> str:
    """A target's short name for progress lines: its ``name``, else its label."""
    return target.name or target.label


def success(rows: list[dict], goals: Sequence[int] | None = None) -> float:
    """The mean fraction of bodies meeting the targets ``goals`` (indices; None: all) of a
    report (:func:`~aerodiff.report`, or a solve's ``report``)."""
    rows = rows if goals is None else [rows[i] for i in goals]
    return float(np.mean([r["fraction"] for r in rows])) if rows else 0.0


def outcome_lines(result: DesignResult) -> list[str]:
    """Per target, by name: bodies meeting it before -> after the solve (and held out)."""
    held = result.holdout_report or [None] * len(result.report)
    lines = []
    for row0, row, row_h in zip(result.initial_report, result.report, held, strict=True):
        text = f"{row['target']}: {row0['met']} -> {row['met']} of {row['total']} met"
        if row_h is not None:
            text += f"; held out {row_h['met']} of {row_h['total']}"
        lines.append(text)
    return lines
