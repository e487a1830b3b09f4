"""Guardrails: warnings that a design problem is probably set up wrong.

A solve whose target sits in the wrong place (a typo, centimetres taken for metres), whose
free position nothing holds, or whose deadline no body can meet runs for minutes and then
fails without saying why. These checks read concrete values only (no simulation; the
model's own distances, each compiled once per region kind and shape), and return messages,
full sentences that name the target by its label and the free parameter by its dotted name;
:func:`warn` issues them as :class:`DesignWarning`. They say "probably": a deliberate design
may trip one, and nothing here refuses a problem.

The scene's size (:func:`scene_size`) is the diagonal of the box around the bodies' initial
centroids, the flow's primitive centres (every keyframe of a Track) and, after a solve, the
targets' regions, at least ``MIN_SIZE`` = 1 m. The flow's centres count because a design
places its flow features where the bodies should go (a sink in the bin, an attractor along
the path); window regions do not, since a window may be a large box that only cuts a field.

Before a solve (:func:`before_solve`):

- :func:`far_targets`: a goal target (Keyframe, Path, Capture, Land; not Avoid, a region to
  stay out of; Orient and Velocity have no place) more than ``FAR_FACTOR`` = 3 times the
  scene's size from every body it selects at the start (distance to the region, 0 inside; a
  Path: to its nearest key point, less the tolerance);
- :func:`unbounded_positions`: a free position (``POSITION_FIELDS``: a primitive's or a
  window region's ``centre``, a Track of them, a window Box's ``lo`` / ``hi``, bodies'
  ``positions``, a rig's ``position``) with an open bound side; for a tie, its first name
  carries the bounds;
- :func:`unreachable_deadlines`: a timed target (Keyframe at ``time``, Capture and Land
  ``by``, each key point of a Path at its time) farther from the nearest selected body than
  any body can travel by then: ``(U + v0) t + g t^2 / 2``, with U the flow's speed bound,
  v0 the group's largest initial speed and g = |gravity|. Drag pulls a body's velocity
  toward the air's, which is at most U, so only gravity makes it faster than max(U, v0), by
  at most g per second: |v(t)| <= max(U, v0) + g t (exact for particles; for leaves, whose
  springs act inside the leaf, a model of the centroid). A body's terminal speed would
  tighten this, but a leaf's (its flat fall) is no bound: edge-on it falls several times
  faster. Nothing is said when U is not finite.

After a solve (:func:`after_solve`):

- :func:`far_moves`: a free position that moved by more than ``FAR_FACTOR`` times the
  scene's size (targets included), measured as the largest displacement of any of its
  points (keyframes included). Only positions are checked: a strength or a velocity has no
  length to compare with the scene's.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from .._numerics import safe_norm
from ..body.base import AbstractBody
from ..body.leaves import Leaves
from ..body.particles import Particles
from ..geometry import AbstractRegion, Box, Cylinder
from ..rigs import carried_by
from ..scene import Scene
from ..tracks import Track
from .catalogue import LeafPath, field_name, is_times, value_at
from .parameters import FreeParameters
from .reparam import AbstractReparam
from .targets import AbstractTarget, Avoid, Capture, Keyframe, Land, Path

FAR_FACTOR = 3.0
"""A target, or a free position's move, is "far" beyond this many times the scene's size."""

MIN_SIZE = 1.0
"""m: the smallest scene size, so that one body or a tight cluster (the path problem's 0.1 m
ball) with a uniform flow does not make a target a metre or two away "far"."""

POSITION_FIELDS = frozenset({"centre", "lo", "hi", "positions", "position"})
"""Fields of the scene that are positions (m): what :func:`unbounded_positions` and
:func:`far_moves` check. Directions (``axis``, ``normal``), velocities and strengths are not."""


class DesignWarning(UserWarning):
    """A design problem that is probably set up wrong."""


def _m(x: float) -> str:
    return f"{x:.3g} m"


def _s(t: float) -> str:
    return f"{t:.3g} s"


def _mps(v: float) -> str:
    return f"{v:.3g} m/s"


def _as_targets(targets: AbstractTarget | Sequence[AbstractTarget]) -> list[AbstractTarget]:
    return [targets] if isinstance(targets, AbstractTarget) else list(targets)


# --- bodies and regions, concrete values ----------------------------------------------------
# The distances are the model's own (the regions' signed_distance, safe_norm), compiled once
# per region kind and shape: op-by-op evaluation would compile every operation instead.


@eqx.filter_jit
def _signed_distance(region: AbstractRegion, x: Array) -> Array:
    return region.signed_distance(x)


_norm_jit = jax.jit(safe_norm)


def _norm(v: ArrayLike) -> np.ndarray:
    """|v| along the last axis, m (concrete values in, numpy out)."""
    return np.asarray(_norm_jit(jnp.asarray(v)), float)


def initial_centroids(body: AbstractBody) -> np.ndarray:
    """The bodies' initial centroids (B, 3), m: particle positions, leaves' centres of mass."""
    if isinstance(body, Particles):
        return np.asarray(body.positions, float)
    if isinstance(body, Leaves):
        m = np.asarray(body.masses, float)[..., None]
        return np.sum(m * np.asarray(body.positions, float), 1) / np.sum(m, 1)
    x, v = (jnp.asarray(a)[None] for a in body.initial_state())  # (1, 3, *S), any other kind
    return np.asarray(body.frames(x, v)["centroids"][0], float)


def _initial_speed(body: AbstractBody) -> float:
    """The largest initial speed of the group's mass points, m/s."""
    if isinstance(body, Particles | Leaves):
        return float(np.max(_norm(body.velocities)))
    v = np.moveaxis(np.asarray(body.initial_state()[1], float), 0, -1)  # (*S, 3)
    return float(np.max(_norm(v)))


