"""aerodiff.plot.history and before_after: a solve's loss, targets met, and its effect."""

import jax
import numpy as np
import pytest
from matplotlib.figure import Figure

import aerodiff as ad
from aerodiff import plot
from aerodiff.design import Outcome
from tests.plot.pictures import assert_not_blank, by_gid, gids


@pytest.fixture(scope="module")
def design(sim):
    """A DesignResult as solve() makes one, built by hand: a solve costs compile time."""
    scene, traj = sim
    before = jax.tree.map(lambda a: a, traj)
    rows = [{"step": k + 1, "loss": 10.0 ** (1 - k), "best_loss": 10.0 ** (1 - k),
             "met": [m, 0], "finite": True, "seconds": 0.1} for k, m in enumerate([0, 1, 2, 2])]
    report = [{"target": "Capture(dust)", "bodies": "dust", "met": 2, "total": 2,
               "fraction": 1.0},
              {"target": "Keyframe(leaves)", "bodies": "leaves", "met": 0, "total": 3,
               "fraction": 0.0}]
    initial = [dict(r, met=0, fraction=0.0) for r in report]
    return ad.DesignResult(scene=scene, parameters={}, initial_parameters={}, history=rows,
                           report=report, initial_report=initial, holdout_report=None,
                           result=Outcome.max_steps, stats={"iterations": 4},
                           trajectory=traj, initial_trajectory=before)


def test_history_shows_loss_on_a_log_scale_and_targets_met(design):
    fig = Figure()
    ax = fig.add_subplot()
    assert plot.history(design, ax=ax) is ax
    assert ax.get_yscale() == "log"
    (loss,) = by_gid(ax, "loss")
    np.testing.assert_allclose(loss.get_xydata(), [[1, 10], [2, 1], [3, 0.1], [4, 0.01]])
    (twin,) = (a for a in fig.axes if a is not ax)
    (met0,) = by_gid(twin, "met:0")
    (met1,) = by_gid(twin, "met:1")
    np.testing.assert_allclose(met0.get_ydata(), [0, 0.5, 1, 1])
    np.testing.assert_allclose(met1.get_ydata(), [0, 0, 0, 0])
    assert ax.get_title() == "solve: 4 iterations, stopped at the step limit short of the goals"
    assert_not_blank(fig)


def test_before_after_side_by_side_on_one_scale(design):
    mouth = ad.Disk(centre=[1.0, 0.0, 0.2], normal=[0.0, 0.0, 1.0], radius=0.3)
    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    flow = design.scene.flow
    assert plot.before_after(design, "dust", targets=[mouth], ax=axes, flows=(flow, flow)) is fig
    for a in axes:
        assert gids(a, "trajectory:") == {"trajectory:dust:0", "trajectory:dust:1"}
        assert gids(a, "region:") == {"region:0:Disk"}
        assert "glyph:vortex:cyclone:0" in gids(a, "glyph:")
    assert axes[0].get_title() == "before: targets met 0/2"
    assert axes[1].get_title() == "after: targets met 2/2"
    assert axes[0].get_xlim() == axes[1].get_xlim()
    assert axes[0].get_ylim() == axes[1].get_ylim()
    assert_not_blank(fig)
