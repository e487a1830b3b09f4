"""Inverse motion design: targets, free parameters and solve()."""

from .catalogue import value_at as value_at
from .guardrails import DesignWarning as DesignWarning
from .outcome import DesignResult as DesignResult
from .outcome import Outcome as Outcome
from .outcome import outcome_lines as outcome_lines
from .outcome import success as success
from .outcome import target_name as target_name
from .parameters import FreeParameters as FreeParameters
from .parameters import free as free
from .program import SOLVERS as SOLVERS
from .shadow import DEFAULT_SHADOW_RATE as DEFAULT_SHADOW_RATE
from .shadow import shadow_trajectory as shadow_trajectory
from .solver import solve as solve
from .targets import AbstractTarget as AbstractTarget
from .targets import Avoid as Avoid
from .targets import Capture as Capture
from .targets import Keyframe as Keyframe
from .targets import Land as Land
from .targets import Orient as Orient
from .targets import Path as Path
from .targets import Velocity as Velocity
from .targets import report as report
from .targets import residual_vector as residual_vector
