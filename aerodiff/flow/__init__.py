"""The linear flow regime: analytic primitives, their sum, tracks and windows."""

from ..tracks import Track as Track
from .field import Flow as Flow
from .images import CircleDeflected as CircleDeflected
from .images import Deflected as Deflected
from .images import SphereDeflected as SphereDeflected
from .images import plane_image as plane_image
from .primitives import AbstractField as AbstractField
from .primitives import AbstractLinePrimitive as AbstractLinePrimitive
from .primitives import AbstractPrimitive as AbstractPrimitive
from .primitives import LineDoublet as LineDoublet
from .primitives import LineSource as LineSource
from .primitives import LineVortex as LineVortex
from .primitives import PointDoublet as PointDoublet
from .primitives import PointSource as PointSource
from .primitives import SpiralVortex as SpiralVortex
from .primitives import Uniform as Uniform
from .window import Window as Window
