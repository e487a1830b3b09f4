"""Built-in scenes from the paper, by name: ``get("leaves")`` -> (Scene, Settings).

A built-in scene is one function that takes size arguments (``n``, ``seed``, ``small``) and
returns the :class:`~aerodiff.Scene` with the :class:`Settings` to simulate it. Adding a
scene is adding one such function with the ``@register`` decorator; its docstring's first
line is the description that ``aerodiff demo --list`` shows.

Some built-in scenes are also design problems: ``problem(name)`` returns a :class:`Problem`
with the scene's targets, free parameters (with bounds and ties) and solve settings, so that
``solve(p.scene, p.targets, p.free, **p.solve_kwargs())`` runs the paper's scene as an inverse
design. A problem is registered with ``@register_problem("name")`` beside its scene.

Example::

    scene, settings = ad.scenes.get("leaves", small=True)
    traj = ad.simulate(scene, **settings.simulate_kwargs())

    p = ad.scenes.problem("cyclone_bin", small=True)
    result = solve(p.scene, p.targets, p.free, **p.solve_kwargs())
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .body.base import AbstractBody
from .body.contact import Ground
from .body.leaves import Leaves
from .body.particles import Particles
from .design import AbstractTarget, Avoid, Capture, FreeParameters, Keyframe, Path, free
from .flow.field import Flow
from .flow.primitives import LineSource, LineVortex, PointSource, SpiralVortex, Uniform
from .flow.window import Window
from .geometry import AbstractRegion, Box, Disk, Sphere
from .scene import Scene
from .sim import max_stable_dt, stability_rates
from .tracks import Track


@dataclasses.dataclass(frozen=True)
class Settings:
    """How a built-in scene is simulated (the arguments of :func:`~aerodiff.simulate`).

    Attributes:
        t1: end time, s.
        dt: frame step, s.
        save_every: save a frame every this many steps.
        substeps: integration steps per ``dt`` (what the stability check needs).
    """

    t1: float
    dt: float
    save_every: int = 1
    substeps: int = 1

    def simulate_kwargs(self) -> dict:
        """Keyword arguments for ``simulate(scene, **settings.simulate_kwargs())``."""
        return dataclasses.asdict(self)


SceneFactory = Callable[..., tuple[Scene, Settings]]
_REGISTRY: dict[str, SceneFactory] = {}


def stable_substeps(scene: Scene, dt: float) -> int:
    """The fewest substeps per ``dt`` that pass :func:`~aerodiff.simulate`'s stability
    check for ``scene`` (its springs, ground and drag at the flow's peak speed)."""
    h_max = max_stable_dt(stability_rates(scene))
    substeps = max(1, math.ceil(dt / h_max))
    while dt / substeps > h_max:  # guard against rounding in the division
        substeps += 1
    return substeps


def register(fn: SceneFactory) -> SceneFactory:
    """Register ``fn`` as the built-in scene named ``fn.__name__``."""
    if fn.__name__ in _REGISTRY:
        raise ValueError(f"a built-in scene {fn.__name__!r} is already registered")
    _REGISTRY[fn.__name__] = fn
    return fn


def names() -> list[str]:
    """Names of the built-in scenes, in the order they were registered."""
    return list(_REGISTRY)


def describe(name: str) -> str:
    """One line that says what the built-in scene ``name`` shows."""
    doc = inspect.getdoc(_factory(name)) or ""
    return doc.splitlines()[0] if doc else ""


def _call_sized(what: str, name: str, fn, size: dict):
    """``fn(**size)``, refusing size arguments that ``fn`` does not take by name."""
    params = inspect.signature(fn).parameters
    unknown = sorted(set(size) - set(params))
    if unknown:
        raise ValueError(
            f"{what} {name!r} takes no argument {', '.join(map(repr, unknown))}; "
            f"it takes {', '.join(params)}"
        )
    return fn(**size)


def success(report: list[dict], goals: Sequence[int] | None = None) -> float:
    """The mean fraction of bodies meeting the targets ``goals`` (indices; None: all) of a
    report (:func:`aerodiff.report`, or a solve's ``report``)."""
    rows = report if goals is None else [report[i] for i in goals]
    return float(np.mean([r["fraction"] for r in rows]))


def get(name: str, **size) -> tuple[Scene, Settings]:
    """Build the built-in scene ``name``; ``size`` goes to its function (``n``, ``seed``,
    ``small``, ...).

    Raises:
        ValueError: for an unknown name (the message lists the built-in scenes) or a size
            argument the scene does not take.
    """
    return _call_sized("scene", name, _factory(name), size)


def _factory(name: str) -> SceneFactory:
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown scene {name!r}; the built-in scenes are: {', '.join(names())}"
        ) from None


