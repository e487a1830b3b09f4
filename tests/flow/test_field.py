"""Flow: the superposition's components, as the public API and as the simulator reads them."""

import jax.numpy as jnp
import numpy as np

import aerodiff as ad
from aerodiff.flow.primitives import split


def _flow():
    return ad.Flow(
        wind=ad.Uniform(velocity=[1.5, -0.5, 0.25]),
        cyclone=ad.SpiralVortex(centre=[[0.3, -0.2, 0.0]], strength=[2.0],
                                source_strength=[-1.0], core_radius=0.2),
        sphere=ad.PointDoublet.sphere(centre=[1.0, 1.0, 1.0], radius=0.3,
                                      velocity=[1.5, -0.5, 0.25]),
    )


def test_velocity_terms_broadcast_to_the_velocity():
    x = jnp.asarray(np.random.default_rng(0).uniform(-2, 2, (50, 3)), jnp.float32)
    flow = _flow()
    X = split(x)
    terms = flow.velocity_terms(X, 0.0)
    full = flow.velocity_components(X, 0.0)
    assert all(c.shape == (50,) for c in full)
    for t, f in zip(terms, full, strict=True):
        np.testing.assert_array_equal(jnp.broadcast_to(t, f.shape), f)
    np.testing.assert_allclose(jnp.stack(full, -1), flow.velocity(x), rtol=0, atol=0)


def test_uniform_and_vertical_lines_give_scalars_where_the_field_is_the_same_everywhere():
    X = split(jnp.zeros((7, 3), jnp.float32))
    wind = ad.Uniform(velocity=[1.0, 2.0, 3.0])
    assert [jnp.shape(c) for c in wind.velocity_terms(X, 0.0)] == [(), (), ()]
    assert [c.shape for c in wind.velocity_components(X, 0.0)] == [(7,)] * 3
    line = ad.LineVortex(centre=[[0.0, 1.0, 0.0]], strength=[1.0])  # vertical: no axial part
    u, v, w = line.velocity_terms(X, 0.0)
    assert u.shape == v.shape == (7,) and jnp.shape(w) == () and float(w) == 0.0
    empty_z = ad.Flow(wind=wind, line=line).velocity_terms(X, 0.0)[2]
    assert jnp.shape(empty_z) == () and float(empty_z) == 3.0
