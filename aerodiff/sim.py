"""simulate(): integrate F = m a for every body group of a scene (eq 10).

Semi-implicit (symplectic) Euler with a fixed step, inside ``jax.lax.scan``:
v <- v + h a(x, v, t);  x <- x + h v. Every ``save_every`` steps a frame is saved.

Gradients: reverse mode through a scan stores what each step needs for its adjoint. With
``checkpoint="nested"`` (default) the steps are grouped into chunks of about sqrt(n) steps;
only the state at chunk boundaries is kept, each chunk is recomputed once during the
backward pass and each step once more inside it, so gradient memory grows as sqrt(n) for n
steps at the cost of two extra forward passes. ``"step"`` keeps the state of every step
(memory linear in n, one extra forward pass; the fastest gradient while memory allows),
``"none"`` keeps every step's intermediates (memory-hungry, rarely faster).
"""

from __future__ import annotations

import math
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._checks import is_concrete, positive_number
from ._tracing import traced
from .body.base import StabilityRates
from .flow.deflection import ObstacleDeflected
from .obstacles import place
from .scene import Scene, wind_of

Checkpoint = Literal["nested", "step", "none"]
# Stable when dt^2 omega2 + 2 dt damping < 4; we keep a margin below that limit.
STABILITY_MARGIN = 0.9


class RESULTS(eqx.Enumeration):
    """Outcome of a simulation."""

    # each message starts with the result's name, which print(traj.result) then shows
    successful = "successful: every saved frame is finite"
    nonfinite = (
        "nonfinite: the state became non-finite (NaN or inf) during the run: the scene is "
        "probably too stiff for dt (try substeps, a smaller dt or a weaker flow near the bodies)"
    )


class SimulationError(RuntimeError):
    """A simulation turned non-finite (raised when ``throw=True``)."""


class BodyTrajectory(eqx.Module):
    """Saved frames of one body group.

    Attributes:
        positions: (F, *S, 3) m; S = (N,) for particles, (L, V) for leaves.
        velocities: (F, *S, 3) m/s.
        centroids: (F, B, 3) m, per body (particle positions, leaf centres of mass).
        orientations: (F, L, 4) unit quaternions (w, x, y, z) of leaves; None for particles.
        births: (B,) s, each body's birth time (``Scene.births``); None: all from t = 0.
    """

    positions: Float[Array, "F ... 3"]
    velocities: Float[Array, "F ... 3"]
    centroids: Float[Array, "F B 3"]
    orientations: Float[Array, "F B 4"] | None = None
    births: Float[Array, " B"] | None = None


class RigTrajectory(eqx.Module):
    """A rig's pose at the saved frames: ``positions`` (F, 3) m, ``headings`` (F,) rad."""

    positions: Float[Array, "F 3"]
    headings: Float[Array, " F"]


class Trajectory(eqx.Module):
    """The saved frames of a simulation.

    Attributes:
        times: (F,) s, frame times (the first frame is the initial state).
        bodies: body group name -> :class:`BodyTrajectory`; also ``traj["leaves"]``.
        finite: (F,) whether every saved state is finite.
        result: :class:`RESULTS` code (``RESULTS.successful`` or ``RESULTS.nonfinite``).
        rigs: rig name -> :class:`RigTrajectory`, the scene's rigs at the frames (targets
            on a carried obstacle read where it was).
    """

    times: Float[Array, " F"]
    bodies: dict[str, BodyTrajectory]
    finite: Bool[Array, " F"]
    result: RESULTS
    rigs: dict[str, RigTrajectory] = eqx.field(default_factory=dict)

    def __getitem__(self, name: str) -> BodyTrajectory:
        try:
            return self.bodies[name]
        except KeyError:
            groups = sorted(self.bodies)
            raise KeyError(f"no body group {name!r}; the groups are {groups}") from None

    @property
    def message(self) -> str:
        """The result in words, its name first ("successful: ..." or "nonfinite: ...")."""
        return RESULTS[self.result]


