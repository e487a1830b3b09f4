"""How often each compiled function was traced: tests assert that a change of values does not
retrace (a retrace means a recompile, seconds on the CPU)."""

from __future__ import annotations

import collections

TRACES: collections.Counter[str] = collections.Counter()


def traced(name: str) -> None:
    """Count one trace of the function ``name``; call it from inside the traced function."""
    TRACES[name] += 1
