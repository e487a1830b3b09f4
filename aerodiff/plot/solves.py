"""Pictures of a solve: its progress (loss, targets met) and its effect (before and after)."""

from __future__ import annotations

import numpy as np

from ..body.contact import Ground
from ._axes import axes_for, check_projection
from .body_paths import trajectories

OUTCOME_WORDS = {
    "targets_met": "every goal met by every body",
    "goals_met": "goals met",
    "converged": "converged short of the goals",
    "max_steps": "stopped at the step limit short of the goals",
    "stalled": "stalled short of the goals",
    "no_improvement": "no better design found",
    "diverged": "diverged (non-finite)",
    "interrupted": "interrupted",
    "callback_failed": "stopped: the callback failed",
    "failed": "the solver failed",
}
"""How a solve ended (an :class:`~aerodiff.design.Outcome`'s name), in a few words for
titles."""


def outcome_words(outcome) -> str:
    """A solve's outcome in a few words, e.g. ``"goals met"`` (``Outcome.goals_met``)."""
    name = getattr(outcome, "name", str(outcome))
    return OUTCOME_WORDS.get(name, name.replace("_", " "))


def history(result, ax=None, *, title: str | None = None):
    """A solve's progress: the loss per iteration (log scale, left) and the fraction of bodies
    meeting each target (right).

    Arguments:
        result: a :class:`~aerodiff.DesignResult` (or its ``history`` list).
        ax: the Axes for the loss; the fractions go on a twin Axes (``ax.twinx()``).
        title: the Axes' title; default the outcome.

    Returns:
        The loss Axes. Lines' gids: ``"loss"``, ``"best_loss"``, and ``"met:<i>"`` for target
        i on the twin Axes.
    """
    rows = list(getattr(result, "history", result))
    ax = axes_for("history", ax, False, figsize=(7, 4))
    steps = np.array([h["step"] for h in rows], float)
    handles = _loss_lines(ax, rows, steps)
    handles += _met_lines(ax.twinx(), rows, steps, getattr(result, "report", None))
    if not rows:
        ax.text(0.5, 0.5, "no iterations", transform=ax.transAxes, ha="center")
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize="small", framealpha=0.8)
    if title is None:
        outcome = getattr(result, "result", None)
        title = (f"solve: {len(rows)} iterations"
                 + (f", {outcome_words(outcome)}" if outcome else ""))
    ax.set_title(title)
    return ax


def _loss_lines(ax, rows, steps) -> list:
    """The loss (and the best so far) on a log scale, non-finite steps as crosses on top."""
    loss = np.array([h["loss"] for h in rows], float)
    best = np.array([h.get("best_loss", np.nan) for h in rows], float)
    finite = np.array([h.get("finite", True) for h in rows], bool) & np.isfinite(loss)
    positive = loss[finite & (loss > 0)]
    floor = 0.1 * float(positive.min()) if positive.size else 1e-12
    ax.set_yscale("log")
    handles = ax.plot(steps[finite], np.maximum(loss[finite], floor), "o-", color="k", ms=3,
                      lw=1.2, label="loss", gid="loss")
    if np.isfinite(best).any():
        ok = np.isfinite(best)
        handles += ax.plot(steps[ok], np.maximum(best[ok], floor), "--", color="0.5", lw=1.0,
                           label="best so far", gid="best_loss")
    if (~finite).any():
        top = float(np.max(loss[finite])) if finite.any() else 1.0
        handles += ax.plot(steps[~finite], np.full((~finite).sum(), top), "x", color="tab:red",
                           label="non-finite", gid="nonfinite")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss (0.5 sum of squared residuals)")
    return handles


def _met_lines(twin, rows, steps, report) -> list:
    """Per target, the fraction of its bodies that meet it, as steps on ``twin``."""
    met = [h.get("met", []) for h in rows]
    n_targets = max((len(m) for m in met), default=0)
    handles = []
    for i in range(n_targets):
        total = report[i]["total"] if report else max(max(m[i] for m in met), 1)
        label = report[i]["target"] if report else f"target {i}"
        frac = np.array([m[i] / total if total else 0.0 for m in met])
        handles += twin.step(steps, frac, where="post", color=f"C{i % 10}", lw=1.4, alpha=0.8,
                             label=f"met: {label}", gid=f"met:{i}")
    twin.set_ylim(-0.03, 1.03)
    twin.set_ylabel("fraction of bodies meeting each target")
    return handles


def _met_text(rows, group) -> str:
    rows = [r for r in rows or [] if r.get("bodies", group) == group]
    return ", ".join(f"{r['met']}/{r['total']}" for r in rows) or "-"


def before_after(result, group: str, *, projection: str = "xz", targets=None, ax=None,
                 ground: float | Ground | None = 0.0, flows=None, **kwargs):
    """The initial and the solved design's trajectories side by side, on the same scale, with
    the targets (or any regions) drawn.

    Arguments:
        result: a :class:`~aerodiff.DesignResult`.
        group: the body group to draw.
        projection: as for :func:`trajectories`.
        targets: the solve's targets and/or regions to draw (see :func:`regions`); the
            bodies that meet the group's first Capture (else Keyframe or Path) are drawn
            blue, the others orange, counted in the legend (see :func:`trajectories`).
        ax: two Axes (before, after); default a new figure.
        ground: as for :func:`trajectories`.
        flows: None, or the (before, after) :class:`~aerodiff.Flow` whose primitives to draw
            as glyphs on each side, e.g. ``(scene.flow, result.scene.flow)``.
        kwargs: further options of :func:`trajectories`.

    Returns:
        The Figure.
    """
    check_projection("before_after", projection)
    three_d = projection == "3d"
    fig, axes = _two_axes(ax, three_d)
    pairs = ((result.initial_trajectory, "before", getattr(result, "initial_report", None)),
             (result.trajectory, "after", getattr(result, "report", None)))
    flows = (None, None) if flows is None else tuple(flows)
    if len(flows) != 2:
        raise ValueError(f"before_after: flows must be two Flows (before, after), got "
                         f"{len(flows)}")
    for a, (traj, when, rows), flow in zip(axes, pairs, flows, strict=True):
        trajectories(traj, group, ax=a, projection=projection, ground=ground, targets=targets,
                     title=f"{when}: targets met {_met_text(rows, group)}", flow=flow,
                     **kwargs)
    # one scale for both: the union of their limits
    for axis in ["x", "y"] + (["z"] if three_d else []):
        lims = np.array([getattr(a, f"get_{axis}lim")() for a in axes])
        for a in axes:
            getattr(a, f"set_{axis}lim")(lims[:, 0].min(), lims[:, 1].max())
    if not three_d:
        for a in axes:
            a.set_aspect("equal", adjustable="box")  # the limits stay, the boxes fit them
    return fig


def _two_axes(ax, three_d: bool):
    """(figure, [before, after]): the given pair of Axes, or a new figure's."""
    if ax is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(12, 4.8), layout="constrained")
        if three_d:
            return fig, [fig.add_subplot(1, 2, k + 1, projection="3d") for k in range(2)]
        return fig, list(fig.subplots(1, 2))
    axes = list(ax)
    if len(axes) != 2:
        raise ValueError(f"before_after: ax must be two Axes (before, after), got {len(axes)}")
    return axes[0].figure, axes
