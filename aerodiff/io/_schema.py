"""What a scene file may hold: the kinds of each table and the keys each kind takes."""

from __future__ import annotations

import inspect

from ..body import BODY_KINDS as BODY_KINDS
from ..design import Avoid, Capture, Keyframe, Land, Orient, Velocity
from ..design import Path as PathTarget
from ..flow.primitives import (
    LineDoublet,
    LineSource,
    LineVortex,
    PointDoublet,
    PointSource,
    SpiralVortex,
    Uniform,
)
from ..geometry import Box, Cylinder, Disk, Point, Sphere
from ..obstacles import OBSTACLE_KINDS as OBSTACLE_KINDS

# the kind key of each table: flow groups by class name, regions, targets, body groups
FLOW_KINDS = {cls.__name__: cls for cls in (Uniform, LineSource, LineVortex, SpiralVortex,
                                            LineDoublet, PointSource, PointDoublet)}
REGION_KINDS = {"point": Point, "sphere": Sphere, "box": Box, "cylinder": Cylinder,
                "disk": Disk}
TARGET_KINDS = {"keyframe": Keyframe, "path": PathTarget, "capture": Capture, "avoid": Avoid,
                "orient": Orient, "velocity": Velocity, "land": Land}
# the top-level keys and tables of a scene file
TOP_LEVEL = ("description", "gravity", "flow", "bodies", "births", "ground", "obstacles",
             "rigs", "targets", "free", "solve", "holdout")

# what a flow value must look like, for the messages (K: primitives in the group)
FLOW_WHAT = {
    "strength": "a number or a list of K numbers",
    "source_strength": "a number or a list of K numbers",
    "core_radius": "a number or a list of K numbers",
    "centre": "a list of K [x, y, z] points",
    "moment": "a list of K [x, y, z] vectors",
    "axis": "an [x, y, z] direction or a list of K of them",
    "velocity": "an [x, y, z] vector",
}
REGION_WHAT = {"centre": "an [x, y, z] point", "lo": "an [x, y, z] corner",
               "hi": "an [x, y, z] corner", "axis": "an [x, y, z] vector",
               "normal": "an [x, y, z] vector", "radius": "a number", "tolerance": "a number"}
OBSTACLE_WHAT = {"centre": "an [x, y, z] point", "point": "an [x, y, z] point",
                 "normal": "an [x, y, z] vector", "axis": "an [x, y, z] vector",
                 "size": "[x, y, z] edge lengths", "vertices": "a list of V [x, y, z] points"}
# keywords of Leaves.random and of Leaves (through it) that a scene file may set
LEAF_PAIRS = ("length", "aspect", "mass", "dome")
LEAF_NUMBERS = ("mass_jitter", "stiffness", "stiffness_jitter")
LEAF_ARRAYS = ("damping", "normal_drag", "tangential_drag")
LEAF_KEYS = ("kind", "n", "seed", "region", *LEAF_PAIRS, *LEAF_NUMBERS, "flat",
             *LEAF_ARRAYS, "normal_force")
PARTICLE_KEYS = ("kind", "n", "seed", "region", "positions", "velocities", "mass", "drag")
RANDOM_KEYS = ("n", "seed", "region")  # a random placement, which explicit positions replace


def signature_of(cls) -> dict[str, inspect.Parameter]:
    """The keyword parameters of a constructor (no self, no *args/**kwargs)."""
    params = inspect.signature(cls).parameters
    return {k: p for k, p in params.items()
            if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}


def required_keys(params: dict[str, inspect.Parameter]) -> tuple[str, ...]:
    """The parameters without a default: the keys a table must have."""
    return tuple(k for k, p in params.items() if p.default is inspect.Parameter.empty)

