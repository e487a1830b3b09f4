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
``save(load(p))`` reads back to an equal problem. Bad input raises :class:`SceneFileError`
(a ValueError) naming the file, the table and the key.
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
from .design.free import FreeParameters, free
from .design.targets import AbstractTarget, Avoid, Capture, Keyframe
from .design.targets import Path as PathTarget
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
from .flow.tracks import Track
from .flow.window import Window
from .geometry import AbstractRegion, Box, Cylinder, Disk, Point, Sphere
from .scene import Scene

__all__ = ["Problem", "SceneFileError", "SolveSettings", "dumps", "from_spec", "load",
           "loads", "save", "with_solution"]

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
        checkpoint: the simulator's gradient checkpointing.
        ensemble: extra seeds: the design is optimised over the bodies redrawn from each.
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
    checkpoint: str = "nested"
    patience: int = 8
    ensemble: tuple[int, ...] = ()

    def solve_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`~aerodiff.design.solve.solve` (all but ensemble)."""
        out = dataclasses.asdict(self)
        del out["ensemble"]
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

    def solve(self, **options):
        """:func:`~aerodiff.design.solve.solve` this problem; ``options`` override the
        ``[solve]`` settings (e.g. ``max_steps=5, verbose=False``). Returns a DesignResult."""
        from .design.solve import solve

        if not self.targets:
            raise SceneFileError(f"{self.source}: there are no [[targets]] to solve for")
        if self.free is None:
            raise SceneFileError(
                f"{self.source}: there is no [free] table: name the free parameters, "
                'e.g. [free] names = ["flow.wind.velocity"]')
        kwargs = self.settings.solve_kwargs() | {"ensemble": self.ensemble,
                                                 "holdout": self.holdout} | options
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
    from .design.solve import _SOLVERS  # the solver names solve() knows

    if not isinstance(table, dict):
        raise SceneFileError(f"{at.source}: solve: expected a table [solve], got "
                             f"{_show(table)}")
    fields = [f.name for f in dataclasses.fields(SolveSettings)]
    _check_keys(at, table, fields, required=("t1", "dt"), what="[solve]")
    v = dict(table)
    out: dict[str, Any] = {}
    for k in ("t1", "dt", "rtol", "atol", "frame_rate"):
        if k in v:
            out[k] = _number(at, k, v[k], positive=True)
    if "regularisation" in v:
        out["regularisation"] = _number(at, "regularisation", v["regularisation"], minimum=0.0)
    for k in ("substeps", "max_steps", "patience"):
        if k in v:
            out[k] = _integer(at, k, v[k], minimum=1)
    if "solver" in v:
        out["solver"] = _string(at, "solver", v["solver"], sorted(_SOLVERS))
    if "jac" in v:
        out["jac"] = _string(at, "jac", v["jac"], ("auto", "fwd", "bwd"))
    if "checkpoint" in v:
        out["checkpoint"] = _string(at, "checkpoint", v["checkpoint"], ("nested", "step", "none"))
    if "ensemble" in v:
        seeds = v["ensemble"]
        if not isinstance(seeds, list):
            raise at.error("ensemble", f"expected a list of seeds, got {_show(seeds)}")
        out["ensemble"] = tuple(_integer(at, "ensemble", s, minimum=0) for s in seeds)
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
            spec["ground"][field] = float(np.asarray(value))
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
        return {"region": _encode(value.region, None), "falloff": float(value.falloff)}
    if isinstance(value, AbstractRegion):
        kind = next(k for k, cls in REGION_KINDS.items() if isinstance(value, cls))
        args = {k: _encode(getattr(value, k), None) for k in _signature(type(value))}
        return {kind: args}
    if value is None:
        raise ValueError("with_solution: a value became None")
    return np.asarray(value, dtype=np.float64).tolist()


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
    if all(isinstance(x, list) for x in v):
        rows = [_inline(x) for x in v]
    else:
        rows = [", ".join(_inline(x) for x in v[i:i + 10]) for i in range(0, len(v), 10)]
    return "[\n" + "".join(f"    {row},\n" for row in rows) + "]"