@dataclasses.dataclass(frozen=True)
class Problem:
    """A built-in design problem: a scene, what its bodies must do and what may change.

    Attributes:
        scene: the initial (rough, hand-made) design.
        targets: :mod:`~aerodiff.design.targets` the bodies must meet.
        free: the free parameters (:func:`~aerodiff.design.free.free`, with bounds and ties).
        settings: how the scene is simulated (``t1``, ``dt``, ``save_every``, ``substeps``);
            ``substeps`` is stable for every design inside the free parameters' bounds.
        options: further keyword arguments for :func:`~aerodiff.design.solve.solve`
            (``max_steps``, ...).
        holdout: bodies of another seed (same groups and sizes) that the solve does not see,
            to judge the design on (``solve(..., holdout=...)``); None for none.
        recipes: scene-file tables of the random Leaves groups (``{"leaves": {"kind":
            "leaves", "n": ..., "seed": ..., "region": ..., ...}}``, ``"holdout.leaves"`` for
            the held-out ones), for :func:`aerodiff.io.to_spec`.
        goals: indices of the targets that say whether the design succeeds (the others
            only shape the solve, e.g. the cyclone bin's walls); None: all of them.
        free_spec: the free parameters as given to :func:`~aerodiff.design.free.free`, in
            scene-file form ``{"names": [...], "bounds": {...}, "ties": [...]}``; None: they
            are recovered from ``free``.
        ensemble: further draws of the bodies (``bodies`` dicts like the scene's) that the
            design is optimised over too (``solve(..., ensemble=...)``); empty for none.
        ensemble_seeds: the seeds those draws come from, for the scene file's ``[solve]
            ensemble`` (the recipes redraw them).

    Unpacks as ``scene, targets, free, settings = problem(...)``. :meth:`to_io` gives it as
    an :class:`aerodiff.io.Problem`, which :func:`aerodiff.io.save` writes to a scene file.
    """

    scene: Scene
    targets: tuple[AbstractTarget, ...]
    free: FreeParameters
    settings: Settings
    options: dict[str, Any] = dataclasses.field(default_factory=dict)
    holdout: dict[str, AbstractBody] | None = None
    recipes: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    free_spec: dict[str, Any] | None = None
    goals: tuple[int, ...] | None = None
    ensemble: tuple[dict[str, AbstractBody], ...] = ()
    ensemble_seeds: tuple[int, ...] = ()

    def success(self, report: list[dict]) -> float:
        """The mean fraction of bodies meeting the goal targets, from a solve's report (or
        :func:`aerodiff.report`): :func:`success` with this problem's goals."""
        return success(report, self.goals)

    def __iter__(self):
        return iter((self.scene, self.targets, self.free, self.settings))

    def to_spec(self) -> dict[str, Any]:
        """The scene file's spec (plain TOML data) of this problem: :func:`aerodiff.io.to_spec`
        with the settings and the options that are ``[solve]`` keys (``max_steps``, ...)."""
        from . import io

        keys = {f.name for f in dataclasses.fields(io.SolveSettings)}
        solve = {"t1": self.settings.t1, "dt": self.settings.dt,
                 "substeps": self.settings.substeps,
                 **{k: v for k, v in self.options.items() if k in keys}}
        if self.goals is not None:
            solve["goals"] = [self.targets[i].name for i in self.goals]
        if self.ensemble_seeds:
            solve["ensemble"] = list(self.ensemble_seeds)
        return io.to_spec(self.scene, self.targets,
                          self.free if self.free_spec is None else self.free_spec, solve,
                          holdout=self.holdout, recipes=self.recipes)

    def to_io(self):
        """This problem as an :class:`aerodiff.io.Problem` (read back from :meth:`to_spec`),
        e.g. ``io.save(p.to_io(), "bin.toml")`` or
        ``io.save(io.with_solution(p.to_io(), result), "solved.toml")``."""
        from . import io

        return io.from_spec(self.to_spec())

    def solve_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``solve(p.scene, p.targets, p.free, **p.solve_kwargs())``."""
        kwargs = {"t1": self.settings.t1, "dt": self.settings.dt,
                  "substeps": self.settings.substeps, **self.options}
        if self.goals is not None:
            kwargs["goals"] = list(self.goals)
        if self.ensemble:
            kwargs["ensemble"] = list(self.ensemble)
        if self.holdout is not None:
            kwargs["holdout"] = self.holdout
        return kwargs


ProblemFactory = Callable[..., Problem]
_PROBLEMS: dict[str, ProblemFactory] = {}


def register_problem(name: str) -> Callable[[ProblemFactory], ProblemFactory]:
    """Register the decorated function as the design problem of the built-in scene ``name``."""

    if name not in _REGISTRY:
        raise ValueError(f"register_problem: no built-in scene {name!r}; register it first")

    def decorate(fn: ProblemFactory) -> ProblemFactory:
        if name in _PROBLEMS:
            raise ValueError(f"a design problem for {name!r} is already registered")
        _PROBLEMS[name] = fn
        return fn

    return decorate


def problem_names() -> list[str]:
    """Names of the built-in scenes that are also design problems."""
    return list(_PROBLEMS)


def problem(name: str, **size) -> Problem:
    """The design problem of the built-in scene ``name``; ``size`` goes to its function.

    Raises:
        ValueError: for a name without a design problem (the message lists those that have
            one) or a size argument the problem does not take.
    """
    try:
        fn = _PROBLEMS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"no design problem {name!r}; the built-in design problems are: "
            f"{', '.join(problem_names())}"
        ) from None
    return _call_sized("problem", name, fn, size)


LEAF_SPRINGS = {"stiffness": 30.0, "damping": 0.01}
"""The built-in scenes' leaf springs: stiffness N/m, damping N s/m (for :meth:`Leaves.random`)."""


