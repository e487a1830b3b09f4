"""aerodiff: differentiable Animation Aerodynamics (Wejchert & Haumann, SIGGRAPH 1991)."""

import importlib.metadata

from .body import (
    AbstractBody as AbstractBody,
    Ground as Ground,
    Leaves as Leaves,
    Particles as Particles,
    leaf_template as leaf_template,
)
from .flow import (
    AbstractPrimitive as AbstractPrimitive,
    Flow as Flow,
    LineDoublet as LineDoublet,
    LineSource as LineSource,
    LineVortex as LineVortex,
    PointDoublet as PointDoublet,
    PointSource as PointSource,
    SpiralVortex as SpiralVortex,
    Track as Track,
    Uniform as Uniform,
    Window as Window,
)
from .geometry import (
    AbstractRegion as AbstractRegion,
    Box as Box,
    Cylinder as Cylinder,
    Disk as Disk,
    Point as Point,
    Sphere as Sphere,
)
from .scene import Scene as Scene
from .sim import (
    RESULTS as RESULTS,
    BodyTrajectory as BodyTrajectory,
    SimulationError as SimulationError,
    Trajectory as Trajectory,
    simulate as simulate,
)

try:
    __version__ = importlib.metadata.version("aerodiff")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"
