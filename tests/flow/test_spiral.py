"""SpiralVortex is exactly a LineVortex plus a LineSource on the same lines."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad


@pytest.mark.parametrize("axis", [None, [0.3, -0.2, 0.9], "per-line"])
@pytest.mark.parametrize("profile", ["compact", "lamb_oseen", "softened"])
def test_spiral_is_vortex_plus_source(axis, profile):
    rng = np.random.default_rng(3)
    centre = rng.normal(size=(3, 3))
    if axis == "per-line":
        axis = rng.normal(size=(3, 3))
    b, a = rng.normal(size=3), rng.normal(size=3)
    kw = dict(axis=axis, core_radius=0.3, profile=profile)
    spiral = ad.SpiralVortex(centre, strength=b, source_strength=a, **kw)
    pair = ad.Flow(v=ad.LineVortex(centre, b, **kw), s=ad.LineSource(centre, a, **kw))
    x = jnp.asarray(rng.normal(size=(64, 3)) * 1.5, jnp.float32)
    np.testing.assert_allclose(spiral(x), pair.velocity(x), rtol=1e-5, atol=1e-6)
    assert spiral.speed_bound() == pytest.approx(pair.speed_bound(), rel=1e-6)


def test_spiral_potential_and_gradients_are_finite_on_the_axis():
    spiral = ad.SpiralVortex([[0.0, 0.0, 0.0]], strength=2.0, source_strength=-1.0)
    on_axis = jnp.zeros(3)
    assert jnp.all(jnp.isfinite(jax.jacfwd(spiral)(on_axis)))
    grad = jax.grad(lambda s: jnp.sum(s(on_axis + 0.01)))(spiral)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree.leaves(grad))
