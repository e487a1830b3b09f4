"""Streamlines on a plane: the dividing streamlines through saddles, and streaks from seeds.

Two tracers, because they serve different callers:

- :func:`trace_streamline` follows one streamline as far as it goes (numpy, RK4 on the unit
  tangent of a gridded field, variable length): it stops where the line leaves the picture,
  stalls, turns back, returns to a saddle or closes on itself. :func:`stagnation_lines`
  traces the separatrices with it, for :func:`aerodiff.plot.streamlines`.
- :func:`trace_streaks` traces many short streaks of a fixed number of steps at once (JAX,
  midpoint rule on the analytic field): it is compiled inside the live preview's function of
  the slider values, where every shape must stay fixed so that a new value never recompiles,
  so a streak that leaves the picture is padded with NaN instead of cut short.

Both step along the normalised in-plane velocity of :func:`plane_velocity` on a
:class:`PlaneFrame` and stop at the extent (:func:`inside`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..primitives import AbstractField
from .flow_slice import FlowSlice
from .plane import Extent, inside, plane_velocity


def trace_streamline(interp, start, direction: float, extent: Extent, ds: float,
                     max_steps: int, avoid: np.ndarray) -> np.ndarray:
    """An in-plane streamline from ``start`` (2,) by RK4 on the unit tangent (steps of arc
    length ``ds``, m), forwards (``direction`` +1) or backwards (-1), until it leaves
    ``extent``, stalls, turns back (a source's or a vortex's centre), comes back to one of
    the points ``avoid`` (P, 2) (another saddle) or closes on itself.

    ``interp`` maps points (N, 2) given as (w, u) to the in-plane velocity (N, 2)
    (:meth:`FlowSlice.interpolator`). Returns the points (n, 2), ``start`` first.
    """

    def tangent(p):
        v = interp(p[::-1][None, :])[0]
        norm = np.hypot(*v)
        return None if not np.isfinite(norm) or norm < 1e-12 else direction * v / norm

    pts = [np.asarray(start, float)]
    previous = None
    for k in range(max_steps):
        p = pts[-1]
        k1 = tangent(p)
        k2 = None if k1 is None else tangent(p + 0.5 * ds * k1)
        k3 = None if k2 is None else tangent(p + 0.5 * ds * k2)
        k4 = None if k3 is None else tangent(p + ds * k3)
        if k1 is None or k2 is None or k3 is None or k4 is None:
            break  # stalled
        if previous is not None and k1 @ previous < 0:
            break  # turned back
        previous = k1
        q = p + ds * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        pts.append(q)
        if not inside(q, extent):
            break
        if k > 5 and avoid.size and np.min(np.linalg.norm(avoid - q, axis=-1)) < ds:
            break
        # a closed streamline (round a vortex) would be drawn again and again
        if k > 40 and np.min(np.linalg.norm(np.asarray(pts[:-30]) - q, axis=-1)) < 1.5 * ds:
            break
    return np.asarray(pts)


def stagnation_lines(s: FlowSlice) -> list[np.ndarray]:
    """Polylines (each (n, 2), plane coordinates) of the streamlines through the saddles.

    Where the flow's stream function is the plane's (``s.planar``), they are the contours
    psi = psi(saddle) near each saddle, of the stream function with its branch cuts turned
    away (:meth:`FlowSlice.psi`); otherwise each saddle's separatrices are traced out along
    the unstable eigenvector and back along the stable one, at most three picture widths.
    """
    if not s.saddles.size:
        return []
    if s.planar:
        return _psi_lines(s)
    interp = s.interpolator()
    span = max(s.extent[1] - s.extent[0], s.extent[3] - s.extent[2])
    ds = span / 500
    lines = []
    for saddle, jac in zip(s.saddles, s.saddle_jacobians, strict=True):
        values, vectors = np.linalg.eig(jac)
        for lam, vec in zip(np.real(values), np.real(vectors).T, strict=True):
            for sign in (1.0, -1.0):
                start = saddle + sign * 2 * ds * vec / np.linalg.norm(vec)
                line = trace_streamline(interp, start, 1.0 if lam > 0 else -1.0, s.extent,
                                        ds, 1500, s.saddles)
                lines.append(np.concatenate([saddle[None, :], line]))
    return lines


def _psi_lines(s: FlowSlice) -> list[np.ndarray]:
    import contourpy

    psi, levels = s.psi()
    gen = contourpy.contour_generator(s.u, s.w, psi)
    near = 3.0 * s.cell
    lines = []
    for saddle, level in zip(s.saddles, levels, strict=True):
        for seg in gen.lines(level):
            seg = np.asarray(seg)
            # the psi level also has streamlines elsewhere: keep those through the saddle
            if len(seg) > 1 and np.min(np.linalg.norm(seg - saddle, axis=-1)) < near:
                lines.append(seg)
    return lines


def seed_grid(extent: Extent, spacing: float) -> np.ndarray:
    """Seeds (S, 2) on a square grid of ``spacing`` (m) over ``extent``, half a spacing in
    from its lower edges."""
    u0, u1, w0, w1 = extent
    gu = np.arange(u0 + spacing / 2, u1, spacing)
    gw = np.arange(w0 + spacing / 2, w1, spacing)
    uu, ww = np.meshgrid(gu, gw)
    return np.stack([uu.ravel(), ww.ravel()], -1)


def trace_streaks(flow: AbstractField, base: Array, e1: Array, e2: Array,
                  seeds: Float[Array, "S 2"], extent: Float[Array, " 4"], ds, steps: int,
                  t=0.0) -> tuple[Float[Array, "S N 2"], Float[Array, "S N"]]:
    """Streaks through ``seeds`` (S, 2): ``steps`` midpoint-rule steps of arc length ``ds``
    (m) along the normalised in-plane velocity, each way (JAX, traceable; fixed shapes).

    Returns:
        (points (S, N = 2 steps + 1, 2) in plane coordinates, the seed in the middle, NaN
        from where a streak leaves ``extent`` on; the speed |v| (S, N) in m/s at each
        point, at the points' NaN-free values where they are NaN).
    """
    t = jnp.asarray(t, base.dtype)

    def tangent(p):
        vin, _ = plane_velocity(flow, base, e1, e2, p, t)
        # the in-plane direction, zero (not NaN) at a stagnation point
        n2 = jnp.sum(vin * vin, -1, keepdims=True)
        return vin * jnp.where(n2 > 0, jax.lax.rsqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)

    lo = jnp.stack([extent[0], extent[2]])[None, :]
    hi = jnp.stack([extent[1], extent[3]])[None, :]

    def trace(sign):
        def step(carry, _):
            p, within = carry
            mid = p + 0.5 * sign * ds * tangent(p)  # midpoint rule: curves without spiralling out
            p = p + sign * ds * tangent(mid)
            within = within & jnp.all((p >= lo) & (p <= hi), -1)
            return (p, within), jnp.where(within[:, None], p, jnp.nan)

        _, out = jax.lax.scan(step, (seeds, jnp.ones(seeds.shape[0], bool)), None, steps)
        return jnp.swapaxes(out, 0, 1)  # (S, steps, 2)

    points = jnp.concatenate([trace(-1.0)[:, ::-1], seeds[:, None], trace(1.0)], 1)
    _, speed = plane_velocity(flow, base, e1, e2, jnp.nan_to_num(points).reshape(-1, 2), t)
    return points, speed.reshape(points.shape[:2])
