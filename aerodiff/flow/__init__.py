"""The linear flow regime: analytic primitives, their sum, tracks and windows."""

from .field import Flow as Flow
from .primitives import (
    AbstractPrimitive as AbstractPrimitive,
    LineDoublet as LineDoublet,
    LineSource as LineSource,
    LineVortex as LineVortex,
    PointDoublet as PointDoublet,
    PointSource as PointSource,
    SpiralVortex as SpiralVortex,
    Uniform as Uniform,
)
from .tracks import Track as Track
from .window import Window as Window
