"""Scene files: a whole design problem in TOML, read and written exactly.

A scene file holds the scene (named flow groups with their values, body groups as their
random seeds and settings, the ground, gravity), the targets, the free parameters with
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

    [[targets]]                            # keyframe, path, capture, avoid
    kind = "capture"
    bodies = "leaves"
    region = {disk = {centre = [4.0, 0.0, 0.8], normal = [0.0, 0.0, 1.0], radius = 0.3}}
    by = 4.0

    [free]
    names = ["flow.cyclone.strength", "flow.wind.velocity"]
    bounds = {"flow.cyclone.strength" = [0.0, inf]}   # inf / -inf: an open side
    ties = []                                          # e.g. [["flow.a.centre", "flow.b.centre"]]

    [solve]                                # t1 and dt are required
    t1 = 4.0
    dt = 0.004166666666666667
    max_steps = 40

    [holdout.leaves]                       # held-out bodies: keys override [bodies.leaves]
    seed = 1

Regions are tables with one key: ``point``, ``sphere``, ``box``, ``cylinder`` or ``disk``
holding the region's arguments. Any flow value may be a track table ``{times, values,
interpolation}``.

Body groups are stored as their recipe (seed, region, ranges), never as arrays; flow values
are stored explicitly. :func:`load` gives a :class:`Problem`, :func:`save` writes one back;
``save(load(p))`` reads back to an equal problem. :func:`to_spec` gives the spec of a scene
built in Python (leaf groups need their recipe), checked to read back to it::

    spec = io.to_spec(scene, targets, {"names": ["flow.wind.velocity"]}, {"t1": 4.0,
                      "dt": 1 / 240}, recipes={"leaves": {"kind": "leaves", "n": 100, ...}})
    io.save(io.from_spec(spec), "scene.toml")

Bad input raises :class:`SceneFileError` (a ValueError) naming the file, the table and the
key.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import inspect
import json
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from .body.base import AbstractBody
from .body.contact import Ground
from .body.leaves import Leaves
from .body.particles import Particles
from .design import (
    DEFAULT_SHADOW_RATE,
    AbstractTarget,
    Avoid,
    Capture,
    FreeParameters,
    Keyframe,
    free,
)
from .design import Path as PathTarget
from .flow.field import Flow
from .flow.primitives import (
    LineDoublet,
    LineSource,
    LineVortex,
    PointDoublet,
    PointSource,
    SpiralVortex,
    Uniform,
)
from .flow.window import Window
from .geometry import AbstractRegion, Box, Cylinder, Disk, Point, Sphere
from .scene import Scene
from .tracks import Track

__all__ = ["Problem", "SceneFileError", "SolveSettings", "dumps", "from_spec", "load",
           "loads", "save", "to_spec", "with_solution"]

FLOW_KINDS = {cls.__name__: cls for cls in (Uniform, LineSource, LineVortex, SpiralVortex,
                                            LineDoublet, PointSource, PointDoublet)}
REGION_KINDS = {"point": Point, "sphere": Sphere, "box": Box, "cylinder": Cylinder,
                "disk": Disk}
TARGET_KINDS = {"keyframe": Keyframe, "path": PathTarget, "capture": Capture, "avoid": Avoid}
BODY_KINDS = ("leaves", "particles")
TOP_LEVEL = ("description", "gravity", "flow", "bodies", "ground", "targets", "free", "solve",
             "holdout")

# what a flow value must look like, for the messages (K: primitives in the group)
_FLOW_WHAT = {
    "strength": "a number or a list of K numbers",
    "source_strength": "a number or a list of K numbers",
    "core_radius": "a number or a list of K numbers",
    "centre": "a list of K [x, y, z] points",
    "moment": "a list of K [x, y, z] vectors",
    "axis": "an [x, y, z] direction or a list of K of them",
    "velocity": "an [x, y, z] vector",
}
_REGION_WHAT = {"centre": "an [x, y, z] point", "lo": "an [x, y, z] corner",
                "hi": "an [x, y, z] corner", "axis": "an [x, y, z] vector",
                "normal": "an [x, y, z] vector", "radius": "a number", "tolerance": "a number"}
# keywords of Leaves.random and of Leaves (through it) that a scene file may set
_LEAF_PAIRS = ("length", "aspect", "mass", "dome")
_LEAF_NUMBERS = ("mass_jitter", "stiffness", "stiffness_jitter")
_LEAF_ARRAYS = ("damping", "normal_drag", "tangential_drag")
_LEAF_KEYS = ("kind", "n", "seed", "region", *_LEAF_PAIRS, *_LEAF_NUMBERS, "flat",
              *_LEAF_ARRAYS, "normal_force")
_PARTICLE_KEYS = ("kind", "n", "seed", "region", "positions", "velocities", "mass", "drag")
_RANDOM_KEYS = ("n", "seed", "region")


class SceneFileError(ValueError):
    """A scene file (or spec dict) that cannot be read; the message names file, table, key."""


@dataclasses.dataclass(frozen=True)
class SolveSettings:
    """The ``[solve]`` table: how the problem is simulated and solved.

    Attributes:
        t1, dt: simulated span and step, s (t1 a whole number of steps).
        substeps: integration steps per dt.
        solver: ``"levenberg_marquardt"``, ``"gauss_newton"``, ``"dogleg"``, ``"bfgs"`` or
            ``"nonlinear_cg"``.
        max_steps, rtol, atol, patience: the solver's limits and tolerances.
        regularisation: weight of the pull toward the initial design.
        frame_rate: frames per second seen by the targets.
        jac: ``"auto"``, ``"fwd"`` or ``"bwd"``.
        gradients: ``"exact"`` or ``"shadow"`` (smooth surrogate derivatives for tumbling
            leaves); shadow_rate: the shadow particles' drag rate, 1/s.
        checkpoint: the simulator's gradient checkpointing.
        ensemble: extra seeds: the design is optimised over the bodies redrawn from each.
        goals: the names of the ``[[targets]]`` that say whether the design succeeds (their
            ``name`` keys; empty: all of them); the others only shape the solve.
        goal_fraction: the fraction of bodies (0-1] that must meet each goal for the design
            to count as solved.
    """

    t1: float
    dt: float
    substeps: int = 1
    solver: str = "levenberg_marquardt"
    max_steps: int = 40
    regularisation: float = 0.0
    rtol: float = 1e-4
    atol: float = 1e-6
    frame_rate: float = 60.0
    jac: str = "auto"
    gradients: str = "exact"
    shadow_rate: float = DEFAULT_SHADOW_RATE
    checkpoint: str = "nested"
    patience: int = 8
    ensemble: tuple[int, ...] = ()
    goals: tuple[str, ...] = ()
    goal_fraction: float = 1.0

    def solve_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`~aerodiff.design.solve.solve` (all but ensemble and
        goals, which :meth:`Problem.solve` gives as target indices)."""
        out = dataclasses.asdict(self)
        del out["ensemble"], out["goals"]
        return out


