"""Built-in scenes from the paper, by name: ``get("leaves")`` -> (Scene, Settings).

A built-in scene is one function that takes size arguments (``n``, ``seed``, ``small``) and
returns the :class:`~aerodiff.Scene` with the :class:`Settings` to simulate it. Adding a
scene is adding one such function with the ``@register`` decorator; its docstring's first
line is the description that ``aerodiff demo --list`` shows.

Some built-in scenes are also design problems: ``problem(name)`` returns a :class:`Problem`
(the class :func:`aerodiff.io.load` gives too) with the scene's targets, free parameters
(with bounds and ties) and solve settings, so that ``p.solve()`` (or ``solve(p.scene,
p.targets, p.free, **p.solve_kwargs())``) runs the paper's scene as an inverse design, and
``aerodiff.io.save(p, "bin.toml")`` writes it as a scene file. A problem is registered with
``@register_problem("name")`` beside its scene.

Example::

    scene, settings = ad.scenes.get("leaves", small=True)
    traj = ad.simulate(scene, **settings.simulate_kwargs())

    p = ad.scenes.problem("cyclone_bin", small=True)
    result = p.solve()

The package: ``_registry`` (the registry, by name), ``_bodies`` (the bodies, recipes and
stable settings the scenes share), and one module per scene with its design problem
(``_leaves``, ``_cyclone_bin``, ``_slide``, ``_path``, ``_chase``; registered in this order).
"""

from .._problem import Problem as Problem
from .._problem import Settings as Settings
from .._problem import success as success
from ._bodies import LEAF_SPRINGS as LEAF_SPRINGS
from ._bodies import PARTICLE_COUNT as PARTICLE_COUNT
from ._registry import ProblemFactory as ProblemFactory
from ._registry import SceneFactory as SceneFactory
from ._registry import describe as describe
from ._registry import factory as factory
from ._registry import get as get
from ._registry import names as names
from ._registry import problem as problem
from ._registry import problem_names as problem_names
from ._registry import register as register
from ._registry import register_problem as register_problem
from ._registry import stable_substeps as stable_substeps

# isort: off
# the scenes register as they are imported, in this order (``aerodiff demo --list``)
from ._leaves import leaves as leaves
from ._cyclone_bin import BIN as BIN
from ._cyclone_bin import BIN_MOUTH as BIN_MOUTH
from ._cyclone_bin import BIN_WALL_NAMES as BIN_WALL_NAMES
from ._cyclone_bin import BIN_WALLS as BIN_WALLS
from ._cyclone_bin import LEAF_ENSEMBLE as LEAF_ENSEMBLE
from ._cyclone_bin import LEAF_ENTRY_PENALTY as LEAF_ENTRY_PENALTY
from ._cyclone_bin import LEAF_MARGIN as LEAF_MARGIN
from ._cyclone_bin import WALL_WEIGHT as WALL_WEIGHT
from ._cyclone_bin import cyclone_bin as cyclone_bin
from ._cyclone_bin import cyclone_bin_problem as cyclone_bin_problem
from ._cyclone_bin import deflecting_bin as deflecting_bin
from ._slide import LANDING as LANDING
from ._slide import SLIDE as SLIDE
from ._slide import SLIDE_MESH as SLIDE_MESH
from ._slide import slide as slide
from ._slide import slide_problem as slide_problem
from ._path import PATH_POINTS as PATH_POINTS
from ._path import PATH_TIMES as PATH_TIMES
from ._path import path as path
from ._path import path_problem as path_problem
from ._chase import CHASE_MOUTH as CHASE_MOUTH
from ._chase import CHASE_PATH as CHASE_PATH
from ._chase import CHASE_TIMES as CHASE_TIMES
from ._chase import chase as chase
from ._chase import chase_problem as chase_problem
# isort: on
