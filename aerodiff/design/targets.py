"""Design targets: what the animator asks of the bodies, turned into smooth residuals.

A target names a body group of the scene (``"leaves"``), optionally a subset of its bodies by
index, and says where their centroids must be: inside a region at a time (:class:`Keyframe`),
along a timed path (:class:`Path`), through a bin's mouth before a deadline (:class:`Capture`)
or out of a region all the time (:class:`Avoid`); or how leaves face (:class:`Orient`), how
fast bodies move (:class:`Velocity`) and where they come to rest on the ground
(:class:`Land`) at a time. Each target maps a :class:`~aerodiff.Trajectory` to

- ``residuals(traj)``: a weighted residual vector for least squares, in metres (Orient:
  radians; Velocity and Land's speed term: m/s), smooth and
  finite (with finite gradients) everywhere, exactly 0 where the target is met and growing
  like the distance to it far away, so that a solver sees a slope while a leaf is still far
  from where it should go;
- ``met(traj)``: per selected body, whether the target is met (the hard criterion of reports).

Times between saved frames are interpolated linearly between the two neighbouring frames.
Distances outside a region pass through :func:`smooth_hinge`, ``max(s, 0)`` with its corner
rounded over ``HINGE_WIDTH`` = 5 mm. Targets see centroids only (Orient: the leaves' saved
orientations; Velocity and Land: the centroids' velocity between frames). A target's
region is not solid: bodies collide only with the scene's obstacles (``Scene(obstacles=)``),
and a Capture whose region is a solid :class:`~aerodiff.Bin` counts who is inside it.
"""

from __future__ import annotations

import abc
import copy
import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from .._checks import as_float_array, brief, is_concrete
from .._numerics import safe_norm, unit
from ..body.leaves import Leaves, quaternion_to_matrix
from ..geometry import AbstractRegion, Box, Cylinder, Disk, Point, Sphere
from ..obstacles import AbstractObstacle, Bin
from ..rigs import carried_by, in_frame
from ..sim import Trajectory
from ..tracks import catmull_rom, interpolate

HINGE_WIDTH = 0.005
"""m: the width over which :func:`smooth_hinge` rounds the corner of max(s, 0)."""

FRONT_PENALTY = 1.0
"""Weight of the "approach from the front" term of a mouth :class:`Capture`'s gap."""

ORIENT_TOLERANCE = math.radians(10.0)
"""rad: how far an :class:`Orient` target's leaf normal may be off, unless told."""

VELOCITY_TOLERANCE = 0.1
"""m/s: how far a :class:`Velocity` target's velocity may be off, unless told."""

REST_SPEED = 0.05
"""m/s: below this speed a body counts as resting for :class:`Land`, unless told."""


def smooth_hinge(s: Float[ArrayLike, "..."], width: float = HINGE_WIDTH) -> Float[Array, "..."]:
    """max(s, 0) with a rounded corner: 0 for s <= 0, s^2 / (2 width) for 0 < s < width and
    s - width / 2 beyond (m in, m out). Continuously differentiable, exactly 0 inside."""
    s = jnp.asarray(s)
    s_pos = jnp.maximum(s, 0.0)
    return jnp.where(s < width, s_pos * s_pos / (2.0 * width), s - 0.5 * width)


