"""Shots fired at obstacles, shared by the crossing tests (`tests/test_obstacles.py`, a few
hundred) and the crossing benchmark (`benchmarks/bench_obstacles.py`, 1,000 per shape and
speed)."""

from __future__ import annotations

import numpy as np


def fire(rng: np.random.Generator, n: int, targets, normals, speeds, spread: float = 1.3
         ) -> tuple[np.ndarray, np.ndarray]:
    """Initial positions (n, 3) m and velocities (n, 3) m/s of ``n`` particles aimed at the
    points ``targets`` (T, 3) m (cycled) along minus their ``normals`` (T or 1, 3, unit;
    cycled): a quarter head-on, the rest tilted by up to ``spread`` rad (grazing), each
    starting 0.1 m before its target along its path, at ``speeds`` m/s (a number, or a
    sequence that is cycled).

    Draws from ``rng`` in a fixed order (the tilts' directions, then their angles), so that
    a seed gives the same shots to every caller."""
    if n < 1:
        raise ValueError(f"fire: n must be at least 1, got {n}")
    targets, normals = np.asarray(targets, float), np.asarray(normals, float)
    if targets.ndim != 2 or targets.shape[1] != 3 or normals.ndim != 2 or \
            normals.shape[1] != 3:
        raise ValueError(f"fire: targets and normals must have shape (T, 3), got "
                         f"{targets.shape} and {normals.shape}")
    speeds = np.atleast_1d(np.asarray(speeds, float))
    k = np.arange(n)
    t, nrm = targets[k % len(targets)], normals[k % len(normals)]
    tilt = rng.normal(size=(n, 3))
    tilt -= np.sum(tilt * nrm, -1, keepdims=True) * nrm
    tilt /= np.linalg.norm(tilt, axis=-1, keepdims=True)
    angle = rng.uniform(0.0, spread, n)
    angle[: n // 4] = 0.0  # a quarter head-on
    d = -np.cos(angle)[:, None] * nrm + np.sin(angle)[:, None] * tilt
    return t - 0.1 * d, speeds[k % len(speeds), None] * d
