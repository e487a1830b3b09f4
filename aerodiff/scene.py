"""Scene: a flow, named body groups and their environment (what the animator describes)."""

from __future__ import annotations

import keyword

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._checks import as_float_array
from .body.base import AbstractBody
from .body.contact import Ground
from .flow.field import Flow
from .flow.images import Deflected, SphereDeflected
from .flow.rigged import RiggedFlow
from .obstacles import AbstractObstacle, place
from .rigs import Rig, carried_by


class Scene(eqx.Module):
    """Everything that is simulated; also what an optimiser varies.

    Arguments:
        flow: the :class:`~aerodiff.Flow`.
        bodies: named body groups, e.g. ``{"leaves": Leaves.random(...), "dust": Particles(...)}``.
        ground: a :class:`~aerodiff.Ground` plane, or None for none.
        gravity: m/s^2, shape (3,); default (0, 0, -9.81).
        obstacles: named solid obstacles that every body collides with, e.g.
            ``{"bin": Bin(...), "slide": MeshObstacle(...)}``; default none.
        rigs: named :class:`~aerodiff.Rig` frames that move flow groups and obstacles
            (``Rig(track, carries=("flow.cyclone", "obstacles.bin"))``); default none.

    The wind the bodies feel is :attr:`wind`: the flow, its carried groups where their rigs
    put them, deflected by a ground or plane made with ``deflect=True``. The solids they
    collide with are :attr:`placed_obstacles`.
    """

    flow: Flow
    bodies: dict[str, AbstractBody]
    ground: Ground | None
    gravity: Float[Array, "3"]
    obstacles: dict[str, AbstractObstacle]
    rigs: dict[str, Rig]

    def __init__(self, flow: Flow, bodies: dict[str, AbstractBody], ground: Ground | None = None,
                 gravity=(0.0, 0.0, -9.81),
                 obstacles: dict[str, AbstractObstacle] | None = None,
                 rigs: dict[str, Rig] | None = None):
        if not isinstance(flow, Flow):
            raise TypeError(f"Scene.flow must be an aerodiff.Flow, got {type(flow).__name__}")
        if not isinstance(bodies, dict) or not bodies:
            raise ValueError(
                "Scene.bodies must be a non-empty dict of named body groups, "
                "e.g. {'leaves': Leaves.random(...)}"
            )
        for name, body in bodies.items():
            if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
                raise ValueError(f"body group names must be Python identifiers, got {name!r}")
            if not isinstance(body, AbstractBody):
                raise TypeError(
                    f"Scene.bodies[{name!r}] must be a body group (Particles, Leaves), "
                    f"got {type(body).__name__}"
                )
        if ground is not None and not isinstance(ground, Ground):
            raise TypeError(f"Scene.ground must be an aerodiff.Ground or None, got {ground!r}")
        obstacles = {} if obstacles is None else obstacles
        if not isinstance(obstacles, dict):
            raise TypeError("Scene.obstacles must be a dict of named obstacles, e.g. "
                            f"{{'bin': Bin(...)}}, got {type(obstacles).__name__}")
        for name, obstacle in obstacles.items():
            if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
                raise ValueError(f"obstacle names must be Python identifiers, got {name!r}")
            if not isinstance(obstacle, AbstractObstacle):
                raise TypeError(
                    f"Scene.obstacles[{name!r}] must be an obstacle (Bin, BoxObstacle, "
                    f"SphereObstacle, ...), got {type(obstacle).__name__}")
        self.flow = flow
        self.bodies = dict(bodies)
        self.ground = ground
        self.gravity = as_float_array("Scene.gravity", gravity, (3,))
        self.obstacles = dict(obstacles)
        self.rigs = _checked_rigs(rigs, self.flow, self.obstacles)
        # a flow no plane can mirror: named now
        wind_of(self.flow, self.ground, self.obstacles, self.rigs)

    @property
    def wind(self) -> Flow | Deflected | SphereDeflected | RiggedFlow:
        """The wind the bodies feel (what the simulator evaluates): :attr:`flow` itself;
        with rigs, the flow whose carried groups they move
        (:class:`~aerodiff.flow.rigged.RiggedFlow`); with a deflecting ground or plane, the
        flow with its images (v . n = 0 on it)."""
        return wind_of(self.flow, self.ground, self.obstacles, self.rigs)

    @property
    def placed_obstacles(self) -> dict[str, AbstractObstacle]:
        """The obstacles where the rigs put them (what bodies collide with): a carried one
        as a :class:`~aerodiff.obstacles.CarriedObstacle`, the others as given."""
        return place(self.obstacles, self.rigs)

    def __getitem__(self, name: str) -> AbstractBody:
        try:
            return self.bodies[name]
        except KeyError:
            groups = sorted(self.bodies)
            raise KeyError(f"no body group {name!r}; the groups are {groups}") from None


