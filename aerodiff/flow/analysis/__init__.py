"""Flow analysis on a plane, for pictures: plane frames, stagnation points, stream functions
with their branch cuts turned away, and streamline tracing (no matplotlib here).

:mod:`aerodiff.plot` and the live preview (:mod:`aerodiff.preview`) both draw from it.
"""

from .branch_cuts import cut_stream_function as cut_stream_function
from .branch_cuts import line_sources as line_sources
from .branch_cuts import stream_function_applies as stream_function_applies
from .flow_slice import FlowSlice as FlowSlice
from .plane import PLANES as PLANES
from .plane import Extent as Extent
from .plane import PlaneFrame as PlaneFrame
from .plane import PrimitivePoint as PrimitivePoint
from .plane import as_flow as as_flow
from .plane import check_extent as check_extent
from .plane import default_extent as default_extent
from .plane import inside as inside
from .plane import plane_frame as plane_frame
from .plane import plane_velocity as plane_velocity
from .plane import primitive_points as primitive_points
from .stagnation import as_float64 as as_float64
from .stagnation import saddles as saddles
from .tracing import seed_grid as seed_grid
from .tracing import stagnation_lines as stagnation_lines
from .tracing import trace_streaks as trace_streaks
from .tracing import trace_streamline as trace_streamline