@dataclasses.dataclass(eq=False)
class Problem:
    """A design problem as read from a scene file.

    Attributes:
        scene: the :class:`~aerodiff.Scene` (the initial design).
        targets: the targets (possibly empty: a forward scene).
        free: the :class:`~aerodiff.design.free.FreeParameters`, or None without ``[free]``.
        settings: the ``[solve]`` table as :class:`SolveSettings`.
        holdout: held-out bodies (a ``bodies`` dict), or None.
        ensemble: alternative bodies dicts (``[solve] ensemble`` seeds), or None.
        spec: the plain dict (TOML data) it was built from; :func:`save` writes it.
        source: the file name used in messages.
    """

    scene: Scene
    targets: list[AbstractTarget]
    free: FreeParameters | None
    settings: SolveSettings
    holdout: dict[str, AbstractBody] | None
    ensemble: list[dict[str, AbstractBody]] | None
    spec: dict[str, Any]
    source: str = "<spec>"

    def __eq__(self, other) -> bool:
        if not isinstance(other, Problem):
            return NotImplemented
        trees = ("scene", "targets", "free", "holdout", "ensemble")
        return (self.spec == other.spec and self.settings == other.settings
                and all(bool(eqx.tree_equal(getattr(self, k), getattr(other, k)))
                        for k in trees))

    @property
    def goals(self) -> list[int] | None:
        """Indices of the targets named by ``[solve] goals`` (None: every target)."""
        if not self.settings.goals:
            return None
        names = [t.name for t in self.targets]
        return [names.index(g) for g in self.settings.goals]

    def solve(self, **options):
        """:func:`~aerodiff.design.solve.solve` this problem; ``options`` override the
        ``[solve]`` settings (e.g. ``max_steps=5, verbose=False``). Returns a DesignResult."""
        from .design import solve

        if not self.targets:
            raise SceneFileError(f"{self.source}: there are no [[targets]] to solve for")
        if self.free is None:
            raise SceneFileError(
                f"{self.source}: there is no [free] table: name the free parameters, "
                'e.g. [free] names = ["flow.wind.velocity"]')
        kwargs = self.settings.solve_kwargs() | {"ensemble": self.ensemble,
                                                 "holdout": self.holdout,
                                                 "goals": self.goals} | options
        return solve(self.scene, self.targets, self.free, **kwargs)


# ---- reading --------------------------------------------------------------------------


def load(path: str | Path) -> Problem:
    """Read the scene file ``path`` (TOML) into a :class:`Problem`.

    Raises:
        SceneFileError: for a missing file, a TOML syntax error, unknown or missing keys,
            wrong types or values; the message names the file, the table and the key.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneFileError(f"{source}: no such scene file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SceneFileError(f"{source}: cannot read the scene file: {e}") from None
    return loads(text, source=source)


def loads(text: str, *, source: str = "<string>") -> Problem:
    """Read a scene file's text (TOML) into a :class:`Problem`; ``source`` names it in
    messages."""
    try:
        spec = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneFileError(f"{source}: not valid TOML: {e}") from None
    return from_spec(spec, source=source)


def from_spec(spec: Mapping[str, Any], *, source: str = "<spec>") -> Problem:
    """Build a :class:`Problem` from the plain dict of a scene file (what ``tomllib`` reads)."""
    if not isinstance(spec, Mapping):
        raise SceneFileError(f"{source}: a scene spec must be a table (dict), got {_show(spec)}")
    spec = _plain(spec)
    root = _Where(source, "")
    _check_keys(root, spec, TOP_LEVEL, required=("bodies", "solve"), what="a scene file")
    settings = _settings(_Where(source, "[solve]"), spec["solve"])

    flow_spec = _table(root, "flow", spec.get("flow", {}))
    groups = {name: _flow_group(source, name, table) for name, table in flow_spec.items()}
    try:
        flow = Flow(groups)
    except (ValueError, TypeError) as e:
        raise SceneFileError(f"{source}: [flow]: {e}") from None

    bodies_spec = _table(root, "bodies", spec["bodies"])
    if not bodies_spec:
        raise root.error("bodies", "needs at least one body group, e.g. [bodies.leaves]")
    bodies = {name: _body(source, f"bodies.{name}", table)
              for name, table in bodies_spec.items()}

    ground = None
    if "ground" in spec:
        ground = _ground(_Where(source, "[ground]"), spec["ground"])
    kwargs = {}
    if "gravity" in spec:
        kwargs["gravity"] = _numbers(root, "gravity", spec["gravity"], "an [x, y, z] vector")
    if "description" in spec:
        _string(root, "description", spec["description"])
    try:
        scene = Scene(flow, bodies, ground=ground, **kwargs)
    except (ValueError, TypeError) as e:
        raise _wrapped(root, e, "Scene", ("gravity",)) from None

    targets_spec = spec.get("targets", [])
    if not isinstance(targets_spec, list) or not all(isinstance(t, dict)
                                                     for t in targets_spec):
        raise root.error("targets", "expected an array of tables ([[targets]] ...), got "
                         + _show(targets_spec))
    targets = [_target(_Where(source, f"[[targets]] #{i}"), table, scene, settings.t1)
               for i, table in enumerate(targets_spec, 1)]
    names = [t.name for t in targets]
    for goal in settings.goals:
        if goal not in names:
            raise _Where(source, "[solve]").error(
                "goals", f"no target named {goal!r}; the targets' names are "
                f"{[n for n in names if n]} (a goal target needs a name key)")

    free_params = None
    if "free" in spec:
        free_params = _free(_Where(source, "[free]"), spec["free"], scene)

    holdout = None
    if "holdout" in spec:
        holdout = _holdout(source, _table(root, "holdout", spec["holdout"]), bodies_spec,
                           bodies)
    ensemble = None
    if settings.ensemble:
        ensemble = [_reseeded(source, bodies_spec, bodies, seed) for seed in settings.ensemble]
    return Problem(scene=scene, targets=targets, free=free_params, settings=settings,
                   holdout=holdout, ensemble=ensemble, spec=spec, source=source)


class _Where:
    """A table of the file, for messages: ``scene.toml: [flow.cyclone] strength: ...``."""

    def __init__(self, source: str, table: str):
        self.source, self.table = source, table

    def error(self, key: str | None, message: str) -> SceneFileError:
        where = f" {self.table}" if self.table else ""
        if key:
            return SceneFileError(f"{self.source}:{where} {key}: {message}")
        return SceneFileError(f"{self.source}:{where}: {message}")


def _show(value) -> str:
    """A value as the file would write it, shortened."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _check_keys(at: _Where, table: Mapping, allowed, *, required=(), what: str,
                prefix: str = "") -> None:
    """Unknown keys and missing required keys are errors."""
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.7)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise at.error(_join(prefix, key),
                           f"unknown key{hint}; the keys of {what} are: "
                           f"{', '.join(sorted(allowed))}")
    for key in required:
        if key not in table:
            raise at.error(_join(prefix, key), f"missing (required in {what})")