def goal_hinge(s: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    """The residual of a distance ``s`` outside a goal: :func:`smooth_hinge` of
    ``s + HINGE_WIDTH``. It vanishes only once a body is ``HINGE_WIDTH`` inside, so that a
    solver that drives it to zero leaves the bodies inside, not on the boundary (where a
    hinge with a flat corner would park them, unmet, and converge slowly)."""
    return smooth_hinge(jnp.asarray(s) + HINGE_WIDTH)


def _segments_to(times: Array, x: Array, t_end: float | None):
    """Straight segments between consecutive frames, cut at ``t_end`` (None: not cut).

    Returns (start points (S, B, 3), end points (S, B, 3), valid (S,)): segment s runs from
    frame s to frame s + 1, or to the interpolated state at ``t_end`` if that comes first;
    segments starting at or after ``t_end`` are invalid (the first one never is). A single
    frame gives one segment of zero length.
    """
    if times.shape[0] == 1:
        return x, x, jnp.ones((1,), bool)
    t0, t1 = times[:-1], times[1:]
    a, b = x[:-1], x[1:]
    if t_end is None:
        return a, b, jnp.ones(t0.shape, bool)
    u = jnp.clip((jnp.minimum(t1, t_end) - t0) / (t1 - t0), 0.0, 1.0)
    b = a + u[:, None, None] * (b - a)
    valid = (t0 < t_end) | (jnp.arange(t0.shape[0]) == 0)
    return a, b, valid


def _plane_crossing(disk: Disk, a: Array, b: Array):
    """Heights of segment ends above the disk's plane and the segment's point nearest to it.

    For a segment that crosses the plane that point is the crossing point, otherwise the end
    nearer the plane. Returns (h_a, h_b, point) of shapes (...), (...), (..., 3).
    """
    ha, hb = disk.height(a), disk.height(b)
    den = ha - hb
    ok = jnp.abs(den) > 1e-12
    # A segment parallel to the plane: either end will do; the division is kept safe.
    s = jnp.where(ok, jnp.clip(ha / jnp.where(ok, den, 1.0), 0.0, 1.0), 0.0)
    return ha, hb, a + s[..., None] * (b - a)


def _crossed_disk(disk: Disk, a: Array, b: Array, front_to_back: bool) -> Array:
    """Whether each segment a -> b passes through the disk (within its radius); with
    ``front_to_back`` only from the +normal side (strictly in front) to behind or onto it."""
    ha, hb, p = _plane_crossing(disk, a, b)
    through = disk.radial_distance(p) <= disk.radius
    if front_to_back:
        return through & (ha > 0) & (hb <= 0)
    return through & (ha * hb <= 0) & (ha != hb)


def _frame_rms_scale(times: Array, mask: Array | None = None) -> Array:
    """Per-frame factor 1 / sqrt(n) over the n frames of ``mask`` (0 elsewhere): the squared
    sum of scaled residuals is then their mean over frames, whatever the frame rate."""
    if mask is None:
        return jnp.full(times.shape, 1.0 / math.sqrt(times.shape[0]), times.dtype)
    n = jnp.maximum(jnp.sum(mask), 1).astype(times.dtype)
    return jnp.where(mask, 1.0 / jnp.sqrt(n), 0.0)


def _region_name(region) -> str:
    return type(region).__name__


def _time_text(t: float) -> str:
    return f"{float(f'{float(t):.6g}')} s"  # 6 digits: float32 times print as typed


def _check_common(kind: str, bodies, indices, weight, name):
    """The arguments every target takes: (bodies, indices, weight, name), checked."""
    if not isinstance(bodies, str) or not bodies:
        raise TypeError(f"{kind}: bodies must be the name of a body group (a str), got {bodies!r}")
    if indices is not None:
        if isinstance(indices, str | bytes) or not isinstance(indices, Sequence | np.ndarray):
            raise TypeError(
                f"{kind}({bodies}): indices must be a sequence of body indices or None, "
                f"got {indices!r}"
            )
        try:
            idx = tuple(int(i) for i in indices)
        except (TypeError, ValueError) as e:
            raise TypeError(
                f"{kind}({bodies}): indices must be integers, got {indices!r}"
            ) from e
        if any(i != j for i, j in zip(idx, np.asarray(indices).ravel().tolist(), strict=True)):
            raise TypeError(f"{kind}({bodies}): indices must be integers, got {indices!r}")
        if not idx:
            raise ValueError(f"{kind}({bodies}): indices is empty; use None for all bodies")
        if min(idx) < 0:
            raise ValueError(f"{kind}({bodies}): indices must be non-negative, got {list(idx)}")
        if len(set(idx)) != len(idx):
            raise ValueError(f"{kind}({bodies}): indices contain duplicates: {list(idx)}")
        indices = idx
    weight = _check_number(f"{kind}({bodies})", "weight", weight, minimum=0.0)
    if name is not None and (not isinstance(name, str) or not name.strip()):
        raise TypeError(f"{kind}({bodies}): name must be a non-empty str or None, got {name!r}")
    return bodies, indices, weight, name


def _check_number(owner: str, name: str, value, *, minimum: float | None = None,
                  positive: bool = False) -> float:
    numeric = isinstance(value, int | float | np.number) or (
        eqx.is_array(value) and value.ndim == 0 and is_concrete(value)
        and jnp.issubdtype(value.dtype, jnp.number))
    if isinstance(value, bool) or not numeric:
        raise TypeError(f"{owner}: {name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{owner}: {name} must be finite, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{owner}: {name} must be positive, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{owner}: {name} must be >= {minimum}, got {value!r}")
    return value


def _check_region(kind: str, bodies: str, region) -> AbstractRegion:
    if not isinstance(region, AbstractRegion):
        raise TypeError(
            f"{kind}({bodies}): region must be an aerodiff region (Point, Sphere, Disk, Box, "
            f"Cylinder), got {type(region).__name__}"
        )
    return region


def _flat_box_axes(region) -> list[str]:
    """The axes along which a concrete Box has zero size (none for other regions)."""
    if not isinstance(region, Box) or not is_concrete(region):
        return []
    size = np.asarray(region.hi) - np.asarray(region.lo)
    return [axis for axis, s in zip("xyz", size, strict=True) if s <= 0]


class AbstractTarget(eqx.Module):
    """What a selection of one body group must do; see the module docstring.

    Attributes:
        bodies: name of the body group in the scene (static).
        indices: the selected bodies of the group (static), None for all of them.
        weight: factor on every residual (static, >= 0; 0 keeps a target in reports only).
        name: what the target is to the animator (static), e.g. ``"bin wall, upwind"``; it
            heads the target's label. None for none.
    """

    bodies: eqx.AbstractVar[str]
    indices: eqx.AbstractVar[tuple[int, ...] | None]
    weight: eqx.AbstractVar[float]
    name: eqx.AbstractVar[str | None]

    @property
    def label(self) -> str:
        """A short description for reports and errors, e.g. 'Capture(leaves, Disk, by=4.0 s)',
        after the target's name if it has one ('mouth: Capture(...)')."""
        text = self._kind_label()
        return f"{self.name}: {text}" if self.name else text

    @abc.abstractmethod
    def _kind_label(self) -> str:
        """The label without the name."""

    @abc.abstractmethod
    def residuals(self, traj: Trajectory) -> Float[Array, " R"]:
        """The weighted residuals (m) of ``traj``: smooth, 0 when met, ~distance far away."""

    @abc.abstractmethod
    def met(self, traj: Trajectory) -> Bool[Array, " B"]:
        """Per selected body: whether it meets the target."""

    def met_with_margin(self, traj: Trajectory) -> Bool[Array, " B"]:
        """Per selected body: whether it meets the target with the margin the residual asks
        for (a target without a margin: :meth:`met`). :func:`~aerodiff.solve` ranks designs
        by it: the statistic it optimises."""
        return self.met(traj)

    def validate(self, scene, t1: float) -> None:
        """Check the target against ``scene`` and the simulated span (0, t1] s before tracing.

        Raises:
            ValueError: unknown body group, indices out of range, times outside the span,
                regions that cannot hold a body; the message names the target and parameter.
        """
        groups = sorted(scene.bodies)
        if self.bodies not in scene.bodies:
            raise ValueError(
                f"{self.label}: bodies = {self.bodies!r} is not a body group of the scene; "
                f"the groups are {groups}"
            )
        if self.indices is not None:
            n = scene.bodies[self.bodies].count
            bad = [i for i in self.indices if i >= n]
            if bad:
                raise ValueError(
                    f"{self.label}: indices {bad} are out of range for body group "
                    f"{self.bodies!r} of {n} bodies (valid: 0 to {n - 1})"
                )
        self._check_born(scene)

    def _first_time(self) -> float | None:
        """The earliest time (s) at which the target reads where its bodies are; None for
        one that reads the whole flight (Avoid)."""
        for field in ("time", "by"):
            if hasattr(self, field):
                return float(getattr(self, field))
        times = getattr(self, "times", None)
        return None if times is None else float(np.min(np.asarray(times)))

    def _check_born(self, scene) -> None:
        """A timed target sees only bodies born by its time (``Scene.births``)."""
        births = getattr(scene, "births", {}).get(self.bodies)
        first = self._first_time()
        if births is None or first is None or not is_concrete(births):
            return
        b = np.asarray(births, float)
        picked = np.arange(b.size) if self.indices is None else np.asarray(self.indices)
        late = [int(i) for i in picked if b[i] > first * (1 + 1e-9)]
        if late:
            raise ValueError(
                f"{self.label}: bodies {late[:5]}{' ...' if len(late) > 5 else ''} of "
                f"{self.bodies!r} are born after t = {first:g} s (Scene.births, up to "
                f"{b[late].max():g} s), when this target looks at them; select the bodies born "
                "by then (indices=...) or move the target later")

    def _span_error(self, name: str, t: float, t1: float) -> None:
        if not 0.0 < t <= t1 * (1 + 1e-9):
            raise ValueError(
                f"{self.label}: {name} = {t} s is outside the simulated span (0, {t1}] s"
            )

    def _centroids(self, traj: Trajectory) -> Float[Array, "F B 3"]:
        c = traj[self.bodies].centroids
        if self.indices is not None:
            c = c[:, np.asarray(self.indices)]
        return c

    def _group_text(self) -> str:
        if self.indices is None:
            return self.bodies
        if len(self.indices) <= 4:
            return f"{self.bodies}[{', '.join(map(str, self.indices))}]"
        return f"{self.bodies}[{len(self.indices)} bodies]"


class Keyframe(AbstractTarget):
    """The selected bodies are inside ``region`` at ``time``.

    Arguments:
        bodies: the body group's name.
        time: s, in the simulated span (0, t1]; need not fall on a saved frame.
        region: a :class:`~aerodiff.Point` (with its tolerance), Sphere, Box, Cylinder or
            Disk (flat: a body within ``HINGE_WIDTH`` of it counts as on it).
        indices: the selected bodies of the group, None for all.
        weight: factor on the residuals.
        name: what the target is (e.g. "mouth"), heading its label; None for none.

    Residuals (B,): ``weight * goal_hinge(region.signed_distance(centroid(time)))``.
    """

    bodies: str = eqx.field(static=True)
    time: float = eqx.field(static=True)
    region: AbstractRegion
    indices: tuple[int, ...] | None = eqx.field(static=True)
    weight: float = eqx.field(static=True)
    name: str | None = eqx.field(static=True)

    def __init__(self, bodies: str, time: float, region: AbstractRegion, *,
                 indices: Sequence[int] | None = None, weight: float = 1.0,
                 name: str | None = None):
        self.bodies, self.indices, self.weight, self.name = _check_common(
            "Keyframe", bodies, indices, weight, name)
        self.time = _check_number(f"Keyframe({bodies})", "time", time)
        self.region = _check_region("Keyframe", bodies, region)

    def _kind_label(self) -> str:
        return (f"Keyframe({self._group_text()}, {_region_name(self.region)}, "
                f"t={_time_text(self.time)})")

    def validate(self, scene, t1: float) -> None:
        super().validate(scene, t1)
        self._span_error("time", self.time, t1)
        flat = _flat_box_axes(self.region)
        if flat:
            raise ValueError(
                f"{self.label}: region Box has zero size along {', '.join(flat)}, so no body "
                "can be inside it; give it a thickness"
            )

    def _distance(self, traj):
        x = interpolate(traj.times, self._centroids(traj), self.time)
        return self.region.signed_distance(x)

    def residuals(self, traj: Trajectory) -> Float[Array, " B"]:
        d = self._distance(traj)
        # a Disk has no inside to aim into: its residual is the plain hinge of the distance
        return self.weight * (smooth_hinge(d) if isinstance(self.region, Disk) else goal_hinge(d))

    def met(self, traj: Trajectory) -> Bool[Array, " B"]:
        slack = HINGE_WIDTH if isinstance(self.region, Disk) else 0.0
        return self._distance(traj) <= slack


class Path(AbstractTarget):
    """The selected bodies follow an animator's timed path.

    Arguments:
        bodies: the body group's name.
        points: key points of the path in m, shape (P, 3), P >= 2.
        times: s, shape (P,), strictly increasing, in (0, t1].
        indices: the selected bodies of the group, None for all.
        tolerance: m, how far from the path a body may be (> 0).
        spline: a C1 Catmull-Rom spline through the key points instead of a polyline.
        weight: factor on the residuals.
        name: what the target is (e.g. "mouth"), heading its label; None for none.

    Each selected body follows the path on its own (not the group's mean). Residuals, each
    ``weight * goal_hinge(|centroid - path| - tolerance)``:

    - (P * B) at the key points: each body at each key time against its key point;
    - (F * B) at every saved frame within [times[0], times[-1]] against the path at that
      frame's time (0 at other frames), scaled by sqrt(P / n) over the n frames in the window,
      so that the frames together weigh as much as the key points, whatever the frame rate.

    Met: every key point within ``tolerance`` at its time.
    """

    bodies: str = eqx.field(static=True)
    points: Float[Array, "P 3"]
    times: Float[Array, " P"]
    indices: tuple[int, ...] | None = eqx.field(static=True)
    tolerance: float = eqx.field(static=True)
    spline: bool = eqx.field(static=True)
    weight: float = eqx.field(static=True)
    name: str | None = eqx.field(static=True)

    def __init__(self, bodies: str, points, times, *, indices: Sequence[int] | None = None,
                 tolerance: float = 0.25, spline: bool = False, weight: float = 1.0,
                 name: str | None = None):
        self.bodies, self.indices, self.weight, self.name = _check_common(
            "Path", bodies, indices, weight, name)
        owner = f"Path({bodies})"
        self.points = as_float_array(f"{owner}: points", points, ("P", 3))
        self.times = as_float_array(f"{owner}: times", times, ("P",))
        n_points, n_times = self.points.shape[0], self.times.shape[0]
        if n_points != n_times:
            raise ValueError(
                f"{owner}: points and times must have the same length, got {n_points} points "
                f"and {n_times} times"
            )
        if n_points < 2:
            raise ValueError(
                f"{owner}: a path needs at least 2 key points, got {n_points} "
                "(for one point use a Keyframe with a Point region)"
            )
        if is_concrete(self.times) and not bool(np.all(np.diff(np.asarray(self.times)) > 0)):
            raise ValueError(
                f"{owner}: times must be strictly increasing, got {np.asarray(self.times)!r}"
            )
        self.tolerance = _check_number(owner, "tolerance", tolerance, positive=True)
        if not isinstance(spline, bool):
            raise TypeError(f"{owner}: spline must be True or False, got {spline!r}")
        self.spline = spline

    def _kind_label(self) -> str:
        kind = "spline" if self.spline else "polyline"
        if is_concrete(self.times):
            t = np.asarray(self.times)
            span = f"{_time_text(t[0])[:-2]}-{_time_text(t[-1])}"
        else:
            span = "traced times"
        return f"Path({self._group_text()}, {self.points.shape[0]} points {kind}, {span})"

    def validate(self, scene, t1: float) -> None:
        super().validate(scene, t1)
        if is_concrete(self.times):
            t = np.asarray(self.times)
            if not np.all(np.diff(t) > 0):
                raise ValueError(f"{self.label}: times must be strictly increasing, got {t!r}")
            for k, tk in enumerate(t):
                self._span_error(f"times[{k}]", float(tk), t1)

    def at(self, t: Float[ArrayLike, " F"]) -> Float[Array, "F 3"]:
        """The animator's path (m) at times ``t`` (F,) in s: through ``points`` at ``times``,
        straight or a Catmull-Rom spline; held at its ends outside them."""
        t = jnp.asarray(t, self.times.dtype)
        if self.spline:
            return catmull_rom(self.times, self.points, t)
        return interpolate(self.times, self.points, t)

    def _key_distances(self, traj):
        x = interpolate(traj.times, self._centroids(traj), self.times)  # (P, B, 3)
        return safe_norm(x - self.points[:, None, :])

    def residuals(self, traj: Trajectory) -> Float[Array, " R"]:
        c = self._centroids(traj)
        on_path = self.at(traj.times)
        d_frames = safe_norm(c - on_path[:, None, :])  # (F, B)
        window = (traj.times >= self.times[0]) & (traj.times <= self.times[-1])
        scale = _frame_rms_scale(traj.times, window) * math.sqrt(self.points.shape[0])
        r_frames = scale[:, None] * goal_hinge(d_frames - self.tolerance)
        r_keys = goal_hinge(self._key_distances(traj) - self.tolerance)
        return self.weight * jnp.concatenate([r_frames.ravel(), r_keys.ravel()])

    def met(self, traj: Trajectory) -> Bool[Array, " B"]:
        return jnp.all(self._key_distances(traj) <= self.tolerance, axis=0)


def _was_inside(disk: Disk, starts) -> Bool[Array, "S B"]:
    """Per segment, whether the body had been behind the mouth within its radius at the start
    of this or an earlier segment: it went in through the bin's wall (bodies pass through
    it), and crossing the mouth from inside afterwards is no capture."""
    inside = (disk.height(starts) < 0) & (disk.radial_distance(starts) < disk.radius)
    return jnp.cumsum(inside, axis=0) > 0


def _capturing(disk: Disk, a, b, valid, was_inside) -> Bool[Array, "S B"]:
    """Per segment a -> b, whether it captures the body: valid, through the disk from its
    front, and the body not in the bin before."""
    return _crossed_disk(disk, a, b, front_to_back=True) & ~was_inside & valid[:, None]


def _shrunk(disk: Disk, margin: float) -> Disk:
    """The mouth as a Capture with ``margin`` sees it: its radius less the margin."""
    if not margin:
        return disk
    return eqx.tree_at(lambda d: d.radius, disk, disk.radius - margin)


def _mouth_gap(disk: Disk, a: Array, b: Array) -> Float[Array, "S B"]:
    """How far each segment a -> b is from one that passes through the mouth from its front
    (m; 0 for a capturing one): its point nearest the plane must be within the radius, its
    end on or behind the plane and its start in front of it (Capture's docstring)."""
    ha, hb, p = _plane_crossing(disk, a, b)
    excess = jnp.stack([jnp.maximum(disk.radial_distance(p) - disk.radius, 0.0),
                        jnp.maximum(hb, 0.0)], -1)
    return safe_norm(excess) + FRONT_PENALTY * jnp.maximum(-ha, 0.0)


def _soft_min(gap: Array, keep: Array, tau: float) -> Float[Array, " B"]:
    """-tau log sum exp(-gap / tau) over the kept segments (axis 0); a finite stand-in for
    the others keeps the gradient clean."""
    return -tau * jax.nn.logsumexp(jnp.where(keep, -gap / tau, -1e30), axis=0)


POLISH_INSIDE_RATE = 60.0
"""1/s: the polishing residual's loss of credit per second and metre inside the bin (see
:func:`fair_capture`)."""

POLISH_ROBUST_SCALE = 0.1
"""m: the polishing residual's Cauchy scale (see :func:`fair_capture`)."""


def fair_capture(target: Capture, inside_rate: float = POLISH_INSIDE_RATE,
                 robust_scale: float | None = POLISH_ROBUST_SCALE) -> Capture:
    """A copy of a mouth's :class:`Capture` whose residual does not credit a flight inside the
    bin: the residual :func:`~aerodiff.solve` polishes a design with (its ``polish``).

    ``inside_rate`` (1/s, >= 0): each segment's gap grows by it times the time integral, up to
    the segment's start, of the body's depth inside the bin (behind the mouth's plane and
    within its radius: the smaller, through :func:`smooth_hinge`), so a body drawn in through
    the wall loses the credit of rising to just under the mouth from inside, smoothly.
    ``robust_scale`` (m, > 0, or None): Cauchy's robust loss on each body's residual r,
    ``s sqrt(log(1 + (r / s)^2))`` (about r below s), so that bodies far from the mouth do
    not outweigh those nearly caught. ``met`` is unchanged.
    """
    if not isinstance(target, Capture) or not isinstance(target.region, Disk):
        raise ValueError(f"fair_capture: a Capture of a mouth (a Disk), got {target!r}")
    inside_rate = _check_number("fair_capture", "inside_rate", inside_rate, minimum=0.0)
    if robust_scale is not None:
        robust_scale = _check_number("fair_capture", "robust_scale", robust_scale,
                                     positive=True)
    out = copy.copy(target)
    object.__setattr__(out, "inside_rate", inside_rate)
    object.__setattr__(out, "robust_scale", robust_scale)
    return out


def _time_inside(disk: Disk, a: Array, times: Array) -> Float[Array, "S B"]:
    """Per segment, the time integral (m s) of the body's depth inside the bin before the
    segment's start: the smaller of its depth behind the mouth's plane and inside its radius
    (each through :func:`smooth_hinge`) at the frames before, times their steps."""
    depth = jnp.minimum(smooth_hinge(-disk.height(a)),
                        smooth_hinge(disk.radius - disk.radial_distance(a)))
    dt = (times[1:] - times[:-1])[: a.shape[0], None] if times.shape[0] > 1 else \
        jnp.zeros((1, 1), a.dtype)
    held = jnp.cumsum(depth * dt, axis=0)
    return jnp.concatenate([jnp.zeros_like(held[:1]), held[:-1]], axis=0)


def _cauchy(r: Array, scale: float) -> Array:
    """Cauchy's robust loss as a residual, ``scale sqrt(log(1 + (r / scale)^2))`` for
    r >= 0, smooth at r = 0 (where it is r)."""
    u = r / scale
    small = u < 1e-3
    u_safe = jnp.where(small, 1.0, u)
    factor = jnp.where(small, 1.0 - 0.25 * u * u, jnp.sqrt(jnp.log1p(u_safe * u_safe)) / u_safe)
    return r * factor


def _entry_depth(disk: Disk, a: Array, b: Array, valid: Array, was_inside: Array,
                 outside: Array) -> Float[Array, " B"]:
    """Per body, the depth below the mouth (m) at which it went into the bin through its
    wall: the segment from outside the bin to inside it that does not capture, before any
    capture. Frames join up, so every later segment starts inside: there is at most one."""
    hb = disk.height(b)
    capturing = _capturing(disk, a, b, valid, was_inside)
    entry = (outside & (hb < 0) & (disk.radial_distance(b) < disk.radius) & ~capturing
             & (jnp.cumsum(capturing, axis=0) == 0))
    return jnp.sum(jnp.where(entry, -hb, 0.0), axis=0)


class Capture(AbstractTarget):
    """The selected bodies are caught by a bin by time ``by``.

    Arguments:
        bodies: the body group's name.
        region: a :class:`~aerodiff.Disk` (a bin's mouth) or a volume (Sphere, Box, Cylinder,
            Point).
        by: the deadline in s, in (0, t1].
        indices: the selected bodies of the group, None for all.
        weight: factor on the residuals.
        name: what the target is (e.g. "mouth"), heading its label; None for none.
        softness: m, the temperature tau of the soft minimum over time (> 0).
        entry_penalty: for a mouth, the weight (>= 0, dimensionless) of the depth below the
            mouth at which a body went into the bin through its wall; 0 (default): no such
            term.
        rig: the name of the scene's rig whose coordinates ``region`` is written in (a
            :class:`~aerodiff.Bin`: the rig that carries it; a Disk: the mouth of a bin that
            rides on it): the target reads where the rig was at each frame, and follows a
            solve that frees the rig; None (default): world coordinates.
        margin: m (>= 0, less than a mouth's radius): how far inside the goal the residual
            asks bodies to be: for a mouth, the residual (and :meth:`met_with_margin`, by
            which solve() ranks designs) sees a disk of radius ``radius - margin``; for a
            volume, bodies ``margin`` inside it. ``met`` stays the exact criterion, so a
            design solved with a margin still catches a body whose flight a small change
            (another draw, another CPU's rounding) moves a little; 0 (default): none.

    Mouth (Disk): a body is captured when its centroid crosses the disk's plane from the front
    (+normal) side to the back within the radius at some time t <= by (frames joined by
    straight segments; the bin below then counts as inside, whatever happens later). The
    residual per body is ``weight * goal_hinge(softmin_s gap_s)`` over the segments s up to
    ``by`` (the last one cut at ``by``), with

        gap_s = |(max(rho(p_s) - R, 0), max(h_end, 0))| + FRONT_PENALTY * max(-h_start, 0),
        softmin_s gap_s = -tau log sum_s exp(-gap_s / tau),

    where p_s is the segment's point nearest the disk's plane (its crossing point if it
    crosses), rho its distance from the disk's axis, R the radius and h_start, h_end the
    heights of the segment's ends above the plane. A capturing segment has gap 0. A body in
    front of the mouth has about its distance to the disk; one crossing from behind pays
    for the height it rose through; one behind the plane pays for its depth (it must come
    round to the front). So a body far away sees the gradient of its distance (spread over
    the frames of closest approach) however far it is. The soft minimum lies below the hard
    one by at most tau log(S), so the residual may reach 0 a little (about tau) before a body
    is captured; ``met`` is the exact criterion.

    Bodies pass through a bin's wall. A body that was behind the mouth within its radius
    before any capture went in through the wall and is not captured (``met``). With
    ``entry_penalty`` > 0 its residual says so: only its segments up to its way in count,
    and it pays ``entry_penalty`` times the depth below the plane at which it went in (else
    its nearest segment, just outside the rim, makes it look nearly captured). Set it where
    a solve can lower the loss by sending bodies in through the wall, as a shadow-gradient
    solve of tumbling leaves does (it then catches fewer leaves as the loss falls); the
    built-in leaf problem uses 2.0. For particles solved with exact gradients, :class:`Avoid`
    targets on the bin's wall serve better: the entry penalty makes those solves worse.

    Bin (a solid :class:`~aerodiff.Bin` obstacle of the scene): captured when inside the bin
    at ``by``: above its floor, inside its wall, below its rim (in the bin's frame at that
    time, so a bin whose centre is a Track carries its mouth along). The walls are solid, so
    a body gets in only through the mouth, and one that bounced out does not count. The
    residual per body is ``weight * goal_hinge(cavity(by) + margin)`` for a body inside the
    bin at ``by`` or one that went in through the mouth before (so one that came out again
    is drawn back in), with ``cavity(by)`` the signed distance of its centroid at ``by`` to
    the bin's inside; any other body's is ``weight * goal_hinge(mouth)``, the mouth's gap
    above (the mouth is the disk of the inner radius at the rim; the soft minimum over the
    flight, so a body far away is guided to it; the cavity's distance would pull it through
    the wall). Pass the obstacle that stands in
    the scene (``scene.obstacles["bin"]``): the target reads its pose and size, and does
    not follow a solve that frees them.

    Volume: captured when inside at ``by``; residual
    ``weight * goal_hinge(region.signed_distance(centroid(by)))``.
    """

    bodies: str = eqx.field(static=True)
    region: AbstractRegion
    by: float = eqx.field(static=True)
    indices: tuple[int, ...] | None = eqx.field(static=True)
    weight: float = eqx.field(static=True)
    name: str | None = eqx.field(static=True)
    softness: float = eqx.field(static=True)
    entry_penalty: float = eqx.field(static=True)
    margin: float = eqx.field(static=True)
    rig: str | None = eqx.field(static=True)
    inside_rate: float = eqx.field(static=True)
    robust_scale: float | None = eqx.field(static=True)

    def __init__(self, bodies: str, region: AbstractRegion, by: float, *,
                 indices: Sequence[int] | None = None, weight: float = 1.0,
                 softness: float = 0.01, entry_penalty: float = 0.0, margin: float = 0.0,
                 name: str | None = None, rig: str | None = None):
        self.bodies, self.indices, self.weight, self.name = _check_common(
            "Capture", bodies, indices, weight, name)
        self.region = _check_region("Capture", bodies, region)
        self.by = _check_number(f"Capture({bodies})", "by", by)
        self.softness = _check_number(f"Capture({bodies})", "softness", softness, positive=True)
        self.entry_penalty = _check_number(f"Capture({bodies})", "entry_penalty",
                                           entry_penalty, minimum=0.0)
        self.margin = _check_number(f"Capture({bodies})", "margin", margin, minimum=0.0)
        # the polishing residual (fair_capture, solve's polish), not arguments
        self.inside_rate, self.robust_scale = 0.0, None
        if rig is not None and not isinstance(rig, str):
            raise ValueError(f"Capture({bodies}): rig = {rig!r} must be the name of the "
                             "scene's rig whose coordinates the region is written in")
        self.rig = rig
        if isinstance(self.region, Disk | Bin) and is_concrete(self.region.radius) and \
                np.float32(self.margin) >= np.asarray(self.region.radius, np.float32):
            raise ValueError(f"Capture({bodies}): margin = {self.margin:g} m must be less than "
                             f"the mouth's radius {float(self.region.radius):g} m")

    def mouth(self, rigs: dict | None = None) -> Disk | None:
        """The mouth bodies go in through, in world coordinates: the region itself for a
        Disk, a :class:`~aerodiff.Bin`'s mouth (where the bin is at ``by``) for a bin, None
        for a volume. A bin on a rig needs the scene's ``rigs`` (``scene.rigs``)."""
        if isinstance(self.region, Disk):
            local = self.region
        elif isinstance(self.region, Bin):
            local, there = self.region.mouth(), self.region.at(self.by)
            assert isinstance(there, Bin)
            local = Disk(centre=local.centre + jnp.asarray(there.centre), normal=local.normal,
                         radius=local.radius)
        else:
            return None
        if self.rig is None:
            return local
        if rigs is None or self.rig not in rigs:
            raise ValueError(f"{self.label}: the mouth rides on rig {self.rig!r}; pass the "
                             "scene's rigs to mouth(rigs) to place it")
        rig = rigs[self.rig]
        n = jnp.asarray(local.normal)
        turned = jnp.stack(rig.vector_to_world((n[0], n[1], n[2]), self.by))
        return Disk(centre=rig.to_world(local.centre, self.by), normal=turned,
                    radius=local.radius)

    def _kind_label(self) -> str:
        region = _region_name(self.region)
        margin = f", margin={self.margin:g} m" if self.margin else ""
        rig = f", rig={self.rig!r}" if self.rig else ""
        return (f"Capture({self._group_text()}, {region}, by={_time_text(self.by)}{margin}"
                f"{rig})")

    def validate(self, scene, t1: float) -> None:
        super().validate(scene, t1)
        self._span_error("by", self.by, t1)
        self._check_rig(scene)
        flat = _flat_box_axes(self.region)
        if flat:
            raise ValueError(
                f"{self.label}: region Box has zero size along {', '.join(flat)}, so no body "
                "can be inside it; give it a thickness, or use a Disk for a mouth"
            )

    def residuals(self, traj: Trajectory) -> Float[Array, " B"]:
        c = _in_rig_frame(self.rig, traj, self._centroids(traj))
        if isinstance(self.region, Bin):
            c = _in_bin_frame(self.region, traj, c)
            mouth = self.region.mouth()
            segments = _segments_to(traj.times, c, self.by)
            a, b, valid = segments
            went_in = jnp.any(_capturing(mouth, a, b, valid, _was_inside(mouth, a)), axis=0)
            cavity = self.region.cavity().signed_distance(interpolate(traj.times, c, self.by))
            # a body in the bin, or one that went in and out again, is scored by where it is
            # at the deadline; any other by its flight's gap to the mouth (the cavity's
            # distance would pull it through the wall)
            inside = went_in | (cavity <= 0.0)
            guide = self._mouth_distance(segments, mouth)
            return self.weight * goal_hinge(jnp.where(inside, cavity + self.margin, guide))
        if not isinstance(self.region, Disk):
            x = interpolate(traj.times, c, self.by)
            return self.weight * goal_hinge(self.region.signed_distance(x) + self.margin)
        segments = _segments_to(traj.times, c, self.by)
        if self.inside_rate:
            segments = (*segments, traj.times)
        r = goal_hinge(self._mouth_distance(segments, self.region))
        return self.weight * (r if self.robust_scale is None else _cauchy(r, self.robust_scale))

    def _check_rig(self, scene) -> None:
        """The named rig is the scene's and carries this bin; a carried bin names its rig."""
        rigs = getattr(scene, "rigs", {})
        carried = carried_by(rigs, "obstacles")
        mine = [name for name, o in scene.obstacles.items()
                if name in carried and _same(o, self.region)]
        if self.rig is None:
            if mine:
                raise ValueError(f"{self.label}: obstacles.{mine[0]} rides on rig "
                                 f"{carried[mine[0]]!r}: pass rig={carried[mine[0]]!r} so that "
                                 "the target follows it")
            return
        _check_rig_name(self.label, self.rig, scene)
        if isinstance(self.region, Bin) and not any(carried[name] == self.rig for name in mine):
            raise ValueError(f"{self.label}: rig {self.rig!r} carries no obstacle equal to "
                             "this target's bin; pass the bin it carries "
                             "(scene.obstacles[name])")

    def _mouth_distance(self, segments, mouth: Disk) -> Float[Array, " B"]:
        """How far each body's flight (``segments``, from ``_segments_to`` up to the deadline)
        came from passing through ``mouth`` (shrunk by the margin), m: the soft minimum of
        the segments' gaps, plus the entry term when ``entry_penalty`` > 0."""
        disk = _shrunk(mouth, self.margin)
        a, b, valid = segments[:3]
        gap = _mouth_gap(disk, a, b)
        if len(segments) > 3:  # inside_rate: the credit of a flight inside the bin is lost
            gap = gap + self.inside_rate * _time_inside(disk, a, segments[3])
        # Segments after the deadline drop out.
        keep = valid[:, None]
        if not self.entry_penalty:
            return _soft_min(gap, keep, self.softness)
        # Nor do the segments after the body was in the bin (the first always counts: a body
        # that starts in the bin is scored by it).
        was_inside = _was_inside(disk, a)
        outside = keep & ~was_inside
        soft_min = _soft_min(gap, outside.at[0].set(valid[0]), self.softness)
        depth = _entry_depth(disk, a, b, valid, was_inside, outside)
        return soft_min + self.entry_penalty * depth

    def met(self, traj: Trajectory) -> Bool[Array, " B"]:
        return self._met(traj, 0.0)

    def met_with_margin(self, traj: Trajectory) -> Bool[Array, " B"]:
        return self._met(traj, self.margin)

    def _met(self, traj: Trajectory, margin: float) -> Bool[Array, " B"]:
        c = _in_rig_frame(self.rig, traj, self._centroids(traj))
        if isinstance(self.region, Bin):
            x = interpolate(traj.times, _in_bin_frame(self.region, traj, c), self.by)
            cavity = self.region.cavity()
            return cavity.signed_distance(x) <= -margin if margin else cavity.contains(x)
        if not isinstance(self.region, Disk):
            x = interpolate(traj.times, c, self.by)
            return self.region.signed_distance(x) <= -margin if margin else \
                self.region.contains(x)
        disk = _shrunk(self.region, margin)
        a, b, valid = _segments_to(traj.times, c, self.by)
        was_inside = _was_inside(disk, a)
        return jnp.any(_capturing(disk, a, b, valid, was_inside), axis=0)


def _check_rig_name(label: str, rig: str | None, scene) -> None:
    """A target's ``rig`` is None or one of the scene's rigs."""
    rigs = getattr(scene, "rigs", {})
    if rig is not None and rig not in rigs:
        raise ValueError(f"{label}: rig = {rig!r} is not a rig of the scene; its rigs are "
                         f"{sorted(rigs)}")


def _same(a, b) -> bool:
    """Whether two obstacles are the same object or equal in every leaf."""
    return a is b or bool(eqx.tree_equal(a, b))


def _in_rig_frame(rig: str | None, traj: Trajectory, c: Float[Array, "F B 3"]
                  ) -> Float[Array, "F B 3"]:
    """World centroids (F, B, 3) in the coordinates of the scene's rig ``rig`` at each
    frame (from ``traj.rigs``); as they are for None."""
    if rig is None:
        return c
    path = traj.rigs[rig]
    origin = tuple(path.positions[:, None, i] for i in range(3))  # (F, 1) each
    local = in_frame((c[..., 0], c[..., 1], c[..., 2]), (origin[0], origin[1], origin[2]),
                     path.headings[:, None])
    return jnp.stack(local, -1)


def _in_bin_frame(bin_: Bin, traj: Trajectory, c: Float[Array, "F B 3"]
                  ) -> Float[Array, "F B 3"]:
    """Centroids (F, B, 3) relative to the bin's ``centre`` at each frame's time (a Track
    of it carries the mouth and cavity along)."""
    return c - bin_.centres(traj.times)[:, None, :]


class Avoid(AbstractTarget):
    """The selected bodies stay out of ``region`` for the whole simulated time.

    Arguments:
        bodies: the body group's name.
        region: any region (an obstacle, a slide, a bin's wall); a region without volume (a
            Disk, a flat Box) needs ``margin`` > 0.
        indices: the selected bodies of the group, None for all.
        margin: m, the clearance the residual asks for (>= 0).
        weight: factor on the residuals.
        name: what the target is (e.g. "mouth"), heading its label; None for none.
        rig: the name of the scene's rig whose coordinates ``region`` is written in (the air
            beside a bin that rides on it), read at each frame; None (default): world
            coordinates.

    Residuals (F * B): ``weight * smooth_hinge(margin - signed_distance) / sqrt(F)`` at every
    saved frame (their squared sum is the mean over frames); 0 at a frame before the body's
    birth (``Scene.births``), where it is not yet in the scene. Met: no frame inside the region
    (a Disk: no segment between frames through it either). Frames are checked, not the
    motion between them: a body fast enough to jump a thin region between two frames is not
    seen (save frames more often).
    """

    bodies: str = eqx.field(static=True)
    region: AbstractRegion
    indices: tuple[int, ...] | None = eqx.field(static=True)
    margin: float = eqx.field(static=True)
    weight: float = eqx.field(static=True)
    name: str | None = eqx.field(static=True)
    rig: str | None = eqx.field(static=True)

    def __init__(self, bodies: str, region: AbstractRegion, *,
                 indices: Sequence[int] | None = None, margin: float = 0.0,
                 weight: float = 1.0, name: str | None = None, rig: str | None = None):
        self.bodies, self.indices, self.weight, self.name = _check_common(
            "Avoid", bodies, indices, weight, name)
        self.region = _check_region("Avoid", bodies, region)
        self.margin = _check_number(f"Avoid({bodies})", "margin", margin, minimum=0.0)
        if rig is not None and not isinstance(rig, str):
            raise ValueError(f"Avoid({bodies}): rig = {rig!r} must be the name of the "
                             "scene's rig whose coordinates the region is written in")
        self.rig = rig

    def _kind_label(self) -> str:
        margin = f", margin={self.margin} m" if self.margin else ""
        rig = f", rig={self.rig!r}" if self.rig else ""
        return f"Avoid({self._group_text()}, {_region_name(self.region)}{margin}{rig})"

    def validate(self, scene, t1: float) -> None:
        super().validate(scene, t1)
        _check_rig_name(self.label, self.rig, scene)
        flat = isinstance(self.region, Disk) or bool(_flat_box_axes(self.region))
        if flat and self.margin <= 0:
            raise ValueError(
                f"{self.label}: region {_region_name(self.region)} has no volume, so margin "
                "= 0 gives no residual; set margin > 0 (the clearance to keep, m)"
            )

    def residuals(self, traj: Trajectory) -> Float[Array, " R"]:
        c = _in_rig_frame(self.rig, traj, self._centroids(traj))
        sd = self.region.signed_distance(c)  # (F, B)
        scale = _frame_rms_scale(traj.times)
        hinge = jnp.where(self._born(traj), smooth_hinge(self.margin - sd), 0.0)
        return self.weight * (scale[:, None] * hinge).ravel()

    def _born(self, traj: Trajectory) -> Bool[Array, "F B"]:
        """Whether each selected body is born at each frame (all true without births)."""
        births = traj[self.bodies].births
        if births is None:
            return jnp.ones(traj.times.shape + (self._centroids(traj).shape[1],), bool)
        if self.indices is not None:
            births = births[np.asarray(self.indices)]
        return traj.times[:, None] >= births[None, :]

    def met(self, traj: Trajectory) -> Bool[Array, " B"]:
        c = _in_rig_frame(self.rig, traj, self._centroids(traj))
        born = self._born(traj)
        inside = jnp.any(self.region.contains(c) & born, axis=0)
        if isinstance(self.region, Disk):
            a, b, _ = _segments_to(traj.times, c, None)
            crossed = _crossed_disk(self.region, a, b, front_to_back=False) & born[1:]
            inside = inside | jnp.any(crossed, 0)
        return ~inside



def _check_vector(owner: str, name: str, value, *, nonzero: bool = False) -> Array:
    """A (3,) vector, or an error naming ``name``."""
    v = as_float_array(f"{owner}: {name}", value, (3,))
    if nonzero and is_concrete(v) and not np.any(np.asarray(v)):
        raise ValueError(f"{owner}: {name} must be a non-zero vector, got {np.asarray(v)!r}")
    return v


def _path_velocity(times: Array, x: Float[Array, "F B 3"], t: float) -> Float[Array, "B 3"]:
    """The velocity (m/s) of the straight segments between frames at time ``t``: that of the
    frame interval (t_k, t_k+1] holding ``t`` (a frame's time: the segment arriving there;
    the first or last outside the frames). One frame: zero."""
    if times.shape[0] == 1:
        return jnp.zeros_like(x[0])
    i = jnp.searchsorted(times, jnp.asarray(t, times.dtype), side="left")
    i = jnp.clip(i, 1, times.shape[0] - 1)
    return (x[i] - x[i - 1]) / (times[i] - times[i - 1])


def _degrees_text(radians: float) -> str:
    return f"{math.degrees(radians):.3g} deg"


class Orient(AbstractTarget):
    """The selected leaves face ``normal`` (or, with ``flat``, lie flat) at ``time``.

    Arguments:
        bodies: the body group's name: leaves (bodies with a surface; particles have no
            normal, and ``validate`` refuses them).
        time: s, in the simulated span (0, t1].
        normal: (3,) the direction the leaf's normal should face (unit-ised; default up).
        flat: the leaf lies flat: its normal within ``tolerance`` of ``normal`` or of
            ``-normal`` (either side up).
        tolerance: rad (> 0, < pi), the angle the leaf's normal may be off; None:
            ``ORIENT_TOLERANCE`` (10 degrees).
        indices: the selected bodies of the group, None for all.
        weight: factor on the residuals.
        name: what the target is, heading its label; None for none.

    A leaf's normal is the z axis of its saved orientation, which
    :meth:`~aerodiff.Leaves.orientations` sets to the area-weighted mean of its triangles'
    normals (the sum of their edges' cross products, unit-ised) from the vertex positions of
    each frame; between frames the two frames' normals are interpolated linearly and
    unit-ised. The angle to ``normal`` is ``atan2(|n x d|, n . d)`` (with ``flat``,
    ``|n . d|``): finite derivatives at 0 and pi, where an arccos has none.

    Residuals (B,), rad: ``weight * goal_hinge(angle - tolerance)`` (the hinge's width
    ``HINGE_WIDTH`` read as 0.005 rad). Met: ``angle <= tolerance``. Only exact gradients
    see it: a shadow-gradient solve carries derivatives of the centroids alone.
    """

    bodies: str = eqx.field(static=True)
    time: float = eqx.field(static=True)
    normal: Float[Array, "3"]
    flat: bool = eqx.field(static=True)
    tolerance: float = eqx.field(static=True)
    indices: tuple[int, ...] | None = eqx.field(static=True)
    weight: float = eqx.field(static=True)
    name: str | None = eqx.field(static=True)

    def __init__(self, bodies: str, time: float, normal=(0.0, 0.0, 1.0), *, flat: bool = False,
                 tolerance: float | None = None, indices: Sequence[int] | None = None,
                 weight: float = 1.0, name: str | None = None):
        self.bodies, self.indices, self.weight, self.name = _check_common(
            "Orient", bodies, indices, weight, name)
        owner = f"Orient({bodies})"
        self.time = _check_number(owner, "time", time)
        self.normal = unit(_check_vector(owner, "normal", normal, nonzero=True))
        if not isinstance(flat, bool):
            raise TypeError(f"{owner}: flat must be True or False, got {flat!r}")
        self.flat = flat
        self.tolerance = _check_number(owner, "tolerance", ORIENT_TOLERANCE if tolerance is None
                                       else tolerance, positive=True)
        if self.tolerance >= math.pi:
            raise ValueError(f"{owner}: tolerance must be less than pi rad (it is an angle "
                             f"in radians), got {tolerance!r}")

    def _kind_label(self) -> str:
        if self.flat:
            what = "flat"
        else:
            what = f"normal {brief(self.normal)}" if is_concrete(self.normal) else "normal"
        return (f"Orient({self._group_text()}, {what} within {_degrees_text(self.tolerance)}, "
                f"t={_time_text(self.time)})")

    def validate(self, scene, t1: float) -> None:
        super().validate(scene, t1)
        self._span_error("time", self.time, t1)
        group = scene.bodies[self.bodies]
        if not isinstance(group, Leaves):
            raise ValueError(
                f"{self.label}: bodies = {self.bodies!r} are {type(group).__name__}, which have "
                "no surface and so no normal; Orient needs leaves"
            )

    def angles(self, traj: Trajectory) -> Float[Array, " B"]:
        """Per selected leaf, the angle (rad) of its normal at ``time`` to ``normal`` (with
        ``flat``, to the nearer of +-``normal``)."""
        q = traj[self.bodies].orientations
        if q is None:
            raise ValueError(f"{self.label}: the trajectory of {self.bodies!r} has no "
                             "orientations (particles have no normal); Orient needs leaves")
        if self.indices is not None:
            q = q[:, np.asarray(self.indices)]
        n = unit(interpolate(traj.times, quaternion_to_matrix(q)[..., :, 2], self.time))  # (B, 3)
        d = jnp.broadcast_to(self.normal.astype(n.dtype), n.shape)
        cos = jnp.sum(n * d, -1)
        sin = safe_norm(jnp.cross(n, d))
        cos = jnp.abs(cos) if self.flat else cos
        # a normal that vanished between two opposite frames faces nowhere: the worst angle
        cos = jnp.where((sin == 0) & (cos == 0), -1.0, cos)
        return jnp.arctan2(sin, cos)

    def residuals(self, traj: Trajectory) -> Float[Array, " B"]:
        return self.weight * goal_hinge(self.angles(traj) - self.tolerance)

    def met(self, traj: Trajectory) -> Bool[Array, " B"]:
        return self.angles(traj) <= self.tolerance


class Velocity(AbstractTarget):
    """The selected bodies move with ``velocity``, or no faster than ``speed``, at ``time``
    (arrive slowly).

    Arguments:
        bodies: the body group's name.
        time: s, in the simulated span (0, t1].
        velocity: (3,) m/s, the velocity to have; or None, with ``speed``.
        speed: m/s (> 0), the most speed to have ("arrive slowly"); or None, with
            ``velocity``. Exactly one of the two.
        tolerance: m/s (> 0), how far from ``velocity`` the velocity may be; only with
            ``velocity`` (None: ``VELOCITY_TOLERANCE``, 0.1 m/s).
        indices: the selected bodies of the group, None for all.
        weight: factor on the residuals.
        name: what the target is, heading its label; None for none.

    A body's velocity is that of its centroid's path between saved frames: the mean over the
    frame interval (t_k, t_k+1] that holds ``time`` (its end included), not the mass points'
    instantaneous velocities, so that shadow gradients (which carry the centroids') see it;
    save frames often enough for the mean to be the speed at ``time``.

    Residuals (B,), m/s: ``weight * goal_hinge(|v - velocity| - tolerance)``, or
    ``weight * goal_hinge(|v| - speed)``. Met: ``|v - velocity| <= tolerance``, or
    ``|v| <= speed``.
    """

    bodies: str = eqx.field(static=True)
    time: float = eqx.field(static=True)
    velocity: Float[Array, "3"] | None
    speed: float | None = eqx.field(static=True)
    tolerance: float | None = eqx.field(static=True)
    indices: tuple[int, ...] | None = eqx.field(static=True)
    weight: float = eqx.field(static=True)
    name: str | None = eqx.field(static=True)

    def __init__(self, bodies: str, time: float, velocity=None, *, speed: float | None = None,
                 tolerance: float | None = None, indices: Sequence[int] | None = None,
                 weight: float = 1.0, name: str | None = None):
        self.bodies, self.indices, self.weight, self.name = _check_common(
            "Velocity", bodies, indices, weight, name)
        owner = f"Velocity({bodies})"
        self.time = _check_number(owner, "time", time)
        if (velocity is None) == (speed is None):
            raise ValueError(f"{owner}: give exactly one of velocity (an [x, y, z] vector, "
                             "m/s) and speed (the most speed, m/s)")
        if velocity is None:
            if tolerance is not None:
                raise ValueError(f"{owner}: tolerance is for a velocity; with speed the speed "
                                 "itself is the bound")
            self.velocity, self.tolerance = None, None
            self.speed = _check_number(owner, "speed", speed, positive=True)
        else:
            self.velocity = _check_vector(owner, "velocity", velocity)
            self.speed = None
            self.tolerance = _check_number(owner, "tolerance", VELOCITY_TOLERANCE
                                           if tolerance is None else tolerance, positive=True)

    def _kind_label(self) -> str:
        at = f"t={_time_text(self.time)}"
        if self.velocity is None:
            return f"Velocity({self._group_text()}, |v| <= {self.speed:g} m/s, {at})"
        v = brief(self.velocity) if is_concrete(self.velocity) else "traced"
        return f"Velocity({self._group_text()}, v = {v} +- {self.tolerance:g} m/s, {at})"

    def validate(self, scene, t1: float) -> None:
        super().validate(scene, t1)
        self._span_error("time", self.time, t1)

    def excess(self, traj: Trajectory) -> Float[Array, " B"]:
        """Per selected body, m/s: ``|v - velocity| - tolerance`` or ``|v| - speed`` at
        ``time`` (<= 0: met)."""
        v = _path_velocity(traj.times, self._centroids(traj), self.time)
        if self.velocity is None:
            assert self.speed is not None
            return safe_norm(v) - self.speed
        assert self.tolerance is not None
        return safe_norm(v - self.velocity.astype(v.dtype)[None]) - self.tolerance

    def residuals(self, traj: Trajectory) -> Float[Array, " B"]:
        return self.weight * goal_hinge(self.excess(traj))

    def met(self, traj: Trajectory) -> Bool[Array, " B"]:
        return self.excess(traj) <= 0.0


def _footprint(region) -> tuple[Array, Array] | tuple[Array, Array, None]:
    """A region seen from above: (lo, hi) xy corners of a Box's rectangle, or (centre xy,
    radius, None) of a round region's circle."""
    if isinstance(region, Box):
        return region.lo[:2], region.hi[:2]
    if isinstance(region, Cylinder):
        return (region.centre + 0.5 * region.axis)[:2], region.radius, None
    if isinstance(region, Point):
        return region.centre[:2], region.tolerance, None
    assert isinstance(region, Sphere | Disk)
    return region.centre[:2], region.radius, None


def _footprint_distance(region, x: Float[Array, "B 3"]) -> Float[Array, " B"]:
    """Signed horizontal distance (m) of points to a region's footprint (< 0 inside)."""
    shape = _footprint(region)
    xy = x[:, :2]
    if len(shape) == 2:
        lo, hi = shape
        q = jnp.abs(xy - (0.5 * (lo + hi))[None]) - (0.5 * (hi - lo))[None]
        return safe_norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q, -1), 0.0)
    centre, radius, _ = shape
    return safe_norm(xy - centre[None]) - radius


