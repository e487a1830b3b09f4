"""``aerodiff COMMAND ...``: the command line, parsed and run."""

from __future__ import annotations

import inspect

from .. import scenes
from ._demo import demo, demo_solve
from ._parser import DEFAULT_DEMO, parsers
from ._solve import solve


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser, demo_parser = parsers()
    try:
        args = parser.parse_args(argv)
        if args.command == "demo" and not args.list and args.name not in scenes.names():
            demo_parser.error(
                f"unknown scene {args.name!r}; the built-in scenes are: "
                f"{', '.join(scenes.names())} (see aerodiff demo --list)"
            )
        if args.command == "demo" and args.body and not takes_body(args.name):
            with_body = ", ".join(n for n in scenes.names() if takes_body(n))
            demo_parser.error(f"--body: the scene {args.name!r} has one kind of body; "
                              f"--body is for {with_body}")
    except SystemExit as e:  # argparse's errors and --help: give the status back to the caller
        return e.code if isinstance(e.code, int) else int(e.code is not None)
    if args.command == "solve":
        return solve(args.scene, out=args.out, max_steps=args.max_steps, quiet=args.quiet,
                     export=args.export, fps=args.fps, ensemble=args.ensemble)
    if args.list:
        return list_scenes()
    if args.name in scenes.problem_names() and not args.forward:
        return demo_solve(args.name, out=args.out, small=args.small, seed=args.seed,
                          animation=not args.no_animation, body=args.body)
    return demo(args.name, out=args.out, small=args.small, seed=args.seed,
                animation=not args.no_animation, body=args.body)


def takes_body(name: str) -> bool:
    """Whether the built-in scene ``name`` has a ``body=`` argument (leaves or particles)."""
    return "body" in inspect.signature(scenes.factory(name)).parameters


def list_scenes() -> int:
    """Print the built-in scenes, one a line with what it shows; returns 0."""
    width = max(len(n) for n in scenes.names())
    print("built-in scenes (aerodiff demo NAME):")
    for name in scenes.names():
        default = " (default)" if name == DEFAULT_DEMO else ""
        print(f"  {name:<{width}}  {scenes.describe(name)}{default}")
    return 0
