"""aerodiff.plot.animate: GIFs and MP4s with the frames asked for."""

import sys

import numpy as np
import pytest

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