@register
def leaves(n: int | None = None, seed: int = 0, small: bool = False) -> tuple[Scene, Settings]:
    """Leaves blown along the ground, then lifted to fly and twirl in the air (paper, figs 5-6).

    Six-triangle leaves (:meth:`Leaves.random`, lying flat) rest on the ground in a patch
    from x = -3 m to -0.5 m, |y| < 1 m. A uniform wind of 4 m/s along +x pushes them along
    the ground toward a horizontal "roller": a line vortex along +y at x = 0, 0.5 m above the
    ground, circulation 25 m^2/s, core 0.3 m. Right-handed about +y, it blows upward on its
    upstream side (x < 0), with the wind over its top and downward behind it, so a leaf that
    slides into it is scooped off the ground, thrown up to 1-2.5 m, tumbles and lands a
    few metres downstream. At full size (100 leaves, 4 s, seed 0) 98 % of the leaves rise
    above 0.5 m, the highest to 2.3 m. The leaves' springs (30 N/m, damping 0.01 N s/m) are
    stiffer than :class:`Leaves`' default so that the roller's core flow (up to 13 m/s)
    stretches no edge by more than about 12 %.

    Arguments:
        n: number of leaves; default 100 (8 when ``small``).
        seed: random seed of the leaves' shapes, masses, stiffness and placement.
        small: a test size: 1 s, and the leaves start in the front of the patch
            (x from -1 m to -0.5 m, |y| < 0.5 m) so that they reach the roller within it.

    Returns:
        The scene and its settings: dt = 1/240 s and the fewest substeps that pass
        :func:`~aerodiff.simulate`'s stability check (4 at full size).
    """
    if n is None:
        n = 8 if small else 100
    if small:
        patch, t1 = Box(lo=[-1.0, -0.5, 0.005], hi=[-0.5, 0.5, 0.02]), 1.0
    else:
        patch, t1 = Box(lo=[-3.0, -1.0, 0.005], hi=[-0.5, 1.0, 0.02]), 4.0
    # The centroid region starts 5 mm up: a flat leaf's rim then lies just above the ground
    # (the dome puts the centroid at most ~2 mm above the rim) and settles onto it at once.
    body = Leaves.random(n=n, key=jax.random.key(seed), region=patch, flat=True,
                         **LEAF_SPRINGS)
    flow = Flow(
        wind=Uniform(velocity=[4.0, 0.0, 0.0]),
        roller=LineVortex(centre=[[0.0, 0.0, 0.5]], axis=[0.0, 1.0, 0.0], strength=[25.0],
                          core_radius=0.3),
    )
    scene = Scene(flow=flow, bodies={"leaves": body}, ground=Ground(height=0.0))
    dt = 1 / 240
    return scene, Settings(t1=t1, dt=dt, save_every=4, substeps=stable_substeps(scene, dt))


BODY_KINDS = ("leaves", "particles")


def _check_body(body: str) -> str:
    if body not in BODY_KINDS:
        raise ValueError(f"body must be one of {BODY_KINDS}, got {body!r}")
    return body


def _bodies(body: str, n: int, seed: int, region: AbstractRegion, *, flat: bool) -> AbstractBody:
    """``n`` six-triangle leaves or ``n`` particle leaves placed in ``region``.

    Leaves: :meth:`Leaves.random` (1-1.5 g, 6-8 cm) with the springs of the ``leaves`` scene
    (30 N/m, 0.01 N s/m). Particle leaves (eq 6) match them: masses 1-1.5 g and drag set
    per particle so that they fall through still air at 1.4-2.6 m/s, the range of a flat
    leaf's fall speed.
    """
    key = jax.random.key(seed)
    if _check_body(body) == "leaves":
        return Leaves.random(n=n, key=key, region=region, flat=flat, **LEAF_SPRINGS)
    k_pos, k_mass, k_fall = jax.random.split(key, 3)
    mass = jax.random.uniform(k_mass, (n,), minval=1e-3, maxval=1.5e-3)
    fall = jax.random.uniform(k_fall, (n,), minval=1.4, maxval=2.6)
    return Particles(region.sample(k_pos, n), mass=mass, drag=mass * 9.81 / fall)


