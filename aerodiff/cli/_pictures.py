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
from ..plot.solves import outcome_words
from ..scene import Scene
from ..sim import Trajectory
from ._report import goal_indices

if TYPE_CHECKING:  # matplotlib is imported when a picture is drawn
    from matplotlib.figure import Figure


ANIMATION_FPS = 12.0
"""Frame rate of the demo's ``animation.gif`` (low: a GIF of a few seconds stays small)."""


ANIMATION_SIZE = (12.0, 5.0)
"""Inches of the demo's ``animation.gif``, at :data:`ANIMATION_DPI`: 960 x 400 pixels."""
ANIMATION_DPI = 80


def write_animation(path: Path, traj: Trajectory, scene: Scene,
                    targets: Sequence[AbstractTarget], small: bool) -> None:
    """The first body group of ``traj`` seen from the side (x-z), cropped to the action:
    leaves as shaded triangles (at least 4 px across), particles as dots, each with its path
    so far; the targets (a bin's mouth and sketch, light keep-out zones), the primitives'
    glyphs, and, with a target, the bodies that meet it in blue and the others in orange,
    with a legend."""
    group = next(iter(scene.bodies))
    duration = float(np.asarray(traj.times)[-1] - np.asarray(traj.times)[0])
    frames = max(2, round(duration * (4.0 if small else ANIMATION_FPS)) + 1)
    say(f"writing {path} ({frames} frames) ...")
    plot.animate(traj, group, path, fps=ANIMATION_FPS, frames=frames, size=ANIMATION_SIZE,
                 dpi=ANIMATION_DPI, projection="xz",
                 targets=[*targets, *scene.placed_obstacles.values()] or None,
                 ground=scene.ground, flow=_drawn_flow(scene), min_leaf_px=8.0, progress=True)


def write_before_after(path: Path, problem: Problem, result: DesignResult, name: str) -> None:
    """Side and top views of every body group's paths, before (left) and after (right), on
    one scale: the targets drawn as what they are (a bin's mouth, keep-out zones, keyframe
    regions at their times), the primitives as glyphs, and the bodies that meet the goal
    (every target without goals) in blue, the others in orange, counted in each legend."""
    from matplotlib.figure import Figure  # no pyplot: works without a display or backend

    scene = problem.scene
    trajs = (result.initial_trajectory, result.trajectory)
    flows = (_drawn_flow(scene), _drawn_flow(result.scene))
    shown = goal_indices(problem)
    # the goals first: the first target of a group that is met or not colours its paths
    targets = [problem.targets[i] for i in shown] + [
        t for i, t in enumerate(problem.targets) if i not in shown]
    drawn = [*targets, *scene.placed_obstacles.values()]  # obstacles as solid sections
    marks = target_points(targets)
    c = np.concatenate([_centroids(trajs, scene), marks])
    lo, hi = (c.min(0) - 0.2, c.max(0) + 0.2) if c.size else (-np.ones(3), np.ones(3))
    width = 12.0
    heights, to_scale = panel_heights(hi - lo, 0.46 * width)
    fig = Figure(figsize=(width, float(heights.sum()) + 1.8), layout="constrained")
    axes = fig.subplots(2, 2, height_ratios=tuple(heights))
    reports = (result.initial_report, result.report)
    what = "targets met" if problem.goals is None else "goal met"
    for col, (traj, when, flow) in enumerate(zip(trajs, ("before", "after"), flows,
                                                 strict=True)):
        met = ", ".join(f"{reports[col][i]['met']}/{reports[col][i]['total']}" for i in shown)
        for k in scene.bodies:
            plot.trajectories(traj, k, ax=axes[0, col], projection="xz", ground=scene.ground,
                              title=f"{when}: side view (x-z), {what} {met}",
                              targets=drawn, flow=flow)
            plot.trajectories(traj, k, ax=axes[1, col], projection="xy", ground=None,
                              title="top view (x-y)" + ("" if to_scale[1] else
                                                        " (y stretched: not to scale)"),
                              targets=drawn, flow=flow, legend=False)
        for row, (a, b) in enumerate(((0, 2), (0, 1))):
            _limits(axes[row, col], lo[[a, b]], hi[[a, b]], bool(to_scale[row]))
        _legend_below(axes[0, col], float(heights[0]))
    fig.suptitle(f"aerodiff solve {name}: before and after {result.stats['iterations']} "
                 f"solver steps: {outcome_words(result.result)}")
    _save(fig, path)