def _table(at: _Where, key: str, value) -> dict:
    if not isinstance(value, dict):
        raise at.error(key, f"expected a table, got {_show(value)}")
    return value


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _number(at: _Where, key: str, v, *, minimum: float | None = None,
            positive: bool = False) -> float:
    if not _is_number(v) or not math.isfinite(v):
        raise at.error(key, f"expected a finite number, got {_show(v)}")
    if positive and v <= 0:
        raise at.error(key, f"must be positive, got {_show(v)}")
    if minimum is not None and v < minimum:
        raise at.error(key, f"must be >= {minimum}, got {_show(v)}")
    return float(v)


def _integer(at: _Where, key: str, v, *, minimum: int | None = None) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise at.error(key, f"expected an integer, got {_show(v)}")
    if minimum is not None and v < minimum:
        raise at.error(key, f"must be >= {minimum}, got {_show(v)}")
    return v


def _boolean(at: _Where, key: str, v) -> bool:
    if not isinstance(v, bool):
        raise at.error(key, f"expected true or false, got {_show(v)}")
    return v


def _string(at: _Where, key: str, v, choices=None) -> str:
    if not isinstance(v, str):
        raise at.error(key, f"expected a string, got {_show(v)}")
    if choices is not None and v not in choices:
        raise at.error(key, f"must be one of {', '.join(map(repr, choices))}; got {_show(v)}")
    return v


def _numbers(at: _Where, key: str, v, what: str, *, allow_inf: bool = False) -> np.ndarray:
    """A number or a rectangular (nested) list of numbers, as a float64 array."""

    def numeric(x) -> bool:
        return _is_number(x) or (isinstance(x, list) and all(numeric(y) for y in x))

    if not numeric(v):
        raise at.error(key, f"expected {what}, got {_show(v)}")
    try:
        arr = np.asarray(v, dtype=np.float64)
    except ValueError:
        raise at.error(key, f"expected {what}, got a ragged list {_show(v)}") from None
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise at.error(key, f"must be finite, got {_show(v)}")
    return arr


def _wrapped(at: _Where, error: Exception, owner: str, keys, prefix: str = "") -> SceneFileError:
    """A library error, prefixed with the file and table, and with the key when the message
    names one of ``keys`` as ``Owner.key``."""
    message = str(error)
    match = re.search(rf"\b{re.escape(owner)}\.(\w+)", message)
    key = match.group(1) if match and match.group(1) in keys else None
    return at.error(_join(prefix, key) if key else (prefix or None), message)


def _signature(cls) -> dict[str, inspect.Parameter]:
    """The keyword parameters of a constructor (no self, no *args/**kwargs)."""
    params = inspect.signature(cls).parameters
    return {k: p for k, p in params.items()
            if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}


def _required(params: dict[str, inspect.Parameter]) -> tuple[str, ...]:
    return tuple(k for k, p in params.items() if p.default is inspect.Parameter.empty)


def _kind(at: _Where, table: Mapping, kinds, what: str) -> str:
    if "kind" not in table:
        raise at.error("kind", f"missing: the kind of {what}, one of {', '.join(kinds)}")
    kind = table["kind"]
    if kind not in kinds:
        close = difflib.get_close_matches(str(kind), list(kinds), n=1, cutoff=0.7)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise at.error("kind", f"unknown {what} {_show(kind)}{hint}; the kinds are: "
                       f"{', '.join(kinds)}")
    return kind


def _region(at: _Where, key: str, v) -> AbstractRegion:
    example = "{box = {lo = [x, y, z], hi = [x, y, z]}}"
    if not isinstance(v, dict) or len(v) != 1 or next(iter(v)) not in REGION_KINDS:
        raise at.error(key, f"expected a region: a table with one key of "
                       f"{', '.join(REGION_KINDS)}, e.g. {example}; got {_show(v)}")
    (kind, args), = v.items()
    prefix = f"{key}.{kind}"
    cls = REGION_KINDS[kind]
    if not isinstance(args, dict):
        raise at.error(prefix, f"expected a table of the {kind}'s arguments, got {_show(args)}")
    params = _signature(cls)
    _check_keys(at, args, params, required=_required(params), what=f"a {kind}", prefix=prefix)
    values = {k: _numbers(at, f"{prefix}.{k}", a, _REGION_WHAT.get(k, "numbers"))
              for k, a in args.items()}
    try:
        return cls(**values)
    except (ValueError, TypeError) as e:
        raise _wrapped(at, e, cls.__name__, params, prefix) from None


def _param(at: _Where, key: str, v, what: str):
    """A flow value: numbers, or a track table {times, values, interpolation}."""
    if not isinstance(v, dict):
        return _numbers(at, key, v, what)
    _check_keys(at, v, ("times", "values", "interpolation"), required=("times", "values"),
                what="a track", prefix=key)
    times = _numbers(at, f"{key}.times", v["times"], "a list of M keyframe times in s")
    values = _numbers(at, f"{key}.values", v["values"], f"a list of M values, each {what}")
    interpolation = _string(at, f"{key}.interpolation", v.get("interpolation", "linear"),
                            ("linear", "monotone"))
    try:
        return Track(times, values, interpolation)
    except (ValueError, TypeError) as e:
        raise at.error(key, str(e)) from None


def _window(at: _Where, key: str, v) -> Window:
    if not isinstance(v, dict):
        raise at.error(key, f"expected a window table {{region = ..., falloff = 0.5}}, "
                       f"got {_show(v)}")
    _check_keys(at, v, ("region", "falloff"), required=("region",), what="a window",
                prefix=key)
    region = _region(at, f"{key}.region", v["region"])
    kwargs = {}
    if "falloff" in v:
        kwargs["falloff"] = _number(at, f"{key}.falloff", v["falloff"], positive=True)
    return Window(region, **kwargs)


