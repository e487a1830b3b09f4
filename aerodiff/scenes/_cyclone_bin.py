"""The ``cyclone_bin`` scene and design problem: leaves lifted by an updraft and funnelled
into a bin by a cyclone (figs 5-7)."""

from __future__ import annotations

import equinox as eqx
import numpy as np

from .._problem import Problem, Settings
from ..body.contact import Ground
from ..design import Avoid, Capture, free
from ..flow.field import Flow
from ..flow.primitives import PointSource, SpiralVortex, Uniform
from ..flow.window import Window
from ..geometry import Box, Disk
from ..obstacles import Bin
from ..scene import Scene
from ._bodies import default_count, draw_bodies, recipes, stable_settings
from ._registry import register, register_problem

BIN_MOUTH = Disk(centre=[0.0, 0.0, 0.9], normal=[0.0, 0.0, 1.0], radius=0.3)
"""The bin's mouth in the ``cyclone_bin`` scene: 0.9 m up, radius 0.3 m, facing up."""

BIN = Bin(centre=[0.0, 0.0, 0.0], radius=0.3, height=0.9)
"""The ``cyclone_bin`` scene's bin as a solid obstacle (``solid=True``): an open-top round bin
at the origin, its mouth :data:`BIN_MOUTH` (inner radius 0.3 m, 0.9 m up), wall and floor
4 cm thick."""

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

def deflecting_bin() -> Bin:
    """:data:`BIN` deflecting the wind (``deflect=True``): the air goes around its wall and
    in only at its mouth (a doublet sheet of 304 unknowns, ``aerodiff.flow.deflection``)."""
    return Bin(BIN.centre, BIN.radius, BIN.height, float(BIN.thickness), BIN.floor, shape=BIN.shape,
               contact=BIN.contact, deflect=True)


WALL_WEIGHT = 0.05
"""Weight of the ``cyclone_bin`` problem's wall targets (see :func:`cyclone_bin_problem`)."""


def _cyclone_flow(wind=3.0, updraft=3.5, updraft_top=(-1.5, 1.5, 1.5), swirl=2.0,
                  sink=-46.0, inhale=-25.0, sink_height=0.5) -> Flow:
    return Flow(
        wind=Uniform(velocity=np.array([wind, 0.0, 0.0])),
        updraft=Uniform(velocity=np.array([0.0, 0.0, updraft]),
                        window=Window(Box(lo=[-6.5, -1.5, -1.0], hi=list(updraft_top)),
                                      falloff=0.5)),
        cyclone=SpiralVortex(centre=np.array([[0.0, 0.0, sink_height]]),
                             strength=np.array([swirl]), source_strength=np.array([sink]),
                             core_radius=0.5,
                             window=Window(Box(lo=[-20.0, -20.0, 0.9], hi=[20.0, 20.0, 20.0]),
                                           falloff=0.3)),
        inhale=PointSource(centre=np.array([[0.0, 0.0, sink_height]]),
                           strength=np.array([inhale]), core_radius=0.5),
    )


def _cyclone_patch() -> Box:
    # 5 mm up: a flat leaf's rim then rests just above the ground (see the leaves scene)
    return Box(lo=[-6.0, -0.75, 0.005], hi=[-2.0, 0.75, 0.02])


