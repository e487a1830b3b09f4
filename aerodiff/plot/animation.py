"""Animations of a body group: frames drawn on one figure and written as a GIF (pillow) or an
MP4 (ffmpeg from ``imageio-ffmpeg``)."""

from __future__ import annotations

import dataclasses
import math
import pathlib
import sys
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from ..body import leaf_triangles
from ..body.contact import Ground
from ..sim import Trajectory
from ..tracks import interpolate
from ._axes import (
    PROJECTIONS,
    check_projection,
    check_trajectory,
    draw_ground,
    equal_3d,
    frame_indices,
    label_axes,
    padded_box,
)
from .leaf_meshes import LIGHT, add_leaf_collection, leaf_polygons
from .outlines import regions


def animate(traj: Trajectory, group: str, path, *, fps: float = 24, frames=None,
            size=(6, 4), dpi: int = 100, projection: str = "3d", progress: bool = True,
            triangles=None, scale: float = 1.0, trail: bool = True, targets=None,
            ground: float | Ground | None = 0.0, color="tab:orange",
            light=LIGHT) -> pathlib.Path:
    """Write an animation of a body group: a GIF (pillow) or an MP4 (ffmpeg).

    Arguments:
        traj: a :class:`~aerodiff.Trajectory`.
        group: the body group; leaves are drawn as shaded triangles, particles as dots.
        path: the file to write, ending in ``.gif`` or ``.mp4``. MP4 needs an ffmpeg: the
            one of the ``imageio-ffmpeg`` package (``pip install imageio-ffmpeg``).
        fps: frames per second of the animation.
        frames: None (every saved frame), a number of frames (the run resampled evenly in
            time, positions interpolated linearly), or a sequence of saved frame indices.
        size: (width, height) in inches; ``dpi``: pixels per inch (MP4 sizes are rounded to
            even pixels).
        projection: ``"3d"`` or a view ``"xz"``, ``"xy"``, ``"yz"``.
        progress: show a progress bar on stderr.
        triangles, scale, light: the leaves' mesh and drawing, as for :func:`leaves`.
        trail: draw each body's path up to the current time.
        targets: targets and/or regions to draw (see :func:`regions`).
        ground: as for :func:`trajectories`.
        color: the bodies' colour.

    Returns:
        The path written (a :class:`pathlib.Path`).
    """
    check_projection("animate", projection)
    check_trajectory("animate", traj)
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"animate: path must end in .gif or .mp4, got {str(path)!r}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"animate: fps must be positive, got {fps!r}")
    exe = _ffmpeg_exe() if suffix == ".mp4" else None
    shots = _shots(traj, group, frames, triangles)
    fig, ax = _figure(shots.everything, projection, size, dpi, ground, targets)
    drawer = _Drawer(ax, shots, projection, group, color, light, scale, trail)
    _write(fig, drawer, path, fps, dpi, exe, progress)
    return path


@dataclasses.dataclass(frozen=True)
class _Shots:
    """What the frames show: times (N,) in s, positions (N, *S, 3) and centroids (N, B, 3)
    in m, the leaves' triangles (None for particles), and every saved position (for the
    limits)."""

    times: np.ndarray
    positions: np.ndarray
    centroids: np.ndarray
    triangles: np.ndarray | None
    everything: np.ndarray


def _shots(traj: Trajectory, group: str, frames, triangles) -> _Shots:
    body = traj[group]
    times = np.asarray(traj.times, float)
    pos = np.asarray(body.positions, float)
    cen = np.asarray(body.centroids, float)
    tris = leaf_triangles(triangles, group, pos.shape[2], "animate") if pos.ndim == 4 else None
    if frames is None or isinstance(frames, Sequence | np.ndarray):
        idx = np.arange(times.shape[0]) if frames is None else np.asarray(
            frame_indices("animate", frames, times.shape[0], 0))
        return _Shots(times[idx], pos[idx], cen[idx], tris, pos.reshape(-1, 3))
    count = int(frames)
    if count < 1:
        raise ValueError(f"animate: frames must be a positive count, got {frames!r}")
    at = np.linspace(times[0], times[-1], count)

    def resample(values):
        return np.asarray(interpolate(jnp.asarray(times), jnp.asarray(values), jnp.asarray(at)),
                          float)

    return _Shots(at, resample(pos), resample(cen), tris, pos.reshape(-1, 3))


