"""Shared test set-up: float32 by default, float64 on request, strict rank promotion, and one
compilation cache for the session.

The suite runs in several processes (two pytest workers, a kernel per notebook, the command
line and another instruction set in subprocesses) that compile many of the same programs:
one persistent JAX cache, new for each session (so a run starts cold, as CI does), lets a
program compiled in one process be loaded in another. Its key holds the XLA flags, so a
process compiled for another instruction set compiles its own.
"""

import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:  # the first process of the session
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="aerodiff-tests-jax-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture
def x64():
    """Run a test in float64 (gradient checks against finite differences)."""
    with jax.enable_x64(True):
        yield