def region_distance(region: AbstractRegion, x: ArrayLike) -> np.ndarray:
    """Signed distance (m, negative inside) of points ``x`` (..., 3) to ``region``: the
    region's own ``signed_distance`` on concrete values."""
    return np.asarray(_signed_distance(region, jnp.asarray(x)), float)


def region_points(region: AbstractRegion) -> np.ndarray:
    """Points (n, 3) whose bounding box contains ``region`` (m); for a region of unknown
    kind, its ``centre`` if it has one."""
    if isinstance(region, Box):
        return np.stack([np.asarray(region.lo, float), np.asarray(region.hi, float)])
    centre = getattr(region, "centre", None)
    if isinstance(region, Cylinder):
        c = np.asarray(region.centre, float)
        ends = np.stack([c, c + np.asarray(region.axis, float)])
    elif centre is not None:
        ends = np.asarray(centre, float)[None]
    else:
        return np.zeros((0, 3))
    r = float(getattr(region, "radius", getattr(region, "tolerance", 0.0)))
    return np.concatenate([ends - r, ends + r])


def _region(target: AbstractTarget, scene: Scene | None = None) -> AbstractRegion | None:
    """The region of a Keyframe, Capture or Avoid (None for a Path), in world coordinates:
    a Capture on a rig: its mouth where the rig is at the deadline (None for a zone on a
    rig, which has no one place)."""
    region = getattr(target, "region", None)
    if getattr(target, "rig", None) is not None:
        if not isinstance(target, Capture) or scene is None:
            return None
        return target.mouth(scene.rigs)
    return region if isinstance(region, AbstractRegion) else None


def _target_points(target: AbstractTarget, scene: Scene | None = None) -> np.ndarray:
    if isinstance(target, Path):
        return np.asarray(target.points, float)
    region = _region(target, scene)
    return np.zeros((0, 3)) if region is None else region_points(region)


def _flow_centres(scene: Scene) -> np.ndarray:
    """Every primitive centre of the flow (every keyframe of a Track), (n, 3) m; a carried
    group's where its rig is at each of the rig's keyframes."""
    parts = [np.zeros((0, 3))]
    carried = {group: scene.rigs[rig] for group, rig in carried_by(scene.rigs, "flow").items()}
    for name, group in scene.flow.groups.items():
        c = getattr(group, "centre", None)
        if isinstance(c, Track):
            c = c.values
        if c is None:
            continue
        c = np.asarray(c, float).reshape(-1, 3)
        if name in carried:
            rig = carried[name]
            times = rig.keyframe_times() if rig.keyframe_times().size else np.zeros(1)
            c = np.concatenate([np.asarray(rig.to_world(jnp.asarray(c), t), float)
                                for t in times])
        parts.append(c)
    return np.concatenate(parts)


