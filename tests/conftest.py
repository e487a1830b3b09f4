"""Shared test set-up: float32 by default, float64 on request, strict rank promotion, and one
compilation cache for the session.

The suite runs in several processes (two pytest workers, a kernel per notebook, the command
line and another instruction set in subprocesses) that compile many of the same programs:
one persistent JAX cache, new for each session (so a run starts cold, as CI does), lets a
program compiled in one process be loaded in another. Its key holds the XLA flags, so a
process compiled for another instruction set compiles its own.
"""

import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
_CACHE_MADE_HERE = None
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:  # the first process of the session
    _CACHE_MADE_HERE = tempfile.mkdtemp(prefix="aerodiff-tests-jax-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE_MADE_HERE
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax  # noqa: E402 (after the environment it reads)
import pytest  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture
def x64():
    """Run a test in float64 (gradient checks against finite differences)."""
    with jax.enable_x64(True):
        yield


def pytest_sessionfinish(session, exitstatus):
    """The process that made the session's compilation cache removes it (the workers end
    first)."""
    if _CACHE_MADE_HERE is not None:
        shutil.rmtree(_CACHE_MADE_HERE, ignore_errors=True)