class Land(AbstractTarget):
    """The selected bodies have landed inside ``region`` by ``by``, and rest there.

    Arguments:
        bodies: the body group's name.
        region: where to land, seen from above: a Box (the rectangle of its lo and hi in x
            and y; its heights do not matter), an upright Cylinder (axis along z), a
            horizontal Disk (normal along z), a Sphere or a Point (the circle of its radius,
            or tolerance, around its centre).
        by: s, in the simulated span (0, t1]: the time at which the bodies are looked at.
        ground_height: z of the ground in m (default 0, the default Ground's); ``validate``
            refuses one that differs from the scene's ground, and a scene file without the
            key takes the scene's.
        height: m (> 0), how far above the ground a centroid may be and count as on it.
        tolerance: m/s (> 0), the speed below which a body counts as resting; None:
            ``REST_SPEED`` (0.05 m/s).
        indices: the selected bodies of the group, None for all.
        weight: factor on the residuals.
        name: what the target is, heading its label; None for none.

    Met at ``by``: the centroid's (x, y) inside the region's footprint, its height above
    the ground at most ``height`` (below it counts too: contact lets a body sink a little)
    and its speed at most ``tolerance`` (the speed of the centroid's path over the frame
    interval holding ``by``, as :class:`Velocity` has it).

    Residuals (3 * B), per body, in m, m and m/s: ``weight * goal_hinge(footprint distance)``,
    ``weight * goal_hinge(z - ground_height - height)`` and
    ``weight * goal_hinge(|v| - tolerance)``, laid out [footprint (B), height (B), speed (B)].
    """

    bodies: str = eqx.field(static=True)
    region: AbstractRegion
    by: float = eqx.field(static=True)
    ground_height: float = eqx.field(static=True)
    height: float = eqx.field(static=True)
    tolerance: float = eqx.field(static=True)
    indices: tuple[int, ...] | None = eqx.field(static=True)
    weight: float = eqx.field(static=True)
    name: str | None = eqx.field(static=True)

    def __init__(self, bodies: str, region: AbstractRegion, by: float, *,
                 ground_height: float = 0.0, height: float = 0.02,
                 tolerance: float | None = None,
                 indices: Sequence[int] | None = None, weight: float = 1.0,
                 name: str | None = None):
        self.bodies, self.indices, self.weight, self.name = _check_common(
            "Land", bodies, indices, weight, name)
        owner = f"Land({bodies})"
        region = _check_region("Land", bodies, region)
        if isinstance(region, AbstractObstacle) or \
                not isinstance(region, Box | Cylinder | Disk | Sphere | Point):
            raise TypeError(f"{owner}: region must be a Box, Cylinder, Disk, Sphere or Point "
                            f"(where to land, seen from above), got {type(region).__name__}")
        self.region = region
        self._check_upright(owner)
        self.by = _check_number(owner, "by", by)
        self.ground_height = _check_number(owner, "ground_height", ground_height)
        self.height = _check_number(owner, "height", height, positive=True)
        self.tolerance = _check_number(owner, "tolerance", REST_SPEED if tolerance is None
                                       else tolerance, positive=True)

    def _check_upright(self, owner: str) -> None:
        region = self.region
        if isinstance(region, Cylinder | Disk) and is_concrete(region):
            v = np.asarray(region.axis if isinstance(region, Cylinder) else region.normal)
            if np.hypot(v[0], v[1]) > 1e-6 * np.linalg.norm(v):
                what = "axis" if isinstance(region, Cylinder) else "normal"
                raise ValueError(f"{owner}: region {type(region).__name__} must have its "
                                 f"{what} along z (a footprint seen from above), got {v!r}")
        if isinstance(region, Box) and is_concrete(region):
            size = np.asarray(region.hi) - np.asarray(region.lo)
            flat = [axis for axis, s in zip("xy", size[:2], strict=True) if s <= 0]
            if flat:
                raise ValueError(f"{owner}: region Box has zero size along {', '.join(flat)}, "
                                 "so its footprint holds no body")

    def _kind_label(self) -> str:
        return (f"Land({self._group_text()}, {_region_name(self.region)}, "
                f"by={_time_text(self.by)}, |v| <= {self.tolerance:g} m/s)")

    def validate(self, scene, t1: float) -> None:
        super().validate(scene, t1)
        self._span_error("by", self.by, t1)
        ground = scene.ground
        if ground is not None and is_concrete(ground.height) and \
                abs(float(ground.height) - self.ground_height) > 1e-6:
            raise ValueError(f"{self.label}: ground_height = {self.ground_height:g} m, but the "
                             f"scene's ground is at z = {float(ground.height):g} m; pass "
                             f"ground_height={float(ground.height):g}")

    def gaps(self, traj: Trajectory) -> Float[Array, "3 B"]:
        """Per selected body at ``by``: (footprint distance m, height above ``height`` m,
        speed above ``tolerance`` m/s); all <= 0: met."""
        c = self._centroids(traj)
        x = interpolate(traj.times, c, self.by)
        v = _path_velocity(traj.times, c, self.by)
        return jnp.stack([_footprint_distance(self.region, x),
                          x[:, 2] - self.ground_height - self.height,
                          safe_norm(v) - self.tolerance])

    def residuals(self, traj: Trajectory) -> Float[Array, " R"]:
        return self.weight * goal_hinge(self.gaps(traj)).ravel()

    def met(self, traj: Trajectory) -> Bool[Array, " B"]:
        return jnp.all(self.gaps(traj) <= 0.0, axis=0)