def _flow_group(source: str, name: str, table):
    at = _Where(source, f"[flow.{name}]")
    if not isinstance(table, dict):
        raise SceneFileError(f"{source}: flow.{name}: expected a table [flow.{name}] with a "
                             f"kind, got {_show(table)}")
    kind = _kind(at, table, FLOW_KINDS, "flow primitive")
    cls = FLOW_KINDS[kind]
    params = _signature(cls)
    _check_keys(at, table, ("kind", *params), required=_required(params), what=kind)
    kwargs = {}
    for key, value in table.items():
        if key == "kind":
            continue
        if key == "profile":
            kwargs[key] = _string(at, key, value)
        elif key == "window":
            kwargs[key] = _window(at, key, value)
        else:
            kwargs[key] = _param(at, key, value, _FLOW_WHAT.get(key, "numbers"))
    try:
        group = cls(**kwargs)
        group.validate(f"flow.{name}")
    except (ValueError, TypeError) as e:
        raise _wrapped(at, e, kind, params) from None
    return group


def _body(source: str, table_name: str, table) -> AbstractBody:
    at = _Where(source, f"[{table_name}]")
    if not isinstance(table, dict):
        raise SceneFileError(f"{source}: {table_name}: expected a table [{table_name}], "
                             f"got {_show(table)}")
    kind = _kind(at, table, BODY_KINDS, "body group")
    if kind == "leaves":
        return _leaves(at, table)
    return _particles(at, table)


def _seed_key(at: _Where, table):
    seed = _integer(at, "seed", table.get("seed", 0), minimum=0)
    return jax.random.key(seed)


def _leaves(at: _Where, table) -> Leaves:
    _check_keys(at, table, _LEAF_KEYS, required=("n", "region"), what="leaves")
    n = _integer(at, "n", table["n"], minimum=1)
    region = _region(at, "region", table["region"])
    key = _seed_key(at, table)
    kwargs: dict[str, Any] = {}
    for k, v in table.items():
        if k in _LEAF_PAIRS:
            pair = _numbers(at, k, v, "a [low, high] pair")
            if pair.shape != (2,) or pair[0] > pair[1]:
                raise at.error(k, f"expected a [low, high] pair with low <= high, got {_show(v)}")
            kwargs[k] = (float(pair[0]), float(pair[1]))
        elif k in _LEAF_NUMBERS:
            kwargs[k] = _number(at, k, v, minimum=0.0)
        elif k in _LEAF_ARRAYS:
            kwargs[k] = _numbers(at, k, v, "a number or a list of numbers per leaf")
        elif k == "flat":
            kwargs[k] = _boolean(at, k, v)
        elif k == "normal_force":
            kwargs[k] = _string(at, k, v, ("paper", "plate"))
    try:
        return Leaves.random(n=n, key=key, region=region, **kwargs)
    except (ValueError, TypeError) as e:
        raise _wrapped(at, e, "Leaves", _LEAF_KEYS) from None


def _particles(at: _Where, table) -> Particles:
    _check_keys(at, table, _PARTICLE_KEYS, what="particles")
    if "positions" in table:
        for k in _RANDOM_KEYS:
            if k in table:
                raise at.error(k, "not allowed with explicit positions: give either "
                               "positions or n, seed and region")
        positions = _numbers(at, "positions", table["positions"],
                             "a list of N [x, y, z] positions")
    else:
        for k in ("n", "region"):
            if k not in table:
                raise at.error(k, "missing: give n and region (and seed) to place the "
                               "particles at random, or positions = [[x, y, z], ...]")
        n = _integer(at, "n", table["n"], minimum=1)
        region = _region(at, "region", table["region"])
        try:
            positions = np.asarray(region.sample(_seed_key(at, table), n), np.float64)
        except TypeError as e:
            raise at.error("region", str(e)) from None
    kwargs = {}
    for k, what in (("velocities", "a list of N [x, y, z] velocities"),
                    ("mass", "a number or a list of N numbers"),
                    ("drag", "a number or a list of N numbers")):
        if k in table:
            kwargs[k] = _numbers(at, k, table[k], what)
    try:
        return Particles(positions, **kwargs)
    except (ValueError, TypeError) as e:
        raise _wrapped(at, e, "Particles", _PARTICLE_KEYS) from None


def _ground(at: _Where, table) -> Ground:
    if not isinstance(table, dict):
        raise SceneFileError(f"{at.source}: ground: expected a table [ground], got "
                             f"{_show(table)}")
    params = _signature(Ground)
    _check_keys(at, table, params, what="the ground")
    kwargs = {k: _number(at, k, v) for k, v in table.items()}
    try:
        return Ground(**kwargs)
    except (ValueError, TypeError) as e:
        raise _wrapped(at, e, "Ground", params) from None


def _settings(at: _Where, table) -> SolveSettings:
    from .design import SOLVERS

    if not isinstance(table, dict):
        raise SceneFileError(f"{at.source}: solve: expected a table [solve], got "
                             f"{_show(table)}")
    fields = [f.name for f in dataclasses.fields(SolveSettings)]
    _check_keys(at, table, fields, required=("t1", "dt"), what="[solve]")
    v = dict(table)
    out: dict[str, Any] = {}
    for k in ("t1", "dt", "rtol", "atol", "frame_rate", "shadow_rate"):
        if k in v:
            out[k] = _number(at, k, v[k], positive=True)
    if "regularisation" in v:
        out["regularisation"] = _number(at, "regularisation", v["regularisation"], minimum=0.0)
    for k in ("substeps", "max_steps", "patience"):
        if k in v:
            out[k] = _integer(at, k, v[k], minimum=1)
    if "solver" in v:
        out["solver"] = _string(at, "solver", v["solver"], sorted(SOLVERS))
    if "jac" in v:
        out["jac"] = _string(at, "jac", v["jac"], ("auto", "fwd", "bwd"))
    if "gradients" in v:
        out["gradients"] = _string(at, "gradients", v["gradients"], ("exact", "shadow"))
    if "checkpoint" in v:
        out["checkpoint"] = _string(at, "checkpoint", v["checkpoint"], ("nested", "step", "none"))
    if "ensemble" in v:
        seeds = v["ensemble"]
        if not isinstance(seeds, list):
            raise at.error("ensemble", f"expected a list of seeds, got {_show(seeds)}")
        out["ensemble"] = tuple(_integer(at, "ensemble", s, minimum=0) for s in seeds)
    if "goals" in v:
        goals = v["goals"]
        if not isinstance(goals, list) or not all(isinstance(g, str) for g in goals):
            raise at.error("goals", f'expected a list of target names (their "name" keys), '
                           f"got {_show(goals)}")
        out["goals"] = tuple(goals)
    if "goal_fraction" in v:
        fraction = _number(at, "goal_fraction", v["goal_fraction"], positive=True)
        if fraction > 1:
            raise at.error("goal_fraction", f"expected a fraction in (0, 1], got {fraction:g}")
        out["goal_fraction"] = fraction
    n_steps = round(out["t1"] / out["dt"])
    if n_steps < 1 or abs(n_steps * out["dt"] - out["t1"]) > 1e-6 * max(1.0, out["t1"]):
        raise at.error("dt", f"t1 = {out['t1']:g} s is not a whole number of steps "
                       f"dt = {out['dt']:g} s (t1 / dt = {out['t1'] / out['dt']:.6g})")
    return SolveSettings(**out)


