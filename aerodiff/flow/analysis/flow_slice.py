"""A flow sampled on a grid of a plane, in float64: velocity, saddles, stream function."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..field import Flow
from . import branch_cuts, stagnation
from .plane import PlaneFrame, check_extent, default_extent, plane_frame, primitive_points


# compiled once per flow structure: op by op, the many small ops compile one by one
@eqx.filter_jit
def _velocity(flow64: Flow, x, t):
    return flow64.velocity(x, t)


class FlowSlice:
    """``flow`` at time ``t`` (s) on a grid of ``plane`` over ``extent``, in float64.

    Arguments:
        flow: the :class:`~aerodiff.Flow`.
        plane: ``"xy"``, ``"xz"``, ``"yz"`` or ``(origin, e1, e2)`` (see :func:`plane_frame`).
        extent: (u_min, u_max, w_min, w_max) in m, or None for a box round the primitives.
        t: time in s.
        resolution: grid points along the extent's longer side (at least 16 along each).
        field: the field whose velocities are sampled, when it is not ``flow`` itself (a
            scene's wind deflected by obstacles, ``Scene.wind``); ``flow`` then places the
            primitives, and the stream function does not apply.

    Attributes:
        frame, t, extent, points (:func:`primitive_points`); ``u`` (nu,) and ``w`` (nw,) the
        grid's plane coordinates, ``x`` (nw, nu, 3) its points; ``velocity`` (nw, nu, 3),
        its in-plane parts ``vu``, ``vw`` and ``speed`` |v| (nw, nu), m/s; ``planar``:
        whether the flow's stream function is this plane's.

    Float64 so that Newton converges and the psi contours are exact to the last digits.
    """

    def __init__(self, flow: Flow, plane, extent, t: float, resolution: int, field=None):
        self.frame: PlaneFrame = plane_frame(plane)
        self.t = float(t)
        self.points = primitive_points(flow, self.frame, self.t)
        self.extent = (default_extent(self.points, self.frame) if extent is None
                       else check_extent(extent))
        u0, u1, w0, w1 = self.extent
        long_side = max(u1 - u0, w1 - w0)
        nu = max(16, round(resolution * (u1 - u0) / long_side))
        nw = max(16, round(resolution * (w1 - w0) / long_side))
        self.u, self.w = np.linspace(u0, u1, nu), np.linspace(w0, w1, nw)
        uu, ww = np.meshgrid(self.u, self.w)  # (nw, nu)
        self.x = self.frame.world(np.stack([uu.ravel(), ww.ravel()], -1)).reshape(nw, nu, 3)
        with jax.enable_x64(True):
            self.flow64 = stagnation.as_float64(flow if field is None else field)
            v = np.asarray(_velocity(self.flow64, jnp.asarray(self.x.reshape(-1, 3)),
                                     jnp.asarray(self.t)), float).reshape(self.x.shape)
        self.velocity = v
        self.vu, self.vw = v @ self.frame.e1, v @ self.frame.e2
        self.speed = np.linalg.norm(v, axis=-1)
        self.planar = field is None and branch_cuts.stream_function_applies(
            flow, self.frame.normal, self.t)
        self._psi: tuple[np.ma.MaskedArray, np.ndarray] | None = None
        self._saddles: tuple[np.ndarray, np.ndarray] | None = None

    def _found_saddles(self) -> tuple[np.ndarray, np.ndarray]:
        if self._saddles is None:
            inplane = np.hypot(self.vu, self.vw)
            i, j = stagnation.grid_minima(inplane)
            with jax.enable_x64(True):
                self._saddles = stagnation.saddles(
                    self.flow64, self.frame, self.t, np.stack([self.u[j], self.w[i]], -1),
                    self.extent, float(np.percentile(inplane, 95)) or 1.0)
        return self._saddles

    @property
    def saddles(self) -> np.ndarray:
        """Saddle stagnation points (P, 2) in plane coordinates (found on first use)."""
        return self._found_saddles()[0]

    @property
    def saddle_jacobians(self) -> np.ndarray:
        """The in-plane velocity's Jacobians (P, 2, 2) (1/s) at the saddles."""
        return self._found_saddles()[1]

    @property
    def cell(self) -> float:
        """The grid's larger cell side (m)."""
        return float(max(self.u[1] - self.u[0], self.w[1] - self.w[0]))

    def psi(self) -> tuple[np.ma.MaskedArray, np.ndarray]:
        """(psi (nw, nu) on the grid, masked beside branch cuts, psi at the saddles (P,)),
        m^2/s, with each line source's cut turned away from its nearest saddle (only
        meaningful where ``planar``)."""
        if self._psi is None:
            self._psi = self._cut_psi()
        return self._psi

    def _cut_psi(self) -> tuple[np.ma.MaskedArray, np.ndarray]:
        saddles3 = self.frame.world(self.saddles)
        with jax.enable_x64(True):
            sources = branch_cuts.line_sources(self.flow64, self.t)
            centres, axes, _ = sources
            phis = np.zeros(centres.shape[0])
            if self.saddles.size:
                for k in range(centres.shape[0]):
                    nearest = saddles3[np.argmin(np.linalg.norm(saddles3 - centres[k], axis=-1))]
                    phis[k] = branch_cuts.source_angles(nearest[None, :], centres[k:k + 1],
                                                        axes[k:k + 1])[0, 0]
            pts = np.concatenate([self.x.reshape(-1, 3), saddles3])
            psi, turned = branch_cuts.cut_stream_function(self.flow64, pts, self.t, sources,
                                                          phis)
        n_grid = self.x.shape[0] * self.x.shape[1]
        grid = psi[:n_grid].reshape(self.x.shape[:2])
        mask = branch_cuts.cut_mask(turned[:, :n_grid].reshape(-1, *grid.shape))
        return np.ma.masked_array(grid, mask), psi[n_grid:]

    def interpolator(self):
        """The in-plane velocity (vu, vw) interpolated linearly on the grid: a callable of
        points (N, 2) given as (w, u), NaN outside the extent."""
        from scipy.interpolate import RegularGridInterpolator

        field = np.stack([self.vu, self.vw], -1)
        return RegularGridInterpolator((self.w, self.u), field, bounds_error=False,
                                       fill_value=np.nan)
