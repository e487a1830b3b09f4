"""A plane through a flow: its frame, plane coordinates, where primitives meet it, and the
in-plane velocity that streamlines, stagnation points and the live preview all read."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ...tracks import evaluate
from ..field import Flow
from ..primitives import (
    AbstractField,
    AbstractLinePrimitive,
    AbstractPrimitive,
    PointDoublet,
    PointSource,
)

PLANES = {"xy": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)), "xz": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
          "yz": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0))}

Extent = tuple[float, float, float, float]


@dataclasses.dataclass(frozen=True)
class PlaneFrame:
    """The plane through ``base`` spanned by orthonormal ``e1``, ``e2`` (each (3,), float64).

    ``base`` has no e1, e2 part, so the plane coordinates of a point x are
    (u, w) = (x . e1, x . e2) in m, and ``base + u e1 + w e2`` is the point of the plane.
    """

    base: np.ndarray
    e1: np.ndarray
    e2: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        """e1 x e2 (3,): the side of the plane the picture is seen from."""
        return np.cross(self.e1, self.e2)

    @property
    def labels(self) -> tuple[str, str]:
        """Axis labels of u and w, e.g. ``("x (m)", "-z (m)")``."""
        return _direction_label(self.e1), _direction_label(self.e2)

    def coordinates(self, x) -> np.ndarray:
        """Plane coordinates (..., 2) of points ``x`` (..., 3)."""
        x = np.asarray(x, float)
        return np.stack([x @ self.e1, x @ self.e2], -1)

    def world(self, uv) -> np.ndarray:
        """Points (N, 3) of the plane at plane coordinates ``uv`` (N, 2) (or (2,))."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        return self.base[None, :] + uv[:, :1] * self.e1[None, :] + uv[:, 1:] * self.e2[None, :]

    def arrays(self, dtype=None) -> tuple[Array, Array, Array]:
        """(base, e1, e2) as JAX arrays of ``dtype`` (default float), for compiled code."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        return (jnp.asarray(self.base, dtype), jnp.asarray(self.e1, dtype),
                jnp.asarray(self.e2, dtype))


def plane_frame(plane, caller: str = "streamlines") -> PlaneFrame:
    """The frame of ``plane``: ``"xy"``, ``"xz"``, ``"yz"``, or ``(origin, e1, e2)``, the plane
    through ``origin`` spanned by ``e1`` and ``e2`` (made orthonormal, e1 first).

    Raises:
        ValueError: for another name, vectors not of shape (3,), a zero e1 or a parallel e2;
            the message starts with ``caller``.
    """
    if isinstance(plane, str):
        if plane not in PLANES:
            raise ValueError(f"{caller}: plane must be one of {sorted(PLANES)} or "
                             f"(origin, e1, e2), got {plane!r}")
        origin = np.zeros(3)
        e1, e2 = (np.asarray(e) for e in PLANES[plane])
    else:
        origin, e1, e2 = _three_vectors(plane, caller)
        if np.linalg.norm(e1) == 0:
            raise ValueError(f"{caller}: plane's e1 must not be zero")
        e1 = e1 / np.linalg.norm(e1)
        e2 = e2 - (e2 @ e1) * e1
        if np.linalg.norm(e2) < 1e-9:
            raise ValueError(f"{caller}: plane's e1 and e2 must not be parallel")
        e2 = e2 / np.linalg.norm(e2)
    base = origin - (origin @ e1) * e1 - (origin @ e2) * e2
    return PlaneFrame(base, e1, e2)


def _three_vectors(plane, caller: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        origin, e1, e2 = (np.asarray(v, float) for v in plane)
    except (TypeError, ValueError):
        raise ValueError(f"{caller}: plane must be 'xy', 'xz', 'yz' or (origin, e1, e2) "
                         f"with three 3-vectors, got {plane!r}") from None
    if not origin.shape == e1.shape == e2.shape == (3,):
        raise ValueError(f"{caller}: plane (origin, e1, e2) needs three vectors of shape "
                         f"(3,), got {origin.shape}, {e1.shape}, {e2.shape}")
    return origin, e1, e2


def _direction_label(e) -> str:
    for k, name in enumerate("xyz"):
        if abs(abs(e[k]) - 1.0) < 1e-12:
            return f"{'-' if e[k] < 0 else ''}{name} (m)"
    return f"along ({e[0]:.2g}, {e[1]:.2g}, {e[2]:.2g}) (m)"


def check_extent(extent, caller: str = "streamlines") -> Extent:
    """``extent`` as (u_min, u_max, w_min, w_max) floats (m), or a ValueError."""
    try:
        ext = tuple(float(v) for v in extent)
    except (TypeError, ValueError):
        ext = ()
    if len(ext) != 4 or not (ext[0] < ext[1] and ext[2] < ext[3]):
        raise ValueError(f"{caller}: extent must be (u_min, u_max, w_min, w_max) with "
                         f"min < max, got {extent!r}")
    return ext[0], ext[1], ext[2], ext[3]


def inside(uv, extent) -> np.ndarray:
    """Whether plane points ``uv`` (..., 2) lie in ``extent`` (edges included)."""
    uv = np.asarray(uv, float)
    return ((uv[..., 0] >= extent[0]) & (uv[..., 0] <= extent[1])
            & (uv[..., 1] >= extent[2]) & (uv[..., 1] <= extent[3]))


def as_flow(flow, caller: str = "streamlines") -> Flow:
    """A :class:`~aerodiff.Flow`, or a single primitive group as a flow of one group."""
    if isinstance(flow, Flow):
        return flow
    if isinstance(flow, AbstractPrimitive):
        return Flow(flow=flow)
    raise TypeError(f"{caller}: flow must be an aerodiff.Flow or a primitive, got "
                    f"{type(flow).__name__}")


class PrimitivePoint(NamedTuple):
    """Primitive ``k`` of group ``name``: where its line meets the plane, or its centre."""

    name: str
    k: int
    group: AbstractPrimitive
    point: np.ndarray  # (3,) m


def primitive_points(flow: Flow, frame: PlaneFrame, t: float) -> list[PrimitivePoint]:
    """Every primitive with a position, at time ``t``: a line primitive where its line meets
    the plane (its centre when the line is within about 73 degrees of lying in it), a point
    primitive at its centre. Uniform flows have no position and are left out."""
    n = frame.normal
    out = []
    placed = getattr(flow, "placed", None)  # a RiggedFlow: carried groups where rigs put them
    for name, g in flow.groups.items():
        if isinstance(g, AbstractLinePrimitive):
            c, a, _ = (np.asarray(v, float) for v in g.line_geometry(t))
            if placed is not None:
                c, a = placed(name, c, t), placed(name, a, t, vector=True)
            for k in range(c.shape[0]):
                an = a[k] @ n
                p = c[k] + ((frame.base - c[k]) @ n) / an * a[k] if abs(an) > 0.3 else c[k]
                out.append(PrimitivePoint(name, k, g, p))
        elif isinstance(g, PointSource | PointDoublet):
            c = np.asarray(evaluate(g.centre, t), float)
            if placed is not None:
                c = placed(name, c, t)
            out.extend(PrimitivePoint(name, k, g, c[k]) for k in range(c.shape[0]))
    return out


def default_extent(points: list[PrimitivePoint], frame: PlaneFrame) -> Extent:
    """A box (u_min, u_max, w_min, w_max) round the primitives' plane points, padded by 60 %
    of its longer side (at least 1 m); (-1, 1, -1, 1) without primitives."""
    if not points:
        return (-1.0, 1.0, -1.0, 1.0)
    uv = frame.coordinates(np.stack([p.point for p in points]))
    lo, hi = uv.min(0), uv.max(0)
    pad = max(1.0, 0.6 * float(np.max(hi - lo)))
    return (float(lo[0] - pad), float(hi[0] + pad), float(lo[1] - pad), float(hi[1] + pad))


def plane_velocity(flow: AbstractField, base: Float[ArrayLike, " 3"], e1: Float[ArrayLike, " 3"],
                   e2: Float[ArrayLike, " 3"], uv: Float[ArrayLike, "... 2"],
                   t) -> tuple[Float[Array, "... 2"], Float[Array, "..."]]:
    """The in-plane velocity (v . e1, v . e2) (..., 2) in m/s at plane points ``uv`` (..., 2),
    and the speed |v| (...) of the whole 3D velocity there (JAX, traceable)."""
    uv = jnp.asarray(uv)
    e1, e2 = jnp.asarray(e1), jnp.asarray(e2)
    lead = (1,) * (uv.ndim - 1)
    x = (jnp.reshape(jnp.asarray(base), lead + (3,)) + uv[..., :1] * jnp.reshape(e1, lead + (3,))
         + uv[..., 1:] * jnp.reshape(e2, lead + (3,)))
    v = flow(x, t)
    return jnp.stack([v @ e1, v @ e2], -1), jnp.linalg.norm(v, axis=-1)