def _target(at: _Where, table, scene: Scene, t1: float) -> AbstractTarget:
    kind = _kind(at, table, TARGET_KINDS, "target")
    cls = TARGET_KINDS[kind]
    params = _signature(cls)
    _check_keys(at, table, ("kind", *params), required=_required(params), what=f"a {kind}")
    kwargs: dict[str, Any] = {}
    for key, v in table.items():
        if key == "kind":
            continue
        default = params[key].default
        if key == "bodies":
            kwargs[key] = _string(at, key, v, sorted(scene.bodies))
        elif key == "region":
            kwargs[key] = _region(at, key, v)
        elif key == "name":
            kwargs[key] = _string(at, key, v)
        elif key == "indices":
            if not isinstance(v, list) or not v:
                raise at.error(key, f"expected a non-empty list of body indices, got {_show(v)}")
            kwargs[key] = tuple(_integer(at, key, i, minimum=0) for i in v)
        elif key == "points":
            kwargs[key] = _numbers(at, key, v, "a list of P [x, y, z] points")
        elif key == "times":
            kwargs[key] = _numbers(at, key, v, "a list of P times in s")
        elif isinstance(default, bool):
            kwargs[key] = _boolean(at, key, v)
        elif isinstance(default, str):
            kwargs[key] = _string(at, key, v)
        else:  # time, by, weight, tolerance, margin, softness, ...
            kwargs[key] = _number(at, key, v)
    try:
        target = cls(**kwargs)
        target.validate(scene, t1)
    except (ValueError, TypeError, KeyError) as e:
        message = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        # the key the message is about, if it names one (after the target's label)
        detail = message.split("): ", 1)[-1]
        key = next((k for k in table if k != "kind" and re.search(rf"\b{k}\b", detail)), None)
        raise at.error(key, message) from None
    return target


def _dotted(at: _Where, key: str, table) -> dict[str, Any]:
    """A table keyed by dotted names; unquoted dotted keys (nested tables) are flattened."""
    if not isinstance(table, dict):
        raise at.error(key, f'expected a table of dotted names, e.g. {{"flow.wind.velocity" '
                       f"= ...}}, got {_show(table)}")
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update({f"{k}.{kk}": vv for kk, vv in _dotted(at, key, v).items()})
        else:
            out[k] = v
    return out


def _free(at: _Where, table, scene: Scene) -> FreeParameters:
    if not isinstance(table, dict):
        raise SceneFileError(f"{at.source}: free: expected a table [free], got {_show(table)}")
    _check_keys(at, table, ("names", "bounds", "ties", "scale"), required=("names",),
                what="[free]")
    names = table["names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise at.error("names", f'expected a non-empty list of dotted names such as '
                       f'"flow.wind.velocity", got {_show(names)}')
    bounds = {}
    for name, pair in _dotted(at, "bounds", table.get("bounds", {})).items():
        key = f'bounds."{name}"'
        if not isinstance(pair, list) or len(pair) != 2:
            raise at.error(key, f"expected [low, high] (inf or -inf for an open side), "
                           f"got {_show(pair)}")
        lo, hi = (_numbers(at, key, side, "[low, high] with numbers or lists of numbers",
                           allow_inf=True) for side in pair)
        # an all-infinite side is an open side
        bounds[name] = (None if np.all(lo == -np.inf) else lo,
                        None if np.all(hi == np.inf) else hi)
    ties = table.get("ties", [])
    if not isinstance(ties, list) or not all(
            isinstance(t, list) and len(t) >= 2 and all(isinstance(n, str) for n in t)
            for t in ties):
        raise at.error("ties", f'expected a list of lists of names, e.g. [["flow.a.centre", '
                       f'"flow.b.centre"]], got {_show(ties)}')
    scale = {name: _numbers(at, f'scale."{name}"', s, "a number or a list of numbers")
             for name, s in _dotted(at, "scale", table.get("scale", {})).items()}
    try:
        return free(scene, *names, bounds=bounds or None, ties=[tuple(t) for t in ties],
                    scale=scale or None)
    except (ValueError, TypeError, KeyError) as e:
        message = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        key = next((k for k, word in (("bounds", "bound"), ("ties", "tie"), ("scale", "scale"))
                    if k in table and re.search(rf"\b{word}", message, re.IGNORECASE)), "names")
        raise at.error(key, message) from None


def _merge_body(base: dict, override: dict) -> dict:
    """A body spec with ``override``'s keys over ``base``'s; explicit positions and a random
    placement (n, seed, region) replace each other, and new positions drop the old
    velocities."""
    merged = dict(base)
    if "positions" in override:
        for k in (*_RANDOM_KEYS, "velocities"):
            merged.pop(k, None)
    if any(k in override for k in _RANDOM_KEYS):
        merged.pop("positions", None)
    merged.update(override)
    return merged


def _holdout(source: str, table: dict, bodies_spec: dict, bodies: dict) -> dict:
    held = dict(bodies)
    for name, override in table.items():
        if name not in bodies_spec:
            raise SceneFileError(
                f"{source}: [holdout] {name}: not a body group of [bodies]; held-out bodies "
                f"replace groups of the scene: {', '.join(sorted(bodies_spec))}")
        if not isinstance(override, dict):
            raise SceneFileError(f"{source}: holdout.{name}: expected a table "
                                 f"[holdout.{name}], got {_show(override)}")
        held[name] = _body(source, f"holdout.{name}",
                           _merge_body(bodies_spec[name], override))
    return held


def _reseeded(source: str, bodies_spec: dict, bodies: dict, seed: int) -> dict:
    """The bodies with every randomly placed group redrawn from ``seed``."""
    out = {}
    for name, table in bodies_spec.items():
        if "positions" in table:
            out[name] = bodies[name]
        else:
            out[name] = _body(source, f"bodies.{name}", {**table, "seed": seed})
    return out


