"""The object boundary regime: bodies that feel the flow."""

from .base import BODY_KINDS as BODY_KINDS
from .base import AbstractBody as AbstractBody
from .base import StabilityRates as StabilityRates
from .contact import Ground as Ground
from .leaves import Leaves as Leaves
from .leaves import leaf_template as leaf_template
from .leaves import leaf_triangles as leaf_triangles
from .particles import Particles as Particles
