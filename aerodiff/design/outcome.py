"""What a solve hands back: the :class:`Outcome` code, the :class:`DesignResult`, and how the
outcome and the goals are told in words and numbers."""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..scene import Scene
from ..sim import Trajectory
from .targets import AbstractTarget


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


# outcomes that say why a solve stopped early whatever the design: told as they are
_ENDED_EARLY = (Outcome.interrupted, Outcome.callback_failed, Outcome.diverged, Outcome.failed)


@dataclasses.dataclass
class DesignResult:
    """What :func:`~aerodiff.solve` returns.

    Attributes:
        scene: the best design found (the input scene with the free parameters solved).
        parameters: the solved physical values, by dotted name.
        initial_parameters: the same names at the start.
        history: one dict per iteration: ``step``, ``loss`` (0.5 sum of squared residuals),
            ``best_loss``, ``met`` (bodies meeting each target within its margin: what
            designs are ranked by), ``finite``, ``seconds``.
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


def judge(outcome: Outcome, improved: bool, fraction: float, goal_fraction: float) -> Outcome:
    """The outcome the user is told, from how the steps ended (``outcome``), whether the
    design beats the initial one on the goals and the ``fraction`` of bodies meeting them:
    success only where the goals are met, never "converged" or "stalled" for a design no
    better than the initial one."""
    if outcome is Outcome.targets_met or outcome in _ENDED_EARLY:
        return outcome
    if fraction >= goal_fraction:
        return Outcome.goals_met
    if not improved:
        return Outcome.no_improvement
    return outcome


def target_name(target: AbstractTarget) -> str:
    """A target's short name for progress lines: its ``name``, else its label."""
    return target.name or target.label


def success(report: list[dict[str, Any]], goals: Sequence[int] | None = None) -> float:
    """The mean fraction of bodies meeting the targets ``goals`` (indices; None: all) of a
    report (:func:`~aerodiff.report`, or a solve's ``report``)."""
    rows = report if goals is None else [report[i] for i in goals]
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
