"""The checks of :func:`~aerodiff.solve`'s arguments, in plain Python before anything is
traced or compiled, each with a message that names the argument and says what it must be."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from .._checks import positive_number
from ..geometry import Disk
from ..scene import Scene
from .parameters import FreeParameters
from .shadow import check_shadow_rate
from .targets import AbstractTarget, Capture


@dataclasses.dataclass(frozen=True)
class Arguments:
    """The checked arguments that a solve goes on with (the others are used as given)."""

    targets: list[AbstractTarget]
    goals: list[int]
    shadow_rate: float
    frame_rate: float
    holdout: dict[str, Any] | None
    ensemble: list[dict[str, Any]]


def check_arguments(scene: Any, targets: Any, free: Any, t1: float, *, jac: Any,
                    gradients: Any, shadow_rate: Any, max_steps: Any, rtol: Any, atol: Any,
                    regularisation: Any, goals: Any, goal_fraction: Any, patience: Any,
                    polish: Any, callback: Any, frame_rate: Any, holdout: Any,
                    ensemble: Any) -> Arguments:
    """Check a solve's arguments (see :func:`~aerodiff.solve`).

    Raises:
        TypeError, ValueError: the first argument that is wrong, by name.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"solve: scene must be an aerodiff.Scene, got {type(scene).__name__}")
    targets = _check_targets(targets, scene, t1)
    _check_free(free, gradients, jac)
    shadow_rate = check_shadow_rate(shadow_rate, "solve: shadow_rate")
    _check_shadowed(free, gradients)
    _check_fits(free, scene)
    _check_solver_options(max_steps, rtol, atol, regularisation)
    goal_list = _check_goals(goals, len(targets))
    if not (isinstance(goal_fraction, int | float) and 0 < goal_fraction <= 1):
        raise ValueError(f"solve: goal_fraction must be in (0, 1], got {goal_fraction!r}")
    if not isinstance(patience, int) or isinstance(patience, bool) or patience < 1:
        raise ValueError(f"solve: patience must be a positive integer, got {patience!r}")
    _check_polish(polish, targets, goal_list)
    if callback is not None and not callable(callback):
        raise TypeError(f"solve: callback must be callable, got {type(callback).__name__}")
    frame_rate = positive_number("solve: frame_rate", frame_rate, "(frames per second)")
    if holdout is not None:
        holdout = _check_bodies("holdout", holdout, scene)
    members = [_check_bodies(f"ensemble[{i}]", m, scene) for i, m in enumerate(ensemble or ())]
    return Arguments(targets, goal_list, shadow_rate, frame_rate, holdout, members)


def polished_goals(targets: Sequence[AbstractTarget], goals: Sequence[int]) -> list[int]:
    """The goals that a solve's ``polish`` stage polishes: those that are a
    :class:`~aerodiff.design.targets.Capture` through a mouth (a Disk region)."""
    return [i for i in goals if _is_mouth(targets[i])]


def _is_mouth(target: AbstractTarget) -> bool:
    return isinstance(target, Capture) and isinstance(target.region, Disk)


def _check_polish(polish: Any, targets: list[AbstractTarget], goals: list[int]) -> None:
    if not isinstance(polish, int) or isinstance(polish, bool) or polish < 0:
        raise ValueError(f"solve: polish must be a whole number of steps >= 0, got {polish!r}")
    if polish and not polished_goals(targets, goals):
        raise ValueError(f"solve: polish = {polish} polishes a goal Capture through a mouth (a "
                         "Disk region), and no goal is one")


def _check_targets(targets: Sequence[Any], scene: Scene, t1: float) -> list[AbstractTarget]:
    targets = list(targets)
    if not targets:
        raise ValueError("solve: give at least one target")
    for target in targets:
        if not isinstance(target, AbstractTarget):
            raise TypeError(f"solve: targets must be aerodiff targets, got {target!r}")
        target.validate(scene, t1)
    return targets


def _check_free(free: Any, gradients: Any, jac: Any) -> None:
    """The free parameters, the Jacobian mode and the kind of gradients."""
    if not isinstance(free, FreeParameters):
        raise TypeError("solve: free must come from aerodiff.free(scene, 'flow.group.field', ...)")
    if free.size == 0:
        raise ValueError("solve: no free parameters")
    if jac not in ("auto", "fwd", "bwd"):
        raise ValueError(f"solve: jac must be 'auto', 'fwd' or 'bwd', got {jac!r}")
    if gradients not in ("exact", "shadow"):
        raise ValueError(f"solve: gradients must be 'exact' or 'shadow', got {gradients!r}")


def _check_shadowed(free: FreeParameters, gradients: str) -> None:
    """Shadow gradients only for free parameters the shadow particles see."""
    if gradients == "shadow":
        # the shadow particles see the flow (and gravity, and the rigs that move the flow;
        # targets read the rigs' poses exactly), not the bodies, the ground or obstacles
        others = [n for n in free.names
                  if not n.startswith(("flow.", "rigs.")) and n != "gravity"]
        if others:
            raise ValueError(
                f"solve: gradients='shadow' differentiates the flow, the rigs and gravity "
                f"only; free {', '.join(others)} would get no slope (use gradients='exact')")


def _check_fits(free: FreeParameters, scene: Scene) -> None:
    """Refuse free parameters made for another scene (no bare KeyError after compiling)."""
    from .catalogue import Catalogue

    catalogue = Catalogue.of(scene)
    # a Track's plain name (its values) is as free(scene, ...) takes it
    missing = [n for group in free.tied for n in group
               if catalogue.aliases.get(n, n) not in catalogue.leaves]
    if missing:
        raise ValueError(f"solve: free names {', '.join(missing)}, which this scene does not "
                         "have: make the free parameters from this scene, free(scene, ...)")
    try:
        free.apply(scene, free.initial())
    except (KeyError, ValueError, TypeError, AttributeError):
        raise ValueError("solve: free does not fit this scene (its shapes differ from the "
                         "scene's): make the free parameters from this scene, free(scene, ...)"
                         ) from None


def _check_solver_options(max_steps: Any, rtol: Any, atol: Any, regularisation: Any) -> None:
    if not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"solve: max_steps must be a positive integer, got {max_steps!r}")
    for name, value in (("rtol", rtol), ("atol", atol)):
        positive_number(f"solve: {name}", value, "(a tolerance)")
    if isinstance(regularisation, bool) or not isinstance(regularisation, int | float) or \
            not math.isfinite(regularisation) or regularisation < 0:
        raise ValueError(f"solve: regularisation must be a number >= 0, got {regularisation!r}")


def _check_goals(goals: Any, n_targets: int) -> list[int]:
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


def _check_bodies(what: str, bodies: Any, scene: Scene) -> dict[str, Any]:
    """``bodies`` as a dict with the scene's body groups, or an error naming ``what``."""
    if not isinstance(bodies, dict):
        raise TypeError(f"solve: {what} must be a dict of body groups like scene.bodies, got "
                        f"{type(bodies).__name__}")
    if set(bodies) != set(scene.bodies):
        raise ValueError(f"solve: {what} has the body groups {sorted(bodies)}; the scene's are "
                         f"{sorted(scene.bodies)}")
    return dict(bodies)