def _recipes(body: str, n: int, seed: int, region: AbstractRegion, *,
             flat: bool) -> dict[str, dict[str, Any]]:
    """The scene-file tables of what :func:`_bodies` draws for a problem's group "leaves"
    (seed) and its held-out group (seed + 1); none for particles, which a scene file
    stores explicitly."""
    if _check_body(body) != "leaves":
        return {}

    def recipe(s):
        return {"kind": "leaves", "n": n, "seed": s, "region": region, "flat": flat,
                **LEAF_SPRINGS}

    return {"leaves": recipe(seed), "holdout.leaves": recipe(seed + 1)}


def _settings(designs: list[Scene], t1: float, dt: float, save_every: int) -> Settings:
    """Settings whose substeps are stable for every scene of ``designs`` (e.g. the initial
    design and the strongest one the free parameters' bounds allow)."""
    substeps = max(stable_substeps(s, dt) for s in designs)
    return Settings(t1=t1, dt=dt, save_every=save_every, substeps=substeps)


# --- the cyclone bin (figs 5-7) ---------------------------------------------------------

BIN_MOUTH = Disk(centre=[0.0, 0.0, 0.9], normal=[0.0, 0.0, 1.0], radius=0.3)
"""The bin's mouth in the ``cyclone_bin`` scene: 0.9 m up, radius 0.3 m, facing up."""

BIN_WALLS = (
    Box(lo=[-0.45, -0.45, -0.2], hi=[-0.3, 0.45, 0.85]),
    Box(lo=[0.3, -0.45, -0.2], hi=[0.45, 0.45, 0.85]),
    Box(lo=[-0.3, -0.45, -0.2], hi=[0.3, -0.3, 0.85]),
    Box(lo=[-0.3, 0.3, -0.2], hi=[0.3, 0.45, 0.85]),
)
"""The air just outside the bin's side, 15 cm thick, up to 5 cm below its rim (four boxes
around the mouth's square): where a body below the rim would hit the bin's wall."""

BIN_WALL_NAMES = ("bin wall, upwind (-x)", "bin wall, downwind (+x)", "bin wall, -y",
                  "bin wall, +y")
"""The names of the ``cyclone_bin`` problem's wall targets, one per box of :data:`BIN_WALLS`."""

WALL_WEIGHT = 0.05
"""Weight of the ``cyclone_bin`` problem's wall targets (see :func:`cyclone_bin_problem`)."""


def _cyclone_flow(wind=3.0, updraft=3.5, updraft_top=(-1.5, 1.5, 1.5), swirl=2.0,
                  sink=-46.0, inhale=-25.0, sink_height=0.5) -> Flow:
    return Flow(
        wind=Uniform(velocity=[wind, 0.0, 0.0]),
        updraft=Uniform(velocity=[0.0, 0.0, updraft],
                        window=Window(Box(lo=[-6.5, -1.5, -1.0], hi=list(updraft_top)),
                                      falloff=0.5)),
        cyclone=SpiralVortex(centre=[[0.0, 0.0, sink_height]], strength=[swirl],
                             source_strength=[sink], core_radius=0.5,
                             window=Window(Box(lo=[-20.0, -20.0, 0.9], hi=[20.0, 20.0, 20.0]),
                                           falloff=0.3)),
        inhale=PointSource(centre=[[0.0, 0.0, sink_height]], strength=[inhale],
                           core_radius=0.5),
    )


def _cyclone_patch() -> Box:
    # 5 mm up: a flat leaf's rim then rests just above the ground (see the leaves scene)
    return Box(lo=[-6.0, -0.75, 0.005], hi=[-2.0, 0.75, 0.02])


