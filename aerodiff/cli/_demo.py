"""``aerodiff demo``: simulate a built-in scene, or solve a built-in design problem."""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from .. import io, scenes
from .._output import say
from .._version import __version__
from ..scene import Scene
from ..sim import RESULTS, Trajectory, simulate
from ._parser import DEFAULT_DEMO
from ._pictures import write_animation, write_before_after, write_picture
from ._report import (
    LIFT_HEIGHT,
    describe_scene,
    exit_status,
    json_text,
    jsonable,
    motion,
    scene_line,
    solve_report,
)
from ._safe import EXIT_INTERRUPTED, warner, write_optional, write_whole

_WARN = warner("demo")

def demo(name: str = DEFAULT_DEMO, *, out: Path | str | None = None, small: bool = False,
         seed: int = 0, animation: bool = True, body: str | None = None,
         solid: bool = False) -> int:
    """Simulate the built-in scene ``name``; write ``trajectories.png``, ``summary.json``
    and (unless ``animation=False``) ``animation.gif`` into ``out`` (default
    ``./aerodiff-out/NAME``). ``body``: ``"leaves"`` or ``"particles"`` for the scenes
    that have both (None: the scene's default); ``solid``: the scene's obstacle (a bin, a
    slide) as a solid, for the scenes that have one. Returns 0 on success, 1 if the run
    turned non-finite (the files are written either way)."""
    out = Path("aerodiff-out") / name if out is None else Path(out)
    t_start = time.perf_counter()
    say(f"aerodiff {__version__}: demo {name!r}: {scenes.describe(name)}")
    say(f"building the scene ({'small' if small else 'full'} size, seed {seed}) ...")
    scene, settings = scenes.get(name, small=small, seed=seed, **size_kwargs(body, solid))
    build_s = time.perf_counter() - t_start
    say(f"  {scene_line(scene)} ({build_s:.1f} s)")
    traj, timing = _simulate_timed(scene, settings)
    ok = bool(np.asarray(traj.finite).all())

    ground = 0.0 if scene.ground is None else float(scene.ground.height)
    motions = {k: motion(traj[k], ground) for k in scene.bodies}
    for k, m in motions.items():
        say(f"  {k}: {m['fraction_lifted']:.0%} rose above {LIFT_HEIGHT} m, max height "
            f"{m['max_height_m']:.2f} m, mean travel {m['mean_travel_m']:.2f} m")

    out.mkdir(parents=True, exist_ok=True)
    png, summary_path = out / "trajectories.png", out / "summary.json"
    say(f"writing {png} and {summary_path} ...")
    write_picture(png, traj, scene, name, settings)
    n_steps = round(settings.t1 / settings.dt)
    summary = {
        "scene": name,
        "description": scenes.describe(name),
        "aerodiff_version": __version__,
        "seed": seed,
        "small": small,
        "simulation": {**settings.simulate_kwargs(), "steps": n_steps,
                       "frames": n_steps // settings.save_every + 1,
                       "integration_step_s": settings.dt / settings.substeps},
        "parameters": describe_scene(scene),
        "bodies": motions,
        "timing": {"build_s": round(build_s, 3), **timing,
                   "total_s": round(time.perf_counter() - t_start, 3)},
        "result": {"successful": ok, "message": traj.message},
    }
    summary_path.write_text(json_text(summary) + "\n")
    if animation and ok:
        write_animation(out / "animation.gif", traj, scene, (), small)
    say("done." if ok else "the simulation did not succeed: see summary.json")
    return 0 if ok else 1


def _simulate_timed(scene: Scene, settings: scenes.Settings) -> tuple[Trajectory, dict]:
    """Simulate (results as codes, not raised), saying how long compiling and running
    took; returns the trajectory and those times (s) for the summary."""
    n_steps = round(settings.t1 / settings.dt)
    say(f"compiling and simulating {settings.t1:g} s: {n_steps} steps of {settings.dt:.4g} s "
        f"x {settings.substeps} substeps, {n_steps // settings.save_every + 1} frames ...")
    t0 = time.perf_counter()
    with compile_timer() as compile_s:
        traj = simulate(scene, **settings.simulate_kwargs(), throw=False)
        finite = np.asarray(traj.finite)  # waits for the run to finish
    wall_s = time.perf_counter() - t0
    compile_time = compile_s()
    say(f"  compiled in {compile_time:.1f} s, simulated in {max(wall_s - compile_time, 0):.1f} s"
        + ("" if finite.all() else f"; {RESULTS[traj.result]}"))
    return traj, {"compile_s": round(compile_time, 3), "wall_s": round(wall_s, 3)}


def size_kwargs(body: str | None, solid: bool = False) -> dict:
    """The ``body=`` and ``solid=`` arguments of a built-in scene, those asked for."""
    return {**({} if body is None else {"body": body}), **({"solid": True} if solid else {})}


