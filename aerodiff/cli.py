"""The ``aerodiff`` command (also ``python -m aerodiff``).

``aerodiff demo [NAME]`` solves a built-in design problem, or simulates a built-in scene
(:mod:`aerodiff.scenes`), and writes a picture of the bodies' paths (``trajectories.png``),
a report (``report.json``, or ``summary.json`` for a forward scene) and an animation of the
(solved) scene (``animation.gif``, unless ``--no-animation``).

``aerodiff solve scene.toml --out DIR`` solves the design problem of a scene file
(:mod:`aerodiff.io`) and writes the solved scene (``solved.toml``), a report
(``report.json``) and the paths before and after (``trajectories.png``); ``--export FOLDER``
also writes the solved design's trajectory for animation tools (:mod:`aerodiff.export`).
Exit status, for both: 0 when the design meets its goals (the goal targets met by the
problem's goal fraction of the bodies), 3 when it does not (interrupted, stalled, out of
steps: the best design is written all the same), 2 for bad arguments or a bad scene file.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from . import scenes
from ._output import say
from ._version import __version__

# The scene `aerodiff demo` runs without a NAME: the paper's garbage bin, solved (inverse
# design). Scenes that are design problems are solved by `demo`; `--forward` only simulates.
DEFAULT_DEMO = "cyclone_bin"
LIFT_HEIGHT = 0.5  # m above the ground: a leaf that rose above it counts as lifted
EXIT_NOT_SOLVED = 3  # `aerodiff solve`: the files are written, but the solve did not succeed


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser, demo_parser = _parsers()
    try:
        args = parser.parse_args(argv)
        if args.command == "demo" and not args.list and args.name not in scenes.names():
            demo_parser.error(
                f"unknown scene {args.name!r}; the built-in scenes are: "
                f"{', '.join(scenes.names())} (see aerodiff demo --list)"
            )
        if args.command == "demo" and args.body and not _takes_body(args.name):
            with_body = ", ".join(n for n in scenes.names() if _takes_body(n))
            demo_parser.error(f"--body: the scene {args.name!r} has one kind of body; "
                              f"--body is for {with_body}")
    except SystemExit as e:  # argparse's errors and --help: give the status back to the caller
        return e.code if isinstance(e.code, int) else int(e.code is not None)
    if args.command == "solve":
        return solve(args.scene, out=args.out, max_steps=args.max_steps, quiet=args.quiet,
                     export=args.export, fps=args.fps, ensemble=args.ensemble)
    if args.list:
        return _list_scenes()
    if args.name in scenes.problem_names() and not args.forward:
        return demo_solve(args.name, out=args.out, small=args.small, seed=args.seed,
                          animation=not args.no_animation, body=args.body)
    return demo(args.name, out=args.out, small=args.small, seed=args.seed,
                animation=not args.no_animation, body=args.body)


def _takes_body(name: str) -> bool:
    return "body" in inspect.signature(scenes._factory(name)).parameters


def _parsers() -> tuple[argparse.ArgumentParser, argparse.ArgumentParser]:

    parser = argparse.ArgumentParser(
        prog="aerodiff",
        description="Differentiable Animation Aerodynamics (Wejchert & Haumann, SIGGRAPH 1991).",
    )
    parser.add_argument("--version", action="version", version=f"aerodiff {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    demo_parser = commands.add_parser(
        "demo", help="solve or simulate a built-in scene and write pictures and a report",
        description="Solve a built-in design problem (cyclone_bin, slide, path: write "
        "trajectories.png before/after and report.json) or simulate a built-in scene (write "
        "trajectories.png and summary.json).",
    )
    demo_parser.add_argument(
        "name", nargs="?", default=DEFAULT_DEMO, metavar="NAME",
        help=f"built-in scene: {', '.join(scenes.names())} (default {DEFAULT_DEMO})",
    )
    demo_parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                             help="output folder (default ./aerodiff-out/NAME)")
    demo_parser.add_argument("--small", action="store_true",
                             help="a small, quick version of the scene (the test size)")
    demo_parser.add_argument("--seed", type=int, default=0, metavar="N",
                             help="random seed of the scene's bodies (default 0)")
    demo_parser.add_argument("--list", action="store_true", help="list the built-in scenes")
    demo_parser.add_argument("--forward", action="store_true",
                             help="only simulate a design problem's initial design, no solve")
    demo_parser.add_argument("--no-animation", action="store_true",
                             help="do not write animation.gif")
    demo_parser.add_argument("--body", choices=["leaves", "particles"], default=None,
                             help="six-triangle leaves or particle leaves (default: the "
                             "scene's: leaves for cyclone_bin, particles for slide and path)")
    solve_parser = commands.add_parser(
        "solve", help="solve a scene file's design problem; write the solved scene and a report",
        description="Solve the design problem of a TOML scene file (see aerodiff.io); write "
        "solved.toml, report.json and trajectories.png (before and after) into DIR. Exit "
        "status 0: solved (the [solve] goals met by its goal_fraction of the bodies); "
        f"{EXIT_NOT_SOLVED}: not solved (the best design is written); 2: bad arguments or "
        "scene file.",
    )
    solve_parser.add_argument("scene", type=Path, metavar="SCENE.toml", help="the scene file")
    solve_parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                              help="output folder (default ./aerodiff-out/SCENE)")
    solve_parser.add_argument("--ensemble", type=int, nargs="*", default=None, metavar="SEED",
                              help="solve over the bodies redrawn from these seeds too (the "
                              "file's [solve] ensemble; none given: none); a design that "
                              "must hold for tumbling leaves wants one or two")
    solve_parser.add_argument("--max-steps", type=int, default=None, metavar="N",
                              help="solver iterations at most (default: the file's [solve])")
    solve_parser.add_argument("--quiet", action="store_true",
                              help="no progress, only the outcome")
    solve_parser.add_argument("--export", type=Path, default=None, metavar="DIR",
                              help="also write the solved design's trajectory for animation "
                              "tools into DIR: NPZ, CSV and glTF (.glb, needs aerodiff[export])")
    solve_parser.add_argument("--fps", type=float, default=24.0, metavar="FPS",
                              help="frame rate of --export (default 24)")
    return parser, demo_parser


def _list_scenes() -> int:
    width = max(len(n) for n in scenes.names())
    print("built-in scenes (aerodiff demo NAME):")
    for name in scenes.names():
        default = " (default)" if name == DEFAULT_DEMO else ""
        print(f"  {name:<{width}}  {scenes.describe(name)}{default}")
    return 0


def _say(text: str) -> None:
    say(text)


def demo(name: str = DEFAULT_DEMO, *, out: Path | str | None = None, small: bool = False,
         seed: int = 0, animation: bool = True, body: str | None = None) -> int:
    """Simulate the built-in scene ``name``; write ``trajectories.png``, ``summary.json``
    and (unless ``animation=False``) ``animation.gif`` into ``out`` (default
    ``./aerodiff-out/NAME``). ``body``: ``"leaves"`` or ``"particles"`` for the scenes
    that have both (None: the scene's default). Returns 0 on success, 1 if the run turned
    non-finite (the files are written either way)."""
    from .sim import RESULTS, simulate

    out = Path("aerodiff-out") / name if out is None else Path(out)
    t_start = time.perf_counter()
    _say(f"aerodiff {__version__}: demo {name!r}: {scenes.describe(name)}")
    _say(f"building the scene ({'small' if small else 'full'} size, seed {seed}) ...")
    scene, settings = scenes.get(name, small=small, seed=seed, **_body(body))
    build_s = time.perf_counter() - t_start
    groups = ", ".join(f"{k} ({type(g).__name__})" for k, g in scene.flow.groups.items())
    bodies = ", ".join(f"{k}: {b.count} {type(b).__name__.lower()}"
                       for k, b in scene.bodies.items())
    _say(f"  {bodies}; flow: {groups} ({build_s:.1f} s)")

    n_steps = round(settings.t1 / settings.dt)
    n_frames = n_steps // settings.save_every + 1
    _say(f"compiling and simulating {settings.t1:g} s: {n_steps} steps of {settings.dt:.4g} s "
         f"x {settings.substeps} substeps, {n_frames} frames ...")
    t0 = time.perf_counter()
    with _compile_timer() as compile_s:
        traj = simulate(scene, **settings.simulate_kwargs(), throw=False)
        finite = np.asarray(traj.finite)  # waits for the run to finish
    wall_s = time.perf_counter() - t0
    compile_time = compile_s()
    ok = bool(finite.all())
    _say(f"  compiled in {compile_time:.1f} s, simulated in {max(wall_s - compile_time, 0):.1f} s"
         + ("" if ok else f"; {RESULTS[traj.result]}"))

    ground = 0.0 if scene.ground is None else float(scene.ground.height)
    motion = {k: _motion(traj[k], ground) for k in scene.bodies}
    for k, m in motion.items():
        _say(f"  {k}: {m['fraction_lifted']:.0%} rose above {LIFT_HEIGHT} m, max height "
             f"{m['max_height_m']:.2f} m, mean travel {m['mean_travel_m']:.2f} m")

    out.mkdir(parents=True, exist_ok=True)
    png, summary_path = out / "trajectories.png", out / "summary.json"
    _say(f"writing {png} and {summary_path} ...")
    _write_picture(png, traj, scene, name, settings)
    summary = {
        "scene": name,
        "description": scenes.describe(name),
        "aerodiff_version": __version__,
        "seed": seed,
        "small": small,
        "simulation": {**dataclasses.asdict(settings), "steps": n_steps, "frames": n_frames,
                       "integration_step_s": settings.dt / settings.substeps},
        "parameters": describe_scene(scene),
        "bodies": motion,
        "timing": {"build_s": round(build_s, 3), "compile_s": round(compile_time, 3),
                   "wall_s": round(wall_s, 3),
                   "total_s": round(time.perf_counter() - t_start, 3)},
        "result": {"successful": ok, "message": RESULTS[traj.result] or "successful"},
    }
    summary_path.write_text(_json(summary) + "\n")
    if animation and ok:
        _write_animation(out / "animation.gif", traj, scene, (), small)
    _say("done." if ok else "the simulation did not succeed: see summary.json")
    return 0 if ok else 1


def _body(body: str | None) -> dict:
    return {} if body is None else {"body": body}


def demo_solve(name: str = DEFAULT_DEMO, *, out: Path | str | None = None,
               small: bool = False, seed: int = 0, animation: bool = True,
               body: str | None = None) -> int:
    """Solve the built-in design problem ``name`` (:func:`aerodiff.scenes.problem`) from its
    rough initial design, showing progress; write ``trajectories.png`` (before and after),
    ``report.json`` (targets met before, after and on held-out bodies, parameters,
    statistics, history) and (unless ``animation=False``) ``animation.gif`` (the solved
    design, its targets drawn) into ``out`` (default ``./aerodiff-out/NAME``). ``body`` as
    for :func:`demo`. Returns the exit status of ``aerodiff solve``: 0 when the design meets
    its goals (the problem's goal fraction of the bodies), :data:`EXIT_NOT_SOLVED` when not
    (the files are written all the same)."""
    from .design import solve as solve_design

    out = Path("aerodiff-out") / name if out is None else Path(out)
    _say(f"aerodiff {__version__}: demo {name!r} (a design problem, solved): "
         f"{scenes.describe(name)}")
    _say(f"building the problem ({'small' if small else 'full'} size, seed {seed}) ...")
    problem = scenes.problem(name, small=small, seed=seed, **_body(body))
    _say("  targets: " + "; ".join(t.label for t in problem.targets))
    _say(f"  free: {', '.join(problem.free.names)}")
    t0 = time.perf_counter()
    result = solve_design(problem.scene, problem.targets, problem.free,
                          **problem.solve_kwargs(), verbose=True)
    rows = _target_rows(problem, result)
    if problem.goals is not None:
        goals = "; ".join(problem.targets[i].label for i in problem.goals)
        met = rows["success"]
        _say(f"the goal: {goals}: {met['after']:.0%} met"
             + (f", {met['holdout']:.0%} held out" if met["holdout"] is not None else "")
             + "; the other targets only shape the solve")
    out.mkdir(parents=True, exist_ok=True)
    png, report_path = out / "trajectories.png", out / "report.json"
    _say(f"writing {png} and {report_path} ...")
    _write_before_after(png, problem, result, name)
    report = {
        "scene": name,
        "description": scenes.describe(name),
        "aerodiff_version": __version__,
        "seed": seed,
        "small": small,
        "result": {"outcome": result.result.name, "successful": result.result.successful,
                   "message": result.message},
        **rows,
        "parameters": {"before": result.initial_parameters, "after": result.parameters},
        "stats": result.stats,
        "history": result.history,
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    report_path.write_text(_json(_jsonable(report)) + "\n")
    if animation:
        _write_animation(out / "animation.gif", result.trajectory, result.scene,
                         problem.targets, small)
    if result.result.successful:
        _say(f"done: {result.message}; written to {out}")
        return 0
    _say(f"not solved: {result.message}; written to {out} (exit status {EXIT_NOT_SOLVED})")
    return EXIT_NOT_SOLVED


def _goal_indices(problem) -> list[int]:
    """The targets that say whether a design succeeds: a built-in problem's goals, else all."""
    goals = getattr(problem, "goals", None)
    return list(range(len(problem.targets))) if goals is None else list(goals)


def _target_rows(problem, result) -> dict:
    """The report's targets (before, after, held out), which of them are the goals, and the
    success: the mean fraction of bodies meeting the goals (every target without
    ``problem.goals``, as for a scene file)."""
    goals = getattr(problem, "goals", None)
    return {"targets": {"before": result.initial_report, "after": result.report,
                        "holdout": result.holdout_report},
            "goals": _goal_indices(problem),
            "success": {"before": scenes.success(result.initial_report, goals),
                        "after": scenes.success(result.report, goals),
                        "holdout": (scenes.success(result.holdout_report, goals)
                                    if result.holdout_report else None)}}


ANIMATION_FPS = 12.0
"""Frame rate of the demo's ``animation.gif`` (low: a GIF of a few seconds stays small)."""


def _write_animation(path: Path, traj, scene, targets, small: bool) -> None:
    """The first body group of ``traj`` seen from the side (x-z), with the targets' regions:
    leaves as shaded triangles, particles as dots, each with its path so far."""
    from . import plot

    group = next(iter(scene.bodies))
    duration = float(np.asarray(traj.times)[-1] - np.asarray(traj.times)[0])
    frames = max(2, round(duration * (4.0 if small else ANIMATION_FPS)) + 1)
    _say(f"writing {path} ({frames} frames) ...")
    plot.animate(traj, group, path, fps=ANIMATION_FPS, frames=frames, size=(7.0, 3.0), dpi=72,
                 projection="xz", targets=list(targets) or None, ground=scene.ground,
                 progress=True)


def _fail(message: str) -> int:
    print(f"aerodiff solve: error: {message}", file=sys.stderr, flush=True)
    return 2


def solve(scene_file: Path | str, *, out: Path | str | None = None,
          max_steps: int | None = None, quiet: bool = False,
          export: Path | str | None = None, fps: float = 24.0,
          ensemble: list[int] | None = None) -> int:
    """Solve the design problem of the scene file ``scene_file`` (:mod:`aerodiff.io`).

    Writes ``solved.toml`` (the solved scene, loadable), ``report.json`` (targets met before
    and after and on held-out bodies, the outcome, statistics, parameters before and after,
    the loss history) and ``trajectories.png`` (before and after) into ``out`` (default
    ``./aerodiff-out/<file name without .toml>``). An interrupted or failed solve still
    writes its best design. With ``export`` (a folder), the solved design's trajectory is
    also written there at ``fps`` frames per second (:func:`aerodiff.export.export`; glTF
    only when pygltflib is installed). ``ensemble`` (seeds) replaces the file's ``[solve]
    ensemble``: the design is solved over the bodies redrawn from each seed too.

    Returns:
        0 when the design meets its goals (``result.successful``); :data:`EXIT_NOT_SOLVED`
        (3) when not; 2 for a bad scene file or a design that cannot be simulated (nothing
        written).
    """
    from . import io
    from .sim import SimulationError

    scene_file = Path(scene_file)
    out = Path("aerodiff-out") / scene_file.stem if out is None else Path(out)
    say = (lambda text: None) if quiet else _say
    if max_steps is not None and max_steps < 1:
        return _fail(f"--max-steps must be a positive integer, got {max_steps}")
    if not (math.isfinite(fps) and fps > 0):
        return _fail(f"--fps must be a positive number of frames per second, got {fps:g}")
    say(f"aerodiff {__version__}: solve {scene_file}")
    try:
        problem = io.load(scene_file)
        if ensemble is not None:
            spec = {**problem.spec, "solve": {**problem.spec["solve"], "ensemble": ensemble}}
            problem = io.from_spec(spec, source=problem.source)
        if not problem.targets:
            raise io.SceneFileError(f"{scene_file}: no [[targets]]: nothing to solve for")
        if problem.free is None:
            raise io.SceneFileError(f'{scene_file}: no [free] table: name the free parameters, '
                                    'e.g. [free] names = ["flow.wind.velocity"]')
    except io.SceneFileError as e:
        return _fail(str(e))
    settings = problem.settings
    if max_steps is not None:
        settings = dataclasses.replace(settings, max_steps=max_steps)
    scene = problem.scene
    bodies = ", ".join(f"{k}: {b.count} {type(b).__name__.lower()}"
                       for k, b in scene.bodies.items())
    groups = ", ".join(f"{k} ({type(g).__name__})" for k, g in scene.flow.groups.items())
    say(f"  bodies: {bodies}; flow: {groups}")
    say(f"  {len(problem.targets)} target(s): "
        + "; ".join(t.label for t in problem.targets))
    say(f"  free: {', '.join(problem.free.names)}; {settings.t1:g} s at dt = {settings.dt:.4g} s, "
        f"{settings.solver}, up to {settings.max_steps} steps")
    try:
        result = problem.solve(max_steps=settings.max_steps, verbose=not quiet)
    except (ValueError, TypeError, SimulationError) as e:  # e.g. too stiff for dt
        return _fail(f"{scene_file}: {e}")
    except KeyboardInterrupt:  # before the solver started: there is no design to keep
        print("aerodiff solve: interrupted before the solve started; nothing written",
              file=sys.stderr, flush=True)
        return 130

    ok = result.result.successful
    out.mkdir(parents=True, exist_ok=True)
    solved_path, report_path, png = (out / "solved.toml", out / "report.json",
                                     out / "trajectories.png")
    say(f"writing {solved_path}, {report_path} and {png} ...")
    written = {}
    try:
        io.save(io.with_solution(problem, result), solved_path)
        written["solved"] = solved_path.name
    except ValueError as e:  # a solved value a scene file cannot hold: keep the rest
        print(f"aerodiff solve: warning: {solved_path} not written: {e}", file=sys.stderr)
    try:
        _write_before_after(png, problem, result, scene_file.name)
        written["picture"] = png.name
    except Exception as e:  # a picture must never cost the solved design and its report
        print(f"aerodiff solve: warning: {png} not written: {e!r}", file=sys.stderr)
    if export is not None:
        exported = _export(Path(export), result.trajectory, scene, fps, say)
        if exported:
            written["export"] = exported
    written["report"] = report_path.name
    report = {
        "scene_file": str(scene_file),
        "aerodiff_version": __version__,
        "result": {"outcome": result.result.name, "successful": ok,
                   "message": result.message},
        **_target_rows(problem, result),
        "parameters": {"before": result.initial_parameters, "after": result.parameters},
        "settings": dataclasses.asdict(settings),
        "stats": result.stats,
        "history": result.history,
        "files": written,
    }
    report_path.write_text(_json(_jsonable(report)) + "\n")
    if quiet:  # solve() printed these already otherwise
        for row in result.report:
            _say(f"  {row['target']}: {row['met']}/{row['total']} met")
    if ok:
        _say(f"done: {result.message}; written to {out}")
        return 0
    _say(f"not solved: {result.message}; written to {out} (exit status {EXIT_NOT_SOLVED})")
    return EXIT_NOT_SOLVED


def _export(folder: Path, traj, scene, fps: float, say) -> list[str]:
    """Write the trajectory for animation tools; a failure warns and costs nothing else."""
    from . import export

    formats = export.FORMATS
    try:
        import pygltflib  # noqa: F401
    except ImportError:
        formats = tuple(f for f in formats if f != "gltf")
        print("aerodiff solve: warning: no glTF export without pygltflib "
              "(pip install aerodiff[export]); writing NPZ and CSV", file=sys.stderr)
    say(f"exporting the solved trajectory at {fps:g} fps into {folder} ...")
    try:
        paths = export.export(traj, folder, fps=fps, formats=formats, triangles=scene)
    except Exception as e:  # an export must never cost the solved design and its report
        print(f"aerodiff solve: warning: export to {folder} failed: {e!r}", file=sys.stderr)
        return []
    return [str(p) for p in paths]


def _jsonable(value):
    """Report data as JSON data: arrays as lists, floats rounded, non-finite as null."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray) or hasattr(value, "__jax_array__") or (
            type(value).__module__.startswith("jax")):
        return _jsonable(np.asarray(value).tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | float | np.integer | np.floating):
        return _num(value)
    return value


def _write_before_after(path: Path, problem, result, name: str) -> None:
    """Side and top views of every body group's paths, before (left) and after (right),
    with the targets' regions marked, on the same scale (only the goal targets of a
    built-in problem that has shaping targets too)."""
    from matplotlib.figure import Figure

    from . import plot

    scene = problem.scene
    trajs = (result.initial_trajectory, result.trajectory)
    c = np.concatenate([np.asarray(t[k].centroids).reshape(-1, 3)
                        for t in trajs for k in scene.bodies])
    c = c[np.all(np.isfinite(c), axis=-1)]
    goals = getattr(problem, "goals", None)
    shown = _goal_indices(problem)
    marks = _target_points([problem.targets[i] for i in shown])
    if marks.size:
        c = np.concatenate([c, marks])
    lo, hi = (c.min(0) - 0.2, c.max(0) + 0.2) if c.size else (-np.ones(3), np.ones(3))
    span = hi - lo
    width = 12.0
    heights = np.clip(0.46 * width * span[[2, 1]] / span[0], 1.4, 5.0)
    fig = Figure(figsize=(width, float(heights.sum()) + 1.8), layout="constrained")
    axes = fig.subplots(2, 2, height_ratios=tuple(heights))
    reports = (result.initial_report, result.report)
    for col, (traj, when) in enumerate(zip(trajs, ("before", "after"), strict=True)):
        met = ", ".join(f"{reports[col][i]['met']}/{reports[col][i]['total']}" for i in shown)
        what = "targets met" if goals is None else "goal met"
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
    fig.savefig(path, dpi=80)
    _shrink_png(path)


def _target_points(targets) -> np.ndarray:
    """Points (P, 3) that mark where the targets are: region centres and path points."""
    points = []
    for target in targets:
        region = getattr(target, "region", None)
        if region is not None and hasattr(region, "centre"):
            points.append(np.asarray(region.centre, float)[None])
        elif region is not None and hasattr(region, "lo"):
            points.append(0.5 * (np.asarray(region.lo, float) + np.asarray(region.hi, float))[None])
        if getattr(target, "points", None) is not None:
            points.append(np.asarray(target.points, float).reshape(-1, 3))
    return np.concatenate(points) if points else np.zeros((0, 3))


def _motion(body_traj, ground: float) -> dict:
    """How far and how high the bodies of one group went (centroids, finite frames only)."""
    c = np.asarray(body_traj.centroids, dtype=float)  # (F, B, 3)
    height = c[..., 2] - ground
    peak = np.nanmax(np.where(np.isfinite(height), height, np.nan), axis=0)  # (B,)
    travel = np.linalg.norm(c[-1, :, :2] - c[0, :, :2], axis=-1)
    m = {
        "count": int(c.shape[1]),
        "lift_height_m": LIFT_HEIGHT,
        "fraction_lifted": float(np.mean(peak > LIFT_HEIGHT)),
        "max_height_m": _num(np.nanmax(peak)),
        "mean_travel_m": _num(np.mean(travel)),
    }
    if body_traj.orientations is not None:
        # total rotation angle between successive frames, in turns: how much the leaves twirl
        q = np.asarray(body_traj.orientations, dtype=float)
        dot = np.clip(np.abs(np.sum(q[1:] * q[:-1], -1)), 0.0, 1.0)
        m["mean_turns"] = _num(np.mean(np.sum(2 * np.arccos(dot), 0)) / (2 * math.pi))
    return m


def _write_picture(path: Path, traj, scene, name: str, settings) -> None:
    """Side and top views of every body group's paths, panels sized to the data."""
    from matplotlib.figure import Figure  # no pyplot: works without a display or backend

    from . import plot

    c = np.concatenate([np.asarray(traj[k].centroids).reshape(-1, 3) for k in scene.bodies])
    c = c[np.all(np.isfinite(c), axis=-1)]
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
    fig.savefig(path, dpi=80)
    _shrink_png(path)


def _shrink_png(path: Path) -> None:
    """Re-save a PNG with a 256-colour palette: a third of the size, same look."""
    try:
        from PIL import Image  # matplotlib depends on Pillow
    except ImportError:
        return
    with Image.open(path) as im:
        small = im.convert("RGB").quantize(256)
    small.save(path, optimize=True)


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
    import equinox as eqx
    import jax

    if isinstance(value, eqx.Module):
        out = {"type": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = _describe(getattr(value, f.name, None))  # None stays null (axis: z)
        return out
    if isinstance(value, jax.Array | np.ndarray | float | int):
        a = np.asarray(value)
        if a.size <= 12:
            return _num(a.tolist()) if a.ndim else _num(a.item())
        return {"shape": list(a.shape), "min": _num(a.min()), "max": _num(a.max()),
                "mean": _num(a.mean())}
    if isinstance(value, tuple):  # static topology (triangles, springs)
        return {"count": len(value)} if len(value) > 12 else [_describe(v) for v in value]
    if isinstance(value, dict):
        return {k: _describe(v) for k, v in value.items()}
    return value if isinstance(value, str | bool) or value is None else repr(value)


def _json(data) -> str:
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


def _num(x):
    """Round floats to 6 significant digits for a readable JSON file (lists too)."""
    if isinstance(x, list):
        return [_num(v) for v in x]
    if isinstance(x, bool | int | np.integer):
        return int(x)
    x = float(x)
    return float(f"{x:.6g}") if math.isfinite(x) else None


@contextlib.contextmanager
def _compile_timer():
    """Seconds JAX spends tracing, lowering and compiling inside the block (from
    ``jax.monitoring`` events); yields a function that reads the total."""
    from jax import monitoring

    total = [0.0]

    def listener(event: str, duration: float, **_) -> None:
        if event.startswith("/jax/core/compile/"):
            total[0] += duration

    monitoring.register_event_duration_secs_listener(listener)
    try:
        yield lambda: total[0]
    finally:
        unregister = getattr(monitoring, "unregister_event_duration_listener", None)
        if unregister is not None:
            unregister(listener)


if __name__ == "__main__":
    sys.exit(main())