def _checked_rigs(rigs, flow: Flow, obstacles: dict[str, AbstractObstacle]) -> dict[str, Rig]:
    """``rigs`` as a dict, each carried name one of the scene's parts, carried once."""
    rigs = {} if rigs is None else rigs
    if not isinstance(rigs, dict):
        raise TypeError("Scene.rigs must be a dict of named rigs, e.g. {'cart': Rig(...)}, "
                        f"got {type(rigs).__name__}")
    owner: dict[str, str] = {}
    for name, rig in rigs.items():
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
            raise ValueError(f"rig names must be Python identifiers, got {name!r}")
        if not isinstance(rig, Rig):
            raise TypeError(f"Scene.rigs[{name!r}] must be an aerodiff.Rig, "
                            f"got {type(rig).__name__}")
        for part in rig.carries:
            kind, key = part.split(".", 1)
            parts = flow.groups if kind == "flow" else obstacles
            if key not in parts:
                raise ValueError(f"rigs.{name}.carries names {part!r}, which is not in the "
                                 f"scene; its {kind} are {sorted(parts)}")
            if part in owner:
                raise ValueError(f"{part} is carried by two rigs, rigs.{owner[part]} and "
                                 f"rigs.{name}; a part rides on one rig")
            owner[part] = name
    return dict(rigs)


def wind_of(flow: Flow, ground: Ground | None, obstacles: dict[str, AbstractObstacle],
            rigs: dict[str, Rig] | None = None
            ) -> Flow | Deflected | SphereDeflected | RiggedFlow:
    """The flow as ``rigs`` move its carried groups and a deflecting ``ground``, plane or
    sphere turns it (``flow`` itself when neither applies); one deflecting obstacle at
    most, and none with carried groups (their images are not built)."""
    carried = carried_by(rigs or {}, "flow")
    if carried:
        deflecting = [f"obstacles.{n}" for n, o in obstacles.items()
                      if getattr(o, "deflect", False)]
        if ground is not None and ground.deflect:
            deflecting.insert(0, "the ground")
        if deflecting:
            group, rig = next(iter(carried.items()))
            raise ValueError(f"Scene: {deflecting[0]} deflects the wind and rigs.{rig} "
                             f"carries flow.{group}: the images of carried groups are not "
                             "built; make the deflection deflect=False or the group fixed")
        return RiggedFlow(flow, rigs or {})
    if ground is None or not ground.deflect:
        return flow.deflected(obstacles)
    others = [name for name, o in obstacles.items() if getattr(o, "deflect", False)]
    if others:
        raise ValueError(f"Scene: the ground and obstacles.{others[0]} both deflect the wind; "
                         "one deflecting plane or sphere is supported (images of images are "
                         "not built)")
    h = jnp.asarray(ground.height)
    zero = jnp.zeros_like(h)
    # the ground's normal is +z at trace time: vertical lines skip their (null) images
    return Deflected(flow, jnp.stack([zero, zero, h]), jnp.array([0.0, 0.0, 1.0], h.dtype),
                     vertical=True)
