"""What the command writes and says about a run: the report of a solve, the summary of a
simulation (motion statistics, the scene's parameters) and JSON that reads well."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from .._problem import Problem, success
from ..design import DesignResult
from ..scene import Scene
from ._parser import EXIT_NOT_SOLVED

LIFT_HEIGHT = 0.5  # m above the ground: a leaf that rose above it counts as lifted


def goal_indices(problem: Problem) -> list[int]:
    """The targets that say whether a design succeeds: the problem's goals, else all."""
    goals = problem.goals
    return list(range(len(problem.targets))) if goals is None else list(goals)


def solve_report(problem: Problem, result: DesignResult) -> dict[str, Any]:
    """A solve's report: its outcome; the targets before, after and held out, which of them
    are the goals, and the success (the mean fraction of bodies meeting the goals); the
    parameters before and after, the statistics and the loss history."""
    goals = problem.goals
    holdout = result.holdout_report
    return {
        "result": {"outcome": result.result.name, "successful": result.result.successful,
                   "message": result.message},
        "targets": {"before": result.initial_report, "after": result.report,
                    "holdout": holdout},
        "goals": goal_indices(problem),
        "success": {"before": success(result.initial_report, goals),
                    "after": success(result.report, goals),
                    "holdout": success(holdout, goals) if holdout else None},
        "parameters": {"before": result.initial_parameters, "after": result.parameters},
        "stats": result.stats,
        "history": result.history,
    }


def exit_status(result: DesignResult, out: Path, say: Callable[[str], None]) -> int:
    """Say how the solve ended and where its files are; 0 when the design meets its goals,
    :data:`EXIT_NOT_SOLVED` when not."""
    if result.result.successful:
        say(f"done: {result.message}; written to {out}")
        return 0
    say(f"not solved: {result.message}; written to {out} (exit status {EXIT_NOT_SOLVED})")
    return EXIT_NOT_SOLVED


def scene_line(scene: Scene) -> str:
    """One line that names a scene's body groups (with their sizes) and flow groups."""
    bodies = ", ".join(f"{k}: {b.count} {type(b).__name__.lower()}"
                       for k, b in scene.bodies.items())
    groups = ", ".join(f"{k} ({type(g).__name__})" for k, g in scene.flow.groups.items())
    return f"{bodies}; flow: {groups}"


def motion(body_traj, ground: float) -> dict:
    """How far and how high the bodies of one group went (centroids, finite frames only)."""
    c = np.asarray(body_traj.centroids, dtype=float)  # (F, B, 3)
    height = c[..., 2] - ground
    peak = np.nanmax(np.where(np.isfinite(height), height, np.nan), axis=0)  # (B,)
    travel = np.linalg.norm(c[-1, :, :2] - c[0, :, :2], axis=-1)
    m = {
        "count": int(c.shape[1]),
        "lift_height_m": LIFT_HEIGHT,
        "fraction_lifted": float(np.mean(peak > LIFT_HEIGHT)),
        "max_height_m": rounded(np.nanmax(peak)),
        "mean_travel_m": rounded(np.mean(travel)),
    }
    if body_traj.orientations is not None:
        # total rotation angle between successive frames, in turns: how much the leaves twirl
        q = np.asarray(body_traj.orientations, dtype=float)
        dot = np.clip(np.abs(np.sum(q[1:] * q[:-1], -1)), 0.0, 1.0)
        m["mean_turns"] = rounded(np.mean(np.sum(2 * np.arccos(dot), 0)) / (2 * math.pi))
    return m


def describe_scene(scene) -> dict:
    """A JSON-ready description of a scene: every flow group, body group and the ground
    with their parameters (large arrays as shape and range)."""
    return {
        "flow": {k: _describe(g) for k, g in scene.flow.groups.items()},
        "bodies": {k: _describe(b) for k, b in scene.bodies.items()},
        "ground": None if scene.ground is None else _describe(scene.ground),
        "gravity": _describe(scene.gravity),
    }


def _describe(value):
    if isinstance(value, eqx.Module):
        out: dict[str, Any] = {"type": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = _describe(getattr(value, f.name, None))  # None stays null (axis: z)
        return out
    if isinstance(value, jax.Array | np.ndarray | float | int):
        a = np.asarray(value)
        if a.size <= 12:
            return rounded(a.tolist()) if a.ndim else rounded(a.item())
        return {"shape": list(a.shape), "min": rounded(a.min()), "max": rounded(a.max()),
                "mean": rounded(a.mean())}
    if isinstance(value, tuple):  # static topology (triangles, springs)
        return {"count": len(value)} if len(value) > 12 else [_describe(v) for v in value]
    if isinstance(value, dict):
        return {k: _describe(v) for k, v in value.items()}
    return value if isinstance(value, str | bool) or value is None else repr(value)


def json_text(data) -> str:
    """Indented JSON with short lists of numbers (vectors, small matrices) on one line."""
    def one_line(match: re.Match) -> str:
        words = match.group(0).split()
        if len(words) > 40:  # long lists stay one number per line
            return match.group(0)
        return " ".join(words).replace("[ ", "[").replace(" ]", "]")

    text = json.dumps(data, indent=2)
    flat = r"[^\[\]{}\"]*"  # list content without brackets, braces or strings
    text = re.sub(rf"\[{flat}\]", one_line, text)  # innermost lists: vectors
    return re.sub(rf"\[(?:{flat}|\[{flat}\])*\]", one_line, text)  # lists of vectors


def rounded(x):
    """Round floats to 6 significant digits for a readable JSON file (lists too)."""
    if isinstance(x, list):
        return [rounded(v) for v in x]
    if isinstance(x, bool | int | np.integer):
        return int(x)
    x = float(x)
    return float(f"{x:.6g}") if math.isfinite(x) else None


def jsonable(value):
    """Report data as JSON data: arrays as lists, floats rounded, non-finite as null."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray) or hasattr(value, "__jax_array__") or (
            type(value).__module__.startswith("jax")):
        return jsonable(np.asarray(value).tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | float | np.integer | np.floating):
        return rounded(value)
    return value
