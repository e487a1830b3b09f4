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
)
from ._outcomes import MET_COLOUR, UNMET_COLOUR, BodyOutcome, as_items, body_outcome
from .leaf_meshes import LIGHT, add_leaf_collection, leaf_polygons
from .outlines import OBSTACLE_COLOUR, draw_obstacle, regions, rig_paths, rigs_of

_MOUTH_COLOUR = "tab:purple"  # a capture's, as plot.regions draws it


def animate(traj: Trajectory, group: str, path, *, fps: float = 24, frames=None,
            size=(6, 4), dpi: int = 100, projection: str = "3d", progress: bool = True,
            triangles=None, scale: float = 1.0, trail: bool = True, targets=None,
            ground: float | Ground | None = 0.0, color="tab:orange",
            light=LIGHT, flow=None, min_leaf_px: float = 4.0,
            legend: bool = True) -> pathlib.Path:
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
        targets: targets and/or regions to draw (see :func:`regions`: a bin's mouth and
            sketch, light keep-out zones, keyframe regions); with a target of the group (its
            first Capture, else Keyframe or Path) the bodies that meet it by the end are
            drawn blue and the others orange, counted in the legend ("caught 96 / 100").
        ground: as for :func:`trajectories`.
        color: the bodies' colour when no target colours them.
        flow: a :class:`~aerodiff.Flow` whose primitives to draw as glyphs (2D views).
        min_leaf_px: leaves smaller than this many pixels across are drawn enlarged about
            their centres until they are (the legend says by how much); 0 for true size.
        legend: draw a legend (bodies, targets, ground).

    2D views show the action: the limits hold most of the bodies' centroids (the 0.5 % that
    fly furthest along each axis may leave the picture) and the targets, with a margin,
    widened to fill the figure at one scale.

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
    still, moving = _split_moving(targets)
    fig, ax = _figure(shots, projection, size, dpi, ground, still, legend, traj, moving)
    outcome = body_outcome(targets, traj, group)
    drawer = _Drawer(ax, shots, projection, group, color, light,
                     _leaf_scale(ax, shots, projection, scale, min_leaf_px), trail, outcome,
                     moving, rigs_of(traj))
    if legend:
        drawer.legend(drawer.scale)
    if projection != "3d":
        if flow is not None:
            from .glyphs import glyphs_beneath

            glyphs_beneath(ax, flow, projection, _view_box(ax, projection), float(shots.times[0]),
                    pad=-0.02)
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


def _split_moving(targets) -> tuple[list, dict]:
    """The targets and still obstacles (drawn once), and what moves, drawn at every
    frame's time, by name: obstacles on a Track or a rig, and captures whose mouth rides on
    a rig (the chasing bin)."""
    from ..design import Capture
    from ..obstacles import AbstractObstacle

    named = targets.items() if isinstance(targets, dict) else \
        ((None, item) for item in as_items(targets))
    still, moving = [], {}
    for name, item in named:
        if isinstance(item, AbstractObstacle) and item.moves:
            moving[name or type(getattr(item, "obstacle", item)).__name__] = item
        elif isinstance(item, Capture) and item.rig is not None:
            moving[name or f"{item.name or 'mouth'} (bin)"] = item
        else:
            still.append(item)
    return still, moving


def _draw_moving(ax, item, projection: str, t: float, rigs: dict, gid: str) -> list:
    """An obstacle or a rigged capture where it is at time ``t`` s; the artists drawn."""
    from ..design import Capture
    from ..rigs import Rig

    if not isinstance(item, Capture):
        return draw_obstacle(ax, item, projection, gid, OBSTACLE_COLOUR, 0.6, "_nolegend_",
                             t=t)
    # the rigs frozen at t: the capture's mouth is drawn where its rig is now
    now = {name: Rig(position=rig.pose(t)[0], heading=rig.pose(t)[1])
           for name, rig in rigs.items()}
    before = set(ax.get_children())
    regions([item], ax, projection=projection, labels=False, rigs=now)
    drawn = [a for a in ax.get_children() if a not in before]
    for a in drawn:
        a.set_label("_nolegend_")
    return drawn


