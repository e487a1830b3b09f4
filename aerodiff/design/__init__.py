"""Inverse motion design: targets, free parameters and solve()."""

from .free import FreeParameters as FreeParameters
from .free import free as free
from .free import value_at as value_at
from .shadow import DEFAULT_SHADOW_RATE as DEFAULT_SHADOW_RATE
from .shadow import shadow_trajectory as shadow_trajectory
from .solve import SOLVERS as SOLVERS
from .solve import DesignResult as DesignResult
from .solve import Outcome as Outcome
from .solve import solve as solve
from .targets import AbstractTarget as AbstractTarget
from .targets import Avoid as Avoid
from .targets import Capture as Capture
from .targets import Keyframe as Keyframe
from .targets import Path as Path
from .targets import report as report
from .targets import residual_vector as residual_vector