def scene_size(scene: Scene, targets: Sequence[AbstractTarget] = ()) -> float:
    """The diagonal (m) of the box around the bodies' initial centroids, the flow's
    primitive centres and the ``targets``' regions (Path: key points), at least MIN_SIZE."""
    pts = [initial_centroids(b) for b in scene.bodies.values()]
    pts += [_flow_centres(scene)] + [_target_points(t, scene) for t in _as_targets(targets)]
    pts = np.concatenate(pts)
    return max(float(_norm(pts.max(0) - pts.min(0))), MIN_SIZE)


def _selected(scene: Scene, target: AbstractTarget) -> np.ndarray | None:
    """The target's bodies' initial centroids (B, 3), or None when the target does not fit
    the scene (``validate`` says why)."""
    if target.bodies not in scene.bodies:
        return None
    c = initial_centroids(scene.bodies[target.bodies])
    if target.indices is None:
        return c
    if max(target.indices) >= c.shape[0]:
        return None
    return c[np.asarray(target.indices)]


def _goal_distance(target: AbstractTarget, x: np.ndarray, scene: Scene | None = None
                   ) -> np.ndarray:
    """Per body of ``x`` (B, 3): its distance to the target's goal, m (0 inside)."""
    if isinstance(target, Path):
        d = _norm(x[:, None, :] - np.asarray(target.points, float)[None]) - target.tolerance
        return np.maximum(d.min(1), 0.0)
    region = _region(target, scene)
    if region is None:  # a target of another kind: no goal to measure
        return np.zeros(x.shape[0])
    return np.maximum(region_distance(region, x), 0.0)


# --- the checks ----------------------------------------------------------------------------


def far_targets(scene: Scene, targets: Sequence[AbstractTarget]) -> list[str]:
    """Goal targets more than FAR_FACTOR times the scene's size from every body they select
    (see the module docstring)."""
    size = None
    out = []
    for t in _as_targets(targets):
        if isinstance(t, Avoid):
            continue
        x = _selected(scene, t)
        if x is None:
            continue
        size = scene_size(scene) if size is None else size
        d = float(_goal_distance(t, x, scene).min())
        if d > FAR_FACTOR * size:
            out.append(
                f"{t.label}: its goal is {_m(d)} from the nearest body of {t.bodies!r} at the "
                f"start, more than {FAR_FACTOR:g}x the scene's size ({_m(size)}, the box around "
                "the bodies and the flow's centres). Is it in the wrong place, or in the wrong "
                "units?"
            )
    return out


def _is_position(scene: Scene, path: LeafPath) -> bool:
    """Whether the scene's leaf at ``path`` (a free parameter's) is a position: its field
    is in POSITION_FIELDS (for a Track: the tracked field, its values, not its times)."""
    if is_times(scene, path):
        return False
    return (field_name(scene, path) in POSITION_FIELDS
            and np.shape(value_at(scene, path))[-1:] == (3,))


def _positions(scene: Scene, free: FreeParameters
               ) -> Iterator[tuple[str, tuple[str, ...], tuple[LeafPath, ...], AbstractReparam]]:
    """(head name, tied names, paths, reparametrisation) of each free position."""
    for names, paths, p in zip(free.tied, free.paths, free.params, strict=True):
        if any(_is_position(scene, path) for path in paths):
            yield names[0], names, paths, p


def _tie_text(names: Sequence[str]) -> str:
    return f" (tied: {', '.join(names[1:])})" if len(names) > 1 else ""


def unbounded_positions(scene: Scene, free: FreeParameters) -> list[str]:
    """Free positions with an open bound side (a tie's bounds are its first name's)."""
    out = []
    for head, names, _, p in _positions(scene, free):
        if p.lo is not None and p.hi is not None:
            continue
        missing = ("bounds" if p.lo is None and p.hi is None
                   else "an upper bound" if p.hi is None else "a lower bound")
        out.append(
            f"{head}{_tie_text(names)} is a free position without {missing}: nothing keeps "
            "the solver from moving it out of the scene, where it stops acting on the bodies; "
            f"give it bounds, e.g. bounds={{{head!r}: (lo, hi)}}."
        )
    return out


def reach(speed: float, gravity: float, t: float) -> float:
    """How far (m) a body can travel in ``t`` s at most, ``speed * t + gravity * t^2 / 2``,
    with ``speed`` the flow's speed bound plus the body's initial speed (m/s) and
    ``gravity`` = |g| (m/s^2); see the module docstring."""
    return speed * t + 0.5 * gravity * t * t


