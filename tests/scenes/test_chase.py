"""The chase: a bin on a rig chases leaves along the ground and inhales them (figs 5-7)."""

import numpy as np
import pytest

import aerodiff as ad
from aerodiff import io as scene_io
from aerodiff import scenes


@pytest.fixture(scope="module")
def small():
    return scenes.problem("chase", small=True, body="particles")


def test_the_rig_carries_the_bin_s_flow_and_mouth(small):
    """Where the rig is, the bin's flow is: right above the mouth the sinks pull straight
    down into it, at every keyframe of the path (the cyclone, updraft and sink ride along)."""
    scene = small.scene
    rig = scene.rigs["cart"]
    assert set(rig.carries) == {"flow.updraft", "flow.cyclone", "flow.inhale"}
    for t, x in zip(scenes.CHASE_TIMES, scenes.CHASE_PATH, strict=True):
        above = np.asarray(x) + [0.0, 0.0, 1.0]
        v = np.asarray(scene.wind.velocity(above, t)) - [1.5, 0.0, 0.0]  # less the wind
        assert v[2] < -1.0 and np.hypot(v[0], v[1]) < 0.05 * abs(v[2])
    goal = small.targets[0]
    assert goal.rig == "cart"
    np.testing.assert_allclose(goal.mouth(scene.rigs).centre, [7.5, 0.0, 0.9], atol=1e-5)


def test_the_rough_design_inhales_some_but_not_most(small):
    traj = ad.simulate(small.scene, **small.settings.simulate_kwargs())
    caught = int(np.sum(np.asarray(small.targets[0].met(traj))))
    n = small.scene.bodies["leaves"].count
    assert 0 < caught < 0.8 * n  # measured: 16 of 30
    # the rig's path is saved with the frames: 2.5 m/s along +x
    np.testing.assert_allclose(np.asarray(traj.rigs["cart"].positions[-1]), [7.5, 0.0, 0.0],
                               atol=1e-5)


def test_the_problem_frees_the_path_timing_and_the_sink_schedule(small):
    assert set(small.free.names) == {
        "rigs.cart.position.times", "rigs.cart.position", "flow.cyclone.source_strength",
        "flow.inhale.strength", "flow.updraft.velocity"}
    loaded = scene_io.loads(scene_io.dumps(small))
    assert loaded == small
