"""aerodiff.plot.animate: GIFs and MP4s with the frames asked for."""

import sys

import numpy as np
import pytest
from matplotlib.colors import to_rgb

import aerodiff as ad
from aerodiff import plot


def test_animate_writes_a_gif_with_the_frames_asked_for(sim, tmp_path, capsys):
    from PIL import Image

    _, traj = sim
    path = plot.animate(traj, "leaves", tmp_path / "leaves.gif", frames=9, fps=12,
                        size=(3, 2), dpi=50, scale=3.0)
    assert path == tmp_path / "leaves.gif"
    with Image.open(path) as gif:
        assert gif.n_frames == 9
        assert gif.size == (150, 100)
        assert abs(gif.info["duration"] - 1000 / 12) <= 10  # GIF keeps centiseconds
        gif.seek(4)
        assert np.asarray(gif.convert("RGB"), float).std() > 10  # not blank
    assert "9/9 frames" in capsys.readouterr().err
    # every saved frame, particles as dots in a side view, quietly
    path = plot.animate(traj, "dust", tmp_path / "dust.gif", size=(3, 2), dpi=40,
                        projection="xz", progress=False)
    with Image.open(path) as gif:
        assert gif.n_frames == traj.times.shape[0]
    assert capsys.readouterr().err == ""


def test_animate_mp4_needs_ffmpeg(sim, tmp_path, monkeypatch):
    _, traj = sim
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        plot.animate(traj, "dust", tmp_path / "dust.avi")
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "imageio_ffmpeg", None)  # as if not installed
        with pytest.raises(RuntimeError, match="pip install imageio-ffmpeg"):
            plot.animate(traj, "dust", tmp_path / "dust.mp4")
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    path = plot.animate(traj, "dust", tmp_path / "dust.mp4", frames=7, size=(2.05, 1.5),
                        dpi=50, projection="xy", progress=False)
    frames, _ = ffmpeg.count_frames_and_secs(str(path))
    assert frames == 7


def test_animate_shows_the_outcome_cropped_to_the_action_at_960_px(sim, tmp_path):
    """Two particles, one of them inside a Keyframe's sphere at the end: a blue and an
    orange body in every frame, a legend, the limits round the bodies and the target."""
    from PIL import Image

    from aerodiff.plot import animation
    from aerodiff.plot._outcomes import MET_COLOUR, UNMET_COLOUR

    _, traj = sim
    end = np.asarray(traj["dust"].centroids)[-1]
    goal = ad.Keyframe("dust", time=0.25, region=ad.Sphere(end[0], 0.02), name="goal")
    path = plot.animate(traj, "dust", tmp_path / "dust.gif", frames=2, size=(12, 5), dpi=80,
                        projection="xz", targets=[goal], progress=False)
    with Image.open(path) as gif:
        assert gif.size == (960, 400)
        rgb = np.asarray(gif.convert("RGB"), float).reshape(-1, 3)
    for colour in (MET_COLOUR, UNMET_COLOUR):
        want = 255 * np.asarray(to_rgb(colour))
        assert np.min(np.abs(rgb - want).max(-1)) < 25  # both colours drawn
    # the legend and the crop, from the figure the frames are drawn on
    shots = animation._shots(traj, "dust", 2, None)
    _, ax = animation._figure(shots, "xz", (12, 5), 80, 0.0, [goal], True)
    outcome = animation.body_outcome([goal], traj, "dust")
    drawer = animation._Drawer(ax, shots, "xz", "dust", "k", None, 1.0, True, outcome)
    drawer.legend(1.0)
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts[:2] == ["met (goal) 1 / 2", "not met (goal) 1 / 2"]
    assert "goal at t = 0.25 s" in texts
    c = np.asarray(traj["dust"].centroids).reshape(-1, 3)
    (x0, x1), (z0, z1) = ax.get_xlim(), ax.get_ylim()
    assert x0 < c[:, 0].min() and c[:, 0].max() < x1 and z0 < c[:, 2].min() < c[:, 2].max() < z1
    assert (x1 - x0) < 4 * np.ptp(c[:, 0]) + 1.0  # cropped to the action, not the scene


def test_animate_draws_leaves_at_least_min_leaf_px_across(sim):
    from aerodiff.plot import animation

    _, traj = sim
    shots = animation._shots(traj, "leaves", 2, None)
    _, ax = animation._figure(shots, "xz", (12, 5), 80, 0.0, None, True)
    ax.set_xlim(-50.0, 50.0)  # a wide view: leaves of a few cm are under 4 pixels
    scale = animation._leaf_scale(ax, shots, "xz", 1.0, 4.0)
    ax.set_xlim(-100.0, 100.0)  # twice as wide: enlarged twice as much, to the same 4 px
    assert scale > 1.0 and animation._leaf_scale(ax, shots, "xz", 1.0, 4.0) == pytest.approx(
        2 * scale)
    assert animation._leaf_scale(ax, shots, "xz", 1.0, 8.0) == pytest.approx(4 * scale)
    ax.set_xlim(-0.5, 0.5)  # close up: true size
    assert animation._leaf_scale(ax, shots, "xz", 1.0, 4.0) == 1.0
