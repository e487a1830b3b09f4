"""The command's arguments: the parsers of ``aerodiff demo`` and ``aerodiff solve``, the
default scene and the exit status of a design that is not solved.

Parsing imports nothing heavy (no JAX, no scenes): ``aerodiff --help`` and a mistyped
argument answer at once, and the commands import the library only when they run.
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

from .._version import __version__

# The scene `aerodiff demo` runs without a NAME: the paper's garbage bin, solved (inverse
# design). Scenes that are design problems are solved by `demo`; `--forward` only simulates.
DEFAULT_DEMO = "cyclone_bin"
EXIT_NOT_SOLVED = 3  # the files are written, but the design does not meet its goals
# The built-in scenes (aerodiff.scenes.names(), in that order) and those with a body= argument
# (--body), written out so that parsing does not import the scenes and JAX; a test checks
# them against the registry.
SCENE_NAMES = ("leaves", "cyclone_bin", "slide", "path", "chase")
WITH_BODY = ("cyclone_bin", "slide", "path", "chase")
WITH_SOLID = ("cyclone_bin", "slide")  # those with a solid= argument (--solid)
PROBLEM_NAMES = ("cyclone_bin", "slide", "path", "chase")  # aerodiff.scenes.problem_names()
SCENE_FILES_DOC = "docs/scene-files.md"  # the scene-file reference, in the repository


def parsers() -> tuple[argparse.ArgumentParser, argparse.ArgumentParser]:
    """The parser of the command line and that of `aerodiff demo` (for its own errors)."""
    parser = argparse.ArgumentParser(
        prog="aerodiff",
        description="Differentiable Animation Aerodynamics (Wejchert & Haumann, SIGGRAPH 1991).",
    )
    parser.add_argument("--version", action="version", version=f"aerodiff {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    demo_parser = _add_demo(commands)
    _add_solve(commands)
    return parser, demo_parser


def _add_demo(commands) -> argparse.ArgumentParser:
    """``aerodiff demo [NAME] ...``."""
    demo_parser = commands.add_parser(
        "demo", help="solve or simulate a built-in scene and write pictures and a report",
        description="Solve a built-in design problem (cyclone_bin, slide, path, chase: write "
        "trajectories.png before/after and report.json) or simulate a built-in scene (write "
        "trajectories.png and summary.json). With --save-toml FILE, write the design problem "
        "as a scene file instead, to edit and solve with aerodiff solve FILE.",
    )
    demo_parser.add_argument(
        "name", nargs="?", default=DEFAULT_DEMO, metavar="NAME",
        help=f"built-in scene: {', '.join(SCENE_NAMES)} (default {DEFAULT_DEMO})",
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
    demo_parser.add_argument("--solid", action="store_true",
                             help="the scene's obstacle as a solid that bodies collide with "
                             f"(the bin, the slide; for {', '.join(WITH_SOLID)}); default: "
                             "see-through, as in the paper")
    demo_parser.add_argument("--save-toml", type=Path, default=None, metavar="FILE",
                             help="write the design problem NAME (at --small, --seed, --body, "
                             "--solid) as a scene file to FILE and exit, without solving it (then: "
                             "aerodiff solve FILE)")
    return demo_parser


class _WholePaths(argparse.HelpFormatter):
    """argparse's help, with lines never broken at a hyphen (a path such as
    docs/scene-files.md stays whole)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        text = " ".join(text.split())
        return textwrap.fill(text, width, initial_indent=indent, subsequent_indent=indent,
                             break_on_hyphens=False)


def _add_solve(commands) -> None:
    """``aerodiff solve SCENE.toml ...``."""
    solve_parser = commands.add_parser(
        "solve", help="solve a scene file's design problem; write the solved scene and a report",
        description="Solve the design problem of a TOML scene file; write "
        "solved.toml, report.json and trajectories.png (before and after) into DIR. Exit "
        "status 0: solved (the [solve] goals met by its goal_fraction of the bodies); "
        f"{EXIT_NOT_SOLVED}: not solved (the best design is written); 2: bad arguments or "
        "scene file.",
        epilog=f"Scene files: every table and key, with units and defaults, in {SCENE_FILES_DOC} "
        "of the aerodiff repository (aerodiff.io reads them); examples to start from in its "
        "examples/ folder (aerodiff solve examples/bin.toml); aerodiff demo NAME --save-toml "
        "FILE writes a built-in problem as one.",
        formatter_class=_WholePaths,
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
    solve_parser.add_argument("--polish", type=int, default=None, metavar="N",
                              help="after the solver's steps, unless every goal was met, up "
                              "to N more with the goal mouths' fair residual, which gives no "
                              "credit for a body drawn in through a bin's wall (default: the "
                              "file's [solve] polish; 0: none)")
    solve_parser.add_argument("--quiet", action="store_true",
                              help="no progress, only the outcome")
    solve_parser.add_argument("--export", type=Path, default=None, metavar="DIR",
                              help="also write the solved design's trajectory for animation "
                              "tools into DIR: NPZ, CSV and glTF (.glb, needs aerodiff[export])")
    solve_parser.add_argument("--fps", type=float, default=24.0, metavar="FPS",
                              help="frame rate of --export (default 24)")


def check_demo(args: argparse.Namespace, demo_parser: argparse.ArgumentParser) -> None:
    """The checks of ``aerodiff demo``'s arguments that argparse cannot make: a known scene,
    ``--body`` only for a scene that has both kinds, ``--solid`` only for one with an
    obstacle (exits with argparse's status 2)."""
    if args.list:
        return
    if args.name not in SCENE_NAMES:
        demo_parser.error(f"unknown scene {args.name!r}; the built-in scenes are: "
                          f"{', '.join(SCENE_NAMES)} (see aerodiff demo --list)")
    if args.body and args.name not in WITH_BODY:
        demo_parser.error(f"--body: the scene {args.name!r} has one kind of body; "
                          f"--body is for {', '.join(WITH_BODY)}")
    if args.solid and args.name not in WITH_SOLID:
        demo_parser.error(f"--solid: the scene {args.name!r} has no obstacle to make solid; "
                          f"--solid is for {', '.join(WITH_SOLID)}")
    if args.save_toml is not None and args.name not in PROBLEM_NAMES:
        demo_parser.error(f"--save-toml: the scene {args.name!r} is not a design problem; "
                          f"--save-toml is for {', '.join(PROBLEM_NAMES)}")
    if args.save_toml is not None and args.save_toml.is_dir():
        demo_parser.error(f"--save-toml: {args.save_toml} is a folder; give a file name "
                          "(e.g. bin.toml)")
