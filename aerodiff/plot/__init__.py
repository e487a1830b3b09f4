"""Pictures of flows, simulations and solves with matplotlib (imported lazily: ``import aerodiff``
never needs it).

- :func:`streamlines`: streamlines of a :class:`~aerodiff.Flow` on a plane, coloured by speed,
  a glyph per primitive (the paper's figure 1) and the stagnation streamlines in bold (fig 3);
  :func:`stagnation_points` finds the points.
- :func:`trajectories`: one line per body; :func:`regions` draws targets, regions and
  obstacles (``scene.obstacles``: their sections through the middle, solid grey).
- :func:`leaves`: leaves as shaded triangles at chosen frames (figs 5-8).
- :func:`history`, :func:`before_after`: a solve's progress and its effect.
- :func:`animate`: a GIF (pillow) or MP4 (ffmpeg from ``imageio-ffmpeg``) of a trajectory.

Every drawing function draws into ``ax`` when given one (so pictures compose into your own
figures) and otherwise makes a new figure with pyplot (so it shows in a notebook); it returns
the Axes (``ax.figure`` is the Figure), :func:`before_after` the Figure. Nothing here selects a
backend: on a machine without a display matplotlib uses Agg.
"""

from .animation import animate as animate
from .body_paths import trajectories as trajectories
from .flowlines import stagnation_points as stagnation_points
from .flowlines import streamlines as streamlines
from .leaf_meshes import leaves as leaves
from .outlines import regions as regions
from .solves import before_after as before_after
from .solves import history as history