def panel_heights(span: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Heights (inches) of a side (x-z) and a top (x-y) panel ``width`` inches wide that show
    ``span`` (3,) m at one scale, and whether each is to scale: a view far wider than tall
    (a 100 m x-range over 1 m) gets a readable height instead of a strip, stretched."""
    natural = width * span[[2, 1]] / max(float(span[0]), 1e-9)
    heights = np.clip(natural, 1.6, 5.0)
    return heights, np.isclose(heights, natural, rtol=0.25)


def _legend_below(ax, height: float) -> None:
    """Move the Axes' legend under it (below the x label, ``height`` inches being the
    panel's), in columns: inside a short side view it hides the paths."""
    legend = ax.get_legend()
    if legend is None:
        return
    handles = legend.legend_handles
    labels = [t.get_text() for t in legend.get_texts()]
    legend.remove()
    ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.42 / height),
              ncols=min(4, len(labels)), fontsize="x-small", frameon=False)


def _limits(ax, lo: np.ndarray, hi: np.ndarray, to_scale: bool) -> None:
    """The panel's limits; one scale on both axes when ``to_scale``."""
    ax.set_aspect("equal" if to_scale else "auto", adjustable="box")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


def _centroids(trajs: Sequence[Trajectory], scene: Scene) -> np.ndarray:
    """The finite centroids (P, 3) of every body group of the scene in the trajectories,
    and where the rigs went (their paths are drawn too)."""
    c = np.concatenate([np.asarray(t[k].centroids).reshape(-1, 3)
                        for t in trajs for k in scene.bodies]
                       + [np.asarray(p.positions, float) for t in trajs
                          for p in t.rigs.values()])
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
    """Side and top views of every body group's paths, panels sized to the data, the
    primitives drawn as glyphs."""
    from matplotlib.figure import Figure

    c = _centroids([traj], scene)
    lo, hi = (c.min(0) - 0.2, c.max(0) + 0.2) if c.size else (-np.ones(3), np.ones(3))
    width = 10.0
    heights, to_scale = panel_heights(hi - lo, 0.92 * width)
    heights = np.clip(heights, 1.6, 6.0)
    fig = Figure(figsize=(width, float(heights.sum()) + 1.6), layout="constrained")
    side, top = fig.subplots(2, 1, height_ratios=tuple(heights))
    obstacles = list(scene.placed_obstacles.values()) or None  # as solid sections
    for i, k in enumerate(scene.bodies):
        plot.trajectories(traj, k, ax=side, projection="xz", ground=scene.ground,
                          title="side view (x-z)", legend=i == 0, flow=_drawn_flow(scene),
                          targets=obstacles)
        plot.trajectories(traj, k, ax=top, projection="xy", ground=None,
                          title="top view (x-y)" + ("" if to_scale[1] else
                                                    " (y stretched: not to scale)"),
                          legend=False, flow=_drawn_flow(scene), targets=obstacles)
    _limits(side, lo[[0, 2]], hi[[0, 2]], bool(to_scale[0]))
    _limits(top, lo[[0, 1]], hi[[0, 1]], bool(to_scale[1]))
    counts = ", ".join(f"{b.count} {k}" for k, b in scene.bodies.items())
    fig.suptitle(f"aerodiff demo '{name}': paths of {counts} over {settings.t1:g} s "
                 "(colours tell the bodies apart)")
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


def _drawn_flow(scene):
    """The flow whose primitives pictures draw as glyphs: with carried groups, the scene's
    wind (a RiggedFlow, which places them where their rigs are); else the flow itself (a
    deflecting plane's images are not drawn)."""
    from ..flow.rigged import RiggedFlow

    wind = scene.wind
    return wind if isinstance(wind, RiggedFlow) else scene.flow
