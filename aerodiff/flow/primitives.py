"""Flow primitives: analytic potential-flow velocity fields (the paper's eqs 2-4).

Each class holds a *group* of K primitives of one kind as arrays (struct of arrays), so a
scene with a hundred vortices is one module. Every parameter is either a constant array or a
:class:`~aerodiff.tracks.Track` over time.

Conventions: positions in m, velocities in m/s, z up. Line primitives are infinite lines
through ``centre`` along ``axis`` (the paper's cylindrical z); the field depends on the
distance from that line only. Point primitives are 3D. Vortices are right-handed about their
axis (positive strength turns counter-clockwise seen from the tip of the axis).

Internally fields are computed on coordinate components ``(X, Y, Z)`` (each of any shape S)
with a loop over the K primitives unrolled at trace time: on XLA:CPU this formulation fuses
into one loop and runs several times faster than an (N, K) broadcast.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._checks import (
    as_float_array,
    check_nonzero_vectors,
    check_positive,
    check_same_size,
    is_concrete,
)
from .._numerics import perpendicular_frame, pointwise, unit
from ..tracks import Track, as_param, evaluate, param_keyframe_values, param_shape
from . import profiles as _profiles
from .window import Window

Components = tuple[Array, Array, Array]
# a primitive's parameter as given: constant numbers (the group's shape) or a keyframed Track
Parameter = ArrayLike | Sequence[Any] | Track
INV_2PI = 1.0 / (2.0 * math.pi)
INV_4PI = 1.0 / (4.0 * math.pi)
# Above this many primitives in one group the loop over them is rolled (lax.fori_loop):
# unrolling keeps the fused loop fastest, rolling keeps compile time flat for large K.
UNROLL_MAX = 32
# the steepest slope of a Window's smootherstep 1 - 10 s^3 + 15 s^4 - 6 s^5, per unit s
SMOOTHERSTEP_SLOPE = 1.875


def split(x) -> Components:
    x = jnp.asarray(x)
    if x.ndim == 0 or x.shape[-1] != 3:
        raise ValueError(f"positions must have shape (..., 3), got {tuple(x.shape)}")
    return x[..., 0], x[..., 1], x[..., 2]


def _in_plane(u, w, e1, e2) -> Components:
    """The vector u e1 + w e2 as components, for in-plane coordinates (u, w) on (e1, e2)."""
    return (u * e1[0] + w * e2[0], u * e1[1] + w * e2[1], u * e1[2] + w * e2[2])


def _components(terms: tuple[Array, ...]) -> Components:
    x, y, z = terms
    return x, y, z


def _sum_over(k_count: int, term, X: Components, width: int = 3) -> tuple[Array, ...]:
    """sum_k term(k) (a tuple of ``width`` arrays) over the K primitives of a group,
    unrolled up to UNROLL_MAX primitives, rolled beyond."""
    if k_count <= UNROLL_MAX:
        # from the first term, not from zeros: see Flow.velocity_terms on loop invariants
        acc = tuple(term(0))
        for k in range(1, k_count):
            acc = tuple(a + b for a, b in zip(acc, term(k), strict=True))
        return acc

    def body(k, acc):
        return tuple(a + b for a, b in zip(acc, term(k), strict=True))

    zero = jnp.zeros_like(X[0])
    return jax.lax.fori_loop(0, k_count, body, (zero,) * width)


def _strength_param(name, value, k: int | None):
    """Strength-like parameter: a number (shared by the group), K numbers or a Track."""
    if not isinstance(value, Track):
        value = as_float_array(name, value)
        if value.ndim == 0 and k is not None:
            value = jnp.full((k,), value)
    return as_param(name, value, ("K",))


def _vector_param(name, value, k: int, default=None, shared_ok=False):
    """(K, 3) parameter; ``shared_ok`` lets one (3,) vector stand for the whole group."""
    if value is None:
        value = np.broadcast_to(np.asarray(default, float), (k, 3))
    if not isinstance(value, Track):
        value = as_float_array(name, value)
        if shared_ok and value.shape == (3,):
            value = jnp.broadcast_to(value, (k, 3))
    return as_param(name, value, ("K", 3))


_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])


def _axis_param(name, value):
    """Line directions: None (the fixed z axis), one (3,) axis shared by the group, or (K, 3)."""
    if value is None:
        return None
    if not isinstance(value, Track):
        value = as_float_array(name, value)
        if value.ndim == 1:
            return as_param(name, value, (3,))
    elif value.values.ndim == 2:
        return as_param(name, value, (3,))
    return as_param(name, value, ("K", 3))


def _check_core_radius(name: str, core_radius) -> None:
    """Core radii positive at every keyframe (a Track's values are named as keyframes)."""
    if isinstance(core_radius, Track):
        check_positive(f"{name}.core_radius", core_radius.values,
                       axes=("keyframe", "primitive"))
    else:
        check_positive(f"{name}.core_radius", core_radius)


def _group_size(name: str, centre) -> int:
    shape = param_shape(centre) if isinstance(centre, Track) else None
    if shape is None:
        arr = as_float_array(f"{name}.centre", centre)
        if arr.ndim != 2 or arr.shape[-1] != 3:
            got = tuple(arr.shape)
            raise ValueError(
                f"{name}.centre must have shape (K, 3), got {got}"
                + (" (for one primitive write [[x, y, z]])" if got == (3,) else "")
            )
        k = int(arr.shape[0])
    else:
        k = int(shape[0])
    if k == 0:
        raise ValueError(f"{name}.centre is empty: a group needs at least one primitive "
                         "(leave the group out of the Flow instead)")
    return k


class AbstractField(eqx.Module):
    """A velocity field (m/s) of position and time: a primitive group or a whole :class:`Flow`.

    Subclasses give :meth:`velocity_terms`; the rest follows from it.
    """

    @abc.abstractmethod
    def velocity_terms(self, X: Components, t) -> Components:
        """The velocity components at points given as components (X, Y, Z) of any shape,
        each of ``X[0]``'s shape or a scalar where it is the same everywhere (uniform flow, the
        axial part of vertical lines).

        The simulator uses these: a loop-invariant (N,) array made inside its scan (ones,
        zeros, a broadcast wind) is hoisted out by reverse mode and read by every step of the
        backward loop, which XLA:CPU runs measurably slower.
        """

    def velocity_components(self, X: Components, t) -> Components:
        """Velocity components (u, v, w), each of ``X[0]``'s shape, at points (X, Y, Z)."""
        shape = jnp.shape(X[0])
        u, v, w = self.velocity_terms(X, t)
        return jnp.broadcast_to(u, shape), jnp.broadcast_to(v, shape), jnp.broadcast_to(w, shape)

    def __call__(self, x: Float[ArrayLike, "... 3"], t: float | Array = 0.0
                 ) -> Float[Array, "... 3"]:
        """Fluid velocity in m/s at positions ``x`` (shape (..., 3), m) and time ``t`` (s)."""
        return jnp.stack(self.velocity_components(split(x), t), axis=-1)

    def speed_bound(self) -> float:
        """An upper bound (or, where said, an estimate) of |v| over space and time, m/s
        (concrete values only): what the stability check reads."""
        raise NotImplementedError(f"{type(self).__name__} gives no speed bound")

    def gradient_bound(self) -> float:
        """An upper bound (or, where said, an estimate) of |grad v|, 1/s (concrete values
        only)."""
        raise NotImplementedError(f"{type(self).__name__} gives no gradient bound")


class AbstractPrimitive(AbstractField):
    """A group of flow primitives of one kind: a velocity field, called as ``group(x, t)``."""

    @abc.abstractmethod
    def _field(self, X: Components, t) -> Components:
        """The unwindowed field's components at points given as components (X, Y, Z)."""

    def velocity_terms(self, X: Components, t) -> Components:
        v = self._field(X, t)
        window = getattr(self, "window", None)
        if window is None:
            return v
        w = window.weight(jnp.stack(X, axis=-1))
        return w * v[0], w * v[1], w * v[2]

    @abc.abstractmethod
    def potential(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "..."]:
        """Velocity potential phi (m^2/s) with v = grad phi, where the field has one."""

    def stream_function(self, x: Float[ArrayLike, "... 3"], t=0.0) -> Float[Array, "..."]:
        """Planar stream function psi (m^2/s), v = grad(psi) x axis, for line primitives."""
        raise TypeError(
            f"{type(self).__name__} is not a planar (line) primitive and has no stream function"
        )

    @abc.abstractmethod
    def speed_bound(self) -> float:
        """An upper bound of |v| over all space and all keyframes (concrete values only)."""

    def gradient_bound(self) -> float:
        """An upper bound of |grad v| (spectral norm, 1/s) over all space and keyframes
        (concrete values only): the rate at which the flow can pull nearby bodies apart or
        together, which the simulator's stability check needs. A window adds the speed
        times its weight's steepest slope."""
        bound = self._unwindowed_gradient_bound()
        window = getattr(self, "window", None)
        if window is not None:
            bound += self.speed_bound() * SMOOTHERSTEP_SLOPE / float(window.falloff)
        return bound

    @abc.abstractmethod
    def _unwindowed_gradient_bound(self) -> float:
        """As :meth:`gradient_bound`, without the window."""

    @abc.abstractmethod
    def validate(self, name: str) -> None:
        """Check values (not only shapes); ``name`` prefixes the messages."""

    @property
    @abc.abstractmethod
    def size(self) -> int:
        """Number K of primitives in the group."""


def _check_window(name, window):
    if window is not None and not isinstance(window, Window):
        raise TypeError(f"{name} must be an aerodiff.Window or None, got {window!r}")
    return window


# Speed bounds are summed over the K primitives of a group: K coincident vortices (the peer
# benchmark's scene) reach K times the speed of one. Per primitive: the largest strength and
# the smallest core over the keyframes (interpolation never leaves the keyframes' range).
def _max_abs(param) -> np.ndarray:
    """max over keyframes of |value| per primitive, shape (K,) (vectors: their norms)."""
    vals = np.abs(np.asarray(param_keyframe_values(param), np.float64))  # bounds may overflow f32
    if vals.ndim == 3:
        vals = np.linalg.norm(vals, axis=-1)
    return np.max(vals, axis=0)


def _min(param) -> np.ndarray:
    """min over keyframes per primitive, shape (K,)."""
    return np.min(np.asarray(param_keyframe_values(param), np.float64), axis=0)


def _line_monopole_gradient(strength, core_radius, profile: str) -> float:
    """Bound of |grad v| of line sources or vortices (the same Jacobian norms), 1/s."""
    peak = _profiles.gradient_peak_factors("line", profile)[0]
    return float(np.sum(_max_abs(strength) / _min(core_radius) ** 2)) * (INV_2PI * peak * 1.01)


class Uniform(AbstractPrimitive):
    """Uniform flow: v = velocity everywhere (the simplest primitive).

    Arguments:
        velocity: flow velocity in m/s, shape (3,), or a Track of shape (M, 3).
    """

    velocity: Float[Array, "3"] | Track
    window: Window | None = None

    def __init__(self, velocity: Parameter, window: Window | None = None):
        self.window = _check_window("Uniform.window", window)
        if not isinstance(velocity, Track):
            velocity = as_float_array("Uniform.velocity", velocity)
        self.velocity = as_param("Uniform.velocity", velocity, (3,))

    @property
    def size(self) -> int:
        return 1

    def _field(self, X, t):
        u = evaluate(self.velocity, t)
        # scalars: an (N,) array of them would be a loop invariant of the simulator's scan
        # (see Flow.velocity_terms)
        return u[0], u[1], u[2]

    @pointwise
    def potential(self, x, t=0.0):
        return jnp.sum(jnp.asarray(x) * evaluate(self.velocity, t), axis=-1)

    @pointwise
    def stream_function(self, x, t=0.0, axis=(0.0, 0.0, 1.0)):
        """psi = (axis x U) . x: the in-plane part of U, for planes normal to ``axis``."""
        a = jnp.asarray(axis, jnp.result_type(float))
        return jnp.sum(jnp.asarray(x) * jnp.cross(a, evaluate(self.velocity, t)), axis=-1)

    def speed_bound(self) -> float:
        vals = np.asarray(param_keyframe_values(self.velocity))
        return float(np.max(np.linalg.norm(vals, axis=-1)))

    def _unwindowed_gradient_bound(self) -> float:
        return 0.0

    def validate(self, name: str) -> None:
        pass  # shape and finiteness are checked at construction; any value is valid


class AbstractLinePrimitive(AbstractPrimitive):
    """Shared parts of primitives along lines (centre, axis, core)."""

    centre: Float[Array, "K 3"] | Track
    axis: Float[Array, "K 3"] | Float[Array, "3"] | Track | None
    core_radius: Float[Array, " K"] | Track
    profile: str = eqx.field(static=True)
    window: Window | None

    def _init_line(self, centre, axis, core_radius, profile, strengths: dict, window=None):
        cls = type(self).__name__
        self.window = _check_window(f"{cls}.window", window)
        k = _group_size(cls, centre)
        self.centre = _vector_param(f"{cls}.centre", centre, k)
        self.axis = _axis_param(f"{cls}.axis", axis)
        self.core_radius = _strength_param(f"{cls}.core_radius", core_radius, k)
        if profile not in _profiles.LINE_PROFILES:
            raise ValueError(
                f"{cls}.profile must be one of {_profiles.LINE_PROFILES}, got {profile!r}"
            )
        self.profile = profile
        converted = {n: _strength_param(f"{cls}.{n}", v, k) for n, v in strengths.items()}
        for n, v in converted.items():
            setattr(self, n, v)
        sizes = {"centre": k, "core_radius": param_shape(self.core_radius)[0]}
        if not self.shared_axis:
            sizes["axis"] = param_shape(self.axis)[0]
        sizes |= {n: param_shape(v)[0] for n, v in converted.items()}
        check_same_size(cls, sizes)
        self.validate(cls)

    @property
    def size(self) -> int:
        return param_shape(self.centre)[0]

    def validate(self, name: str) -> None:
        _check_core_radius(name, self.core_radius)
        if self.axis is not None:
            check_nonzero_vectors(f"{name}.axis", param_keyframe_values(self.axis))

    @property
    def shared_axis(self) -> bool:
        """Whether one axis (shape (3,)) serves the whole group: parallel lines."""
        return self.axis is None or len(param_shape(self.axis)) == 1

    def _axis_at(self, t):
        if self.axis is None:
            return jnp.array([0.0, 0.0, 1.0], evaluate(self.centre, t).dtype)
        return evaluate(self.axis, t)

    def line_geometry(self, t):
        """Centres (K, 3), unit axes (K, 3) and core radii (K,) at time t."""
        c = evaluate(self.centre, t)
        a = self._axis_at(t)
        a = unit(jnp.broadcast_to(a, c.shape) if a.ndim == 1 else a)
        return c, a, evaluate(self.core_radius, t)

    def _plane_sum(self, X, t, term) -> Components:
        """sum_k of in-plane fields, projected back to 3D.

        ``term(k, du, dw, r2, rc)`` gives line k's field (U, W) in its plane's frame
        (e1, e2) from the in-plane offsets (du, dw) of the points. With a shared axis the
        points are projected onto the plane once for the group and the sum is projected back
        once: per primitive the work is then that of a 2D field.
        """
        c = evaluate(self.centre, t)
        rc = evaluate(self.core_radius, t)
        if self.axis is None:
            # vertical lines, known at trace time: the plane is (x, y), nothing to project
            def vertical(k):
                du, dw = X[0] - c[k, 0], X[1] - c[k, 1]
                return term(k, du, dw, du * du + dw * dw, rc[k], _EX, _EY)

            big_u, big_w = _sum_over(self.size, vertical, X, width=2)
            return big_u, big_w, jnp.zeros((), big_u.dtype)
        a = evaluate(self.axis, t)
        if self.shared_axis:
            e1, e2 = perpendicular_frame(unit(a[None, :]))
            e1, e2 = e1[0], e2[0]
            u = X[0] * e1[0] + X[1] * e1[1] + X[2] * e1[2]
            w = X[0] * e2[0] + X[1] * e2[1] + X[2] * e2[2]
            cu = c[:, 0] * e1[0] + c[:, 1] * e1[1] + c[:, 2] * e1[2]
            cw = c[:, 0] * e2[0] + c[:, 1] * e2[1] + c[:, 2] * e2[2]

            def planar(k):
                du, dw = u - cu[k], w - cw[k]
                return term(k, du, dw, du * du + dw * dw, rc[k], e1, e2)

            if self.size <= UNROLL_MAX:
                # Summed as a reduction so that XLA materialises the in-plane sums once:
                # as plain adds it would recompute them inside each of the three outputs.
                terms = [planar(k) for k in range(self.size)]
                big_u = jnp.sum(jnp.stack([tk[0] for tk in terms]), axis=0)
                big_w = jnp.sum(jnp.stack([tk[1] for tk in terms]), axis=0)
            else:
                big_u, big_w = _sum_over(self.size, planar, X, width=2)
            return _in_plane(big_u, big_w, e1, e2)

        e1, e2 = perpendicular_frame(unit(a))

        def spatial(k):
            dx, dy, dz = X[0] - c[k, 0], X[1] - c[k, 1], X[2] - c[k, 2]
            du = dx * e1[k, 0] + dy * e1[k, 1] + dz * e1[k, 2]
            dw = dx * e2[k, 0] + dy * e2[k, 1] + dz * e2[k, 2]
            uu, ww = term(k, du, dw, du * du + dw * dw, rc[k], e1[k], e2[k])
            return _in_plane(uu, ww, e1[k], e2[k])

        return _components(_sum_over(self.size, spatial, X))

    def _local(self, x, t):
        """Per-primitive perpendicular offsets p (K, ..., 3), r2 and frames, for potentials."""
        c, a, rc = self.line_geometry(t)
        x = jnp.asarray(x)[..., None, :]
        d = x - c
        p = d - jnp.sum(d * a, -1, keepdims=True) * a
        r2 = jnp.sum(p * p, -1)
        return p, r2, a, rc


def _angle(p, e1, e2):
    """Polar angle of p in the (e1, e2) plane, with a finite gradient on the axis itself."""
    u, w = jnp.sum(p * e1, -1), jnp.sum(p * e2, -1)
    on_axis = (u == 0) & (w == 0)
    return jnp.where(on_axis, 0.0, jnp.arctan2(w, jnp.where(on_axis, 1.0, u)))


def _safe_log_r2(r2, tiny=1e-30):
    return jnp.log(jnp.maximum(r2, tiny))


def _line_log_potential(r2, rc, profile):
    """G(r2) with dG/dr2 = h/2: the regularised ln r (exact for every profile but LO's core)."""
    if profile == "softened":
        return 0.5 * jnp.log(r2 + rc * rc)
    if profile == "compact":
        c2 = rc * rc
        s = r2 / c2
        big_p = s * (4.0 + s * (-3.0 + s * (4.0 / 3.0 - s / 4.0)))
        inside = 0.5 * jnp.log(c2) + 0.5 * (big_p - 25.0 / 12.0)
        return jnp.where(s < 1.0, inside, 0.5 * _safe_log_r2(r2))
    return 0.5 * _safe_log_r2(r2)  # Lamb-Oseen: the singular ln r, valid outside the core


class LineSource(AbstractLinePrimitive):
    """Line sources (a > 0) and sinks (a < 0) along lines (eq 2): v_r = a / (2 pi r).

    Arguments:
        centre: a point on each line in m, shape (K, 3) (or a Track (M, K, 3)).
        strength: a, the volume flux per unit length in m^2/s; a number or shape (K,).
        axis: line directions. None (default): vertical lines along z, fixed (the fastest
            case). A (3,) direction shared by the group, or (K, 3) per line (need not be unit;
            may be Tracks): then the axis is a parameter like any other.
        core_radius: R_c in m, a number or shape (K,); default 0.05.
        profile: core profile, see :mod:`aerodiff.flow.profiles`; default ``"compact"``.

    Flux through a coaxial cylinder of radius R, per unit length: a g(R).
    """

    strength: Float[Array, " K"] | Track

    def __init__(self, centre: Parameter, strength: Parameter, axis: Parameter | None = None,
                 core_radius: Parameter = 0.05, profile: str = "compact",
                 window: Window | None = None):
        self._init_line(centre, axis, core_radius, profile, {"strength": strength}, window)

    def _field(self, X, t):
        q = evaluate(self.strength, t) * INV_2PI

        def term(k, du, dw, r2, rc, e1, e2):
            f = q[k] * _profiles.line_radial(r2, rc, self.profile)[0]
            return f * du, f * dw

        return self._plane_sum(X, t, term)

    @pointwise
    def potential(self, x, t=0.0):
        _, r2, _, rc = self._local(x, t)
        g = _line_log_potential(r2, rc, self.profile)
        return jnp.sum(evaluate(self.strength, t) * INV_2PI * g, axis=-1)

    @pointwise
    def stream_function(self, x, t=0.0):
        """psi = a theta / (2 pi) (exact outside the core); branch cut along -e1."""
        p, _, a, _ = self._local(x, t)
        e1, e2 = perpendicular_frame(a)
        return jnp.sum(evaluate(self.strength, t) * INV_2PI * _angle(p, e1, e2), axis=-1)

    def speed_bound(self) -> float:
        peak = _profiles.peak_factors("line", self.profile)[0]
        return float(np.sum(_max_abs(self.strength) / _min(self.core_radius))) * (
            INV_2PI * peak * 1.01)

    def _unwindowed_gradient_bound(self) -> float:
        return _line_monopole_gradient(self.strength, self.core_radius, self.profile)


class LineVortex(AbstractLinePrimitive):
    """Line vortices (eq 3): v_theta = b / (2 pi r), right-handed about ``axis``.

    Arguments:
        centre: a point on each line in m, shape (K, 3) (or a Track (M, K, 3)).
        strength: b, the circulation in m^2/s; a number or shape (K,).
        axis: None (vertical, fixed), (3,) shared or (K, 3); see :class:`LineSource`.
        core_radius: R_c in m, a number or shape (K,); default 0.05.
        profile: core profile; default ``"compact"``.

    Circulation around a coaxial circle of radius R: b g(R).
    """

    strength: Float[Array, " K"] | Track

    def __init__(self, centre: Parameter, strength: Parameter, axis: Parameter | None = None,
                 core_radius: Parameter = 0.05, profile: str = "compact",
                 window: Window | None = None):
        self._init_line(centre, axis, core_radius, profile, {"strength": strength}, window)

    def _field(self, X, t):
        q = evaluate(self.strength, t) * INV_2PI

        def term(k, du, dw, r2, rc, e1, e2):
            f = q[k] * _profiles.line_radial(r2, rc, self.profile)[0]
            return -f * dw, f * du  # axis x (du e1 + dw e2) = du e2 - dw e1

        return self._plane_sum(X, t, term)

    @pointwise
    def potential(self, x, t=0.0):
        """phi = b theta / (2 pi): multivalued (cut along -e1), exact outside the core only."""
        p, _, a, _ = self._local(x, t)
        e1, e2 = perpendicular_frame(a)
        return jnp.sum(evaluate(self.strength, t) * INV_2PI * _angle(p, e1, e2), axis=-1)

    @pointwise
    def stream_function(self, x, t=0.0):
        """psi = -b G(r) / (2 pi), the regularised -b ln r / (2 pi): valid everywhere."""
        _, r2, _, rc = self._local(x, t)
        g = _line_log_potential(r2, rc, self.profile)
        return -jnp.sum(evaluate(self.strength, t) * INV_2PI * g, axis=-1)

    def speed_bound(self) -> float:
        peak = _profiles.peak_factors("line", self.profile)[0]
        return float(np.sum(_max_abs(self.strength) / _min(self.core_radius))) * (
            INV_2PI * peak * 1.01)

    def _unwindowed_gradient_bound(self) -> float:
        return _line_monopole_gradient(self.strength, self.core_radius, self.profile)


class SpiralVortex(AbstractLinePrimitive):
    """Coincident line vortices and sources/sinks: the paper's cyclone in one primitive.

    The sum of a :class:`LineVortex` of circulation ``strength`` (b) and a
    :class:`LineSource` of flux ``source_strength`` (a, negative for a sink) on the same
    lines; streamlines are logarithmic spirals. Equal to the two primitives added, at about
    the cost of one (they share the geometry and the core profile).

    Arguments:
        centre: a point on each line in m, shape (K, 3) (or a Track (M, K, 3)).
        strength: b, the circulation in m^2/s; a number or shape (K,).
        source_strength: a, the volume flux per unit length in m^2/s; a number or (K,).
        axis, core_radius, profile: as for :class:`LineVortex`.
    """

    strength: Float[Array, " K"] | Track
    source_strength: Float[Array, " K"] | Track

    def __init__(self, centre: Parameter, strength: Parameter, source_strength: Parameter,
                 axis: Parameter | None = None, core_radius: Parameter = 0.05,
                 profile: str = "compact", window: Window | None = None):
        self._init_line(centre, axis, core_radius, profile,
                        {"strength": strength, "source_strength": source_strength}, window)

    def _parts(self):
        c, a, rc, prof = self.centre, self.axis, self.core_radius, self.profile
        return (LineVortex(c, self.strength, axis=a, core_radius=rc, profile=prof),
                LineSource(c, self.source_strength, axis=a, core_radius=rc, profile=prof))

    def _field(self, X, t):
        b = evaluate(self.strength, t) * INV_2PI
        a = evaluate(self.source_strength, t) * INV_2PI

        def term(k, du, dw, r2, rc, e1, e2):
            h = _profiles.line_radial(r2, rc, self.profile)[0]
            fa, fb = a[k] * h, b[k] * h
            return fa * du - fb * dw, fa * dw + fb * du

        return self._plane_sum(X, t, term)

    def potential(self, x, t=0.0):
        """Sum of the vortex's (multivalued, outside the core) and the source's potential."""
        vortex, source = self._parts()
        return vortex.potential(x, t) + source.potential(x, t)

    def stream_function(self, x, t=0.0):
        vortex, source = self._parts()
        return vortex.stream_function(x, t) + source.stream_function(x, t)

    def speed_bound(self) -> float:
        vortex, source = self._parts()
        return vortex.speed_bound() + source.speed_bound()

    def _unwindowed_gradient_bound(self) -> float:
        return sum(_line_monopole_gradient(a, self.core_radius, self.profile)
                   for a in (self.strength, self.source_strength))


class LineDoublet(AbstractLinePrimitive):
    """Line doublets: the flow around a circular cylinder when added to a uniform flow.

    phi = (m . p) h(r^2) / (2 pi) with p the offset perpendicular to the axis; singular
    h = 1/r^2. A uniform flow U plus a doublet of moment m = 2 pi U R^2 (parallel to U) is
    the potential flow past a cylinder of radius R (use :meth:`cylinder`).

    Arguments:
        centre: points on the lines in m, shape (K, 3).
        moment: m in m^3/s, shape (K, 3); its part along ``axis`` is ignored.
        axis, core_radius, profile: as for :class:`LineSource`.
    """

    moment: Float[Array, "K 3"] | Track

    def __init__(self, centre: Parameter, moment: Parameter, axis: Parameter | None = None,
                 core_radius: Parameter = 0.05, profile: str = "compact",
                 window: Window | None = None):
        cls = type(self).__name__
        k = _group_size(cls, centre)
        self._init_line(centre, axis, core_radius, profile, {}, window)
        self.moment = _vector_param(f"{cls}.moment", moment, k)
        check_same_size(cls, {"centre": k, "moment": param_shape(self.moment)[0]})

    @classmethod
    def cylinder(cls, centre, radius, velocity, axis=(0.0, 0.0, 1.0), core_fraction=0.5):
        """The doublet that turns the uniform ``velocity`` around a cylinder of ``radius``."""
        c = jnp.atleast_2d(jnp.asarray(centre, jnp.result_type(float)))
        u = jnp.asarray(velocity, jnp.result_type(float))
        r = jnp.broadcast_to(jnp.asarray(radius, u.dtype), c.shape[:1])
        m = 2 * math.pi * r[:, None] ** 2 * u[None, :]
        return cls(c, m, axis=axis, core_radius=core_fraction * r)

    def _moment(self, a, t):
        m = evaluate(self.moment, t)
        return m - jnp.sum(m * a, -1, keepdims=True) * a

    def _field(self, X, t):
        m = evaluate(self.moment, t) * INV_2PI

        def term(k, du, dw, r2, rc, e1, e2):
            h, dh = _profiles.line_radial(r2, rc, self.profile)
            m1 = m[k, 0] * e1[0] + m[k, 1] * e1[1] + m[k, 2] * e1[2]  # in-plane moment
            m2 = m[k, 0] * e2[0] + m[k, 1] * e2[1] + m[k, 2] * e2[2]
            f = 2.0 * dh * (m1 * du + m2 * dw)
            return h * m1 + f * du, h * m2 + f * dw

        return self._plane_sum(X, t, term)

    @pointwise
    def potential(self, x, t=0.0):
        p, r2, a, rc = self._local(x, t)
        h = _profiles.line_radial(r2, rc, self.profile)[0]
        m = self._moment(a, t)
        return jnp.sum(jnp.sum(p * m, -1) * h * INV_2PI, axis=-1)

    @pointwise
    def stream_function(self, x, t=0.0):
        """psi = -((m x p) . axis) / (2 pi r^2): exact outside the core."""
        p, r2, a, _ = self._local(x, t)
        h = jnp.where(r2 > 0, 1.0 / jnp.where(r2 > 0, r2, 1.0), 0.0)
        m = self._moment(a, t)
        return -jnp.sum(jnp.sum(jnp.cross(m, p) * a, -1) * h * INV_2PI, axis=-1)

    def speed_bound(self) -> float:
        peak = _profiles.peak_factors("line", self.profile)[1]
        return float(np.sum(_max_abs(self.moment) / _min(self.core_radius) ** 2)) * (
            INV_2PI * peak * 1.01)

    def _unwindowed_gradient_bound(self) -> float:
        peak = _profiles.gradient_peak_factors("line", self.profile)[1]
        return float(np.sum(_max_abs(self.moment) / _min(self.core_radius) ** 3)) * (
            INV_2PI * peak * 1.01)


class _PointGroup(AbstractPrimitive):
    centre: Float[Array, "K 3"] | Track
    core_radius: Float[Array, " K"] | Track
    profile: str = eqx.field(static=True)
    window: Window | None

    def _init_point(self, centre, core_radius, profile, window=None):
        cls = type(self).__name__
        self.window = _check_window(f"{cls}.window", window)
        k = _group_size(cls, centre)
        self.centre = _vector_param(f"{cls}.centre", centre, k)
        self.core_radius = _strength_param(f"{cls}.core_radius", core_radius, k)
        if profile not in _profiles.POINT_PROFILES:
            raise ValueError(
                f"{cls}.profile must be one of {_profiles.POINT_PROFILES}, got {profile!r}"
            )
        self.profile = profile
        return k

    @property
    def size(self) -> int:
        return param_shape(self.centre)[0]

    def validate(self, name: str) -> None:
        _check_core_radius(name, self.core_radius)

    def _offset(self, X, c, k):
        dx, dy, dz = X[0] - c[k, 0], X[1] - c[k, 1], X[2] - c[k, 2]
        return (dx, dy, dz), dx * dx + dy * dy + dz * dz


class PointSource(_PointGroup):
    """Point sources (a > 0) and sinks (a < 0) in 3D: v = a r_hat / (4 pi r^2).

    Arguments:
        centre: positions in m, shape (K, 3) (or a Track (M, K, 3)).
        strength: a, the volume flux in m^3/s; a number or shape (K,).
        core_radius: R_c in m, a number or shape (K,); default 0.05.
        profile: ``"compact"`` (default) or ``"softened"``.

    Flux through a sphere of radius R around the centre: a g(R).
    """

    strength: Float[Array, " K"] | Track

    def __init__(self, centre: Parameter, strength: Parameter, core_radius: Parameter = 0.05,
                 profile: str = "compact", window: Window | None = None):
        k = self._init_point(centre, core_radius, profile, window)
        self.strength = _strength_param("PointSource.strength", strength, k)
        check_same_size("PointSource", {"centre": k, "strength": param_shape(self.strength)[0],
                                        "core_radius": param_shape(self.core_radius)[0]})
        self.validate("PointSource")

    def _field(self, X, t):
        c = evaluate(self.centre, t)
        rc = evaluate(self.core_radius, t)
        q = evaluate(self.strength, t) * INV_4PI

        def term(k):
            d, r2 = self._offset(X, c, k)
            f = q[k] * _profiles.point_radial(r2, rc[k], self.profile)[0]
            return f * d[0], f * d[1], f * d[2]

        return _components(_sum_over(self.size, term, X))

    @pointwise
    def potential(self, x, t=0.0):
        c = evaluate(self.centre, t)
        rc = evaluate(self.core_radius, t)
        d = jnp.asarray(x)[..., None, :] - c
        r2 = jnp.sum(d * d, -1)
        g = _point_inverse_r(r2, rc, self.profile)
        return jnp.sum(evaluate(self.strength, t) * INV_4PI * g, axis=-1)

    def speed_bound(self) -> float:
        peak = _profiles.peak_factors("point", self.profile)[0]
        return float(np.sum(_max_abs(self.strength) / _min(self.core_radius) ** 2)) * (
            INV_4PI * peak * 1.01)

    def _unwindowed_gradient_bound(self) -> float:
        peak = _profiles.gradient_peak_factors("point", self.profile)[0]
        return float(np.sum(_max_abs(self.strength) / _min(self.core_radius) ** 3)) * (
            INV_4PI * peak * 1.01)


def _point_inverse_r(r2, rc, profile):
    """G3(r2) with dG3/dr2 = h/2: the regularised -1/r."""
    if profile == "softened":
        return -jax.lax.rsqrt(r2 + rc * rc)
    u = r2 / (rc * rc)
    q = _profiles._Q
    big_q = u * (q[0] + u * (q[1] / 2 + u * (q[2] / 3 + u * q[3] / 4)))
    big_q1 = q[0] + q[1] / 2 + q[2] / 3 + q[3] / 4
    inside = -1.0 / rc + (big_q - big_q1) / (2.0 * rc)
    outside = -jax.lax.rsqrt(jnp.where(u < 1.0, rc * rc, r2))
    return jnp.where(u < 1.0, inside, outside)


class PointDoublet(_PointGroup):
    """Point doublets: the flow around a sphere when added to a uniform flow.

    phi = (m . d) / (4 pi r^3) (regularised in the core). A uniform flow U plus a doublet of
    moment m = 2 pi U R^3 is the potential flow past a sphere of radius R (:meth:`sphere`).

    Arguments:
        centre: positions in m, shape (K, 3).
        moment: m in m^4/s, shape (K, 3).
        core_radius, profile: as for :class:`PointSource`.
    """

    moment: Float[Array, "K 3"] | Track

    def __init__(self, centre: Parameter, moment: Parameter, core_radius: Parameter = 0.05,
                 profile: str = "compact", window: Window | None = None):
        k = self._init_point(centre, core_radius, profile, window)
        self.moment = _vector_param("PointDoublet.moment", moment, k)
        check_same_size("PointDoublet", {"centre": k, "moment": param_shape(self.moment)[0],
                                         "core_radius": param_shape(self.core_radius)[0]})
        self.validate("PointDoublet")

    @classmethod
    def sphere(cls, centre, radius, velocity, core_fraction=0.5):
        """The doublet that turns the uniform ``velocity`` around a sphere of ``radius``."""
        c = jnp.atleast_2d(jnp.asarray(centre, jnp.result_type(float)))
        u = jnp.asarray(velocity, jnp.result_type(float))
        r = jnp.broadcast_to(jnp.asarray(radius, u.dtype), c.shape[:1])
        return cls(c, 2 * math.pi * r[:, None] ** 3 * u[None, :], core_radius=core_fraction * r)

    def _field(self, X, t):
        c = evaluate(self.centre, t)
        rc = evaluate(self.core_radius, t)
        m = evaluate(self.moment, t) * INV_4PI

        def term(k):
            d, r2 = self._offset(X, c, k)
            h, dh = _profiles.point_radial(r2, rc[k], self.profile)
            f = 2.0 * dh * (m[k, 0] * d[0] + m[k, 1] * d[1] + m[k, 2] * d[2])
            return h * m[k, 0] + f * d[0], h * m[k, 1] + f * d[1], h * m[k, 2] + f * d[2]

        return _components(_sum_over(self.size, term, X))

    @pointwise
    def potential(self, x, t=0.0):
        c = evaluate(self.centre, t)
        rc = evaluate(self.core_radius, t)
        d = jnp.asarray(x)[..., None, :] - c
        h = _profiles.point_radial(jnp.sum(d * d, -1), rc, self.profile)[0]
        return jnp.sum(jnp.sum(d * evaluate(self.moment, t), -1) * h * INV_4PI, axis=-1)

    def speed_bound(self) -> float:
        peak = _profiles.peak_factors("point", self.profile)[1]
        return float(np.sum(_max_abs(self.moment) / _min(self.core_radius) ** 3)) * (
            INV_4PI * peak * 1.01)

    def _unwindowed_gradient_bound(self) -> float:
        peak = _profiles.gradient_peak_factors("point", self.profile)[1]
        return float(np.sum(_max_abs(self.moment) / _min(self.core_radius) ** 4)) * (
            INV_4PI * peak * 1.01)


__all__ = [
    "AbstractPrimitive",
    "LineDoublet",
    "LineSource",
    "LineVortex",
    "PointDoublet",
    "PointSource",
    "SpiralVortex",
    "Uniform",
    "is_concrete",
]
