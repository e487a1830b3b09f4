"""Writing scene files: a problem (or a spec dict) as readable TOML that reads back equal."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .._problem import Problem
from ._read import from_spec
from ._spec import problem_spec
from ._toml import to_toml

_HEADER = "# aerodiff scene file (aerodiff.io): the scene, targets, free parameters, solve\n"


def save(problem: Problem | Mapping[str, Any], path: str | Path) -> Path:
    """Write ``problem`` (a :class:`Problem`, or a spec dict, checked first) to ``path`` as
    TOML; returns the path. The file reads back to an equal problem."""
    path = Path(path)
    path.write_text(dumps(problem, source=str(path)), encoding="utf-8")
    return path


def dumps(problem: Problem | Mapping[str, Any], *, source: str = "<spec>") -> str:
    """The scene file's text (TOML) of ``problem``: a Problem (read from a file or built in
    Python, as :func:`aerodiff.scenes.problem` gives) or a spec dict (refused if it would
    not load). A header table per flow and body group, short arrays and small inline
    tables (regions, tracks, windows) on one line."""
    if isinstance(problem, Problem):
        spec = problem_spec(problem)
    else:
        spec = from_spec(problem, source=source).spec
        assert spec is not None  # from_spec keeps the data it read
    return _HEADER + to_toml(spec, grouped=("flow", "bodies", "holdout"))
