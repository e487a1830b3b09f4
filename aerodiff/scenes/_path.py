"""The ``path`` scene and design problem: leaves led along an animator's key points by a
moving attractor (time-dependent flows)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._problem import Problem, Settings
from ..body.particles import Particles
from ..design import Path, free
from ..flow.field import Flow
from ..flow.primitives import PointSource
from ..geometry import Sphere
from ..scene import Scene
from ..tracks import Track
from ._bodies import check_body, draw_bodies, recipes, stable_settings
from ._registry import register, register_problem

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
    if check_body(body) == "particles":
        x0 = start.sample(jax.random.key(seed), n)
        bodies = Particles(x0, mass=1.25e-3, drag=1.25e-3 * 9.81 / 2.0)
    else:
        bodies = draw_bodies(body, n, seed, start, flat=False)
    offset = np.array([0.0, 0.0, 0.15])
    attractor = PointSource(
        centre=Track(times=np.linspace(0.0, 3.0, len(PATH_POINTS)),
                     values=(PATH_POINTS + offset)[:, None, :]),
        strength=np.array([-8.0]), core_radius=0.3)
    scene = Scene(flow=Flow(attractor=attractor), bodies={"leaves": bodies})
    return scene, stable_settings([scene], t1=3.0, dt=1 / 240, save_every=4)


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
        settings=stable_settings([scene, strongest], settings.t1, settings.dt,
                                 settings.save_every, max_steps=max_steps or 20),
        holdout=held_out.bodies,
        recipes=recipes(body, scene.bodies["leaves"].count, seed, _path_start(),
                         flat=False),
        free_spec={"names": names, "bounds": bounds},
    )
