"""The ``chase`` scene and design problem: a garbage bin chases leaves blown along the
ground, lifts them and inhales them (the paper's animation, figs 5-7 in one shot)."""

from __future__ import annotations

import equinox as eqx
import numpy as np

from .._problem import Problem, Settings
from ..body.contact import Ground
from ..design import Capture, free
from ..flow.field import Flow
from ..flow.primitives import PointSource, SpiralVortex, Uniform
from ..flow.window import Window
from ..geometry import Box, Disk
from ..rigs import Rig
from ..scene import Scene
from ..tracks import Track
from ._bodies import default_count, draw_bodies, recipes, stable_settings
from ._registry import register, register_problem

CHASE_MOUTH = Disk(centre=[0.0, 0.0, 0.9], normal=[0.0, 0.0, 1.0], radius=0.3)
"""The chasing bin's mouth in its rig's coordinates: 0.9 m up, radius 0.3 m, facing up."""

CHASE_TIMES = (0.0, 2.0, 4.0)
"""s: the keyframe times of the bin's path and of the cyclone's strength schedule."""

CHASE_PATH = ((-2.5, 0.0, 0.0), (2.5, 0.0, 0.0), (7.5, 0.0, 0.0))
"""m: where the bin is at :data:`CHASE_TIMES` (the initial design: 2.5 m/s along +x)."""

CARRIED = ("flow.updraft", "flow.cyclone", "flow.inhale")
"""What the bin's rig carries: its updraft ahead, the cyclone over its mouth, the sink in it."""


def _chase_flow(wind=1.5, updraft=3.5, swirl=2.0, sink=-46.0, inhale=-25.0) -> Flow:
    # In the rig's coordinates the bin faces -x (its heading is pi): the air ahead of it is
    # at negative x, as the cyclone_bin scene's leaves are.
    sink = np.broadcast_to(np.asarray(sink, float), (len(CHASE_TIMES),))
    return Flow(
        wind=Uniform(velocity=np.array([wind, 0.0, 0.0])),
        updraft=Uniform(velocity=np.array([0.0, 0.0, updraft]),
                        window=Window(Box(lo=[-2.5, -1.2, -1.0], hi=[-0.4, 1.2, 1.5]),
                                      falloff=0.5)),
        cyclone=SpiralVortex(centre=np.array([[0.0, 0.0, 0.5]]), strength=np.array([swirl]),
                             source_strength=Track(np.array(CHASE_TIMES), sink[:, None]),
                             core_radius=0.5,
                             window=Window(Box(lo=[-20.0, -20.0, 0.9], hi=[20.0, 20.0, 20.0]),
                                           falloff=0.3)),
        inhale=PointSource(centre=np.array([[0.0, 0.0, 0.5]]), strength=np.array([inhale]),
                           core_radius=0.5),
    )


def _chase_rig(path=CHASE_PATH) -> Rig:
    return Rig(Track(np.array(CHASE_TIMES), np.array(path, float)), heading=np.pi,
               carries=CARRIED)


def _chase_patch() -> Box:
    return Box(lo=[0.0, -0.6, 0.005], hi=[2.0, 0.6, 0.02])


@register
def chase(n: int | None = None, seed: int = 0, small: bool = False,
          body: str = "leaves") -> tuple[Scene, Settings]:
    """A garbage bin chases leaves along the ground and inhales them (figs 5-7 in one shot).

    Flat leaves rest on the ground at x from 0 to 2 m (|y| < 0.6 m) in a 1.5 m/s ``wind``
    along +x. A bin (its mouth :data:`CHASE_MOUTH`, 0.9 m up) starts 2.5 m behind them and
    chases them along +x on a rig (``rigs.cart``, :data:`CHASE_PATH` at
    :data:`CHASE_TIMES`: 2.5 m/s), facing the way it goes. The rig carries
    (:data:`CARRIED`):

    - ``updraft``: 3.5 m/s upward in a window from 0.4 to 2.5 m ahead of the bin (|y| < 1.2
      m, up to 1.5 m): it lifts the leaves the bin comes upon;
    - ``cyclone``: a spiral vortex on the bin's axis (circulation 2 m^2/s, a line sink whose
      strength follows a schedule, -46 m^2/s at each of :data:`CHASE_TIMES`), windowed to
      the air above the mouth;
    - ``inhale``: a point sink of -25 m^3/s in the bin, 0.4 m below the mouth.

    The bin is see-through (as in the paper): leaves pass through its wall.

    Arguments:
        n: number of bodies; default 100 leaves or :data:`PARTICLE_COUNT` (300) particle
            leaves, whose least-squares loss over 100 has local minima the solve stops in
            (as the cyclone bin's; measured in ``benchmarks/README.md``, "The chase"); when
            ``small``: 12 leaves or 30 particle leaves.
        seed: random seed of the bodies.
        small: the test size.
        body: ``"leaves"`` (six-triangle leaves) or ``"particles"`` (particle leaves).

    Returns:
        The scene and its settings: 4 s at dt = 1/240 s, frames every 4 steps, the fewest
        stable substeps.
    """
    if n is None:
        n = default_count(body, small)
    bodies = draw_bodies(body, n, seed, _chase_patch(), flat=True)
    scene = Scene(flow=_chase_flow(), bodies={"leaves": bodies}, ground=Ground(height=0.0),
                  rigs={"cart": _chase_rig()})
    return scene, stable_settings([scene], t1=4.0, dt=1 / 240, save_every=4)


