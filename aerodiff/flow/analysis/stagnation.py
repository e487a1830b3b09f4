"""Saddle stagnation points of the in-plane velocity: where streamlines divide.

Candidates are the local minima of the in-plane speed on a grid; Newton steps on v = 0 (in
float64, so that they converge to the last digits) refine them, and only saddles (det of the
in-plane Jacobian < 0) are kept: the regularised zero at the centre of a source's or a
vortex's core is a stagnation point too, but no streamline divides there.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..field import Flow
from .plane import Extent, PlaneFrame, plane_velocity

# Newton runs on this many candidates at once (padded), so that its compiled code is reused.
MAX_CANDIDATES = 32


def as_float64(tree):
    """Every inexact array of ``tree`` as float64 (call inside ``jax.enable_x64(True)``)."""
    return jax.tree.map(
        lambda a: jnp.asarray(a, jnp.float64) if eqx.is_inexact_array(a) else a, tree)


def grid_minima(speed: np.ndarray, max_count: int = MAX_CANDIDATES):
    """Indices (i, j) of the interior local minima of ``speed`` (nw, nu), lowest first."""
    core = speed[1:-1, 1:-1]
    is_min = np.ones_like(core, bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                is_min &= core <= speed[1 + di:speed.shape[0] - 1 + di,
                                        1 + dj:speed.shape[1] - 1 + dj]
    i, j = np.nonzero(is_min)
    order = np.argsort(core[i, j])[:max_count]
    return i[order] + 1, j[order] + 1


@eqx.filter_jit
def _newton(flow64: Flow, base, e1, e2, t, p, max_step):
    """Twelve Newton steps on the in-plane velocity v(p) = 0 from points p (M, 2) (plane
    coordinates), each step at most ``max_step`` long; returns (p, v(p), dv/dp)."""

    def inplane(q):
        return plane_velocity(flow64, base, e1, e2, q, t)[0]

    f_and_j = jax.vmap(lambda q: (inplane(q), jax.jacfwd(inplane)(q)))

    def body(_, p):
        f, j = f_and_j(p)
        det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
        regular = jnp.abs(det) > 1e-300
        safe = jnp.where(regular, det, 1.0)
        step = -jnp.stack([j[:, 1, 1] * f[:, 0] - j[:, 0, 1] * f[:, 1],
                           j[:, 0, 0] * f[:, 1] - j[:, 1, 0] * f[:, 0]], -1)
        step = jnp.where(regular[:, None], step / safe[:, None], 0.0)
        # far from a root Newton jumps: a step is clipped to a tenth of the picture
        length = jnp.sqrt(jnp.sum(step * step, -1, keepdims=True))
        return p + step * jnp.minimum(1.0, max_step / jnp.maximum(length, 1e-300))

    p = jax.lax.fori_loop(0, 12, body, p)
    f, j = f_and_j(p)
    return p, f, j


def saddles(flow64: Flow, frame: PlaneFrame, t: float, starts, extent: Extent,
            v_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Saddle stagnation points found by Newton steps from ``starts`` (M, 2), M at most
    :data:`MAX_CANDIDATES`: those inside ``extent`` where |v| < 1e-7 ``v_scale``, one of
    each (closer than 1e-5 of the extent's longer side counts as the same).

    Call inside ``jax.enable_x64(True)`` with ``flow64`` from :func:`as_float64`.

    Returns:
        (points (P, 2), the in-plane velocity's Jacobians there (P, 2, 2)), plane coordinates.
    """
    span = max(extent[1] - extent[0], extent[3] - extent[2])
    starts = np.asarray(starts, float).reshape(-1, 2)
    if not starts.size:
        return np.zeros((0, 2)), np.zeros((0, 2, 2))
    m = MAX_CANDIDATES
    padded = np.concatenate([starts, np.repeat(starts[:1], m - len(starts), axis=0)])[:m]
    args = (jnp.asarray(v, jnp.float64)
            for v in (frame.base, frame.e1, frame.e2, t, padded, 0.1 * span))
    p, f, jac = (np.asarray(v, float) for v in _newton(flow64, *args))
    ok = np.all(np.isfinite(f), -1) & (np.linalg.norm(f, axis=-1) < 1e-7 * v_scale)
    ok &= np.linalg.det(jac) < 0
    ok &= (p[:, 0] >= extent[0]) & (p[:, 0] <= extent[1])
    ok &= (p[:, 1] >= extent[2]) & (p[:, 1] <= extent[3])
    kept, jacs = [], []
    for q, j in zip(p[ok], jac[ok], strict=True):
        if all(np.linalg.norm(q - r) > 1e-5 * span for r in kept):
            kept.append(q)
            jacs.append(j)
    return np.asarray(kept).reshape(-1, 2), np.asarray(jacs).reshape(-1, 2, 2)
