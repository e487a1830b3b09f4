"""Progress lines that never cost a user's work.

``aerodiff solve ... | tee log`` and a Ctrl-C kill ``tee`` first: the next line printed
then raises ``BrokenPipeError``, which would end the solve (or the command) before the
design is written. :func:`say` prints a line; once the output is closed it says nothing
more and the work goes on.
"""

from __future__ import annotations

import os
import sys


def say(text: str) -> None:
    """Print ``text`` and flush; when standard output is closed, drop it (and every later
    line) instead of raising."""
    try:
        print(text, flush=True)
    except (BrokenPipeError, ValueError):  # ValueError: printing to a closed file
        # further writes (and Python's own flush at exit) go nowhere
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            sys.stdout = open(os.devnull, "w")  # kept open for the rest of the process
