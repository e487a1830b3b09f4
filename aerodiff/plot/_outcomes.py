"""What the targets say about the bodies, for the pictures: which target's outcome colours the
paths (caught or missed, met or not), the two colours and their legend words, and where the
bodies are at each Keyframe's time."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..design import AbstractTarget, Avoid, Capture, Keyframe
from ..geometry import AbstractRegion
from ..sim import Trajectory
from ..tracks import interpolate

MET_COLOUR = "tab:blue"
"""Bodies that meet the colouring target (caught by a bin)."""
UNMET_COLOUR = "tab:orange"
"""Bodies that do not (missed): blue and orange stay apart for colour-blind readers."""
OTHER_COLOUR = "0.6"
"""Bodies the target does not select."""


@dataclasses.dataclass(frozen=True)
class BodyOutcome:
    """Per body of a group (B,): ``met`` and ``selected`` (by the target's ``indices``), the
    target's index among the items drawn and the legend words."""

    index: int
    target: AbstractTarget
    met: np.ndarray
    selected: np.ndarray

    @property
    def words(self) -> tuple[str, str]:
        """(met, unmet) words: ``("caught", "missed")`` for a Capture."""
        return ("caught", "missed") if isinstance(self.target, Capture) else ("met", "not met")

    def labels(self) -> tuple[str, str]:
        """The legend entries with counts, e.g. ``("caught 96 / 100", "missed 4 / 100")``;
        a target other than a Capture is named: ``"met: keyframe 3 / 8"``."""
        n, total = int(self.met[self.selected].sum()), int(self.selected.sum())
        yes, no = self.words
        name = "" if isinstance(self.target, Capture) else f" ({target_name(self.target)})"
        return f"{yes}{name} {n} / {total}", f"{no}{name} {total - n} / {total}"

    def colours(self) -> list:
        """A colour per body: met, unmet or not selected."""
        return [MET_COLOUR if m and s else UNMET_COLOUR if s else OTHER_COLOUR
                for m, s in zip(self.met, self.selected, strict=True)]


def as_items(items) -> list:
    """Targets and regions as a list (one item, a dict of named ones or None accepted)."""
    if items is None:
        return []
    if isinstance(items, AbstractRegion | AbstractTarget):
        return [items]
    if isinstance(items, dict):  # named obstacles (scene.obstacles)
        return list(items.values())
    return list(items)


def target_name(target: AbstractTarget) -> str:
    """What the picture calls a target: its name, or its kind (``"path"``)."""
    return target.name or type(target).__name__.lower()


def body_outcome(items, traj: Trajectory, group: str) -> BodyOutcome | None:
    """The outcome of the target that colours ``group``'s bodies: the first Capture of the
    group among ``items``, else its first Keyframe or Path (Avoid regions only shape a solve);
    None when there is none."""
    items = as_items(items)
    mine = [(i, t) for i, t in enumerate(items)
            if isinstance(t, AbstractTarget) and not isinstance(t, Avoid) and t.bodies == group]
    if not mine:
        return None
    i, target = next(((i, t) for i, t in mine if isinstance(t, Capture)), mine[0])
    n = traj[group].centroids.shape[1]
    selected = np.zeros(n, bool)
    chosen = np.arange(n) if target.indices is None else np.asarray(target.indices)
    selected[chosen] = True
    met = np.zeros(n, bool)
    met[chosen] = np.asarray(target.met(traj), bool)
    return BodyOutcome(i, target, met, selected)


def keyframe_positions(items, traj: Trajectory, group: str) -> list[tuple[int, Keyframe,
                                                                          np.ndarray]]:
    """Per Keyframe of ``group`` among ``items``: (its index, it, the centroids (B, 3) of the
    group's bodies at its time, interpolated between saved frames)."""
    times = jnp.asarray(np.asarray(traj.times, float))
    c = jnp.asarray(np.asarray(traj[group].centroids, float))
    return [(i, t, np.asarray(interpolate(times, c, t.time), float))
            for i, t in enumerate(as_items(items))
            if isinstance(t, Keyframe) and t.bodies == group]
