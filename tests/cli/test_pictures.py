"""The command line's pictures draw a scene's obstacles (as solid grey sections), beside
its targets."""

import numpy as np

import aerodiff as ad
from aerodiff.cli import _pictures


def test_the_animation_draws_the_scene_s_obstacles(tmp_path, monkeypatch):
    bin_ = ad.Bin(centre=[0.0, 0.0, 0.0], radius=0.3, height=0.9)
    scene = ad.Scene(ad.Flow(wind=ad.Uniform(velocity=[1.0, 0.0, 0.0])),
                     {"dust": ad.Particles(np.array([[-1.0, 0.0, 1.5], [-1.2, 0.0, 1.2]]))},
                     obstacles={"bin": bin_})
    traj = ad.simulate(scene, 0.1, 0.0025, save_every=20)
    drawn = {}
    monkeypatch.setattr(_pictures.plot, "animate",
                        lambda *a, targets=None, **k: drawn.setdefault("targets", targets))
    _pictures.write_animation(tmp_path / "a.gif", traj, scene, [], small=True)
    assert drawn["targets"] == [bin_]