def _plain(value):
    """Plain TOML data: tuples to lists, numpy numbers and arrays to Python, dicts copied."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray | jax.Array):
        return np.asarray(value).tolist()
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


# ---- the solved design back into the spec ---------------------------------------------


def with_solution(problem: Problem, solved) -> Problem:
    """The problem with its initial design replaced by a solved one, ready to :func:`save`.

    ``solved`` is a :class:`~aerodiff.design.solve.DesignResult` or a Scene of the same
    structure as ``problem.scene``. Every flow value, ground value and gravity that differs
    is written explicitly into the spec (a Track as a track table); a body group keeps its
    recipe unless a free parameter changed it, then the changed values are written
    explicitly (particle positions replace the random placement).

    Raises:
        ValueError: if a changed body value cannot be written in a scene file (leaf vertex
            positions, masses or springs: leaves are stored as their random recipe).
    """
    scene = getattr(solved, "scene", solved)
    if not isinstance(scene, Scene):
        raise TypeError(f"with_solution: expected a DesignResult or a Scene, got "
                        f"{type(solved).__name__}")
    old = problem.scene
    if (set(scene.flow.groups) != set(old.flow.groups)
            or set(scene.bodies) != set(old.bodies)):
        raise ValueError("with_solution: the solved scene has other flow or body groups than "
                         "the problem's")
    spec = copy.deepcopy(problem.spec)
    for name, group in scene.flow.groups.items():
        table = spec["flow"][name]
        for field, value in _changed(group, old.flow.groups[name]):
            table[field] = _encode(value, table.get(field))
    if scene.ground is not None and old.ground is not None:
        for field, value in _changed(scene.ground, old.ground):
            spec["ground"][field] = _data(value)
    if not bool(eqx.tree_equal(scene.gravity, old.gravity)):
        spec["gravity"] = _encode(scene.gravity, None)
    for name, body in scene.bodies.items():
        table = spec["bodies"][name]
        for field, value in _changed(body, old.bodies[name]):
            if isinstance(body, Particles) and field in _PARTICLE_KEYS:
                if field == "positions":
                    for k in _RANDOM_KEYS:
                        table.pop(k, None)
                table[field] = _encode(value, None)
            elif isinstance(body, Leaves) and field in _LEAF_ARRAYS:
                table[field] = _encode(value, None)
            else:
                raise ValueError(
                    f"with_solution: bodies.{name}.{field} changed, but a scene file stores "
                    f"{type(body).__name__.lower()} as their recipe and cannot hold it")
    return from_spec(spec, source=problem.source)


def _changed(new, old):
    """(field, new value) for every dataclass field of a module that differs."""
    for f in dataclasses.fields(new):
        if f.metadata.get("static", False):
            continue
        a, b = getattr(new, f.name), getattr(old, f.name)
        if not bool(eqx.tree_equal(a, b)):
            yield f.name, a


def _encode(value, before):
    """A flow value as TOML data: numbers, a track table, a window table."""
    if isinstance(value, Track):
        out = {"times": _encode(value.times, None), "values": _encode(value.values, None)}
        had = isinstance(before, dict) and "interpolation" in before
        if had or value.interpolation != "linear":
            out["interpolation"] = value.interpolation
        return out
    if isinstance(value, Window):
        return {"region": _encode(value.region, None), "falloff": _data(value.falloff)}
    if isinstance(value, AbstractRegion):
        kind = next(k for k, cls in REGION_KINDS.items() if isinstance(value, cls))
        args = {k: _encode(getattr(value, k), None) for k in _signature(type(value))}
        return {kind: args}
    if value is None:
        raise ValueError("with_solution: a value became None")
    return _data(value)


def _data(value):
    """Numbers as TOML data (floats, nested lists); a float32 value as its shortest decimal,
    which reads back to the same float32."""
    arr = np.asarray(value)
    if arr.dtype == np.float32:
        return np.vectorize(lambda x: float(str(np.float32(x))), otypes=[np.float64])(arr).tolist()
    return np.asarray(arr, dtype=np.float64).tolist()


# ---- a scene built in Python into a spec --------------------------------------------


def to_spec(scene: Scene, targets=(), free=None, settings=None, *, holdout=None,
            recipes: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """The spec (plain TOML data, what :func:`from_spec` reads) of a scene built in Python.

    Arguments:
        scene: the :class:`~aerodiff.Scene`. Flow groups, the ground and gravity are written
            explicitly; Particles groups as their positions, velocities, mass and drag (or
            their recipe, if ``recipes`` has one); Leaves groups as their recipe.
        targets: Keyframe, Path, Capture or Avoid targets (or one target).
        free: the free parameters, either in scene-file form, a dict ``{"names": [...],
            "bounds": {name: (lo, hi)}, "ties": [[...], ...], "scale": {...}}`` (None, inf or
            -inf for an open side; what was passed to :func:`~aerodiff.design.free.free`),
            or a :class:`~aerodiff.design.free.FreeParameters` (its bounds and scales are
            recovered from its reparametrisation, in its float precision); None for none.
        settings: the ``[solve]`` table (t1 and dt in s required): a dict, a
            :class:`SolveSettings`, or any object with ``t1``, ``dt`` (and ``substeps``),
            such as :class:`aerodiff.scenes.Settings`.
        holdout: held-out bodies, ``{group: body}`` for groups of ``scene`` (a whole
            ``bodies`` dict is fine: groups equal to the scene's are not written).
        recipes: ``{group: scene-file table}`` of random body groups, e.g. ``{"leaves":
            {"kind": "leaves", "n": 100, "seed": 0, "region": Box(...), "flat": True}}``
            (regions may be region objects); ``"holdout.<group>"`` for a held-out group.

    Returns:
        The spec dict; ``from_spec(spec)`` reads back to ``scene``, ``targets``, ``free``
        and ``holdout`` exactly (checked here).

    Raises:
        ValueError: naming the group or field that cannot be written or does not read back
            (e.g. a Leaves group without a recipe, a recipe that draws other leaves).
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"to_spec: scene must be an aerodiff.Scene, got {type(scene).__name__}")
    if isinstance(targets, AbstractTarget):
        targets = [targets]
    targets = list(targets)
    recipes = dict(recipes or {})
    spec: dict[str, Any] = {}
    default_gravity = inspect.signature(Scene).parameters["gravity"].default
    if not np.array_equal(np.asarray(scene.gravity, np.float64),
                          np.asarray(np.asarray(default_gravity, np.float32), np.float64)):
        spec["gravity"] = _encode(scene.gravity, None)
    spec["flow"] = {name: _flow_table(name, group)
                    for name, group in scene.flow.groups.items()}
    spec["bodies"] = {name: _body_table(f"bodies.{name}", body, recipes.get(name))
                      for name, body in scene.bodies.items()}
    if scene.ground is not None:
        spec["ground"] = _ground_table(scene.ground)
    if targets:
        spec["targets"] = [_target_table(k, t) for k, t in enumerate(targets)]
    if free is not None:
        spec["free"] = _free_table(scene, free)
    spec["solve"] = _solve_table(settings)
    if holdout is not None:
        spec["holdout"] = _holdout_table(scene, spec["bodies"], holdout, recipes)
    spec = _plain(spec)

    try:
        built = from_spec(spec, source="to_spec")
    except SceneFileError as e:
        raise ValueError(f"to_spec: the spec does not read back: {e}") from None
    where = _difference(built.scene, scene)
    if where:
        raise ValueError(f"to_spec: {where} does not read back equal from the spec"
                         + _recipe_hint(where, recipes))
    for k, (a, b) in enumerate(zip(built.targets, targets, strict=True)):
        if not bool(eqx.tree_equal(a, b)):
            raise ValueError(f"to_spec: targets[{k}] ({b.label}) does not read back equal")
    if free is not None and not isinstance(free, Mapping):
        if not bool(eqx.tree_equal(built.free, free)):
            raise ValueError(f"to_spec: free ({', '.join(free.names)}) does not read back "
                             "equal; pass it in scene-file form, {'names': ..., 'bounds': ...}")
    if holdout is not None:
        for name, body in holdout.items():
            if not bool(eqx.tree_equal(built.holdout[name], body)):
                raise ValueError(f"to_spec: holdout.{name} does not read back equal"
                                 + _recipe_hint(f"holdout.{name}", recipes))
    return spec


