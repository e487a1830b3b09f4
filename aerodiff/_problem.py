"""A design problem: a scene, what its bodies must do, what may change, and how it is solved.

One :class:`Problem` class serves the built-in problems (:func:`aerodiff.scenes.problem`)
and the scene files (:func:`aerodiff.io.load`); one :class:`Settings` class holds how a
problem is simulated and solved (a scene file's ``[solve]`` table). Both live here, below
``scenes`` and ``io``, so that neither needs the other.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any

import equinox as eqx

from .body.base import AbstractBody
from .design import (
    DEFAULT_SHADOW_RATE,
    AbstractTarget,
    DesignResult,
    FreeParameters,
    solve,
    success,
)
from .scene import Scene


class SceneFileError(ValueError):
    """A scene file (or spec dict) that cannot be read or solved; the message names the
    file, the table and the key."""


@dataclasses.dataclass(frozen=True)
class Settings:
    """How a problem is simulated and solved (a scene file's ``[solve]`` table).

    Attributes:
        t1, dt: simulated span and frame step, s (t1 a whole number of steps).
        save_every: save a frame every this many steps (:func:`~aerodiff.simulate`; a
            solve picks its frames from ``frame_rate``).
        substeps: integration steps per dt (what the stability check needs).
        solver: ``"levenberg_marquardt"``, ``"gauss_newton"``, ``"dogleg"``, ``"bfgs"`` or
            ``"nonlinear_cg"``.
        max_steps, rtol, atol, patience: the solver's limits and tolerances.
        polish: polishing steps after the solver's, with the goal mouths' fair residual
            (:func:`~aerodiff.solve`'s ``polish``; 0: none).
        regularisation: weight of the pull toward the initial design.
        frame_rate: frames per second seen by the targets.
        jac: ``"auto"``, ``"fwd"`` or ``"bwd"``.
        gradients: ``"exact"`` or ``"shadow"`` (smooth surrogate derivatives for tumbling
            leaves); shadow_rate: the shadow particles' drag rate, 1/s.
        checkpoint: the simulator's gradient checkpointing.
        ensemble: the seeds of further draws of the bodies that the design is optimised
            over too.
        goals: the names of the targets that say whether the design succeeds (empty: all
            of them); the others only shape the solve.
        goal_fraction: the fraction of bodies (0-1] that must meet each goal for the design
            to count as solved.
    """

    t1: float
    dt: float
    save_every: int = 1
    substeps: int = 1
    solver: str = "levenberg_marquardt"
    max_steps: int = 40
    regularisation: float = 0.0
    rtol: float = 1e-4
    atol: float = 1e-6
    frame_rate: float = 60.0
    jac: str = "auto"
    gradients: str = "exact"
    shadow_rate: float = DEFAULT_SHADOW_RATE
    checkpoint: str = "nested"
    patience: int = 8
    polish: int = 0
    ensemble: tuple[int, ...] = ()
    goals: tuple[str, ...] = ()
    goal_fraction: float = 1.0

    def simulate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``simulate(scene, **settings.simulate_kwargs())``."""
        return {"t1": self.t1, "dt": self.dt, "save_every": self.save_every,
                "substeps": self.substeps}

    def solve_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`~aerodiff.solve`: every setting but
        save_every, ensemble and goals (which :meth:`Problem.solve_kwargs` gives as bodies
        and target indices)."""
        out = dataclasses.asdict(self)
        del out["save_every"], out["ensemble"], out["goals"]
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """A design problem: a scene, what its bodies must do and what may change.

    Unpacks as ``scene, targets, free, settings = problem``; :meth:`solve` solves it.
    :func:`aerodiff.io.save` writes it to a scene file.

    Attributes:
        scene: the :class:`~aerodiff.Scene` (the initial design).
        targets: the targets the bodies must meet (empty: a forward scene).
        free: the :class:`~aerodiff.FreeParameters` (with bounds and ties), or None (a
            scene file without ``[free]``).
        settings: how the scene is simulated and solved (:class:`Settings`); a built-in
            problem's ``substeps`` is stable for every design inside the free parameters'
            bounds.
        holdout: bodies of another seed (a ``bodies`` dict) that the solve does not see, to
            judge the design on; None for none.
        ensemble: further draws of the bodies (``bodies`` dicts, from the seeds
            ``settings.ensemble``) that the design is optimised over too.
        recipes: scene-file tables of random Leaves groups (``{"leaves": {"kind": "leaves",
            "n": ..., "seed": ..., "region": ..., ...}}``, ``"holdout.leaves"`` for the
            held-out ones), for writing a problem built in Python; empty for none.
        free_spec: the free parameters in scene-file form (``{"names": [...], "bounds":
            {...}, "ties": [...]}``) for writing; None: they are recovered from ``free``.
        spec: the scene file's data (plain TOML data) the problem was read from; None for
            a problem built in Python (it is written from its values and recipes).
        source: the file name used in messages.
    """

    scene: Scene
    targets: tuple[AbstractTarget, ...]
    free: FreeParameters | None
    settings: Settings
    holdout: dict[str, AbstractBody] | None = None
    ensemble: tuple[dict[str, AbstractBody], ...] = ()
    recipes: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    free_spec: Mapping[str, Any] | None = None
    spec: dict[str, Any] | None = None
    source: str = "<spec>"

    def __iter__(self) -> Iterator[Any]:
        return iter((self.scene, self.targets, self.free, self.settings))

    def __eq__(self, other: object) -> bool:
        """Equal problems build equal scenes, targets, free parameters, held-out and
        ensemble bodies and settings; when both come from scene files, their data match
        too (a description, say)."""
        if not isinstance(other, Problem):
            return NotImplemented
        trees = ("scene", "targets", "free", "holdout", "ensemble")
        same_spec = self.spec is None or other.spec is None or self.spec == other.spec
        return (same_spec and self.settings == other.settings
                and all(bool(eqx.tree_equal(getattr(self, k), getattr(other, k)))
                        for k in trees))

    @property
    def goals(self) -> tuple[int, ...] | None:
        """Indices of the targets named by ``settings.goals`` (None: every target)."""
        if not self.settings.goals:
            return None
        names = [t.name for t in self.targets]
        missing = [g for g in self.settings.goals if g not in names]
        if missing:
            raise ValueError(f"{self.source}: goals {missing} name no target; the targets' "
                             f"names are {[n for n in names if n]}")
        return tuple(names.index(g) for g in self.settings.goals)

    def success(self, report: list[dict]) -> float:
        """The mean fraction of bodies meeting the goal targets, from a solve's report (or
        :func:`aerodiff.report`): :func:`success` with this problem's goals."""
        return success(report, self.goals)

    def solve_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``solve(p.scene, p.targets, p.free, **p.solve_kwargs())``:
        the settings, the goals as target indices, the ensemble and held-out bodies."""
        kwargs = self.settings.solve_kwargs()
        goals = self.goals
        if goals is not None:
            kwargs["goals"] = list(goals)
        if self.ensemble:
            kwargs["ensemble"] = list(self.ensemble)
        if self.holdout is not None:
            kwargs["holdout"] = self.holdout
        return kwargs

    def check_solvable(self) -> None:
        """Raise :class:`SceneFileError` if there is nothing to solve: no targets, or no
        free parameters."""
        if not self.targets:
            raise SceneFileError(f"{self.source}: no [[targets]]: nothing to solve for")
        if self.free is None:
            raise SceneFileError(f"{self.source}: no [free] table: name the free parameters, "
                                 'e.g. [free] names = ["flow.wind.velocity"]')

    def solve(self, **overrides) -> DesignResult:
        """:func:`~aerodiff.solve` this problem; ``overrides`` replace its
        settings (e.g. ``max_steps=5, verbose=False``).

        Raises:
            SceneFileError: without targets or free parameters.
        """
        self.check_solvable()
        assert self.free is not None  # checked above
        return solve(self.scene, self.targets, self.free, **(self.solve_kwargs() | overrides))
