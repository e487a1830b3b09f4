"""``aerodiff solve``: solve a scene file's design problem and write what it found."""

from __future__ import annotations

import dataclasses
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

from .. import export as trajectory_export
from .. import io
from .._output import say
from .._problem import Problem, Settings
from .._version import __version__
from ..design import DesignResult
from ..scene import Scene
from ..sim import SimulationError, Trajectory
from ._pictures import write_before_after
from ._report import exit_status, json_text, jsonable, scene_line, solve_report
from ._safe import EXIT_INTERRUPTED, warner, write_optional, write_whole

Say = Callable[[str], None]
# what a solve does before its first line (measured on the built-in bin at full size, 2 cores:
# about 7 s simulating the initial design, compiling included, and 3.5 s tracing the step)
BEFORE_SOLVE = ("simulating the initial design (compiling the simulator), then tracing the "
                "solver's step ...")
_WARN = warner("solve")


def solve(scene_file: Path | str, *, out: Path | str | None = None,
          max_steps: int | None = None, quiet: bool = False,
          export: Path | str | None = None, fps: float = 24.0,
          ensemble: list[int] | None = None, polish: int | None = None) -> int:
    """Solve the design problem of the scene file ``scene_file`` (:mod:`aerodiff.io`).

    Writes ``solved.toml`` (the solved scene, loadable), ``report.json`` (targets met before
    and after and on held-out bodies, the outcome, statistics, parameters before and after,
    the loss history) and ``trajectories.png`` (before and after) into ``out`` (default
    ``./aerodiff-out/<file name without .toml>``). An interrupted or failed solve still
    writes its best design. With ``export`` (a folder), the solved design's trajectory is
    also written there at ``fps`` frames per second (:func:`aerodiff.export.export`; glTF
    only when pygltflib is installed). ``ensemble`` (seeds) replaces the file's ``[solve]
    ensemble``: the design is solved over the bodies redrawn from each seed too. ``polish``
    (steps) replaces the file's ``[solve] polish`` (:func:`aerodiff.solve`'s ``polish``).
    ``quiet``: no progress lines, only the outcome.

    Returns:
        0 when the design meets its goals (``result.successful``); :data:`EXIT_NOT_SOLVED`
        (3) when not; 2 for a bad scene file or a design that cannot be simulated (nothing
        written).
    """
    scene_file = Path(scene_file)
    out = Path("aerodiff-out") / scene_file.stem if out is None else Path(out)
    tell: Say = (lambda text: None) if quiet else say  # progress; the outcome is always said
    if max_steps is not None and max_steps < 1:
        return _fail(f"--max-steps must be a positive integer, got {max_steps}")
    if polish is not None and polish < 0:
        return _fail(f"--polish must be a whole number of steps >= 0, got {polish}")
    if not (math.isfinite(fps) and fps > 0):
        return _fail(f"--fps must be a positive number of frames per second, got {fps:g}")
    tell(f"aerodiff {__version__}: solve {scene_file}")
    tell("reading the scene file and building its bodies ...")
    try:
        problem = _load(scene_file, ensemble)
    except io.SceneFileError as e:
        return _fail(str(e))
    settings = problem.settings
    if max_steps is not None:
        settings = dataclasses.replace(settings, max_steps=max_steps)
    if polish is not None:
        settings = dataclasses.replace(settings, polish=polish)
    _describe_problem(problem, settings, tell)
    tell(BEFORE_SOLVE)
    try:
        result = problem.solve(max_steps=settings.max_steps, polish=settings.polish,
                               verbose=not quiet)
    except (ValueError, TypeError, SimulationError) as e:  # e.g. too stiff for dt
        return _fail(f"{scene_file}: {in_scene_file_terms(str(e))}")
    except KeyboardInterrupt:  # before the solver started: there is no design to keep
        print("aerodiff solve: interrupted before the solve started; nothing written",
              file=sys.stderr, flush=True)
        return 130
    interrupted = _write(out, scene_file, problem, result, settings, export=export,
                         fps=fps, tell=tell)
    if quiet:  # the solve printed these already otherwise
        for row in result.report:
            say(f"  {row['target']}: {row['met']}/{row['total']} met")
    status = exit_status(result, out, say)
    if interrupted:
        say(f"interrupted: the solved design is in {out} (exit status {EXIT_INTERRUPTED})")
        return EXIT_INTERRUPTED
    return status


# the simulator's and the solver's advice names Python arguments; a scene file has keys
_SCENE_FILE_TERMS = (
    (re.compile(r"\bsubsteps ?= ?(\d+)"), r"[solve] substeps = \1"),
    (re.compile(r"\(or dt <= ([0-9.e+-]+)\)"), r"(or [solve] dt <= \1)"),
    (re.compile(r",? or pass check_stability=False"), ""),
    (re.compile(r"\bmax_steps ?= ?(\d+)"), r"[solve] max_steps = \1"),
    (re.compile(r"\bpolish ?= ?(\d+)"), r"[solve] polish = \1"),
    (re.compile(r"gradients='(\w+)'"), r'[solve] gradients = "\1"'),
)


