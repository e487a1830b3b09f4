"""The pictures the command writes: the bodies' paths (side and top views), before and
after a solve, and the animation of a scene."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import plot
from .._output import say
from .._problem import Problem, Settings
from ..design import AbstractTarget, DesignResult
from ..scene import Scene
from ..sim import Trajectory
from ._report import goal_indices

if TYPE_CHECKING:  # matplotlib is imported when a picture is drawn
    from matplotlib.figure import Figure


ANIMATION_FPS = 12.0
"""Frame rate of the demo's ``animation.gif`` (low: a GIF of a few seconds stays small)."""


def write_animation(path: Path, traj: Trajectory, scene: Scene,
                    targets: Sequence[AbstractTarget], small: bool) -> None:
    """The first body group of ``traj`` seen from the side (x-z), with the targets' regions:
    leaves as shaded triangles, particles as dots, each with its path so far."""
    group = next(iter(scene.bodies))
    duration = float(np.asarray(traj.times)[-1] - np.asarray(traj.times)[0])
    frames = max(2, round(duration * (4.0 if small else ANIMATION_FPS)) + 1)
    say(f"writing {path} ({frames} frames) ...")
    plot.animate(traj, group, path, fps=ANIMATION_FPS, frames=frames, size=(7.0, 3.0), dpi=72,
                 projection="xz", targets=list(targets) or None, ground=scene.ground,
                 progress=True)



def write_before_after(path: Path, problem: Problem, result: DesignResult, name: str) -> None:
    """Side and top views of every body group's paths, before (left) and after (right),
    with the goal targets' places marked (every target's without goals), on one scale."""
    from matplotlib.figure import Figure  # no pyplot: works without a display or backend

    scene = problem.scene
    trajs = (result.initial_trajectory, result.trajectory)
    shown = goal_indices(problem)
    marks = target_points([problem.targets[i] for i in shown])
    c = np.concatenate([_centroids(trajs, scene), marks])
    lo, hi = (c.min(0) - 0.2, c.max(0) + 0.2) if c.size else (-np.ones(3), np.ones(3))
    span = hi - lo
    width = 12.0
    heights = np.clip(0.46 * width * span[[2, 1]] / span[0], 1.4, 5.0)
    fig = Figure(figsize=(width, float(heights.sum()) + 1.8), layout="constrained")
    axes = fig.subplots(2, 2, height_ratios=tuple(heights))
    reports = (result.initial_report, result.report)
    what = "targets met" if problem.goals is None else "goal met"
    for col, (traj, when) in enumerate(zip(trajs, ("before", "after"), strict=True)):
        met = ", ".join(f"{reports[col][i]['met']}/{reports[col][i]['total']}" for i in shown)
        for i, k in enumerate(scene.bodies):
            plot.trajectories(traj, k, ax=axes[0, col], projection="xz", ground=scene.ground,
                              title=f"{when}: side view (x-z), {what} {met}",
                              legend=i == 0 and col == 0)
            plot.trajectories(traj, k, ax=axes[1, col], projection="xy", ground=None,
                              title=f"{when}: top view (x-y)", legend=False)
        for row, (a, b) in enumerate(((0, 2), (0, 1))):
            ax = axes[row, col]
            if marks.size:
                ax.scatter(marks[:, a], marks[:, b], marker="*", s=90, color="tab:red",
                           zorder=4, label="target")
            ax.set_aspect("equal", adjustable="box")  # one scale, the same limits both sides
            ax.set_xlim(lo[a], hi[a])
            ax.set_ylim(lo[b], hi[b])
    fig.suptitle(f"aerodiff solve {name}: before and after {result.stats['iterations']} "
                 f"solver steps ({result.result.name})")
    _save(fig, path)


def _centroids(trajs: Sequence[Trajectory], scene: Scene) -> np.ndarray:
    """The finite centroids (P, 3) of every body group of the scene in the trajectories."""
    c = np.concatenate([np.asarray(t[k].centroids).reshape(-1, 3)
                        for t in trajs for k in scene.bodies])
    return c[np.all(np.isfinite(c), axis=-1)]


def _save(fig: Figure, path: Path) -> None:
    """Save the figure as a PNG, then shrink it to 256 colours."""
    fig.savefig(path, dpi=80)
    shrink_png(path)


def target_points(targets: Sequence[AbstractTarget]) -> np.ndarray:
    """Points (P, 3) that mark where the targets are: region centres and path points."""
    points = []
    for target in targets:
        region = getattr(target, "region", None)
        if region is not None and hasattr(region, "centre"):
            points.append(np.asarray(region.centre, float)[None])
        elif region is not None and hasattr(region, "lo"):
            points.append(0.5 * (np.asarray(region.lo, float) + np.asarray(region.hi, float))[None])
        path_points = getattr(target, "points", None)
        if path_points is not None:
            points.append(np.asarray(path_points, float).reshape(-1, 3))
    return np.concatenate(points) if points else np.zeros((0, 3))



def write_picture(path: Path, traj: Trajectory, scene: Scene, name: str,
                  settings: Settings) -> None:
    """Side and top views of every body group's paths, panels sized to the data."""
    from matplotlib.figure import Figure

    c = _centroids([traj], scene)
    span = np.ptp(c, axis=0) + 0.4 if c.size else np.ones(3)  # m, with a margin
    width = 10.0
    heights = width * 0.92 * span[[2, 1]] / span[0]  # inches that keep x and z/y at one scale
    heights = np.clip(heights, 1.4, 6.0)
    fig = Figure(figsize=(width, float(heights.sum()) + 1.6), layout="constrained")
    side, top = fig.subplots(2, 1, height_ratios=tuple(heights))
    for i, k in enumerate(scene.bodies):
        plot.trajectories(traj, k, ax=side, projection="xz", ground=scene.ground,
                          title="side view (x-z)", legend=i == 0)
        plot.trajectories(traj, k, ax=top, projection="xy", ground=None,
                          title="top view (x-y)", legend=False)
    counts = ", ".join(f"{b.count} {k}" for k, b in scene.bodies.items())
    fig.suptitle(f"aerodiff demo '{name}': paths of {counts} over {settings.t1:g} s")
    _save(fig, path)


def shrink_png(path: Path) -> None:
    """Re-save a PNG with a 256-colour palette: a third of the size, same look."""
    try:
        from PIL import Image  # matplotlib depends on Pillow
    except ImportError:
        return
    with Image.open(path) as im:
        small = im.convert("RGB").quantize(256)
    small.save(path, optimize=True)