@register
def cyclone_bin(n: int | None = None, seed: int = 0, small: bool = False,
                body: str = "leaves") -> tuple[Scene, Settings]:
    """Leaves lifted by an updraft and funnelled into a bin by a cyclone (paper, figs 5-7).

    A bin stands at the origin with its mouth 0.9 m up (radius 0.3 m, :data:`BIN_MOUTH`).
    Flat leaves rest on the ground 2-6 m upwind of it (x from -6 m to -2 m, |y| < 0.75 m).
    The flow, a rough hand-made design that catches some leaves but not most:

    - ``wind``: uniform, 3 m/s along +x;
    - ``updraft``: uniform 3.5 m/s upward, windowed to the box x in [-6.5, -1.5] m,
      |y| < 1.5 m, z < 1.5 m (falling to zero over 0.5 m outside it): a flat leaf on the
      ground in a horizontal wind feels no lift (eq 9's normal force needs flow through the
      leaf), so a gust lifts the leaves while the wind carries them toward the bin;
    - ``cyclone``: a :class:`SpiralVortex` on the bin's axis (vertical), circulation 2 m^2/s
      and a line sink of -46 m^2/s, core 0.5 m, windowed to the air above the mouth (it
      fades out over the 0.3 m below it): it draws the leaves that fly above the mouth in
      toward the axis, swirling, and leaves those on the ground alone;
    - ``inhale``: a point sink of -25 m^3/s in the bin, 0.4 m below the mouth (core 0.5 m),
      on the cyclone's centre: it pulls leaves above the mouth down through it.

    Leaves pass through the bin's walls (there are no exact obstacles): those drawn in low
    end up inside the bin without passing the mouth, which the Capture target does not count.

    Arguments:
        n: number of bodies; default 100 (when ``small``: 12 leaves or 30 particle leaves,
            which are cheap, and fewer would leave the solve too few residuals to go on).
        seed: random seed of the bodies' shapes, masses and placement.
        small: a test size (fewer bodies, the same scene and span).
        body: ``"leaves"`` (six-triangle leaves, flat) or ``"particles"`` (particle leaves of
            the same masses and fall speeds, eq 6).

    Returns:
        The scene and its settings: 4 s at dt = 1/240 s, frames every 4 steps, the fewest
        stable substeps.
    """
    if n is None:
        n = 100 if not small else 12 if body == "leaves" else 30
    bodies = _bodies(body, n, seed, _cyclone_patch(), flat=True)
    scene = Scene(flow=_cyclone_flow(), bodies={"leaves": bodies}, ground=Ground(height=0.0))
    return scene, _settings([scene], t1=4.0, dt=1 / 240, save_every=4)


LEAF_MARGIN = 0.1
"""m: the cyclone bin's :class:`Capture` ``margin`` for six-triangle leaves: the solve asks
them through the mouth within 0.2 m of its axis (radius 0.3 m), so that a leaf whose flight
another draw or another CPU's rounding moves a little is still caught."""

LEAF_ENSEMBLE = 1
"""Further draws of the leaves (seeds ``seed + 2``, ...) that the cyclone bin's leaf problem
is solved over: the loss of twice as many tumbling leaves is less noisy (by about
1/sqrt(2)), and the design is not fitted to one draw's chance flights."""

LEAF_ENTRY_PENALTY = 2.0
"""The cyclone bin's :class:`Capture` ``entry_penalty`` for six-triangle leaves (solved with
shadow gradients), see :class:`Capture`; particles (exact gradients) do better without it
(96% caught against 45%)."""

# Bounds of the cyclone bin's free parameters (see cyclone_bin_problem); the strongest flow
# they allow sets the problem's substeps.
_CYCLONE_BOUNDS = {
    "flow.wind.velocity": ([0.5, -1.0, -1e-3], [6.0, 1.0, 1e-3]),
    "flow.updraft.velocity": ([-1e-3, -1e-3, 0.5], [1e-3, 1e-3, 7.0]),
    "flow.updraft.window.region.hi": ([-3.0, 0.8, 0.8], [0.0, 2.5, 2.5]),
    "flow.cyclone.strength": (-20.0, 20.0),
    "flow.cyclone.source_strength": (-100.0, 0.0),
    "flow.inhale.strength": (-100.0, 0.0),
    "flow.inhale.centre": ([-0.3, -0.3, 0.2], [0.3, 0.3, 0.6]),
}