def _figure(everything: np.ndarray, projection: str, size, dpi: int, ground, targets):
    """A pyplot-free figure of ``size`` (inches, even pixels) with fixed limits round
    ``everything`` (N, 3), the ground and the targets."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w_px, h_px = (2 * max(1, round(v * dpi / 2)) for v in size)
    fig = Figure(figsize=(w_px / dpi, h_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d") if projection == "3d" else fig.add_subplot()
    draw_ground(ax, ground, projection, everything)
    if targets is not None:
        regions(targets, ax, projection=projection, labels=False)
    label_axes(ax, projection)
    if projection == "3d":
        equal_3d(ax, everything)
    else:
        i, j = PROJECTIONS[projection]
        lo, hi = padded_box(everything)
        ax.set_xlim(float(lo[i]), float(hi[i]))
        ax.set_ylim(float(lo[j]), float(hi[j]))
        ax.set_aspect("equal", adjustable="box")  # the limits stay fixed over the frames
    return fig, ax


class _Drawer:
    """Draws frame n of the shots: the bodies, their trails so far and the title."""

    def __init__(self, ax, shots: _Shots, projection: str, group: str, color, light,
                 scale: float, trail: bool):
        from matplotlib.colors import to_rgba

        self.ax, self.shots, self.projection, self.group = ax, shots, projection, group
        self.color, self.light, self.scale = color, light, scale
        self.rgb = np.asarray(to_rgba(color))
        self.idx = PROJECTIONS[projection]
        n = len(shots.times)
        self.title = ax.set_title(f"{group}: t = {shots.times[-1]:.3f} s  ({n}/{n})")
        ax.figure.tight_layout()  # after the title: room for it
        self.trails = ([ax.plot(*([] for _ in self.idx), color="0.5", lw=0.6)[0]
                        for _ in range(shots.centroids.shape[1])] if trail else [])
        self.drawn: list = []

    def __len__(self) -> int:
        return len(self.shots.times)

    def __call__(self, n: int) -> None:
        for artist in self.drawn:
            artist.remove()
        self.drawn.clear()
        s = self.shots
        if s.triangles is not None:
            verts, face = leaf_polygons(s.positions[n], s.triangles, self.rgb, light=self.light,
                                        scale=self.scale)
            self.drawn.append(add_leaf_collection(self.ax, verts, face, self.projection,
                                                  f"frame:{n}", 0.45 * self.rgb))
        else:
            self.drawn.append(self.ax.scatter(*(s.positions[n][:, i] for i in self.idx), s=8,
                                              color=self.color))
        for b, line in enumerate(self.trails):
            seg = s.centroids[: n + 1, b]
            if self.projection == "3d":
                line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
            else:
                line.set_data(seg[:, self.idx[0]], seg[:, self.idx[1]])
        # the frame number makes every frame differ: GIF writers merge identical frames
        self.title.set_text(f"{self.group}: t = {s.times[n]:.3f} s  ({n + 1}/{len(self)})")


def _ffmpeg_exe() -> str:
    try:
        import imageio_ffmpeg  # pyright: ignore[reportMissingImports]  # the optional extra
    except ImportError:
        raise RuntimeError(
            "animate: writing MP4 needs ffmpeg; pip install imageio-ffmpeg (or "
            "pip install 'aerodiff[video]'), or write a .gif instead"
        ) from None
    return imageio_ffmpeg.get_ffmpeg_exe()


def _write(fig, draw: _Drawer, path: pathlib.Path, fps: float, dpi: int, exe: str | None,
           progress: bool) -> None:
    """Every frame through matplotlib's writer: pillow for a GIF, ffmpeg ``exe`` for MP4."""
    import matplotlib
    from matplotlib.animation import FFMpegWriter, PillowWriter

    # the writers' fps is a frame rate in frames per second, fractions included
    if exe is None:
        writer = PillowWriter(fps=fps)  # pyright: ignore[reportArgumentType]
        context = matplotlib.rc_context()
    else:
        writer = FFMpegWriter(fps=fps, codec="libx264",  # pyright: ignore[reportArgumentType]
                              extra_args=["-pix_fmt", "yuv420p"])
        context = matplotlib.rc_context({"animation.ffmpeg_path": exe})
    bar = _Progress(f"animate {path.name}", len(draw), progress)
    path.parent.mkdir(parents=True, exist_ok=True)
    with context, writer.saving(fig, str(path), dpi):
        for n in range(len(draw)):
            draw(n)
            writer.grab_frame()
            bar.update(n + 1)


class _Progress:
    """A text progress bar on stderr."""

    def __init__(self, label: str, total: int, enabled: bool, width: int = 30):
        self.label, self.total, self.enabled, self.width = label, total, enabled, width

    def update(self, done: int):
        if not self.enabled:
            return
        filled = round(self.width * done / max(self.total, 1))
        bar = "#" * filled + "-" * (self.width - filled)
        end = "\n" if done >= self.total else ""
        sys.stderr.write(f"\r{self.label} [{bar}] {done}/{self.total} frames{end}")
        sys.stderr.flush()
