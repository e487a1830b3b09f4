"""Flow: the superposition's components, as the public API and as the simulator reads them."""

import jax
import jax.numpy as jnp
import numpy as np

import aerodiff as ad
from aerodiff.flow.primitives import split


def test_bodies_move_alike_whether_the_flow_terms_are_scalars_or_arrays():
    # A uniform-only flow gives the simulator scalar velocity terms; adding a vortex of zero
    # strength makes them (N,) arrays of the same values. Particles and leaves (which stack
    # the components) must move identically either way.
    wind = ad.Uniform(velocity=[1.5, -0.5, 0.25])
    still = ad.LineVortex(centre=[[5.0, 5.0, 0.0]], strength=[0.0])
    leaves = ad.Leaves.random(n=2, key=jax.random.key(0),
                              region=ad.Box(lo=[-0.5, -0.5, 1.0], hi=[0.5, 0.5, 1.5]))
    dust = ad.Particles(np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 1.5]]), mass=1e-3, drag=2e-3)
    runs = []
    for flow in (ad.Flow(wind=wind), ad.Flow(wind=wind, still=still)):
        X = split(jnp.zeros((4, 3), jnp.float32))
        shapes = [jnp.shape(c) for c in flow.velocity_terms(X, 0.0)]
        scene = ad.Scene(flow=flow, bodies={"leaves": leaves, "dust": dust})
        traj = ad.simulate(scene, t1=0.2, dt=1 / 100, save_every=5, substeps=4)
        runs.append((shapes, traj))
    (scalar_shapes, a), (array_shapes, b) = runs
    assert scalar_shapes == [(), (), ()] and array_shapes[:2] == [(4,), (4,)]
    for group in ("leaves", "dust"):
        np.testing.assert_allclose(a[group].positions, b[group].positions, rtol=0, atol=1e-6)
        assert float(np.ptp(np.asarray(a[group].positions)[..., 0])) > 0.01  # they moved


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
