"""The stream function on a plane, with each line source's branch cut turned where it
does no harm.

A line source of flux a has the multivalued stream function a theta / (2 pi): the library's
:meth:`~aerodiff.Flow.stream_function` takes theta in (-pi, pi], which cuts the plane along
-e1 of the source's own frame. Contours of psi drawn across a cut jump, and a stagnation
point on the cut (the Rankine body's nose) has two values; so each source's cut is turned to
point away from a chosen angle, and the grid cells it crosses are masked.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._numerics import perpendicular_frame
from ...tracks import evaluate
from ..field import Flow
from ..primitives import AbstractLinePrimitive, LineSource, SpiralVortex, Uniform

_jit_frame = jax.jit(perpendicular_frame)


@eqx.filter_jit
def _stream_function(flow64: Flow, x, t):
    return flow64.stream_function(x, t)


def stream_function_applies(flow: Flow, normal: np.ndarray, t: float) -> bool:
    """Whether ``flow.stream_function`` is the stream function of the plane with ``normal``:
    only uniform flow and unwindowed line primitives, all lines along one axis normal to
    the plane."""
    axis0 = None
    for g in flow.groups.values():
        if getattr(g, "window", None) is not None:
            return False
        if isinstance(g, Uniform):
            continue
        if not isinstance(g, AbstractLinePrimitive):
            return False
        a = np.asarray(g.line_geometry(t)[1], float)
        axis0 = a[0] if axis0 is None else axis0
        if not (np.all(np.abs(a @ normal) > 1 - 1e-6) and np.all(a @ axis0 > 1 - 1e-6)):
            return False
    return True


LineSources = tuple[np.ndarray, np.ndarray, np.ndarray]


def line_sources(flow: Flow, t: float) -> LineSources:
    """(centres (S, 3), unit axes (S, 3), fluxes (S,) in m^2/s) of every line source part
    (line sources and the source part of spiral vortices): the multivalued stream functions."""
    cs, axes, fluxes = [], [], []
    for g in flow.groups.values():
        if isinstance(g, LineSource | SpiralVortex):
            c, a, _ = g.line_geometry(t)
            q = g.strength if isinstance(g, LineSource) else g.source_strength
            cs.append(np.asarray(c, float))
            axes.append(np.asarray(a, float))
            fluxes.append(np.asarray(evaluate(q, t), float))
    if not cs:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(cs), np.concatenate(axes), np.concatenate(fluxes)


def source_angles(x: np.ndarray, centres: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """The library's polar angles (S, N) in (-pi, pi] of points x (N, 3) about each line
    source, in the source's frame (e1, e2) of :func:`~aerodiff._numerics.perpendicular_frame`."""
    e1, e2 = (np.asarray(e, float) for e in _jit_frame(jnp.asarray(axes)))
    d = x[None, :, :] - centres[:, None, :]
    return np.arctan2(np.einsum("snk,sk->sn", d, e2), np.einsum("snk,sk->sn", d, e1))


def cut_stream_function(flow64: Flow, x: np.ndarray, t: float, sources: LineSources,
                        phis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The stream function at x (N, 3) with line source s's branch cut turned to point
    away from the angle ``phis[s]``.

    Each source's a theta / (2 pi) changes by a multiple of its flux a: the flow's own
    stream function is used and only the branch is changed. Call inside
    ``jax.enable_x64(True)`` with a float64 flow.

    Returns:
        (psi (N,) in m^2/s, the sources' angles (S, N) on their new branches).
    """
    psi = np.asarray(_stream_function(flow64, jnp.asarray(x), jnp.asarray(t)), float)
    centres, axes, fluxes = sources
    if fluxes.size == 0:
        return psi, np.zeros((0, x.shape[0]))
    theta = source_angles(x, centres, axes)
    turned = phis[:, None] + np.mod(theta - phis[:, None] + math.pi, 2 * math.pi) - math.pi
    psi = psi + np.sum(fluxes[:, None] * (turned - theta), axis=0) / (2 * math.pi)
    return psi, turned


def cut_mask(angles: np.ndarray) -> np.ndarray:
    """Grid cells (nw, nu) next to a branch cut, from the sources' angles (S, nw, nu): where
    neighbours' angles differ by more than pi the cut lies between them."""
    mask = np.zeros(angles.shape[1:], bool)
    for theta in angles:
        jump_u = np.abs(np.diff(theta, axis=1)) > math.pi
        jump_w = np.abs(np.diff(theta, axis=0)) > math.pi
        mask[:, :-1] |= jump_u
        mask[:, 1:] |= jump_u
        mask[:-1, :] |= jump_w
        mask[1:, :] |= jump_w
    return mask
