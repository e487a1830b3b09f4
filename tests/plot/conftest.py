"""A small simulation shared by the plot tests (compiled once for the package)."""

import jax
import matplotlib
import numpy as np
import pytest

import aerodiff as ad

matplotlib.use("Agg")


@pytest.fixture(scope="package")
def sim():
    """3 leaves and 2 particles blown about for 0.25 s: 6 saved frames."""
    flow = ad.Flow(wind=ad.Uniform([1.5, 0.0, 0.0]),
                   cyclone=ad.LineVortex([[0.5, 0.0, 0.0]], strength=3.0))
    leaves = ad.Leaves.random(3, jax.random.key(0), ad.Box([-0.3, -0.2, 0.3], [0.3, 0.2, 0.6]))
    dust = ad.Particles(positions=np.array([[0.0, 0.0, 0.5], [0.1, 0.1, 0.6]]), mass=1e-3,
                        drag=2e-3)
    scene = ad.Scene(flow=flow, bodies={"leaves": leaves, "dust": dust},
                     ground=ad.Ground(height=0.0))
    dt = 1 / 240
    traj = ad.simulate(scene, t1=0.25, dt=dt, save_every=12,
                       substeps=ad.scenes.stable_substeps(scene, dt))
    assert traj.times.shape == (6,)
    return scene, traj
