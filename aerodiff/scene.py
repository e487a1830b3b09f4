"""Scene: a flow, named body groups and their environment (what the animator describes)."""

from __future__ import annotations

import keyword

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._checks import as_float_array, brief, is_concrete
from .body.base import AbstractBody
from .body.contact import Ground
from .flow.deflection import deflected_wind
from .flow.field import Flow
from .flow.primitives import AbstractField
from .obstacles import AbstractObstacle, place
from .rigs import Rig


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
        births: emission: ``{group: times}``, a birth time in s (>= 0) per body of the
            group (B,), or one for all; default none (every body from t = 0). Before its
            birth a body waits where it starts (its emitter): it feels nothing and does not
            move, and targets do not see it (a timed target before a selected body's birth
            is refused; :class:`~aerodiff.Avoid` skips its frames before it). Birth times
            are fixed, not free parameters: a release is a step in time, whose derivative
            is zero wherever it is defined.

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
    births: dict[str, Float[Array, " B"]]

    def __init__(self, flow: Flow, bodies: dict[str, AbstractBody], ground: Ground | None = None,
                 gravity=(0.0, 0.0, -9.81),
                 obstacles: dict[str, AbstractObstacle] | None = None,
                 rigs: dict[str, Rig] | None = None,
                 births: dict[str, ArrayLike] | None = None):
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
        self.births = _checked_births(births, self.bodies)
        # a flow no plane can mirror, an obstacle that cannot deflect: named now
        deflected_wind(self.flow, self.ground, self.obstacles, self.rigs, build=False)

    @property
    def wind(self) -> AbstractField:
        """The wind the bodies feel (what the simulator, plots and previews evaluate):
        :attr:`flow` itself; with rigs, the flow whose carried groups they move
        (:class:`~aerodiff.flow.rigged.RiggedFlow`); with a deflecting ground or plane, the
        flow with its images (v . n = 0 on it); with other deflecting obstacles, around
        them too (a sphere's images, or source panels:
        :class:`~aerodiff.flow.deflection.ObstacleDeflected`). Each access builds it (a
        panel system is assembled and factorised then): keep it in a variable."""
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


def _checked_births(births, bodies: dict[str, AbstractBody]) -> dict[str, Array]:
    """``births`` as ``{group: (B,) times}``: named groups, one finite time >= 0 per body."""
    births = {} if births is None else births
    if not isinstance(births, dict):
        raise TypeError("Scene.births must be a dict of birth times by body group, e.g. "
                        f"{{'leaves': np.linspace(0, 2, 100)}}, got {type(births).__name__}")
    out = {}
    for name, times in births.items():
        if name not in bodies:
            raise ValueError(f"Scene.births[{name!r}]: not a body group of the scene; the "
                             f"groups are {sorted(bodies)}")
        n = bodies[name].count
        t = as_float_array(f"Scene.births[{name!r}]", times)
        if t.ndim == 0:
            t = jnp.full((n,), t)
        if t.shape != (n,):
            raise ValueError(f"Scene.births[{name!r}] must give one time per body, shape "
                             f"({n},) (or one number for all), got {tuple(t.shape)}")
        if is_concrete(t) and not bool(np.all(np.isfinite(np.asarray(t)) &
                                              (np.asarray(t) >= 0))):
            raise ValueError(f"Scene.births[{name!r}] must be finite times >= 0 s, got "
                             f"{brief(t)}")
        out[name] = t
    return out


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
            rigs: dict[str, Rig] | None = None, prebuilt=None) -> AbstractField:
    """The flow as ``rigs`` move its carried groups and deflecting obstacles turn it
    (``flow`` itself when neither applies): see
    :func:`~aerodiff.flow.deflection.deflected_wind` (``prebuilt``: its panel system,
    built once)."""
    wind = deflected_wind(flow, ground, obstacles, rigs, prebuilt)
    assert wind is not None  # built
    return wind
