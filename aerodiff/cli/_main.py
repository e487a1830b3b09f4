"""``aerodiff COMMAND ...``: the command line, parsed and run.

Parsing needs only :mod:`._parser`; the command's modules (and with them JAX and the rest
of aerodiff) are imported once a command runs, so ``--help`` and argument errors are quick.
"""

from __future__ import annotations

import inspect

from .._output import say
from ._parser import DEFAULT_DEMO, check_demo, parsers


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser, demo_parser = parsers()
    try:
        args = parser.parse_args(argv)
        if args.command == "demo":
            check_demo(args, demo_parser)
    except SystemExit as e:  # argparse's errors and --help: give the status back to the caller
        return e.code if isinstance(e.code, int) else int(e.code is not None)
    if args.command == "solve":
        from ._solve import solve

        return solve(args.scene, out=args.out, max_steps=args.max_steps, quiet=args.quiet,
                     export=args.export, fps=args.fps, ensemble=args.ensemble,
                     polish=args.polish)
    if args.list:
        return list_scenes()
    if args.save_toml is not None:
        from ._demo import save_problem

        return save_problem(args.name, args.save_toml, small=args.small, seed=args.seed,
                            body=args.body, solid=args.solid)
    from .. import scenes
    from ._demo import demo, demo_solve

    if args.name in scenes.problem_names() and not args.forward:
        return demo_solve(args.name, out=args.out, small=args.small, seed=args.seed,
                          animation=not args.no_animation, body=args.body, solid=args.solid)
    return demo(args.name, out=args.out, small=args.small, seed=args.seed,
                animation=not args.no_animation, body=args.body, solid=args.solid)


def takes_body(name: str) -> bool:
    """Whether the built-in scene ``name`` has a ``body=`` argument (leaves or particles)."""
    from .. import scenes

    return "body" in inspect.signature(scenes.factory(name)).parameters


def takes_solid(name: str) -> bool:
    """Whether the built-in scene ``name`` has a ``solid=`` argument (a solid obstacle)."""
    from .. import scenes

    return "solid" in inspect.signature(scenes.factory(name)).parameters


def list_scenes() -> int:
    """Print the built-in scenes, one a line with what it shows; returns 0."""
    from .. import scenes

    width = max(len(n) for n in scenes.names())
    say("built-in scenes (aerodiff demo NAME):")
    for name in scenes.names():
        default = " (default)" if name == DEFAULT_DEMO else ""
        say(f"  {name:<{width}}  {scenes.describe(name)}{default}")
    return 0
