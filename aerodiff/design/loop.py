"""The step loop of a solve: iterate, keep the best design, tell the progress, stop.

Designs are ranked by the bodies meeting the goals (within their margins), then by the loss:
the loss of chaotic bodies can fall while fewer of them are caught. The loop never raises for
a failed, interrupted or broken-callback solve: it stops and says why (:class:`Outcome`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import optimistix as optx
from jaxtyping import PyTree

from .._output import say
from ..scene import Scene
from .outcome import Outcome
from .parameters import FreeParameters
from .program import StepProgram


@dataclasses.dataclass
class Steps:
    """What the loop hands back.

    Attributes:
        history: one dict per iteration (see :class:`~aerodiff.DesignResult`).
        best_y: the best design's variables (the initial ones if none was better).
        best_loss: its loss (inf when no finite design was evaluated).
        outcome: how the steps ended, before the design is judged.
        first_step_s: seconds of the first step (compiling included), None without steps.
        seconds: wall time of the loop.
        best_met: the bodies the best design met on the goals (within their margins), None
            when no finite design was evaluated.
    """

    history: list[dict[str, Any]]
    best_y: PyTree
    best_loss: float
    outcome: Outcome
    first_step_s: float | None
    seconds: float
    best_met: int | None = None


@dataclasses.dataclass(frozen=True)
class Goals:
    """What a design is ranked and stopped by: the goal targets' indices, the bodies each
    target is scored on (over all draws), and the targets' names for progress lines."""

    indices: list[int]
    totals: list[int]
    names: list[str]

    def rank(self, met: np.ndarray, loss: float) -> tuple[int, float]:
        """A design's rank (higher is better): bodies meeting the goals, then -loss."""
        return (sum(int(met[i]) for i in self.indices), -loss)

    def all_met(self, met: np.ndarray) -> bool:
        return all(int(met[i]) == self.totals[i] for i in self.indices)

    def met_text(self, met: np.ndarray) -> str:
        return ", ".join(f"{name} {int(m)}/{n}"
                         for name, m, n in zip(self.names, met, self.totals, strict=True))


class _Best:
    """The best design evaluated so far, and how many iterations ago it was found."""

    def __init__(self, y0: PyTree):
        self.y, self.rank, self.loss, self.since = y0, None, math.inf, 0

    def offer(self, y: PyTree, rank: tuple[int, float], loss: float, finite: bool) -> None:
        if finite and (self.rank is None or rank > self.rank):
            self.y, self.rank, self.loss, self.since = y, rank, loss, 0
        else:
            self.since += 1

    def take_final(self, y: PyTree, rank: tuple[int, float], loss: float) -> None:
        """The iterate that met every goal: it is the design unless one ranked above it."""
        if self.rank is None or rank >= self.rank:
            self.y, self.rank, self.loss = y, rank, loss


def run_steps(program: StepProgram, scene: Scene, free: FreeParameters, goals: Goals, *,
              max_steps: int, patience: int, verbose: bool,
              callback: Callable[..., Any] | None, first: int = 1) -> Steps:
    """Take up to ``max_steps`` compiled steps from ``program.y0`` (see the module
    docstring), numbered from ``first``; a KeyboardInterrupt ends the loop as
    :attr:`Outcome.interrupted`."""
    history: list[dict[str, Any]] = []
    best = _Best(program.y0)
    outcome = Outcome.max_steps
    y, state = program.y0, program.state0
    t_start = time.perf_counter()
    first_step_s = None
    try:
        for k in range(max_steps):
            t0 = time.perf_counter()
            y, state, aux, terminate, result = program.step(y, state, scene)
            loss, met, finite = float(aux[0]), np.asarray(aux[1]), bool(aux[2])
            seconds = time.perf_counter() - t0
            first_step_s = seconds if first_step_s is None else first_step_s
            rank = goals.rank(met, loss)
            best.offer(y, rank, loss, finite)
            entry = {"step": k + first, "loss": loss, "best_loss": best.loss,
                     "met": [int(m) for m in met], "finite": finite, "seconds": seconds}
            history.append(entry)
            if verbose:
                say(f"  step {k + first:3d}  loss {loss:.4e}  best {best.loss:.4e}  "
                    f"met [{goals.met_text(met)}]  {seconds:.2f} s")
            if not _called_back(callback, entry, free.values(y) if callback else {}, verbose):
                outcome = Outcome.callback_failed
                break
            stop = _stop(goals, met, finite, bool(terminate), result, best.since >= patience)
            if stop is Outcome.targets_met:
                best.take_final(y, rank, loss)
            if stop is not None:
                outcome = stop
                break
    except KeyboardInterrupt:
        outcome = Outcome.interrupted
        if verbose:
            say("solve: interrupted; keeping the best design so far")
    return Steps(history, best.y, best.loss, outcome, first_step_s,
                 time.perf_counter() - t_start, None if best.rank is None else best.rank[0])


def _called_back(callback: Callable[..., Any] | None, entry: dict[str, Any],
                 parameters: dict[str, Any], verbose: bool) -> bool:
    """Call the user's callback with an iteration's values; False when it raised (the
    user's code must not cost the design)."""
    if callback is None:
        return True
    try:
        callback(step=entry["step"], loss=entry["loss"], best_loss=entry["best_loss"],
                 met=entry["met"], parameters=parameters)
    except Exception as e:
        if verbose:
            say(f"solve: the callback raised {type(e).__name__}: {e}; keeping the best "
                "design so far")
        return False
    return True


def _stop(goals: Goals, met: np.ndarray, finite: bool, terminate: bool, result: Any,
          stalled: bool) -> Outcome | None:
    """Why the loop stops after an iteration, or None to go on: every goal met, the
    solver's own verdict, or no better design for ``patience`` iterations."""
    if finite and goals.all_met(met):
        return Outcome.targets_met
    if terminate:
        return Outcome.converged if result == optx.RESULTS.successful else Outcome.failed
    if stalled:
        return Outcome.diverged if not finite else Outcome.stalled
    return None