@register_problem("cyclone_bin")
def cyclone_bin_problem(n: int | None = None, seed: int = 0, small: bool = False,
                        body: str = "leaves", max_steps: int | None = None) -> Problem:
    """Solve the cyclone bin: every body captured by the bin's mouth by t = 4 s.

    Targets: ``Capture("leaves", BIN_MOUTH, by=4.0, name="mouth")``, the goal, and one
    ``Avoid("leaves", wall, margin=0.02, weight=WALL_WEIGHT)`` per box of :data:`BIN_WALLS`,
    named by :data:`BIN_WALL_NAMES`.
    Bodies pass through the bin (there are no solid obstacles), so without the walls the
    sink draws the leaves that arrive low in through the side, which the Capture does not
    count but whose gap it leaves small; the weak wall targets make the solve lift them over
    the rim instead (seed 0, 100 particle leaves: 96% captured and 98% held out, against 89%
    and 89% without; seed 1: 88% and 78% against 77% and 71%). Bodies that were captured
    drift out through the (absent) walls afterwards, so the wall targets report few bodies
    "met": they shape the solve; the Capture is what counts. For six-triangle leaves the
    Capture also charges a leaf that went in through the wall (``entry_penalty`` =
    :data:`LEAF_ENTRY_PENALTY`): with shadow gradients the walls alone let the loss fall
    while fewer leaves were caught.

    Free (15 values), with bounds:

    - ``flow.wind.velocity``: 0.5-6 m/s along x, |v_y| < 1 m/s, horizontal (|v_z| < 1 mm/s);
    - ``flow.updraft.velocity``: 0.5-7 m/s up, vertical;
    - ``flow.updraft.window.region.hi``: the updraft box's far corner, x in [-3, 0] m,
      y in [0.8, 2.5] m, z in [0.8, 2.5] m;
    - ``flow.cyclone.strength`` (circulation, within +-20 m^2/s),
      ``flow.cyclone.source_strength`` (line sink, -100 to 0 m^2/s) and
      ``flow.inhale.strength`` (point sink, -100 to 0 m^3/s);
    - ``flow.inhale.centre``, tied to ``flow.cyclone.centre`` (the sink stays on the
      cyclone's axis): within the mouth's radius, 0.3-0.7 m below it, so that the sink
      cannot "capture" bodies that came in through the wall by jiggling them across the
      mouth.

    The held-out bodies are of seed ``seed + 1``.

    ``body`` defaults to six-triangle leaves, solved with shadow-particle gradients
    (``options["gradients"] = "shadow"``, :mod:`~aerodiff.design.shadow`): the exact
    sensitivities of leaves tumbling for 4 s grow by 5 to over 38 orders of magnitude (a
    chaotic flight; in float32 the Jacobian overflows) and are no guide to the solver, while
    the fraction of leaves a design catches changes smoothly. Their loss is noisy at every
    scale (another CPU's rounding sends some leaves elsewhere), so the leaf problem is solved
    for designs that hold: over a second draw of the leaves (:data:`LEAF_ENSEMBLE`, seed
    ``seed + 2``), with the mouth's residual asking for a margin (:data:`LEAF_MARGIN`), and
    without stopping early (``patience`` = ``max_steps``). Particle leaves
    (``body="particles"``) keep exact gradients. Measured over instruction sets and seeds:
    ``benchmarks/README.md`` ("Robustness").

    The design counts as solved (``result.successful``, the exit status of ``aerodiff demo``)
    when at least 95% of the bodies are captured (80% when ``small``).

    Arguments:
        n, seed, small, body: as for :func:`cyclone_bin`.
        max_steps: the solver's iteration limit; default 40 (25 when ``small``).
    """
    scene, settings = cyclone_bin(n=n, seed=seed, small=small, body=body)
    held_out, _ = cyclone_bin(n=n, seed=seed + 1, small=small, body=body)
    strongest = eqx.tree_at(lambda s: s.flow, scene, _cyclone_flow(
        wind=6.0, updraft=7.0, swirl=20.0, sink=-100.0, inhale=-100.0, sink_height=0.2))
    ties = [("flow.inhale.centre", "flow.cyclone.centre")]
    fp = free(scene, *_CYCLONE_BOUNDS, bounds=_CYCLONE_BOUNDS, ties=ties)
    n = scene.bodies["leaves"].count
    leaves = body == "leaves"
    seeds = tuple(seed + 2 + k for k in range(LEAF_ENSEMBLE)) if leaves else ()
    ensemble = tuple(cyclone_bin(n=n, seed=s, small=small, body=body)[0].bodies for s in seeds)
    steps = max_steps or (25 if small else 40)
    return Problem(
        scene=scene,
        targets=(Capture("leaves", BIN_MOUTH, by=4.0, name="mouth",
                         entry_penalty=LEAF_ENTRY_PENALTY if leaves else 0.0,
                         margin=LEAF_MARGIN if leaves else 0.0),
                 *(Avoid("leaves", wall, margin=0.02, weight=WALL_WEIGHT, name=wall_name)
                   for wall, wall_name in zip(BIN_WALLS, BIN_WALL_NAMES, strict=True))),
        goals=(0,),
        free=fp,
        settings=_settings([scene, strongest], settings.t1, settings.dt, settings.save_every),
        options={"max_steps": steps, "goal_fraction": 0.8 if small else 0.95,
                 **({"gradients": "shadow", "patience": steps} if leaves else {})},
        holdout=held_out.bodies,
        recipes=_recipes(body, n, seed, _cyclone_patch(), flat=True),
        free_spec={"names": list(_CYCLONE_BOUNDS), "bounds": _CYCLONE_BOUNDS, "ties": ties},
        ensemble=ensemble,
        ensemble_seeds=seeds,
    )


# --- the slide (fig 8) --------------------------------------------------------------------

SLIDE = Box(lo=[0.0, -0.75, -0.2], hi=[1.5, 0.75, 0.9])
"""The slide's body in the ``slide`` scene: 1.5 m along the wind, 1.5 m wide, 0.9 m high
(it reaches 0.2 m below the ground so that a body pressed into the ground under it is in it)."""

