"""Reparametrisations: from_value is the preimage of to_value, exact at the initial value."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aerodiff.design.reparam import (
    IncreasingTimes,
    Logistic,
    Softplus,
    Unbounded,
    reparam_for,
)

P0 = jnp.array([-2.0, 0.5, 3.0])
INSIDE = jnp.array([-1.0, 2.5, 3.5])  # other values inside every bound below


def _cases():
    s = jnp.array([2.0, 0.5, 3.0])
    lo, hi = jnp.full(3, -4.0), jnp.full(3, 6.0)
    yield "unbounded", Unbounded(P0, s)
    yield "lower", Softplus(P0, s, lo, None)
    yield "upper", Softplus(P0, s, None, hi)
    yield "logistic", Logistic(P0, s, lo, hi)
    gaps = jnp.array([2.5, 2.5, 2.5])
    g = jnp.asarray(1e-3)
    for name, t_lo, t_hi in (("times", None, None), ("times-lower", -4.0, None),
                             ("times-upper", None, 6.0), ("times-both", -4.0, 6.0)):
        t_lo = None if t_lo is None else jnp.asarray(t_lo)
        t_hi = None if t_hi is None else jnp.asarray(t_hi)
        yield name, IncreasingTimes(P0, gaps, t_lo, t_hi, g)


@pytest.mark.parametrize("reparam", [pytest.param(r, id=n) for n, r in _cases()])
def test_from_value_is_the_preimage(reparam):
    np.testing.assert_array_equal(np.asarray(reparam.to_value(reparam.y0)), np.asarray(P0))
    np.testing.assert_array_equal(np.asarray(reparam.from_value(P0)), np.asarray(reparam.y0))
    y = reparam.from_value(INSIDE)
    assert np.all(np.isfinite(np.asarray(y)))
    np.testing.assert_allclose(np.asarray(reparam.to_value(y)), np.asarray(INSIDE), rtol=1e-5,
                               atol=1e-5)
    # and the other way round, from any y
    y = reparam.y0 + jnp.array([0.7, -1.3, 2.1])
    np.testing.assert_allclose(np.asarray(reparam.from_value(reparam.to_value(y))),
                               np.asarray(y), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(("bound", "kind"), [
    (None, Unbounded), ((-4.0, None), Softplus), ((None, 6.0), Softplus),
    ((-4.0, 6.0), Logistic), ((-np.inf, np.inf), Unbounded),
])
def test_bounds_choose_the_reparametrisation(bound, kind):
    p = reparam_for("flow.g.strength", "strength", P0, False, bound, None)
    assert type(p) is kind
    assert type(reparam_for("flow.g.strength.times", "strength", P0, True, bound, None)) \
        is IncreasingTimes


def test_bounds_hold_far_out():
    for _, reparam in _cases():
        for big in (-80.0, 80.0):
            p = np.asarray(reparam.to_value(reparam.y0 + big))
            assert np.all(np.isfinite(p))
            if reparam.lo is not None:
                assert np.all(p >= np.asarray(reparam.lo))
            if reparam.hi is not None:
                assert np.all(p <= np.asarray(reparam.hi))
            if isinstance(reparam, IncreasingTimes):
                assert np.all(np.diff(p) > 0)


def test_the_maps_are_differentiable():
    for _, reparam in _cases():
        g = jax.grad(lambda y, r=reparam: jnp.sum(r.to_value(y)))(reparam.y0)
        assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g) != 0)