# the chase's free parameters and their bounds (see chase_problem)
_CHASE_BOUNDS = {
    "rigs.cart.position.times": (-1.0, 5.0),
    "rigs.cart.position": ([-4.0, -1e-3, -1e-3], [9.0, 1e-3, 1e-3]),
    "flow.cyclone.source_strength": (-100.0, 0.0),
    "flow.inhale.strength": (-100.0, 0.0),
    "flow.updraft.velocity": ([-1e-3, -1e-3, 0.5], [1e-3, 1e-3, 7.0]),
}
CHASE_LEAF_MARGIN = 0.1
"""m: the chase's Capture ``margin`` for six-triangle leaves (as the cyclone bin's)."""

CHASE_PARTICLE_POLISH_STEPS = 20
"""Polishing steps of the full-size particle chase (``settings.polish``, as the cyclone
bin's particle problem): single runs 2026-12-22, seed 1, where the plain solve stalls at
74% caught, 71% held out: 86-89% and 85-87% with it (native, AVX2); seeds 0 and 2 meet
every goal without it, so the stage does not run (``benchmarks/README.md``, "The chase")."""


@register_problem("chase")
def chase_problem(n: int | None = None, seed: int = 0, small: bool = False,
                  body: str = "leaves", max_steps: int | None = None) -> Problem:
    """Solve the chase: every body inhaled by the moving bin's mouth by t = 4 s.

    Target: ``Capture("leaves", CHASE_MOUTH, by=4.0, rig="cart", name="mouth")``: the mouth
    where the rig has taken it (crossed downward within its radius). Free, with bounds:

    - ``rigs.cart.position.times``: the timing of the bin's path (its three keyframes, in
      order, from -1 to 5 s: before the first and after the last the bin stands);
    - ``rigs.cart.position``: where the bin is at them (x from -4 to 9 m; it stays on the
      line y = 0 on the ground);
    - ``flow.cyclone.source_strength``: the cyclone's sink schedule (-100 to 0 m^2/s at each
      keyframe);
    - ``flow.inhale.strength`` (-100 to 0 m^3/s) and ``flow.updraft.velocity`` (0.5-7 m/s up).

    Held-out bodies: seed ``seed + 1``. Six-triangle leaves are solved with shadow-particle
    gradients, a margin of :data:`CHASE_LEAF_MARGIN` and no early stop, as the cyclone
    bin's; particle leaves with exact gradients and, at full size, a polishing stage
    (:data:`CHASE_PARTICLE_POLISH_STEPS`). Solved when at least 95% of the bodies are
    inhaled (80% when ``small``).

    Arguments:
        n, seed, small, body: as for :func:`chase`.
        max_steps: the solver's iteration limit; default 40 (25 when ``small``).
    """
    scene, settings = chase(n=n, seed=seed, small=small, body=body)
    held_out, _ = chase(n=n, seed=seed + 1, small=small, body=body)
    strongest = eqx.tree_at(lambda s: s.flow, scene, _chase_flow(
        updraft=7.0, sink=-100.0, inhale=-100.0))
    fp = free(scene, *_CHASE_BOUNDS, bounds=_CHASE_BOUNDS)
    n = scene.bodies["leaves"].count
    leaves = body == "leaves"
    steps = max_steps or (25 if small else 40)
    goal = Capture("leaves", CHASE_MOUTH, by=4.0, rig="cart", name="mouth",
                   margin=CHASE_LEAF_MARGIN if leaves else 0.0)
    polish = 0 if leaves or small else CHASE_PARTICLE_POLISH_STEPS
    solve = {"max_steps": steps, "goal_fraction": 0.8 if small else 0.95, "goals": ("mouth",),
             "polish": polish, **({"gradients": "shadow", "patience": steps} if leaves else {})}
    return Problem(
        scene=scene,
        targets=(goal,),
        free=fp,
        settings=stable_settings([scene, strongest], settings.t1, settings.dt,
                                 settings.save_every, **solve),
        holdout=held_out.bodies,
        recipes=recipes(body, n, seed, _chase_patch(), flat=True),
        free_spec={"names": list(_CHASE_BOUNDS), "bounds": _CHASE_BOUNDS},
    )
