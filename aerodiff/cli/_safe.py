"""Writing a solved design so that no Ctrl-C or closed pipe loses it.

The files that hold the design (the solved scene file and the report) are written first,
with Ctrl-C held back until each is whole; the pictures, the animation and the export come
after, and an interrupt there costs only them.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator

EXIT_INTERRUPTED = 130  # the shell's status for a command ended by Ctrl-C (128 + SIGINT)


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) back until the block has finished, then raise KeyboardInterrupt:
    a half-written design file is worse than an exit a moment later. Outside the main thread
    (where Python takes no signal handlers) the block just runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def write_whole(write: Callable[[], object]) -> bool:
    """Run ``write`` (the files that hold a design) to its end whatever Ctrl-C does: with
    interrupts held, and again if one came just before they were held. Returns whether the
    user interrupted (the caller stops after the design files)."""
    interrupted = False
    while True:
        finished = False
        try:
            with interrupts_held():
                write()
                finished = True
        except KeyboardInterrupt:
            interrupted = True
            if finished:
                return True
            continue  # it came before the writing began: write now, interrupts held
        return interrupted


def write_optional(steps: list[tuple[str, Callable[[], object]]],
                   warn: Callable[[str], None]) -> tuple[list[str], bool]:
    """Run the writers ``(name, write)`` in order; a writer that fails warns and costs none
    of the others, and Ctrl-C skips the rest. Returns the names written and whether the
    user interrupted."""
    done = []
    for k, (name, write) in enumerate(steps):
        try:
            write()
        except KeyboardInterrupt:
            skipped = ", ".join(n for n, _ in steps[k:])
            warn(f"interrupted: not written: {skipped}")
            return done, True
        except Exception as e:  # a picture must never cost the solved design and its report
            warn(f"{name} not written: {e!r}")
            continue
        done.append(name)
    return done, False


def warner(command: str) -> Callable[[str], None]:
    """A function that prints ``aerodiff <command>: warning: ...`` to stderr, and nothing
    once stderr is closed."""
    def warn(text: str) -> None:
        try:
            print(f"aerodiff {command}: warning: {text}", file=sys.stderr, flush=True)
        except (BrokenPipeError, ValueError):
            pass

    return warn