def _recipe_hint(where: str, recipes) -> str:
    parts = where.split(".")
    key = "holdout." + parts[1] if parts[0] == "holdout" else parts[1] if len(parts) > 1 else ""
    if parts[0] in ("bodies", "holdout") and (key in recipes or parts[1] in recipes):
        return f": its recipe (recipes[{key!r}]) draws other bodies"
    return ""


def _difference(a: Scene, b: Scene) -> str | None:
    """The first part (``flow.wind.velocity``, ``bodies.leaves``, ...) where two scenes
    differ, or None."""
    if set(a.flow.groups) != set(b.flow.groups):
        return "flow"
    for name, group in b.flow.groups.items():
        other = a.flow.groups[name]
        if type(other) is not type(group):
            return f"flow.{name}"
        for f in dataclasses.fields(group):
            if not bool(eqx.tree_equal(getattr(other, f.name), getattr(group, f.name))):
                return f"flow.{name}.{f.name}"
    if set(a.bodies) != set(b.bodies):
        return "bodies"
    for name, body in b.bodies.items():
        if not bool(eqx.tree_equal(a.bodies[name], body)):
            return f"bodies.{name}"
    if not bool(eqx.tree_equal(a.ground, b.ground)):
        return "ground"
    if not bool(eqx.tree_equal(a, b)):
        return "gravity"
    return None


def _flow_table(name: str, group) -> dict[str, Any]:
    cls = type(group)
    if FLOW_KINDS.get(cls.__name__) is not cls:
        raise ValueError(f"to_spec: flow.{name} is a {cls.__name__}, which a scene file "
                         f"cannot hold; the kinds are: {', '.join(FLOW_KINDS)}")
    table: dict[str, Any] = {"kind": cls.__name__}
    for key, param in _signature(cls).items():
        value = getattr(group, key)
        if value is None:  # axis None: the fixed vertical; no window
            continue
        if key == "profile":
            if value != param.default:
                table[key] = value
        else:
            table[key] = _encode(value, None)
    return table


def _body_table(where: str, body, recipe) -> dict[str, Any]:
    if recipe is not None:
        if not isinstance(recipe, Mapping):
            raise ValueError(f"to_spec: recipes for {where} must be a scene-file table "
                             f"(dict), got {type(recipe).__name__}")
        kind = "leaves" if isinstance(body, Leaves) else "particles"
        table = {"kind": kind, **recipe}
        return {k: _encode(v, None) if isinstance(v, AbstractRegion) else v
                for k, v in table.items()}
    if isinstance(body, Particles):
        return {"kind": "particles",
                **{k: _encode(getattr(body, k), None)
                   for k in ("positions", "velocities", "mass", "drag")}}
    if isinstance(body, Leaves):
        raise ValueError(
            f"to_spec: {where} is a Leaves group without a recipe: a scene file stores leaves "
            f"as the arguments of Leaves.random; pass recipes={{{where.split('.', 1)[1]!r}: "
            '{"kind": "leaves", "n": ..., "seed": ..., "region": ..., ...}}')
    raise ValueError(f"to_spec: {where} is a {type(body).__name__}, which a scene file "
                     "cannot hold (leaves and particles only)")


def _ground_table(ground: Ground) -> dict[str, float]:
    default = Ground()
    table = {"height": _data(ground.height)}
    for f in dataclasses.fields(ground):
        v = _data(getattr(ground, f.name))
        if f.name != "height" and v != _data(getattr(default, f.name)):
            table[f.name] = v
    return table


def _target_table(k: int, target) -> dict[str, Any]:
    kind = next((name for name, cls in TARGET_KINDS.items() if type(target) is cls), None)
    if kind is None:
        raise ValueError(f"to_spec: targets[{k}] is a {type(target).__name__}, which a scene "
                         f"file cannot hold; the kinds are: {', '.join(TARGET_KINDS)}")
    table: dict[str, Any] = {"kind": kind}
    for key, param in _signature(type(target)).items():
        value = getattr(target, key)
        if value is None or (param.default is not inspect.Parameter.empty
                             and isinstance(value, bool | int | float | str)
                             and value == param.default):
            continue
        if isinstance(value, AbstractRegion):
            table[key] = _encode(value, None)
        elif key == "indices":
            table[key] = [int(i) for i in value]
        elif isinstance(value, bool | str):
            table[key] = value
        elif isinstance(value, int | float):
            table[key] = float(value)
        else:
            table[key] = _encode(value, None)
    return table


def _side(value, open_side: float):
    """A bound side as TOML data: inf for an open side, a number when all equal."""
    if value is None:
        return open_side
    arr = np.asarray(value)
    if arr.size and np.all(arr == arr.flat[0]):
        return _data(arr.flat[0])
    return _data(arr)


