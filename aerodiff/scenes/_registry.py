"""The registry of built-in scenes and design problems, by name."""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any

from .._problem import Problem, Settings
from ..scene import Scene
from ..sim import max_stable_dt, stability_rates

SceneFactory = Callable[..., tuple[Scene, Settings]]
ProblemFactory = Callable[..., Problem]
_REGISTRY: dict[str, SceneFactory] = {}
_PROBLEMS: dict[str, ProblemFactory] = {}


def register(fn: SceneFactory) -> SceneFactory:
    """Register ``fn`` as the built-in scene named ``fn.__name__``."""
    if fn.__name__ in _REGISTRY:
        raise ValueError(f"a built-in scene {fn.__name__!r} is already registered")
    _REGISTRY[fn.__name__] = fn
    return fn


def register_problem(name: str) -> Callable[[ProblemFactory], ProblemFactory]:
    """Register the decorated function as the design problem of the built-in scene ``name``."""

    if name not in _REGISTRY:
        raise ValueError(f"register_problem: no built-in scene {name!r}; register it first")

    def decorate(fn: ProblemFactory) -> ProblemFactory:
        if name in _PROBLEMS:
            raise ValueError(f"a design problem for {name!r} is already registered")
        _PROBLEMS[name] = fn
        return fn

    return decorate


def names() -> list[str]:
    """Names of the built-in scenes, in the order they were registered."""
    return list(_REGISTRY)


def problem_names() -> list[str]:
    """Names of the built-in scenes that are also design problems."""
    return list(_PROBLEMS)


def factory(name: str) -> SceneFactory:
    """The function that builds the built-in scene ``name`` (its signature says which size
    arguments it takes).

    Raises:
        ValueError: for an unknown name (the message lists the built-in scenes).
    """
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown scene {name!r}; the built-in scenes are: {', '.join(names())}"
        ) from None


def describe(name: str) -> str:
    """One line that says what the built-in scene ``name`` shows."""
    doc = inspect.getdoc(factory(name)) or ""
    return doc.splitlines()[0] if doc else ""


def get(name: str, **size) -> tuple[Scene, Settings]:
    """Build the built-in scene ``name``; ``size`` goes to its function (``n``, ``seed``,
    ``small``, ...).

    Raises:
        ValueError: for an unknown name (the message lists the built-in scenes) or a size
            argument the scene does not take.
    """
    return _call_sized("scene", name, factory(name), size)


def problem(name: str, **size) -> Problem:
    """The design problem of the built-in scene ``name``; ``size`` goes to its function.

    Raises:
        ValueError: for a name without a design problem (the message lists those that have
            one) or a size argument the problem does not take.
    """
    try:
        fn = _PROBLEMS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"no design problem {name!r}; the built-in design problems are: "
            f"{', '.join(problem_names())}"
        ) from None
    return _call_sized("problem", name, fn, size)


def _call_sized(what: str, name: str, fn: Callable[..., Any], size: dict):
    """``fn(**size)``, refusing size arguments that ``fn`` does not take by name."""
    params = inspect.signature(fn).parameters
    unknown = sorted(set(size) - set(params))
    if unknown:
        raise ValueError(
            f"{what} {name!r} takes no argument {', '.join(map(repr, unknown))}; "
            f"it takes {', '.join(params)}"
        )
    return fn(**size)


def stable_substeps(scene: Scene, dt: float) -> int:
    """The fewest substeps per ``dt`` that pass :func:`~aerodiff.simulate`'s stability
    check for ``scene`` (its springs, ground and drag at the flow's peak speed)."""
    h_max = max_stable_dt(stability_rates(scene))
    substeps = max(1, math.ceil(dt / h_max))
    while dt / substeps > h_max:  # guard against rounding in the division
        substeps += 1
    return substeps
