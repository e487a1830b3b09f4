"""What every picture of the plot package shares: projections, Axes, labels, the ground,
frame selection and limits."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..body.contact import Ground
from ..sim import Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes

PROJECTIONS = {"xz": (0, 2), "xy": (0, 1), "yz": (1, 2), "3d": (0, 1, 2)}
LABELS = ("x (m)", "y (m)", "z (m)")


def check_projection(fn: str, projection: str) -> None:
    if projection not in PROJECTIONS:
        raise ValueError(
            f"{fn}: projection must be one of {sorted(PROJECTIONS)}, got {projection!r}"
        )


def check_trajectory(fn: str, traj) -> None:
    if not isinstance(traj, Trajectory):
        raise TypeError(f"{fn}: traj must be an aerodiff.Trajectory, got {type(traj).__name__}")


def axes_for(fn: str, ax, three_d: bool, figsize=(8, 4)) -> Axes:
    """``ax`` checked, or a new pyplot Axes (3D when asked)."""
    if ax is None:
        import matplotlib.pyplot as plt

        if three_d:
            fig = plt.figure(figsize=(7, 5))
            return fig.add_subplot(projection="3d")
        return plt.subplots(figsize=figsize)[1]
    if three_d and getattr(ax, "name", "") != "3d":
        raise ValueError(f"{fn}: projection='3d' needs a 3D Axes "
                         "(fig.add_subplot(projection='3d'))")
    return ax


def ground_height(ground: float | Ground | None) -> float | None:
    return float(ground.height) if isinstance(ground, Ground) else ground


def draw_ground(ax, ground: float | Ground | None, projection: str, points) -> list:
    """The ground as a line (views showing z) or a plane outline (3D) under ``points``."""
    height = ground_height(ground)
    if height is None:
        return []
    if projection == "3d":
        (lo_x, hi_x), (lo_y, hi_y) = span(points[..., 0]), span(points[..., 1])
        gx = [lo_x, hi_x, hi_x, lo_x, lo_x]
        gy = [lo_y, lo_y, hi_y, hi_y, lo_y]
        return ax.plot(gx, gy, [height] * 5, color="0.45", lw=1.0, label="ground")
    if 2 in PROJECTIONS[projection]:
        return [ax.axhline(height, color="0.45", lw=1.2, label="ground", zorder=1)]
    return []


def label_axes(ax, projection: str) -> None:
    axes_idx = PROJECTIONS[projection]
    ax.set_xlabel(LABELS[axes_idx[0]])
    ax.set_ylabel(LABELS[axes_idx[1]])
    if projection == "3d":
        ax.set_zlabel(LABELS[2])
    else:
        # metres are metres both ways; "datalim" widens the limits to the box, never clips
        ax.set_aspect("equal", adjustable="datalim")


def span(values) -> tuple[float, float]:
    """(min, max) of the finite ``values``; (-1, 1) when there are none."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return -1.0, 1.0
    return float(finite.min()), float(finite.max())


def last_finite(centroids: np.ndarray) -> np.ndarray:
    """(B, 3): each body's last finite centroid (its end point even if the run blew up)."""
    ok = np.all(np.isfinite(centroids), axis=-1)  # (F, B)
    last = np.where(ok.any(0), ok.shape[0] - 1 - np.argmax(ok[::-1], axis=0), 0)
    return centroids[last, np.arange(centroids.shape[1])]


def frame_indices(fn: str, frames, n_frames: int, default: int) -> list[int]:
    """Saved frame indices from a count (spread evenly, first and last included), a
    sequence of indices (negative from the end) or None (``default`` frames)."""
    if frames is None:
        frames = min(default, n_frames)
    if isinstance(frames, int | np.integer):
        if frames < 1:
            raise ValueError(f"{fn}: frames must be a positive count, got {frames}")
        return sorted(set(np.round(np.linspace(0, n_frames - 1, int(frames))).astype(int)))
    out = []
    for f in frames:
        f = int(f)
        if not -n_frames <= f < n_frames:
            raise ValueError(f"{fn}: frame {f} out of range for {n_frames} frames")
        out.append(f % n_frames)
    return out


def padded_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) round the finite ``points`` (N, 3), padded by 5 % of the longer side
    (at least 1 cm)."""
    points = points[np.all(np.isfinite(points), axis=-1)]
    lo, hi = points.min(0), points.max(0)
    pad = 0.05 * max(float(np.max(hi - lo)), 0.2)
    return lo - pad, hi + pad


def equal_3d(ax, points: np.ndarray) -> None:
    """Limits around ``points`` (N, 3) with one scale on all three axes."""
    if not np.all(np.isfinite(points), axis=-1).any():
        return
    lo, hi = padded_box(points)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