LANDING = Box(lo=[3.0, -1.0, -0.1], hi=[5.0, 1.0, 0.5])
"""Where the ``slide`` scene's leaves should be at the end: 1.5-3.5 m beyond the slide,
within 0.5 m of the ground."""


def _slide_flow(wind=5.0, strengths=(10.0, -10.0)) -> Flow:
    return Flow(
        wind=Uniform(velocity=[wind, 0.0, 0.0]),
        wedge=LineSource(centre=[[-0.3, 0.0, 0.0], [1.8, 0.0, 0.0]], axis=[0.0, 1.0, 0.0],
                         strength=list(strengths), core_radius=0.3),
    )


def _slide_release() -> Box:
    return Box(lo=[-2.5, -0.5, 1.2], hi=[-1.5, 0.5, 1.8])


@register
def slide(n: int | None = None, seed: int = 0, small: bool = False,
          body: str = "leaves") -> tuple[Scene, Settings]:
    """Leaves blown up and over a slide by a wind and an obstacle wedge (paper, fig 8).

    The slide (:data:`SLIDE`) is a block from x = 0 to 1.5 m, |y| < 0.75 m, 0.9 m high.
    Leaves are released in the air upwind of it (x from -2.5 to -1.5 m, |y| < 0.5 m,
    1.2-1.8 m up, random orientations) into:

    - ``wind``: uniform, 5 m/s along +x (the paper's main driving flow);
    - ``wedge``: the obstacle, two line sources across the wind (along y) on the ground, a
      source of 10 m^2/s at the slide's upwind foot (x = -0.3 m) and a sink of -10 m^2/s
      beyond its far end (x = 1.8 m), core 0.3 m. With the wind they make a Rankine oval
      whose dividing streamline the flow does not cross: a stronger pair makes a taller
      obstacle. This rough design is too weak: most leaves fall into the slide.

    Bodies pass through the slide (there are no exact obstacles); the design problem's
    :class:`Avoid` target keeps them out.

    Arguments:
        n: number of bodies; default 30 (10 when ``small``).
        seed: random seed of the bodies' shapes, masses and placement.
        small: a test size (fewer bodies).
        body: ``"leaves"`` (six-triangle leaves) or ``"particles"`` (particle leaves).

    Returns:
        The scene and its settings: 2 s at dt = 1/240 s, frames every 4 steps.
    """
    if n is None:
        n = 10 if small else 30
    bodies = _bodies(body, n, seed, _slide_release(), flat=False)
    scene = Scene(flow=_slide_flow(), bodies={"leaves": bodies}, ground=Ground(height=0.0))
    return scene, _settings([scene], t1=2.0, dt=1 / 240, save_every=4)


_SLIDE_BOUNDS = {
    "flow.wind.velocity": ([1.0, -1.0, -1e-3], [10.0, 1.0, 1e-3]),
    "flow.wedge.strength": (-80.0, 80.0),
}


@register_problem("slide")
def slide_problem(n: int | None = None, seed: int = 0, small: bool = False,
                  body: str = "particles", max_steps: int | None = None) -> Problem:
    """Solve the slide: leaves pass over it without entering it and land beyond it.

    Targets: ``Avoid("leaves", SLIDE, margin=0.05)`` (5 cm clearance, at every frame) and
    ``Keyframe("leaves", 2.0, LANDING)``. Free: the wind (horizontal, 1-10 m/s along x) and
    the strengths of the wedge's two line sources (within +-80 m^2/s). The held-out bodies
    are of seed ``seed + 1``. ``body`` defaults to particle leaves (see
    :func:`cyclone_bin_problem` on the gradients of tumbling leaves).

    Arguments:
        n, seed, small, body: as for :func:`slide`.
        max_steps: the solver's iteration limit; default 30 (10 when ``small``).
    """
    scene, settings = slide(n=n, seed=seed, small=small, body=body)
    held_out, _ = slide(n=n, seed=seed + 1, small=small, body=body)
    strongest = eqx.tree_at(lambda s: s.flow, scene, _slide_flow(10.0, (80.0, -80.0)))
    return Problem(
        scene=scene,
        targets=(Avoid("leaves", SLIDE, margin=0.05, weight=10.0),
                 Keyframe("leaves", 2.0, LANDING)),
        free=free(scene, *_SLIDE_BOUNDS, bounds=_SLIDE_BOUNDS),
        settings=_settings([scene, strongest], settings.t1, settings.dt, settings.save_every),
        options={"max_steps": max_steps or (10 if small else 30)},
        holdout=held_out.bodies,
        recipes=_recipes(body, scene.bodies["leaves"].count, seed, _slide_release(),
                         flat=False),
        free_spec={"names": list(_SLIDE_BOUNDS), "bounds": _SLIDE_BOUNDS},
    )


