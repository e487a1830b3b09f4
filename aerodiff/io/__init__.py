"""Scene files: a whole design problem in TOML, read and written exactly.

A scene file holds the scene (named flow groups with their values, body groups as their
random seeds and settings, the ground, obstacles, gravity), the targets, the free parameters with
their bounds and ties, the solver settings, and optionally held-out bodies::

    gravity = [0.0, 0.0, -9.81]            # optional; this is the default

    [flow.wind]
    kind = "Uniform"
    velocity = [2.0, 0.0, 0.0]

    [flow.cyclone]
    kind = "LineVortex"                    # Uniform, LineSource, LineVortex, SpiralVortex,
    centre = [[4.0, 0.0, 0.0]]             # LineDoublet, PointSource, PointDoublet
    strength = {times = [0.0, 4.0], values = [[4.0], [8.0]], interpolation = "monotone"}
    core_radius = 0.3
    window = {region = {sphere = {centre = [4.0, 0.0, 0.5], radius = 2.0}}, falloff = 0.5}

    [bodies.leaves]
    kind = "leaves"                        # Leaves.random: n, seed, region and its keywords
    n = 100
    seed = 0
    region = {box = {lo = [-3.0, -1.0, 0.005], hi = [-1.0, 1.0, 0.02]}}
    flat = true

    [bodies.dust]
    kind = "particles"                     # n, seed and region, or explicit positions
    positions = [[0.0, 0.0, 1.0]]
    mass = 1e-3
    drag = 2e-3

    [ground]                               # optional: no [ground], no ground
    height = 0.0

    [obstacles.bin]                        # optional: plane, sphere, box, cylinder, bin, mesh
    kind = "bin"                           # with the class's arguments (aerodiff.Bin)
    centre = [4.0, 0.0, 0.0]
    radius = 0.4
    height = 0.6
    contact = {friction = 0.3}             # optional: aerodiff.Contact's keys

    [[targets]]                            # keyframe, path, capture, avoid
    kind = "capture"
    bodies = "leaves"
    region = {disk = {centre = [4.0, 0.0, 0.8], normal = [0.0, 0.0, 1.0], radius = 0.3}}
    by = 4.0

    [free]
    names = ["flow.cyclone.strength", "flow.wind.velocity"]
    bounds = {"flow.cyclone.strength" = [0.0, inf]}   # inf / -inf: an open side
    ties = []                                          # e.g. [["flow.a.centre", "flow.b.centre"]]

    [solve]                                # t1 and dt are required (aerodiff.io.Settings)
    t1 = 4.0
    dt = 0.004166666666666667
    max_steps = 40

    [holdout.leaves]                       # held-out bodies: keys override [bodies.leaves]
    seed = 1

Regions are tables with one key: ``point``, ``sphere``, ``box``, ``cylinder`` or ``disk``
holding the region's arguments. Any flow value may be a track table ``{times, values,
interpolation}``.

Body groups are stored as their recipe (seed, region, ranges), never as arrays; flow values
are stored explicitly. :func:`load` gives a :class:`Problem` (the one problem class of
:func:`aerodiff.scenes.problem` too), :func:`save` writes one back, a built-in problem
included; ``load(save(p))`` reads back to an equal problem. :func:`to_spec` gives the spec
of a scene built in Python (leaf groups need their recipe), checked to read back to it::

    spec = io.to_spec(scene, targets, {"names": ["flow.wind.velocity"]}, {"t1": 4.0,
                      "dt": 1 / 240}, recipes={"leaves": {"kind": "leaves", "n": 100, ...}})
    io.save(io.from_spec(spec), "scene.toml")

Bad input raises :class:`SceneFileError` (a ValueError) naming the file, the table and the
key.

The package: ``_schema`` (kinds and keys), ``_values`` (one value, checked), ``_read``
(files and specs into problems), ``_spec`` (problems built in Python into specs),
``_solution`` (a solved design into the spec), ``_write`` and ``_toml`` (the TOML text).
"""

from .._problem import Problem as Problem
from .._problem import SceneFileError as SceneFileError
from .._problem import Settings as Settings
from ._read import from_spec as from_spec
from ._read import load as load
from ._read import loads as loads
from ._schema import BODY_KINDS as BODY_KINDS
from ._schema import FLOW_KINDS as FLOW_KINDS
from ._schema import REGION_KINDS as REGION_KINDS
from ._schema import TARGET_KINDS as TARGET_KINDS
from ._solution import with_solution as with_solution
from ._spec import to_spec as to_spec
from ._write import dumps as dumps
from ._write import save as save

SolveSettings = Settings  # the [solve] table's settings: the one Settings class
