"""aerodiff: differentiable Animation Aerodynamics (Wejchert & Haumann, SIGGRAPH 1991)."""

import importlib.metadata as _metadata

from .body import AbstractBody as AbstractBody
from .body import Ground as Ground
from .body import Leaves as Leaves
from .body import Particles as Particles
from .body import leaf_template as leaf_template
from .design import AbstractTarget as AbstractTarget
from .design import Avoid as Avoid
from .design import Capture as Capture
from .design import DesignResult as DesignResult
from .design import FreeParameters as FreeParameters
from .design import Keyframe as Keyframe
from .design import Outcome as Outcome
from .design import Path as Path
from .design import free as free
from .design import report as report
from .design import solve as solve
from .flow import AbstractPrimitive as AbstractPrimitive
from .flow import Flow as Flow
from .flow import LineDoublet as LineDoublet
from .flow import LineSource as LineSource
from .flow import LineVortex as LineVortex
from .flow import PointDoublet as PointDoublet
from .flow import PointSource as PointSource
from .flow import SpiralVortex as SpiralVortex
from .flow import Track as Track
from .flow import Uniform as Uniform
from .flow import Window as Window
from .geometry import AbstractRegion as AbstractRegion
from .geometry import Box as Box
from .geometry import Cylinder as Cylinder
from .geometry import Disk as Disk
from .geometry import Point as Point
from .geometry import Sphere as Sphere
from .scene import Scene as Scene
from .sim import RESULTS as RESULTS
from .sim import BodyTrajectory as BodyTrajectory
from .sim import SimulationError as SimulationError
from .sim import Trajectory as Trajectory
from .sim import simulate as simulate

try:
    __version__ = _metadata.version("aerodiff")
except _metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"

from . import export as export
from . import io as io
from . import plot as plot
from . import scenes as scenes
