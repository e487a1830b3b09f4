"""aerodiff: differentiable Animation Aerodynamics (Wejchert & Haumann, SIGGRAPH 1991).

The names below are imported lazily, on first use (``ad.Flow`` imports :mod:`aerodiff.flow`
and JAX): ``import aerodiff`` itself is quick, so the ``aerodiff`` command answers
``--help`` and argument errors without loading JAX. ``dir(aerodiff)``, ``from aerodiff
import Flow`` and ``aerodiff.Flow`` are as if everything had been imported.
"""

import importlib as _importlib
from typing import TYPE_CHECKING as _TYPE_CHECKING

from ._version import __version__ as __version__

if _TYPE_CHECKING:  # the same names, for type checkers and editors
    from . import body as body
    from . import design as design
    from . import export as export
    from . import flow as flow
    from . import geometry as geometry
    from . import io as io
    from . import obstacles as obstacles
    from . import plot as plot
    from . import rigs as rigs
    from . import scene as scene
    from . import scenes as scenes
    from . import sim as sim
    from . import tracks as tracks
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
    from .design import Land as Land
    from .design import Orient as Orient
    from .design import Outcome as Outcome
    from .design import Path as Path
    from .design import Velocity as Velocity
    from .design import free as free
    from .design import report as report
    from .design import solve as solve
    from .flow import AbstractPrimitive as AbstractPrimitive
    from .flow import CircleDeflected as CircleDeflected
    from .flow import Deflected as Deflected
    from .flow import Flow as Flow
    from .flow import LineDoublet as LineDoublet
    from .flow import LineSource as LineSource
    from .flow import LineVortex as LineVortex
    from .flow import PointDoublet as PointDoublet
    from .flow import PointSource as PointSource
    from .flow import SphereDeflected as SphereDeflected
    from .flow import SpiralVortex as SpiralVortex
    from .flow import Track as Track
    from .flow import Uniform as Uniform
    from .flow import Window as Window
    from .flow import plane_image as plane_image
    from .geometry import AbstractRegion as AbstractRegion
    from .geometry import Box as Box
    from .geometry import Cylinder as Cylinder
    from .geometry import Disk as Disk
    from .geometry import Point as Point
    from .geometry import Sphere as Sphere
    from .obstacles import AbstractObstacle as AbstractObstacle
    from .obstacles import Bin as Bin
    from .obstacles import BoxObstacle as BoxObstacle
    from .obstacles import Contact as Contact
    from .obstacles import CylinderObstacle as CylinderObstacle
    from .obstacles import MeshObstacle as MeshObstacle
    from .obstacles import PlaneObstacle as PlaneObstacle
    from .obstacles import SphereObstacle as SphereObstacle
    from .rigs import Rig as Rig
    from .scene import Scene as Scene
    from .sim import RESULTS as RESULTS
    from .sim import BodyTrajectory as BodyTrajectory
    from .sim import SimulationError as SimulationError
    from .sim import Trajectory as Trajectory
    from .sim import simulate as simulate

# public name -> the module (under aerodiff) that defines it
_EXPORTS: dict[str, str] = {
    "AbstractBody": "body",
    "Ground": "body",
    "Leaves": "body",
    "Particles": "body",
    "leaf_template": "body",
    "AbstractTarget": "design",
    "Avoid": "design",
    "Capture": "design",
    "DesignResult": "design",
    "FreeParameters": "design",
    "Keyframe": "design",
    "Land": "design",
    "Orient": "design",
    "Outcome": "design",
    "Path": "design",
    "Velocity": "design",
    "free": "design",
    "report": "design",
    "solve": "design",
    "AbstractPrimitive": "flow",
    "Deflected": "flow",
    "Flow": "flow",
    "LineDoublet": "flow",
    "LineSource": "flow",
    "LineVortex": "flow",
    "PointDoublet": "flow",
    "PointSource": "flow",
    "SphereDeflected": "flow",
    "CircleDeflected": "flow",
    "SpiralVortex": "flow",
    "Track": "flow",
    "Uniform": "flow",
    "Window": "flow",
    "plane_image": "flow",
    "AbstractRegion": "geometry",
    "Box": "geometry",
    "Cylinder": "geometry",
    "Disk": "geometry",
    "Point": "geometry",
    "Sphere": "geometry",
    "AbstractObstacle": "obstacles",
    "Bin": "obstacles",
    "BoxObstacle": "obstacles",
    "Contact": "obstacles",
    "CylinderObstacle": "obstacles",
    "MeshObstacle": "obstacles",
    "PlaneObstacle": "obstacles",
    "SphereObstacle": "obstacles",
    "Rig": "rigs",
    "Scene": "scene",
    "RESULTS": "sim",
    "BodyTrajectory": "sim",
    "SimulationError": "sim",
    "Trajectory": "sim",
    "simulate": "sim",
}
# the public names: those above, the subpackages a user reaches as ad.io, ad.plot, ... and the
# modules the names above live in (ad.flow, ad.sim, ...), attributes as if imported eagerly
__all__ = [
    "RESULTS", "AbstractBody", "AbstractObstacle", "AbstractPrimitive", "AbstractRegion",
    "AbstractTarget", "Avoid", "Bin", "BodyTrajectory", "Box", "BoxObstacle", "Capture",
    "CircleDeflected", "Contact", "Cylinder", "CylinderObstacle", "Deflected", "DesignResult",
    "Disk", "Flow",
    "FreeParameters", "Ground", "Keyframe", "Land", "Leaves", "LineDoublet", "LineSource",
    "LineVortex", "MeshObstacle", "Orient", "Outcome", "Particles", "Path", "PlaneObstacle",
    "Point", "PointDoublet", "PointSource", "Rig", "Scene", "SimulationError", "Sphere",
    "SphereDeflected", "SphereObstacle", "SpiralVortex", "Track", "Trajectory", "Uniform",
    "Velocity", "Window", "body", "design", "export", "flow", "free", "geometry", "io",
    "leaf_template", "obstacles", "plane_image", "plot", "report", "rigs", "scene", "scenes", "sim",
    "simulate", "solve", "tracks",
]
_SUBMODULES = frozenset(__all__) - frozenset(_EXPORTS)


def __getattr__(name: str) -> object:
    """Import a public name (or subpackage) of aerodiff on first use."""
    if name in _EXPORTS:
        value = getattr(_importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    elif name in _SUBMODULES:
        value = _importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # once: later look-ups do not come here
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