def residual_vector(targets: Sequence[AbstractTarget], traj: Trajectory) -> Float[Array, " R"]:
    """All targets' weighted residuals, concatenated in order (m)."""
    targets = _check_targets(targets)
    if not targets:
        return jnp.zeros((0,), traj.times.dtype)
    return jnp.concatenate([t.residuals(traj) for t in targets])


def report(targets: Sequence[AbstractTarget], traj: Trajectory) -> list[dict]:
    """Per target: ``{"target": label, "bodies": group, "met": n, "total": B, "fraction": n/B}``
    (needs a concrete trajectory)."""
    targets = _check_targets(targets)
    if not isinstance(traj, Trajectory):
        raise TypeError(f"traj must be the Trajectory of a simulation, got "
                        f"{type(traj).__name__}")
    rows = []
    for t, met in zip(targets, _met_all(targets, traj), strict=True):
        met = np.asarray(met)
        n, total = int(met.sum()), int(met.size)
        rows.append({"target": t.label, "bodies": t.bodies, "met": n, "total": total,
                     "fraction": n / total if total else 0.0})
    return rows


@eqx.filter_jit
def _met_all(targets, traj):
    # One compiled evaluation (the many small ops of the criteria are slow op by op).
    return [t.met(traj) for t in targets]


def _check_targets(targets) -> list[AbstractTarget]:
    if isinstance(targets, Trajectory):
        raise TypeError("targets must be targets (Keyframe, Path, Capture, Avoid, Orient, "
                        "Velocity, Land), got a Trajectory: the targets come first, "
                        "report(targets, traj)")
    if isinstance(targets, AbstractTarget):
        targets = [targets]
    targets = list(targets)
    for k, t in enumerate(targets):
        if not isinstance(t, AbstractTarget):
            raise TypeError(
                f"targets[{k}] must be a target (Keyframe, Path, Capture, Avoid, Orient, "
                f"Velocity, Land), got {type(t).__name__}"
            )
    return targets