def demo_solve(name: str = DEFAULT_DEMO, *, out: Path | str | None = None,
               small: bool = False, seed: int = 0, animation: bool = True,
               body: str | None = None, solid: bool = False) -> int:
    """Solve the built-in design problem ``name`` (:func:`aerodiff.scenes.problem`) from its
    rough initial design, showing progress; write ``trajectories.png`` (before and after),
    ``report.json`` (targets met before, after and on held-out bodies, parameters,
    statistics, history) and (unless ``animation=False``) ``animation.gif`` (the solved
    design, its targets drawn) into ``out`` (default ``./aerodiff-out/NAME``). ``body`` and
    ``solid`` as for :func:`demo`. Returns the exit status of ``aerodiff solve``: 0 when the
    design meets its goals (the problem's goal fraction of the bodies),
    :data:`EXIT_NOT_SOLVED` when not (the files are written all the same)."""
    out = Path("aerodiff-out") / name if out is None else Path(out)
    say(f"aerodiff {__version__}: demo {name!r} (a design problem, solved): "
        f"{scenes.describe(name)}")
    say(f"building the problem ({'small' if small else 'full'} size, seed {seed}) ...")
    problem = scenes.problem(name, small=small, seed=seed, **size_kwargs(body, solid))
    assert problem.free is not None  # a built-in problem has free parameters
    say("  targets: " + "; ".join(t.label for t in problem.targets))
    say(f"  free: {', '.join(problem.free.names)}")
    t0 = time.perf_counter()
    result = problem.solve(verbose=True)
    report = solve_report(problem, result)
    goals = problem.goals
    if goals is not None:
        labels = "; ".join(problem.targets[i].label for i in goals)
        met = report["success"]
        say(f"the goal: {labels}: {met['after']:.0%} met"
            + (f", {met['holdout']:.0%} held out" if met["holdout"] is not None else "")
            + "; the other targets only shape the solve")
    png, report_path, solved_path = (out / "trajectories.png", out / "report.json",
                                     out / "solved.toml")
    report = {"scene": name, "description": scenes.describe(name),
              "aerodiff_version": __version__, "seed": seed, "small": small, **report,
              "wall_s": round(time.perf_counter() - t0, 3)}

    def design_files() -> None:  # the solved design first, each file whole
        out.mkdir(parents=True, exist_ok=True)
        say(f"writing {solved_path}, {report_path} and {png} ...")
        io.save(io.with_solution(problem, result), solved_path)
        report_path.write_text(json_text(jsonable(report)) + "\n")

    interrupted = write_whole(design_files)
    if not interrupted:
        steps: list[tuple[str, Callable[[], object]]] = [
            (png.name, lambda: write_before_after(png, problem, result, name))]
        if animation:
            steps.append(("animation.gif", lambda: write_animation(
                out / "animation.gif", result.trajectory, result.scene, problem.targets,
                small)))
        interrupted = write_optional(steps, _WARN)[1]
    status = exit_status(result, out, say)
    if interrupted:
        say(f"interrupted: the solved design is in {out} (exit status {EXIT_INTERRUPTED})")
        return EXIT_INTERRUPTED
    return status


def save_problem(name: str, path: Path | str, *, small: bool = False, seed: int = 0,
                 body: str | None = None, solid: bool = False) -> int:
    """Write the built-in design problem ``name`` (:func:`aerodiff.scenes.problem` at
    ``small``, ``seed``, ``body``, ``solid``) as a scene file at ``path``
    (:func:`aerodiff.io.save`), without solving it; says where it wrote. Returns 0, or 1
    when the file cannot be written (the reason on stderr)."""
    path = Path(path)
    say(f"aerodiff {__version__}: the design problem {name!r} "
        f"({'small' if small else 'full'} size, seed {seed}) as a scene file ...")
    problem = scenes.problem(name, small=small, seed=seed, **size_kwargs(body, solid))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        io.save(problem, path)
    except OSError as e:
        print(f"aerodiff demo: --save-toml: cannot write {path}: {e.strerror or e}",
              file=sys.stderr)
        return 1
    say(f"wrote {path}; solve it with: aerodiff solve {path}")
    return 0


@contextlib.contextmanager
def compile_timer() -> Iterator[Callable[[], float]]:
    """Seconds JAX spends tracing, lowering and compiling inside the block (from
    ``jax.monitoring`` events); yields a function that reads the total."""
    from jax import monitoring

    total = [0.0]

    def listener(event: str, duration_secs: float, **_: str | int) -> None:
        if event.startswith("/jax/core/compile/"):
            total[0] += duration_secs

    monitoring.register_event_duration_secs_listener(listener)
    try:
        yield lambda: total[0]
    finally:
        unregister = getattr(monitoring, "unregister_event_duration_listener", None)
        if unregister is not None:
            unregister(listener)