def _deadlines(target: AbstractTarget, x: np.ndarray, scene: Scene | None = None
               ) -> Iterator[tuple[str, float, float]]:
    """(what, time, distance) of each timed goal of ``target`` for bodies at ``x``."""
    if isinstance(target, Keyframe):
        yield "its region", target.time, float(_goal_distance(target, x, scene).min())
    elif isinstance(target, Capture | Land):
        yield "its region", target.by, float(_goal_distance(target, x, scene).min())
    elif isinstance(target, Path):
        points, times = np.asarray(target.points, float), np.asarray(target.times, float)
        d = _norm(x[:, None, :] - points[None]).min(0) - target.tolerance
        for k, (tk, dk) in enumerate(zip(times, d, strict=True)):
            yield f"key point {k} (t = {_s(tk)})", float(tk), max(float(dk), 0.0)


def unreachable_deadlines(scene: Scene, targets: Sequence[AbstractTarget],
                          t1: float) -> list[str]:
    """Timed goals that no body of the group can reach in time (see :func:`reach`); times
    beyond ``t1`` s count as ``t1`` (``validate`` refuses them). Nothing when the flow's
    speed bound is not finite."""
    flow_speed = scene.wind.speed_bound()  # with a deflecting plane, its images' speeds too
    if not math.isfinite(flow_speed):
        return []
    g = float(_norm(scene.gravity))
    out = []
    for target in _as_targets(targets):
        x = _selected(scene, target)
        if x is None:
            continue
        v0 = _initial_speed(scene.bodies[target.bodies])
        for what, t, d in _deadlines(target, x, scene):
            t = min(float(t), float(t1))
            far = reach(flow_speed + v0, g, max(t, 0.0))
            if d > far:
                start = f" plus an initial speed of up to {_mps(v0)}" if v0 > 0 else ""
                out.append(
                    f"{target.label}: {what} is {_m(d)} from the nearest body of "
                    f"{target.bodies!r} at the start, but no body can travel more than "
                    f"{_m(far)} in {_s(t)} (at the flow's speed bound {_mps(flow_speed)}{start}, "
                    "and falling freely); give it more time or move it closer."
                )
                break  # a path's later key points would repeat the news
    return out


def before_solve(scene: Scene, targets: Sequence[AbstractTarget], free: FreeParameters,
                 t1: float) -> list[str]:
    """The warnings about a design problem before it is solved: :func:`far_targets`,
    :func:`unbounded_positions`, :func:`unreachable_deadlines` (``t1``: the simulated span,
    s). Concrete values only; returns messages, warns nothing (see :func:`warn`)."""
    return (far_targets(scene, targets) + unbounded_positions(scene, free)
            + unreachable_deadlines(scene, targets, t1))


def _displacement(a: ArrayLike, b: ArrayLike) -> float:
    """The largest distance (m) between corresponding points of two position arrays."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(_norm(b - a))) if a.size else 0.0


def far_moves(initial_scene: Scene, solved_scene: Scene, targets: Sequence[AbstractTarget],
              free: FreeParameters) -> list[str]:
    """Free positions that moved by more than FAR_FACTOR times the scene's size (targets
    included) between ``initial_scene`` and ``solved_scene``."""
    size = None
    out = []
    for head, names, paths, _ in _positions(initial_scene, free):
        moved = max(_displacement(value_at(initial_scene, p), value_at(solved_scene, p))
                    for p in paths)
        size = scene_size(initial_scene, targets) if size is None else size
        if moved > FAR_FACTOR * size:
            out.append(
                f"{head}{_tie_text(names)} moved {_m(moved)} in the solve, more than "
                f"{FAR_FACTOR:g}x the scene's size ({_m(size)}, the box around the bodies, the "
                "flow's centres and the targets): the solver probably pushed it out of the "
                "scene; bound it, or check the targets it was chasing."
            )
    return out


def after_solve(initial_scene: Scene, solved_scene: Scene,
                targets: Sequence[AbstractTarget], free: FreeParameters) -> list[str]:
    """The warnings about a solved design: :func:`far_moves`. Returns messages."""
    return far_moves(initial_scene, solved_scene, targets, free)


def warn(messages: Sequence[str], stacklevel: int = 2) -> None:
    """Issue each message as a :class:`DesignWarning`. ``stacklevel`` counts from the
    caller of this function as :func:`warnings.warn` does (1: the caller's line; 2, the
    default: its caller's, e.g. the user's line that called ``solve``)."""
    for msg in messages:
        warnings.warn(msg, DesignWarning, stacklevel=stacklevel + 1)
