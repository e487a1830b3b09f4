"""Shared test set-up: float32 by default, float64 on request, strict rank promotion."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture
def x64():
    """Run a test in float64 (gradient checks against finite differences)."""
    with jax.enable_x64(True):
        yield