def _free_table(scene: Scene, fp) -> dict[str, Any]:
    if isinstance(fp, Mapping):
        unknown = sorted(set(fp) - {"names", "bounds", "ties", "scale"})
        if unknown or "names" not in fp:
            raise ValueError(f"to_spec: free must have the keys names (and bounds, ties, "
                             f"scale), got {sorted(fp)}")
        table: dict[str, Any] = {"names": list(fp["names"])}
        if fp.get("bounds"):
            table["bounds"] = {
                name: [_side(pair[0], -math.inf), _side(pair[1], math.inf)]
                for name, pair in fp["bounds"].items()}
        if fp.get("ties"):
            table["ties"] = [list(t) for t in fp["ties"]]
        if fp.get("scale"):
            table["scale"] = {name: _side(s, 1.0) for name, s in fp["scale"].items()}
        return table
    if not isinstance(fp, FreeParameters):
        raise TypeError(f"to_spec: free must be a FreeParameters or a dict in scene-file "
                        f"form, got {type(fp).__name__}")
    table = {"names": list(fp.names)}
    bounds = {}
    for name, p in zip(fp.names, fp.params, strict=True):
        if p.lo is not None or p.hi is not None:
            bounds[name] = [_side(p.lo, -math.inf), _side(p.hi, math.inf)]
    if bounds:
        table["bounds"] = bounds
    ties = [list(t) for t in fp.tied if len(t) > 1]
    if ties:
        table["ties"] = ties
    # a scale is written only where the automatic one differs
    def side(s):
        return None if isinstance(s, float) and math.isinf(s) else s

    auto = free(scene, *fp.names, ties=ties,
                bounds={k: (side(lo), side(hi)) for k, (lo, hi) in bounds.items()} or None)
    scale = {name: _side(p.scale, 1.0)
             for name, p, q in zip(fp.names, fp.params, auto.params, strict=True)
             if not bool(eqx.tree_equal(p.scale, q.scale))}
    if scale:
        table["scale"] = scale
    return table


def _solve_table(settings) -> dict[str, Any]:
    if settings is None:
        raise ValueError("to_spec: settings is required: the [solve] table needs t1 and dt "
                         "(s), e.g. {'t1': 4.0, 'dt': 1 / 240}")
    if isinstance(settings, Mapping):
        return dict(settings)
    if isinstance(settings, SolveSettings):
        table = {}
        for f in dataclasses.fields(SolveSettings):
            v = getattr(settings, f.name)
            if f.name in ("t1", "dt") or v != f.default:
                table[f.name] = list(v) if isinstance(v, tuple) else v
        return table
    if not (hasattr(settings, "t1") and hasattr(settings, "dt")):
        raise TypeError(f"to_spec: settings must be a dict, a SolveSettings or have t1 and dt, "
                        f"got {type(settings).__name__}")
    table = {"t1": float(settings.t1), "dt": float(settings.dt)}
    if getattr(settings, "substeps", 1) != 1:
        table["substeps"] = int(settings.substeps)
    return table


def _holdout_table(scene: Scene, bodies_spec: dict, holdout, recipes) -> dict[str, Any]:
    if not isinstance(holdout, Mapping):
        raise TypeError(f"to_spec: holdout must be a dict of body groups, got "
                        f"{type(holdout).__name__}")
    out = {}
    for name, body in holdout.items():
        if name not in scene.bodies:
            raise ValueError(f"to_spec: holdout.{name}: not a body group of the scene "
                             f"({', '.join(sorted(scene.bodies))})")
        if bool(eqx.tree_equal(body, scene.bodies[name])):
            continue
        table = _body_table(f"holdout.{name}", body, recipes.get(f"holdout.{name}"))
        base = bodies_spec[name]
        out[name] = {k: v for k, v in _plain(table).items() if _plain(base).get(k) != v}
        if "positions" in out[name]:  # new positions drop the base's velocities
            out[name].update({k: table[k] for k in ("velocities",) if k in table})
    return out


# ---- writing --------------------------------------------------------------------------

_HEADER = "# aerodiff scene file (aerodiff.io): the scene, targets, free parameters, solve\n"
_LINE = 100  # longest line the writer makes where it can


def save(problem: Problem | Mapping[str, Any], path: str | Path) -> Path:
    """Write ``problem`` (a :class:`Problem`, or a spec dict, checked first) to ``path`` as
    TOML; returns the path. The file reads back to an equal problem."""
    path = Path(path)
    path.write_text(dumps(problem, source=str(path)), encoding="utf-8")
    return path


def dumps(problem: Problem | Mapping[str, Any], *, source: str = "<spec>") -> str:
    """The scene file's text (TOML) of ``problem`` (a Problem or a spec dict)."""
    if isinstance(problem, Problem):
        spec = problem.spec
    else:
        spec = from_spec(problem, source=source).spec  # refuse what would not load
    text = _HEADER + _toml(spec)
    try:
        exact = tomllib.loads(text) == spec
    except tomllib.TOMLDecodeError:
        exact = False
    if not exact:  # the readable layout failed on something unusual: tomli-w's is exact
        import tomli_w

        text = _HEADER + tomli_w.dumps(spec)
    return text


def _toml(spec: dict) -> str:
    """TOML text: a header table per flow/body group, short arrays and small inline tables
    (regions, tracks, windows) on one line."""
    out: list[str] = []
    _emit(out, spec, [])
    return "\n".join(out).lstrip("\n") + "\n"


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _header_table(path: list[str], value: dict, line: str) -> bool:
    """Whether a dict at ``path`` is written as its own [table] rather than inline."""
    depth = len(path)
    if depth == 1 or (depth == 2 and path[0] in ("flow", "bodies", "holdout")):
        return True
    return len(line) > _LINE


def _emit(out: list[str], table: dict, path: list[str], array: bool = False) -> None:
    literals, tables = [], []  # tables: (key, table, in an array of tables), in file order
    for k, v in table.items():
        if isinstance(v, dict):
            line = f"{_key(k)} = {_inline(v)}"
            if _header_table([*path, k], v, line):
                tables.append((k, v, False))
            else:
                literals.append(line)
        elif _is_table_array(v):
            tables += [(k, x, True) for x in v]
        else:
            literals.append(f"{_key(k)} = {_literal(v, len(_key(k)) + 3)}")
    name = ".".join(_key(p) for p in path)
    if array:
        out += ["", f"[[{name}]]"]
    elif path and (literals or not tables):
        out += ["", f"[{name}]"]
    out += literals
    for k, v, in_array in tables:
        _emit(out, v, [*path, k], array=in_array)


def _scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # shortest exact form; inf, -inf, nan are TOML too
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    raise TypeError(f"not TOML data: {v!r}")


def _inline(v) -> str:
    if isinstance(v, dict):
        if not v:
            return "{}"
        return "{ " + ", ".join(f"{_key(k)} = {_inline(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_inline(x) for x in v) + "]"
    return _scalar(v)


def _literal(v, indent: int) -> str:
    """A value after ``key = ``: one line if it fits, else one row (or ten numbers) a line."""
    one = _inline(v)
    if not isinstance(v, list) or indent + len(one) <= _LINE or not v:
        return one
    if all(isinstance(x, list | str) for x in v):
        rows = [_inline(x) for x in v]
    else:
        rows = [", ".join(_inline(x) for x in v[i:i + 10]) for i in range(0, len(v), 10)]
    return "[\n" + "".join(f"    {row},\n" for row in rows) + "]"