def _figure(shots: _Shots, projection: str, size, dpi: int, ground, targets, legend: bool,
            traj: Trajectory | None = None, moving=None):
    """A pyplot-free figure of ``size`` (inches, even pixels) with fixed limits round the
    action (:func:`_action_box`), the ground, the targets and the rigs' paths; a 2D view's
    Axes placed with fixed margins (inches: the labels, the title, the legend's column on
    the right)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w_px, h_px = (2 * max(1, round(v * dpi / 2)) for v in size)
    fig = Figure(figsize=(w_px / dpi, h_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    if projection == "3d":
        ax = fig.add_subplot(projection="3d")
    else:
        w, h = w_px / dpi, h_px / dpi
        left, bottom, top = min(0.7, 0.15 * w), min(0.5, 0.15 * h), min(0.4, 0.12 * h)
        right = min(2.3, 0.35 * w) if legend else min(0.2, 0.05 * w)
        ax = fig.add_axes((left / w, bottom / h, 1 - (left + right) / w,
                           1 - (bottom + top) / h))
    draw_ground(ax, ground, projection, shots.everything)
    rigs = {} if traj is None else rigs_of(traj)
    if targets:
        regions(targets, ax, projection=projection, labels=projection != "3d", rigs=rigs)
    if traj is not None:
        rig_paths(traj, ax, projection)
    from ..obstacles import AbstractObstacle

    for name, item in (moving or {}).items():  # drawn frame by frame; the legend's entry once
        solid = isinstance(item, AbstractObstacle)
        ax.plot(*([] for _ in range(3 if projection == "3d" else 2)), ls="" if solid else "-",
                marker="s" if solid else "", lw=2.2, alpha=0.6 if solid else 1.0,
                color=OBSTACLE_COLOUR if solid else _MOUTH_COLOUR,
                label=f"{name} (obstacle, moving)" if solid else f"{name} (moving)")
    label_axes(ax, projection)
    framed = list(targets or []) + [m for m in (moving or {}).values()
                                    if getattr(m, "rig", None) is None]
    # the rigs' paths and what rides on them (a rigged capture: its mouth on the path)
    rigged = [np.asarray(p.positions, float) + np.array([0.0, 0.0, 1.0]) * k
              for p in (traj.rigs.values() if traj is not None else ()) for k in (0, 1)]
    if projection == "3d":
        equal_3d(ax, shots.everything)
    else:
        _restore_limits(ax, projection, shots, framed, rigged)
    return fig, ax


def _action_box(shots: _Shots, targets, extra=()) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) m: where the action is: the 0.5-99.5 percentiles of the centroids
    along each axis, every target's region and the ``extra`` points ((n, 3) arrays: the
    rigs' paths), padded by 8 % of the longer side."""
    c = shots.centroids.reshape(-1, 3)
    c = c[np.all(np.isfinite(c), axis=-1)]
    if c.size == 0:
        c = shots.everything[np.all(np.isfinite(shots.everything), axis=-1)]
    if c.size == 0:
        return -np.ones(3), np.ones(3)
    lo, hi = np.percentile(c, 0.5, axis=0), np.percentile(c, 99.5, axis=0)
    for t_lo, t_hi in _target_boxes(targets):
        lo, hi = np.minimum(lo, t_lo), np.maximum(hi, t_hi)
    for points in extra:
        lo, hi = np.minimum(lo, points.min(0)), np.maximum(hi, points.max(0))
    pad = 0.08 * max(float(np.max(hi - lo)), 0.2)
    return lo - pad, hi + pad