def _scan(body, carry, length: int):
    if length == 0:
        return carry
    return jax.lax.scan(lambda c, _: (body(c), None), carry, None, length=length)[0]


def _advance(step, carry, n: int, chunk: int | None):
    """Apply ``step`` n times; with ``chunk``, checkpoint chunks of that many steps."""
    if chunk is None or chunk >= n:
        return _scan(step, carry, n)
    q, r = divmod(n, chunk)
    carry = _scan(jax.checkpoint(lambda c: _scan(step, c, chunk), prevent_cse=False), carry, q)
    return _scan(step, carry, r)


def _frames(frame, carry, n: int, block: int | None):
    """Run ``frame`` (carry -> carry, out) n times, stacking outputs; optional checkpointed
    blocks of ``block`` frames."""

    def scan_frames(c, length):
        return jax.lax.scan(lambda c, _: frame(c), c, None, length=length)

    if block is None or block >= n:
        return scan_frames(carry, n)
    q, r = divmod(n, block)
    carry, outs = jax.lax.scan(
        lambda c, _: jax.checkpoint(lambda c: scan_frames(c, block), prevent_cse=False)(c),
        carry, None, length=q
    )
    outs = jax.tree.map(lambda a: a.reshape((q * block, *a.shape[2:])), outs)
    if r:
        carry, tail = scan_frames(carry, r)
        outs = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), outs, tail)
    return carry, outs


def _state_finite(state) -> Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree.leaves(state)]))


def _as_one_vector(tree):
    """(flat, rebuild): the float arrays of ``tree`` as one vector, and ``rebuild(flat)``.

    The scan's step reads the flow, ground and gravity from one vector, sliced inside the
    step, rather than from dozens of small arrays captured by it: in reverse mode every
    captured array gets its own cotangent accumulator in the backward loop, which
    XLA:CPU's thunk scheduler overlaps poorly on two threads (value+gradient 1.16x slower on
    the peers' benchmark; with one vector, one accumulator and the slices fuse away).
    Static slices rather than ``jax.flatten_util.ravel_pytree``, whose unravel (a split)
    made that value+gradient slower (figures in benchmarks/README.md).
    """
    arrays, static = eqx.partition(tree, eqx.is_inexact_array)
    leaves, treedef = jax.tree.flatten(arrays)
    if not leaves:
        return None, lambda flat: tree
    dtype = jnp.result_type(*leaves)
    shapes = [jnp.shape(a) for a in leaves]
    sizes = [math.prod(sh) for sh in shapes]
    flat = jnp.concatenate([jnp.ravel(a).astype(dtype) for a in leaves])
    dtypes = [a.dtype for a in leaves]

    def rebuild(flat):
        out, start = [], 0
        for sh, n, dt in zip(shapes, sizes, dtypes, strict=True):
            out.append(flat[start:start + n].reshape(sh).astype(dt))
            start += n
        return eqx.combine(jax.tree.unflatten(treedef, out), static)

    return flat, rebuild


