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
from .obstacles import AbstractObstacle


class Scene(eqx.Module):
    """Everything that is simulated; also what an optimiser varies.

    Arguments:
        flow: the :class:`~aerodiff.Flow`.
        bodies: named body groups, e.g. ``{"leaves": Leaves.random(...), "dust": Particles(...)}``.
        ground: a :class:`~aerodiff.Ground` plane, or None for none.
        gravity: m/s^2, shape (3,); default (0, 0, -9.81).
        obstacles: named solid obstacles that every body collides with, e.g.
            ``{"bin": Bin(...), "slide": MeshObstacle(...)}``; default none.

    The wind the bodies feel is :attr:`wind`: the flow, deflected by a ground or plane
    made with ``deflect=True``.
    """

    flow: Flow
    bodies: dict[str, AbstractBody]
    ground: Ground | None
    gravity: Float[Array, "3"]
    obstacles: dict[str, AbstractObstacle]

    def __init__(self, flow: Flow, bodies: dict[str, AbstractBody], ground: Ground | None = None,
                 gravity=(0.0, 0.0, -9.81),
                 obstacles: dict[str, AbstractObstacle] | None = None):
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
        wind_of(self.flow, self.ground, self.obstacles)  # a flow no plane can mirror: named now

    @property
    def wind(self) -> Flow | Deflected | SphereDeflected:
        """The wind the bodies feel (what the simulator evaluates): :attr:`flow` itself, or
        with a deflecting ground or plane, the flow with its images (v . n = 0 on it)."""
        return wind_of(self.flow, self.ground, self.obstacles)

    def __getitem__(self, name: str) -> AbstractBody:
        try:
            return self.bodies[name]
        except KeyError:
            groups = sorted(self.bodies)
            raise KeyError(f"no body group {name!r}; the groups are {groups}") from None


def wind_of(flow: Flow, ground: Ground | None, obstacles: dict[str, AbstractObstacle]
            ) -> Flow | Deflected | SphereDeflected:
    """The flow as a deflecting ``ground``, plane or sphere turns it (``flow`` itself when
    none deflects); one deflecting obstacle at most."""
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