@register
def cyclone_bin(n: int | None = None, seed: int = 0, small: bool = False,
                body: str = "leaves", solid: bool = False,
                deflect: bool = False) -> tuple[Scene, Settings]:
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

    By default leaves pass through the bin's walls, as in the paper: those drawn in low end
    up inside the bin without passing the mouth, which the Capture target does not count.
    With ``solid=True`` the bin stands as a solid obstacle (:data:`BIN`,
    ``scene.obstacles["bin"]``): its wall and floor collide. With ``deflect=True`` it is solid
    and deflects the wind too (:func:`deflecting_bin`): the sinks draw air in only through
    the mouth, the wind goes around the wall. The ground does not deflect: the updraft is
    air that comes out of it.

    Arguments:
        n: number of bodies; default 100 leaves or :data:`PARTICLE_COUNT` (300) particle
            leaves (when ``small``: 12 leaves or 30 particle leaves, which are cheap, and
            fewer would leave the solve too few residuals to go on).
        seed: random seed of the bodies' shapes, masses and placement.
        small: a test size (fewer bodies, the same scene and span).
        body: ``"leaves"`` (six-triangle leaves, flat) or ``"particles"`` (particle leaves of
            the same masses and fall speeds, eq 6).
        solid: whether the bin is a solid obstacle (default False).
        deflect: whether the bin is solid and deflects the wind (default False).

    Returns:
        The scene and its settings: 4 s at dt = 1/240 s, frames every 4 steps, the fewest
        stable substeps.
    """
    if n is None:
        n = default_count(body, small)
    bodies = draw_bodies(body, n, seed, _cyclone_patch(), flat=True)
    scene = Scene(flow=_cyclone_flow(), bodies={"leaves": bodies}, ground=Ground(height=0.0),
                  obstacles={"bin": deflecting_bin() if deflect else BIN}
                  if solid or deflect else None)
    return scene, stable_settings([scene], t1=4.0, dt=1 / 240, save_every=4)


def _beside(bin_: Bin, width: float = 0.15) -> tuple[Box, ...]:
    """The air just outside a solid bin's wall, ``width`` m thick, up to 5 cm below its rim
    (four boxes around the wall's square)."""
    r = float(bin_.radius + bin_.thickness)
    big, top = r + width, float(bin_.height) - 0.05
    return (Box(lo=[-big, -big, -0.2], hi=[-r, big, top]),
            Box(lo=[r, -big, -0.2], hi=[big, big, top]),
            Box(lo=[-r, -big, -0.2], hi=[r, -r, top]),
            Box(lo=[-r, r, -0.2], hi=[r, big, top]))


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
shadow gradients), see :class:`Capture`; particles (exact gradients) are caught more
often without it."""

PARTICLE_POLISH_STEPS = 20
"""Polishing steps of the full-size particle problem (``settings.polish``, the ``polish`` of
:func:`~aerodiff.solve`): after its 40 steps the solve goes on from its
best design with a mouth residual that does not credit a particle for rising inside the bin
after it was drawn in through the wall (Capture's own residual has a barrier there on the
way to designs that catch more). The full protocol (4 instruction sets x seeds 0-4): caught
94.7-98.7%, held out 94.0-99.0%, fresh 93.9-97.8%, the instruction sets of a seed within 1.7
points; the plain solve, 40 steps, on the quick protocol: 91-94% caught (``benchmarks/README.md``,
"Robustness"). Not for the small problem (its 25 steps are the quick look) nor for leaves
(no gain measured)."""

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
                        body: str = "leaves", max_steps: int | None = None,
                        solid: bool = False, deflect: bool = False) -> Problem:
    """Solve the cyclone bin: every body captured by the bin's mouth by t = 4 s.

    Targets: ``Capture("leaves", BIN_MOUTH, by=4.0, name="mouth")``, the goal, and one
    ``Avoid("leaves", wall, margin=0.02, weight=WALL_WEIGHT)`` per box of :data:`BIN_WALLS`,
    named by :data:`BIN_WALL_NAMES`.
    Bodies pass through the bin (there are no solid obstacles), so without the walls the
    sink draws the leaves that arrive low in through the side, which the Capture does not
    count but whose gap it leaves small; the weak wall targets make the solve lift them over
    the rim instead (more bodies caught, and more held-out ones). Bodies that were captured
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
    (``settings.gradients = "shadow"``, :mod:`~aerodiff.design.shadow`): the exact
    sensitivities of leaves tumbling for 4 s grow by 5 to over 38 orders of magnitude (a
    chaotic flight; in float32 the Jacobian overflows) and are no guide to the solver, while
    the fraction of leaves a design catches changes smoothly. Their loss is noisy at every
    scale (another CPU's rounding sends some leaves elsewhere), so the leaf problem is solved
    for designs that hold: over a second draw of the leaves (:data:`LEAF_ENSEMBLE`, seed
    ``seed + 2``), with the mouth's residual asking for a margin (:data:`LEAF_MARGIN`), and
    without stopping early (``patience`` = ``max_steps``). Particle leaves
    (``body="particles"``) keep exact gradients. Measured over instruction sets and seeds:
    ``benchmarks/README.md`` ("Robustness").

    With ``solid=True`` the bin is a solid obstacle (:data:`BIN`) and the goal is
    ``Capture("leaves", BIN, by=4.0, name="bin")``: inside the bin at t = 4 s (see
    :class:`Capture`), with the four weak Avoid targets in the air just outside its wall
    and no ``entry_penalty``. The sinks still draw air through the wall (the wind does not go
    around the bin), so leaves that arrive low are pressed against its outside, and neither
    the exact nor the shadow gradients see through the contact: measured at full size it
    is the harder problem (``benchmarks/README.md``, "Solid bin"), so it is not the default.
    The Avoid targets beside the wall matter: with earlier forms of the residual, single runs
    at seed 0 caught 36 -> 41 of 100 particle leaves without them and 36 -> 100 with them
    (``benchmarks/README.md``).

    The design counts as solved (``result.successful``, the exit status of ``aerodiff demo``)
    when at least 95% of the bodies are captured (80% when ``small``).

    With ``deflect=True``, as ``solid=True`` with the bin deflecting the wind
    (:func:`deflecting_bin`): each step evaluates its sheet at every body's point, so a
    solve costs several times more (``benchmarks/README.md``, "Wind around obstacles").

    Arguments:
        n, seed, small, body, solid, deflect: as for :func:`cyclone_bin`.
        max_steps: the solver's iteration limit; default 40 (25 when ``small``).
    """
    scene, settings = cyclone_bin(n=n, seed=seed, small=small, body=body, solid=solid,
                                  deflect=deflect)
    solid = solid or deflect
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
    goal = Capture("leaves", BIN, by=4.0, name="bin", margin=LEAF_MARGIN if leaves else 0.0) \
        if solid else Capture("leaves", BIN_MOUTH, by=4.0, name="mouth",
                              entry_penalty=LEAF_ENTRY_PENALTY if leaves else 0.0,
                              margin=LEAF_MARGIN if leaves else 0.0)
    polish = 0 if leaves or solid or small else PARTICLE_POLISH_STEPS
    walls = _beside(BIN) if solid else BIN_WALLS
    solve = {"max_steps": steps, "goal_fraction": 0.8 if small else 0.95, "goals": (goal.name,),
             "ensemble": seeds, "polish": polish,
             **({"gradients": "shadow", "patience": steps} if leaves else {})}
    return Problem(
        scene=scene,
        targets=(goal, *(Avoid("leaves", wall, margin=0.02, weight=WALL_WEIGHT, name=wall_name)
                         for wall, wall_name in zip(walls, BIN_WALL_NAMES, strict=True))),
        free=fp,
        settings=stable_settings([scene, strongest], settings.t1, settings.dt,
                                 settings.save_every, **solve),
        holdout=held_out.bodies,
        ensemble=ensemble,
        recipes=recipes(body, n, seed, _cyclone_patch(), flat=True),
        free_spec={"names": list(_CYCLONE_BOUNDS), "bounds": _CYCLONE_BOUNDS, "ties": ties},
    )