def in_scene_file_terms(message: str) -> str:
    """``message`` with the advice given in scene-file keys (``[solve] substeps = 7``)
    rather than the Python arguments (``substeps=7``) a command-line user never wrote."""
    for pattern, replacement in _SCENE_FILE_TERMS:
        message = pattern.sub(replacement, message)
    return message


def _fail(message: str) -> int:
    print(f"aerodiff solve: error: {message}", file=sys.stderr, flush=True)
    return 2


def _load(scene_file: Path, ensemble: list[int] | None) -> Problem:
    """The scene file's problem, with the command line's ensemble seeds (which the solved
    scene file keeps).

    Raises:
        SceneFileError: for a bad file, or one with nothing to solve.
    """
    problem = io.load(scene_file)
    if ensemble is not None:
        assert problem.spec is not None  # read from a file
        spec = {**problem.spec, "solve": {**problem.spec["solve"], "ensemble": ensemble}}
        problem = io.from_spec(spec, source=problem.source)
    problem.check_solvable()
    return problem


def _describe_problem(problem: Problem, settings: Settings, tell: Say) -> None:
    assert problem.free is not None  # check_solvable
    tell(f"  bodies: {scene_line(problem.scene)}")
    tell(f"  {len(problem.targets)} target(s): " + "; ".join(t.label for t in problem.targets))
    tell(f"  free: {', '.join(problem.free.names)}; {settings.t1:g} s at "
         f"dt = {settings.dt:.4g} s, {settings.solver}, up to {settings.max_steps} steps")


def _write(out: Path, scene_file: Path, problem: Problem, result: DesignResult,
           settings: Settings, *, export: Path | str | None, fps: float, tell: Say) -> bool:
    """Write the solved scene and the report first (Ctrl-C held back until each is whole),
    then the picture and the export (if asked for); a file that cannot be written warns and
    costs none of the others. Returns whether Ctrl-C skipped some of the latter."""
    solved_path, report_path, png = (out / "solved.toml", out / "report.json",
                                     out / "trajectories.png")
    written: dict[str, str | list[str]] = {}
    report = {"scene_file": str(scene_file), "aerodiff_version": __version__,
              **solve_report(problem, result),
              "settings": dataclasses.asdict(settings), "files": written}

    def design_files() -> None:
        out.mkdir(parents=True, exist_ok=True)
        tell(f"writing {solved_path}, {report_path} and {png} ...")
        try:
            io.save(io.with_solution(problem, result), solved_path)
            written["solved"] = solved_path.name
        except ValueError as e:  # a solved value a scene file cannot hold: keep the rest
            _WARN(f"{solved_path} not written: {e}")
        written["report"] = report_path.name
        report_path.write_text(json_text(jsonable(report)) + "\n")

    if write_whole(design_files):
        return True
    exported: list[str] = []

    def export_files() -> None:
        assert export is not None
        exported.extend(export_trajectory(Path(export), result.trajectory, problem.scene,
                                          fps, tell))

    steps: list[tuple[str, Callable[[], object]]] = [
        (png.name, lambda: write_before_after(png, problem, result, scene_file.name))]
    if export is not None:
        steps.append((f"the export into {export}", export_files))
    done, interrupted = write_optional(steps, _WARN)
    if png.name in done:
        written["picture"] = png.name
    if exported:
        written["export"] = exported
    # the report lists the files that were written
    interrupted |= write_whole(lambda: report_path.write_text(json_text(jsonable(report)) + "\n"))
    return interrupted




def export_trajectory(folder: Path, traj: Trajectory, scene: Scene, fps: float,
                      tell: Say) -> list[str]:
    """Write the trajectory for animation tools; a failure warns and costs nothing else."""
    formats = trajectory_export.FORMATS
    try:
        import pygltflib  # noqa: F401
    except ImportError:
        formats = tuple(f for f in formats if f != "gltf")
        print("aerodiff solve: warning: no glTF export without pygltflib "
              "(pip install aerodiff[export]); writing NPZ and CSV", file=sys.stderr)
    tell(f"exporting the solved trajectory at {fps:g} fps into {folder} ...")
    try:
        paths = trajectory_export.export(traj, folder, fps=fps, formats=formats,
                                         triangles=scene)
    except Exception as e:  # an export must never cost the solved design and its report
        _WARN(f"export to {folder} failed: {e!r}")
        return []
    return [str(p) for p in paths]
