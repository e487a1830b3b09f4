"""The ``aerodiff`` command (also ``python -m aerodiff``).

``aerodiff demo [NAME]`` solves a built-in design problem, or simulates a built-in scene
(:mod:`aerodiff.scenes`), and writes a picture of the bodies' paths (``trajectories.png``),
a report (``report.json``, or ``summary.json`` for a forward scene) and an animation of the
(solved) scene (``animation.gif``, unless ``--no-animation``); ``aerodiff demo NAME
--save-toml FILE`` writes the built-in design problem as a scene file and solves nothing.

``aerodiff solve scene.toml --out DIR`` solves the design problem of a scene file
(:mod:`aerodiff.io`) and writes the solved scene (``solved.toml``), a report
(``report.json``) and the paths before and after (``trajectories.png``); ``--export FOLDER``
also writes the solved design's trajectory for animation tools (:mod:`aerodiff.export`).
Exit status, for both: 0 when the design meets its goals (the goal targets met by the
problem's goal fraction of the bodies), 3 when it does not (interrupted, stalled, out of
steps: the best design is written all the same), 2 for bad arguments or a bad scene file.

The package: ``_parser`` (the arguments, the default scene, the exit status), ``_main``
(parse and run), ``_demo`` and ``_solve`` (the two commands), ``_pictures`` and
``_report`` (what they write).

``main`` and the parser are imported at once; the commands (``demo``, ``demo_solve``,
``solve``) and what they write are imported on first use, because they import JAX.
"""

import importlib as _importlib
from typing import TYPE_CHECKING as _TYPE_CHECKING

from ._main import main as main
from ._parser import DEFAULT_DEMO as DEFAULT_DEMO
from ._parser import EXIT_NOT_SOLVED as EXIT_NOT_SOLVED
from ._parser import parsers as parsers

if _TYPE_CHECKING:  # the same names, for type checkers and editors
    from ._demo import demo as demo
    from ._demo import demo_solve as demo_solve
    from ._pictures import ANIMATION_FPS as ANIMATION_FPS
    from ._report import LIFT_HEIGHT as LIFT_HEIGHT
    from ._report import describe_scene as describe_scene
    from ._solve import solve as solve

# the names imported on first use -> their module
_LAZY = {"demo": "_demo", "demo_solve": "_demo", "ANIMATION_FPS": "_pictures",
         "LIFT_HEIGHT": "_report", "describe_scene": "_report", "solve": "_solve"}


def __getattr__(name: str) -> object:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(_importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