@eqx.filter_jit
def _run(scene: Scene, h: float, steps_per_frame: int, n_frames: int, checkpoint: str):
    traced("simulate")
    births = scene.births
    flat_params, rebuild = _as_one_vector(
        (scene.flow, scene.ground, scene.gravity, scene.obstacles, scene.rigs))
    # deflecting obstacles' panels: assembled and factorised once, outside the time loop
    prebuilt = scene.wind
    prebuilt = prebuilt if isinstance(prebuilt, ObstacleDeflected) else None

    def step(carry):
        flow, ground, gravity, obstacles, rigs = rebuild(flat_params)
        # the flow itself unless rigs carry groups or obstacles deflect it
        wind = wind_of(flow, ground, obstacles, rigs, prebuilt)
        obstacles = place(obstacles, rigs)
        # The carry holds each coordinate as its own array: stacked (3, *S) carries make
        # XLA:CPU emit one concatenate loop that recomputes the shared flow terms for every
        # component (measured 7x slower); the bodies' stacks below are sliced away again.
        i, state = carry
        t = i * h
        if isinstance(wind, ObstacleDeflected):
            wind = wind.at(t)  # one solve per step for every body group
        new = {}
        for name, body in scene.bodies.items():
            xs, vs = state[name]
            fluid = wind.velocity_terms(xs, t)
            a = body.accelerations(xs, vs, fluid, gravity)
            if ground is not None:
                a = tuple(p + q for p, q in zip(a, ground.accelerations(xs, vs, h), strict=True))
            for obstacle in obstacles.values():
                a = tuple(p + q for p, q in zip(a, obstacle.accelerations(xs, vs, h, t),
                                                strict=True))
            v_new = body.velocity_update(xs, vs, a, h, fluid)
            x_new = tuple(xs[j] + h * v_new[j] for j in range(3))
            if name in births:  # a body waits where it starts until its birth
                born = births[name] <= t
                born = born.reshape(born.shape + (1,) * (jnp.ndim(xs[0]) - 1))
                v_new = tuple(jnp.where(born, a, b) for a, b in zip(v_new, vs, strict=True))
                x_new = tuple(jnp.where(born, a, b) for a, b in zip(x_new, xs, strict=True))
            new[name] = (x_new, v_new)
        return i + 1, new

    # Every checkpoint below is the body of a scan, where the recomputation cannot be merged
    # with the forward pass anyway: prevent_cse=False drops the optimisation barriers that
    # otherwise cut XLA's fusions (value+gradient 10% faster on the peers' benchmark).
    n_steps = steps_per_frame * n_frames
    step_chunk = frame_block = None
    if checkpoint == "step":
        step = jax.checkpoint(step, prevent_cse=False)
    elif checkpoint == "nested" and n_steps > 1:
        # Steps are checkpointed too: storing a whole chunk's intermediates for its adjoint
        # overflows the caches and ran 3x slower than recomputing each step once more.
        step = jax.checkpoint(step, prevent_cse=False)
        chunk = max(1, math.isqrt(n_steps))
        if chunk >= steps_per_frame:
            frame_block = max(1, chunk // steps_per_frame)
        else:
            step_chunk = chunk

    def frame(carry):
        carry = _advance(step, carry, steps_per_frame, step_chunk)
        return carry, (carry[1], _state_finite(carry[1]))

    state0 = {name: tuple(tuple(a) for a in body.initial_state())
              for name, body in scene.bodies.items()}
    carry0 = (jnp.asarray(0, jnp.int32), state0)
    _, (states, finite) = _frames(frame, carry0, n_frames, frame_block)
    states = jax.tree.map(lambda a0, a: jnp.concatenate([a0[None], a]), state0, states)
    finite = jnp.concatenate([_state_finite(state0)[None], finite])
    times = jnp.arange(n_frames + 1, dtype=scene.gravity.dtype) * (h * steps_per_frame)
    bodies = {}
    for name, body in scene.bodies.items():
        x, v = (jnp.stack(c, axis=1) for c in states[name])  # (F, 3, *S)
        bodies[name] = BodyTrajectory(**body.frames(x, v), births=births.get(name))
    result = RESULTS.where(jnp.all(finite), RESULTS.successful, RESULTS.nonfinite)
    rigs = {name: RigTrajectory(*rig.path(times)) for name, rig in scene.rigs.items()}
    return Trajectory(times, bodies, finite, result, rigs)


def stability_rates(scene: Scene) -> StabilityRates:
    """The largest stiffness and damping rates of a scene (concrete values only)."""
    g = float(np.linalg.norm(np.asarray(scene.gravity)))
    wind = scene.wind
    flow_speed = wind.speed_bound()
    flow_gradient = wind.gradient_bound()
    rates = StabilityRates()
    for name, body in scene.bodies.items():
        v0 = float(np.max(np.abs(np.asarray(body.initial_state()[1])))) * math.sqrt(3)
        relative = flow_speed + v0 + body.terminal_speed(g)
        rates = rates + _named(repr(name),
                               body.stability_rates(relative, flow_gradient))
    if scene.ground is not None:
        rates = rates + _named("ground contact", scene.ground.stability_rates())
    for name, obstacle in scene.obstacles.items():
        rates = rates + _named(f"obstacles.{name} contact",
                               StabilityRates(*obstacle.contact.rates()))
    return rates


def _named(name: str, rates: StabilityRates) -> StabilityRates:
    """``rates`` whose parts carry ``name`` (one part of that name when it has none)."""
    parts = tuple((f"{name} {part}", w2, c) for part, w2, c in rates.parts) or (
        (name, rates.omega2, rates.damping),)
    return StabilityRates(rates.omega2, rates.damping, parts)


def max_stable_dt(rates: StabilityRates) -> float:
    """Largest h with h^2 omega2 + 2 h damping <= 4 * STABILITY_MARGIN; 0 when a rate is not
    finite (a flow whose speed bound overflows), so that no step passes.

    A part with negative damping is a force integrated implicitly whose stiffness grows with
    its rate (the leaves' implicit drag against the flow's gradient): the bound must hold
    with it and without it (the mass points where that rate is 0), so both are checked.
    """
    h = _max_stable_dt(float(rates.omega2), float(rates.damping))
    implicit = [(w2, c) for _, w2, c in rates.parts if c < 0]
    if implicit:
        h = min(h, _max_stable_dt(float(rates.omega2) - sum(w2 for w2, _ in implicit),
                                  float(rates.damping) - sum(c for _, c in implicit)))
    return h


def _max_stable_dt(w2: float, c: float) -> float:
    if not (math.isfinite(w2) and math.isfinite(c)):
        return 0.0
    limit = 4.0 * STABILITY_MARGIN
    if w2 <= 0 and c <= 0:
        return math.inf
    if c < 0:  # an implicit part's negative damping: no cancellation in this form
        return (-c + math.sqrt(c * c + w2 * limit)) / w2
    # the positive root of w2 h^2 + 2 c h - limit, written without the cancellation of
    # -c + sqrt(c^2 + w2 limit) when c^2 dwarfs w2 limit (a very fast flow's drag rate)
    return limit / (c + math.sqrt(c * c + max(w2, 0.0) * limit))


def _check_stable(scene: Scene, dt: float, substeps: int) -> None:
    """Refuse a step h = dt / substeps above the largest stable one, saying what limits it."""
    rates = stability_rates(scene)
    h_max = max_stable_dt(rates)
    h = dt / substeps
    if h <= h_max:
        return
    speed, gradient = scene.wind.speed_bound(), scene.wind.gradient_bound()
    largest = float(np.finfo(np.asarray(scene.gravity).dtype).max)
    if h_max == 0.0 or not speed * gradient < largest:
        raise ValueError(
            f"simulate: the scene's stability rates are not finite in "
            f"{np.asarray(scene.gravity).dtype} (the flow's peak speed {speed:.3g} m/s, its "
            f"peak gradient {gradient:.3g} 1/s): a strength too large or a core radius too "
            "small for float arithmetic")
    need = math.ceil(dt / h_max)
    implicit = ("integrate leaves' springs implicitly (Leaves(spring_integration="
                "'implicit' or 'xpbd')), " if any("springs (explicit)" in part for part, _, _ in
                                                  rates.parts) else "")
    raise ValueError(
        f"simulate: the scene is too stiff for dt = {dt:.4g} s with substeps = {substeps} "
        f"(largest stable step {h_max:.3g} s; stiffness omega^2 = {rates.omega2:.3g} 1/s^2, "
        f"damping {rates.damping:.3g} 1/s; {_limits(rates, h)}; the flow's peak speed "
        f"{speed:.3g} m/s, its peak gradient {gradient:.3g} 1/s). Use "
        f"substeps={need} (or dt <= {h_max * substeps:.3g}), soften springs or ground, "
        f"{implicit}widen the cores or weaken the flow near the bodies, or pass "
        "check_stability=False.")


def _limits(rates: StabilityRates, h: float) -> str:
    """What limits the step: the parts of ``rates`` by their share of h^2 omega2 + 2 h c."""
    if not rates.parts:
        return "from springs, ground and the flow's peak gradient"
    shares = sorted(((max(h * h * w2 + 2 * h * c, 0.0), name) for name, w2, c in rates.parts),
                    reverse=True)
    total = sum(share for share, _ in shares) or 1.0
    named = [f"{name} {100 * share / total:.0f}%" for share, name in shares
             if share > 0.01 * total]
    return "limited by " + ", ".join(named)


def simulate(
    scene: Scene,
    t1: float,
    dt: float,
    *,
    save_every: int = 1,
    substeps: int = 1,
    checkpoint: Checkpoint = "nested",
    check_stability: bool = True,
    throw: bool = True,
) -> Trajectory:
    """Simulate ``scene`` from t = 0 to ``t1`` s with frames every ``save_every * dt`` s.

    Arguments:
        scene: the :class:`~aerodiff.Scene`.
        t1: end time in s; must be a whole number of steps ``dt``.
        dt: the frame step in s; each is split into ``substeps`` integration steps.
        save_every: save a frame every this many steps (t1 / dt must be a multiple).
        substeps: integration steps per ``dt`` (for stiff scenes).
        checkpoint: gradient memory strategy, ``"nested"`` (sqrt(n) memory, default),
            ``"step"`` or ``"none"``; see the module docstring.
        check_stability: refuse, before tracing, a scene too stiff for the step
            (springs, ground contact, drag at the flow's peak speed), with the largest
            stable step and the substeps that would do.
        throw: raise :class:`SimulationError` if the state turns non-finite; otherwise the
            trajectory's ``result`` says so.

    Returns:
        A :class:`Trajectory` with F = t1 / (dt save_every) + 1 frames.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"simulate: scene must be an aerodiff.Scene, got {type(scene).__name__}")
    for name, value in (("t1", t1), ("dt", dt)):
        positive_number(f"simulate: {name}", value, "of seconds")
    for name, value in (("save_every", save_every), ("substeps", substeps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"simulate: {name} must be a positive integer, got {value!r}")
    if checkpoint not in ("nested", "step", "none"):
        raise ValueError(
            f"simulate: checkpoint must be 'nested', 'step' or 'none', got {checkpoint!r}"
        )
    n_steps = round(t1 / dt)
    if n_steps < 1 or abs(n_steps * dt - t1) > 1e-6 * max(1.0, t1):
        raise ValueError(
            f"simulate: t1 = {t1} s is not a whole number of steps dt = {dt} s "
            f"(t1 / dt = {t1 / dt:.6g})"
        )
    if n_steps % save_every:
        divisors = [d for d in range(1, min(n_steps, 64) + 1) if n_steps % d == 0]
        raise ValueError(
            f"simulate: save_every = {save_every} does not divide the {n_steps} steps; "
            f"choose one of {divisors}"
        )
    h = dt / substeps
    if check_stability and is_concrete(scene):
        _check_stable(scene, dt, substeps)
    # A leaf made from a Python number is weak-typed; the same value given later as an array
    # is not, and would compile again: make every leaf strong.
    scene = jax.tree.map(lambda a: jnp.asarray(a, a.dtype) if eqx.is_array(a) else a, scene)
    traj = _run(scene, h, save_every * substeps, n_steps // save_every, checkpoint)
    if not throw:
        return traj
    if is_concrete(traj.finite):
        finite = np.asarray(traj.finite)
        if not finite.all():
            k = int(np.argmin(finite))
            raise SimulationError(
                f"simulate: {RESULTS[traj.result]}. First non-finite frame: {k} at "
                f"t = {float(traj.times[k]):.4g} s (dt = {dt:.4g} s, substeps = {substeps})."
            )
        return traj
    ok = jnp.all(traj.finite)
    bodies = {
        name: eqx.tree_at(lambda b: b.positions, b,
                          eqx.error_if(b.positions, ~ok, "simulate: " + RESULTS[RESULTS.nonfinite]))
        for name, b in traj.bodies.items()
    }
    return eqx.tree_at(lambda t: t.bodies, traj, bodies)