def _target_boxes(targets) -> list[tuple[np.ndarray, np.ndarray]]:
    """(lo, hi) (3,) boxes round each target's region (a Path's key points)."""
    from ..design import Path
    from ..geometry import Box
    from ..obstacles import AbstractObstacle

    boxes = []
    for item in as_items(targets):
        if isinstance(item, Path):
            p = np.asarray(item.points, float)
            boxes.append((p.min(0) - item.tolerance, p.max(0) + item.tolerance))
            continue
        if isinstance(item, AbstractObstacle):
            extent = item.extent()  # None for a plane: it frames nothing
            if extent is not None:
                boxes.append(extent)
            continue
        region = getattr(item, "region", item)
        if isinstance(region, Box):
            boxes.append((np.asarray(region.lo, float), np.asarray(region.hi, float)))
        elif hasattr(region, "centre"):
            c = np.asarray(region.centre, float)
            r = float(getattr(region, "radius", getattr(region, "tolerance", 0.0)))
            boxes.append((c - r, c + r))
    return boxes


def _restore_limits(ax, projection: str, shots: _Shots, targets, extra=()) -> None:
    """The action's box in view, widened along one axis to the Axes' shape (one scale)."""
    i, j = PROJECTIONS[projection]
    lo, hi = _action_box(shots, targets, extra)
    (x0, x1), (y0, y1) = (lo[i], hi[i]), (lo[j], hi[j])
    bbox = ax.get_position()
    fig_w, fig_h = ax.figure.get_size_inches()
    box_ratio = (bbox.height * fig_h) / max(bbox.width * fig_w, 1e-9)  # height / width
    if (y1 - y0) / (x1 - x0) < box_ratio:  # too wide: more height
        grow = 0.5 * (box_ratio * (x1 - x0) - (y1 - y0))
        y0, y1 = y0 - grow, y1 + grow
    else:
        grow = 0.5 * ((y1 - y0) / box_ratio - (x1 - x0))
        x0, x1 = x0 - grow, x1 + grow
    ax.set_xlim(float(x0), float(x1))
    ax.set_ylim(float(y0), float(y1))
    ax.set_aspect("equal", adjustable="box")  # the limits stay fixed over the frames


def _view_box(ax, projection: str) -> np.ndarray:
    """The view's corners as points (2, 1, 3) (for the glyphs' extent)."""
    i, j = PROJECTIONS[projection]
    box = np.zeros((2, 1, 3))
    box[:, 0, i], box[:, 0, j] = ax.get_xlim(), ax.get_ylim()
    return box


def _leaf_scale(ax, shots: _Shots, projection: str, scale: float, min_px: float) -> float:
    """``scale``, raised so that a leaf of median size is ``min_px`` pixels across."""
    if shots.triangles is None or projection == "3d" or min_px <= 0:
        return scale
    pos = shots.positions[0]
    ok = np.all(np.isfinite(pos), axis=(-1, -2))
    if not ok.any():
        return scale
    pos = pos[ok]
    across = 2.0 * float(np.median(np.linalg.norm(pos - pos.mean(1, keepdims=True),
                                                  axis=-1).max(-1)))
    x0, x1 = ax.get_xlim()
    px_per_m = ax.get_position().width * ax.figure.get_size_inches()[0] * ax.figure.dpi / (
        x1 - x0)
    px = scale * across * px_per_m
    return scale if px >= min_px or across <= 0 else scale * min_px / px


