"""The ``slide`` scene and design problem: leaves blown up and over a slide by a wind and
an obstacle wedge (fig 8)."""

from __future__ import annotations

import equinox as eqx
import numpy as np

from .._problem import Problem, Settings
from ..body.contact import Ground
from ..design import Avoid, Keyframe, free
from ..flow.field import Flow
from ..flow.primitives import LineSource, Uniform
from ..geometry import Box
from ..obstacles import MeshObstacle
from ..scene import Scene
from ._bodies import draw_bodies, recipes, stable_settings
from ._registry import register, register_problem

SLIDE = Box(lo=[0.0, -0.75, -0.2], hi=[1.5, 0.75, 0.9])
"""The slide's body in the ``slide`` scene: 1.5 m along the wind, 1.5 m wide, 0.9 m high
(it reaches 0.2 m below the ground so that a body pressed into the ground under it is in it)."""

SLIDE_MESH = MeshObstacle(
    vertices=[[0.0, -0.75, 0.0], [1.2, -0.75, 0.9], [1.5, -0.75, 0.0],
              [0.0, 0.75, 0.0], [1.2, 0.75, 0.9], [1.5, 0.75, 0.0]],
    faces=[[0, 2, 1], [3, 4, 5],  # the two side faces (y = -+0.75 m)
           [0, 1, 4], [0, 4, 3],  # the ramp, rising 0.9 m over 1.2 m against the wind
           [1, 2, 5], [1, 5, 4],  # the steep back
           [0, 3, 5], [0, 5, 2]],  # the floor, on the ground
    closed=True)
"""The slide as a solid obstacle (``solid=True``): a closed triangle mesh, a prism within
:data:`SLIDE` (|y| < 0.75 m) whose profile rises from the ground at x = 0 along a ramp to its
top edge 0.9 m up at x = 1.2 m and falls to the ground at x = 1.5 m."""

LANDING = Box(lo=[3.0, -1.0, -0.1], hi=[5.0, 1.0, 0.5])
"""Where the ``slide`` scene's leaves should be at the end: 1.5-3.5 m beyond the slide,
within 0.5 m of the ground."""


def _slide_flow(wind=5.0, strengths=(10.0, -10.0)) -> Flow:
    return Flow(
        wind=Uniform(velocity=np.array([wind, 0.0, 0.0])),
        wedge=LineSource(centre=np.array([[-0.3, 0.0, 0.0], [1.8, 0.0, 0.0]]),
                         axis=np.array([0.0, 1.0, 0.0]), strength=np.array(strengths),
                         core_radius=0.3),
    )


def _slide_release() -> Box:
    return Box(lo=[-2.5, -0.5, 1.2], hi=[-1.5, 0.5, 1.8])


@register
def slide(n: int | None = None, seed: int = 0, small: bool = False,
          body: str = "leaves", solid: bool = False) -> tuple[Scene, Settings]:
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

    By default bodies pass through the slide, as in the paper; the design problem's
    :class:`Avoid` target keeps them out. With ``solid=True`` the slide is a solid obstacle
    (:data:`SLIDE_MESH`, ``scene.obstacles["slide"]``): a leaf that meets it slides along it.

    Arguments:
        n: number of bodies; default 30 (10 when ``small``).
        seed: random seed of the bodies' shapes, masses and placement.
        small: a test size (fewer bodies).
        body: ``"leaves"`` (six-triangle leaves) or ``"particles"`` (particle leaves).
        solid: whether the slide is a solid obstacle (default False).

    Returns:
        The scene and its settings: 2 s at dt = 1/240 s, frames every 4 steps.
    """
    if n is None:
        n = 10 if small else 30
    bodies = draw_bodies(body, n, seed, _slide_release(), flat=False)
    scene = Scene(flow=_slide_flow(), bodies={"leaves": bodies}, ground=Ground(height=0.0),
                  obstacles={"slide": SLIDE_MESH} if solid else None)
    return scene, stable_settings([scene], t1=2.0, dt=1 / 240, save_every=4)


_SLIDE_BOUNDS = {
    "flow.wind.velocity": ([1.0, -1.0, -1e-3], [10.0, 1.0, 1e-3]),
    "flow.wedge.strength": (-80.0, 80.0),
}


@register_problem("slide")
def slide_problem(n: int | None = None, seed: int = 0, small: bool = False,
                  body: str = "particles", max_steps: int | None = None,
                  solid: bool = False) -> Problem:
    """Solve the slide: leaves pass over it without entering it and land beyond it.

    Targets: ``Avoid("leaves", SLIDE, margin=0.05)`` (5 cm clearance, at every frame) and
    ``Keyframe("leaves", 2.0, LANDING)``. Free: the wind (horizontal, 1-10 m/s along x) and
    the strengths of the wedge's two line sources (within +-80 m^2/s). The held-out bodies
    are of seed ``seed + 1``. ``body`` defaults to particle leaves (see
    :func:`cyclone_bin_problem` on the gradients of tumbling leaves).

    With ``solid=True`` the slide is the solid :data:`SLIDE_MESH` and the Avoid target keeps
    5 cm clear of it. Leaves that meet it are pressed against its ramp by the wind, and the
    exact gradients do not see through the contact: measured at full size (30 particle
    leaves, seed 0, 30 steps) the solve stalls at 18 -> 18 clear and 11 -> 20 landed (held
    out 18 and 17), where the default problem clears and lands all 30. So it is not the
    default.

    Arguments:
        n, seed, small, body, solid: as for :func:`slide`.
        max_steps: the solver's iteration limit; default 30 (10 when ``small``).
    """
    scene, settings = slide(n=n, seed=seed, small=small, body=body, solid=solid)
    held_out, _ = slide(n=n, seed=seed + 1, small=small, body=body)
    strongest = eqx.tree_at(lambda s: s.flow, scene, _slide_flow(10.0, (80.0, -80.0)))
    return Problem(
        scene=scene,
        targets=(Avoid("leaves", SLIDE_MESH if solid else SLIDE, margin=0.05, weight=10.0),
                 Keyframe("leaves", 2.0, LANDING)),
        free=free(scene, *_SLIDE_BOUNDS, bounds=_SLIDE_BOUNDS),
        settings=stable_settings([scene, strongest], settings.t1, settings.dt,
                                 settings.save_every, max_steps=max_steps or (10 if small else 30)),
        holdout=held_out.bodies,
        recipes=recipes(body, scene.bodies["leaves"].count, seed, _slide_release(),
                         flat=False),
        free_spec={"names": list(_SLIDE_BOUNDS), "bounds": _SLIDE_BOUNDS},
    )