# --- the path (time-dependent flows) ------------------------------------------------------

PATH_POINTS = np.array([[0.0, 0.0, 1.0], [1.5, 0.0, 1.6], [2.5, 1.0, 1.2], [2.0, 2.2, 1.8],
                        [0.8, 2.5, 1.2]])
"""The animator's key points (m) in the ``path`` scene; the first is where the leaves start."""

PATH_TIMES = np.array([0.0, 0.5, 1.5, 2.0, 3.0])
"""When the leaves should be at :data:`PATH_POINTS` (s)."""


def _path_start() -> Sphere:
    return Sphere(centre=PATH_POINTS[0], radius=0.1)


@register
def path(n: int | None = None, seed: int = 0, small: bool = False,
         body: str = "particles") -> tuple[Scene, Settings]:
    """A group of leaves led along an animator's path by a moving attractor (time-dependent flows).

    Particle leaves start in a ball of radius 0.1 m around the first key point of
    :data:`PATH_POINTS`. An ``attractor``, a point sink of -8 m^3/s (core 0.3 m), moves
    through the key points (0.15 m above each, where the group hangs below it against its
    weight) on a :class:`Track` with linear interpolation. Its keyframes are evenly spaced
    in time (0, 0.75, 1.5, 2.25, 3 s), while the animator wants the group at the key points
    at :data:`PATH_TIMES` (0, 0.5, 1.5, 2, 3 s): the rough design is early here and late
    there, by up to half a metre.

    Arguments:
        n: number of bodies; default 12 (6 when ``small``).
        seed: random seed of the bodies' placement (and masses).
        small: a test size (fewer bodies).
        body: ``"particles"`` (particle leaves, default: all of them fall through still air
            at 2 m/s, so that the group stays together) or ``"leaves"`` (six-triangle leaves).

    Returns:
        The scene and its settings: 3 s at dt = 1/240 s, frames every 4 steps.
    """
    if n is None:
        n = 6 if small else 12
    start = _path_start()
    if _check_body(body) == "particles":
        x0 = start.sample(jax.random.key(seed), n)
        bodies = Particles(x0, mass=1.25e-3, drag=1.25e-3 * 9.81 / 2.0)
    else:
        bodies = _bodies(body, n, seed, start, flat=False)
    offset = np.array([0.0, 0.0, 0.15])
    attractor = PointSource(
        centre=Track(times=np.linspace(0.0, 3.0, len(PATH_POINTS)),
                     values=(PATH_POINTS + offset)[:, None, :]),
        strength=[-8.0], core_radius=0.3)
    scene = Scene(flow=Flow(attractor=attractor), bodies={"leaves": bodies})
    return scene, _settings([scene], t1=3.0, dt=1 / 240, save_every=4)


@register_problem("path")
def path_problem(n: int | None = None, seed: int = 0, small: bool = False,
                 body: str = "particles", max_steps: int | None = None) -> Problem:
    """Solve the path: every leaf within 0.25 m of each key point at its time.

    Target: ``Path("leaves", PATH_POINTS[1:], PATH_TIMES[1:], tolerance=0.25)`` (four timed
    key points after the start). Free: the attractor's keyframe times (its timing; the
    keyframe positions stay where the animator put them), kept in order within 0.25 s of the
    scene's span (-0.25 to 3.25 s: the first and last keyframes sit on the span's ends, and a
    bound must contain them strictly), and its strength (within -30 to -1 m^3/s). The held-out
    bodies are of seed ``seed + 1``.

    Arguments:
        n, seed, small, body: as for :func:`path`.
        max_steps: the solver's iteration limit; default 20.
    """
    scene, settings = path(n=n, seed=seed, small=small, body=body)
    held_out, _ = path(n=n, seed=seed + 1, small=small, body=body)
    bounds = {"flow.attractor.strength": (-30.0, -1.0),
              "flow.attractor.centre.times": (-0.25, settings.t1 + 0.25)}
    names = ["flow.attractor.centre.times", "flow.attractor.strength"]
    strongest = eqx.tree_at(lambda s: s.flow.groups["attractor"].strength, scene,
                            jnp.array([-30.0]))
    return Problem(
        scene=scene,
        targets=(Path("leaves", PATH_POINTS[1:], PATH_TIMES[1:], tolerance=0.25),),
        free=free(scene, *names, bounds=bounds),
        settings=_settings([scene, strongest], settings.t1, settings.dt, settings.save_every),
        options={"max_steps": max_steps or 20},
        holdout=held_out.bodies,
        recipes=_recipes(body, scene.bodies["leaves"].count, seed, _path_start(),
                         flat=False),
        free_spec={"names": names, "bounds": bounds},
    )