class _Drawer:
    """Draws frame n of the shots: the bodies (in their outcome's colours when there is
    one), their trails so far and the title."""

    def __init__(self, ax, shots: _Shots, projection: str, group: str, color, light,
                 scale: float, trail: bool, outcome: BodyOutcome | None = None,
                 moving: dict | None = None, rigs: dict | None = None):
        from matplotlib.colors import to_rgba

        self.ax, self.shots, self.projection, self.group = ax, shots, projection, group
        self.color, self.light, self.scale = color, light, scale
        self.outcome = outcome
        self.moving, self.rigs = dict(moving or {}), dict(rigs or {})
        n_bodies = shots.centroids.shape[1]
        if outcome is None:
            self.rgbs = np.tile(np.asarray(to_rgba(color)), (n_bodies, 1))
        else:
            self.rgbs = np.array([to_rgba(c) for c in outcome.colours()])
        self.idx = PROJECTIONS[projection]
        n = len(shots.times)
        self.title = ax.set_title(f"{group}: t = {shots.times[-1]:.3f} s  ({n}/{n})")
        if projection == "3d":
            ax.figure.tight_layout()  # after the title: room for it (2D: fixed margins)
        self.trails = ([ax.plot(*([] for _ in self.idx), lw=0.6, alpha=0.6,
                                color=0.55 * self.rgbs[b, :3] + 0.45)[0]
                        for b in range(n_bodies)] if trail else [])
        self.drawn: list = []

    def __len__(self) -> int:
        return len(self.shots.times)

    def legend(self, scale: float) -> None:
        """The bodies (with the outcome's counts; leaves enlarged to ``scale`` said so), the
        targets, the ground, outside the Axes on the right."""
        from matplotlib.lines import Line2D

        kind = "leaves" if self.shots.triangles is not None else "particles"
        enlarged = f", drawn {scale:.2g}x size" if scale > 1.0 + 1e-6 else ""
        if self.outcome is None:
            bodies = [Line2D([], [], ls="", marker="s", color=self.color,
                             label=f"{self.group} ({kind}{enlarged})")]
        else:
            met, unmet = self.outcome.labels()
            bodies = [Line2D([], [], ls="", marker="s", color=MET_COLOUR, label=met),
                      Line2D([], [], ls="", marker="s", color=UNMET_COLOUR, label=unmet)]
            if enlarged:
                bodies.append(Line2D([], [], ls="", label=f"({kind}{enlarged})"))
        handles, labels = self.ax.get_legend_handles_labels()
        seen = {h.get_label() for h in bodies}
        others = []
        for h, label in zip(handles, labels, strict=True):
            if label not in seen:
                seen.add(label)
                others.append(h)
        title = None if self.outcome is None else f"by t = {self.shots.times[-1]:g} s:"
        self.ax.legend(handles=bodies + others, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                       fontsize="small", framealpha=0.9, borderaxespad=0.0, title=title,
                       title_fontsize="small", alignment="left")

    def __call__(self, n: int) -> None:
        for artist in self.drawn:
            artist.remove()
        self.drawn.clear()
        s = self.shots
        for k, item in enumerate(self.moving.values()):
            self.drawn += _draw_moving(self.ax, item, self.projection, float(s.times[n]),
                                       self.rigs, f"frame:{n}:obstacle:{k}")
        groups = self._colour_groups()
        if s.triangles is not None:
            for k, (members, rgb) in enumerate(groups):
                verts, face = leaf_polygons(s.positions[n][members], s.triangles, rgb,
                                            light=self.light, scale=self.scale)
                if len(verts):
                    self.drawn.append(add_leaf_collection(
                        self.ax, verts, face, self.projection,
                        f"frame:{n}" if k == 0 else f"frame:{n}:{k}", 0.75 * rgb))
        else:
            self.drawn.append(self.ax.scatter(*(s.positions[n][:, i] for i in self.idx), s=18,
                                              color=self.rgbs, zorder=4, gid=f"frame:{n}"))
        for b, line in enumerate(self.trails):
            seg = s.centroids[: n + 1, b]
            if self.projection == "3d":
                line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
            else:
                line.set_data(seg[:, self.idx[0]], seg[:, self.idx[1]])
        # the frame number makes every frame differ: GIF writers merge identical frames
        self.title.set_text(f"{self.group}: t = {s.times[n]:.3f} s  ({n + 1}/{len(self)})")

    def _colour_groups(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(body mask (B,), rgba (4,)) per colour drawn."""
        colours, inverse = np.unique(self.rgbs, axis=0, return_inverse=True)
        return [(inverse.reshape(-1) == k, colours[k]) for k in range(len(colours))]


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
