"""Reading scene files: TOML text or its plain data into a :class:`~aerodiff.io.Problem`."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np

from .._problem import Problem, SceneFileError, Settings
from ..body.base import AbstractBody
from ..body.contact import Ground
from ..body.leaves import Leaves
from ..body.particles import Particles
from ..design import SOLVERS, AbstractTarget, FreeParameters, free
from ..flow.field import Flow
from ..flow.primitives import AbstractPrimitive
from ..obstacles import AbstractObstacle, Contact
from ..rigs import Rig
from ..scene import Scene
from ._encode import plain_data
from ._schema import (
    BODY_KINDS,
    FLOW_KINDS,
    FLOW_WHAT,
    LEAF_ARRAYS,
    LEAF_KEYS,
    LEAF_NUMBERS,
    LEAF_PAIRS,
    OBSTACLE_KINDS,
    OBSTACLE_WHAT,
    PARTICLE_KEYS,
    RANDOM_KEYS,
    TARGET_KINDS,
    TOP_LEVEL,
    required_keys,
    signature_of,
)
from ._values import (
    Where,
    as_table,
    check_keys,
    read_boolean,
    read_integer,
    read_kind,
    read_number,
    read_numbers,
    read_region,
    read_string,
    read_value,
    read_window,
    show,
    wrapped_error,
)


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
        raise SceneFileError(f"{source}: a scene spec must be a table (dict), got {show(spec)}")
    data: dict[str, Any] = plain_data(spec)
    root = Where(source, "")
    check_keys(root, data, TOP_LEVEL, required=("bodies", "solve"), what="a scene file")
    settings = _solve_settings(Where(source, "[solve]"), data["solve"])
    bodies_spec = as_table(root, "bodies", data["bodies"])
    scene = _scene(root, data, bodies_spec)
    targets = _targets(root, data.get("targets", []), scene, settings)
    free_params = None
    if "free" in data:
        free_params = _free(Where(source, "[free]"), data["free"], scene)
    holdout = None
    if "holdout" in data:
        holdout = _holdout(source, as_table(root, "holdout", data["holdout"]), bodies_spec,
                           scene.bodies)
    ensemble = tuple(_reseeded(source, bodies_spec, scene.bodies, seed)
                     for seed in settings.ensemble)
    return Problem(scene=scene, targets=targets, free=free_params, settings=settings,
                   holdout=holdout, ensemble=ensemble, spec=data, source=source)


def _scene(root: Where, spec: dict[str, Any], bodies_spec: dict) -> Scene:
    """The scene of a spec: ``[flow]``, ``[bodies]``, ``[ground]``, ``[obstacles]`` and
    ``gravity``."""
    source = root.source
    flow_spec = as_table(root, "flow", spec.get("flow", {}))
    groups = {name: _flow_group(source, name, table) for name, table in flow_spec.items()}
    try:
        flow = Flow(groups)
    except (ValueError, TypeError) as e:
        raise SceneFileError(f"{source}: [flow]: {e}") from None
    if not bodies_spec:
        raise root.error("bodies", "needs at least one body group, e.g. [bodies.leaves]")
    bodies = {name: _body(source, f"bodies.{name}", table)
              for name, table in bodies_spec.items()}
    ground = None
    if "ground" in spec:
        ground = _ground(Where(source, "[ground]"), spec["ground"])
    obstacles_spec = as_table(root, "obstacles", spec.get("obstacles", {}))
    obstacles = {name: _obstacle(source, name, table) for name, table in obstacles_spec.items()}
    rigs_spec = as_table(root, "rigs", spec.get("rigs", {}))
    rigs = {name: _rig(source, name, table) for name, table in rigs_spec.items()}
    births_at = Where(source, "[births]")
    births_spec = as_table(root, "births", spec.get("births", {}))
    births = {}
    for name, times in births_spec.items():
        if name not in bodies:
            raise births_at.error(name, f"not a body group; the groups are {sorted(bodies)}")
        births[name] = read_numbers(births_at, name, times,
                                    "a birth time in s per body (or one for all)")
    kwargs = {}
    if "gravity" in spec:
        kwargs["gravity"] = read_numbers(root, "gravity", spec["gravity"], "an [x, y, z] vector")
    if "description" in spec:
        read_string(root, "description", spec["description"])
    try:
        return Scene(flow, bodies, ground=ground, obstacles=obstacles, rigs=rigs,
                     births=births, **kwargs)
    except (ValueError, TypeError) as e:
        raise wrapped_error(root, e, "Scene", ("gravity",)) from None


def _rig(source: str, name: str, table) -> Rig:
    """``[rigs.NAME]``: ``position`` (an [x, y, z] point or a track table of them),
    ``heading`` (rad, a number or a track table) and ``carries`` (dotted names)."""
    at = Where(source, f"[rigs.{name}]")
    table = as_table(Where(source, "[rigs]"), name, table)
    check_keys(at, table, ("position", "heading", "carries"), what="a rig")
    kwargs: dict[str, Any] = {}
    if "position" in table:
        kwargs["position"] = read_value(at, "position", table["position"], "an [x, y, z] point")
    if "heading" in table:
        kwargs["heading"] = read_value(at, "heading", table["heading"], "an angle in rad")
    if "carries" in table:
        carries = table["carries"]
        if not isinstance(carries, list):
            raise at.error("carries", f"expected a list of dotted names, got {show(carries)}")
        kwargs["carries"] = tuple(read_string(at, "carries", c) for c in carries)
    try:
        return Rig(**kwargs)
    except (ValueError, TypeError) as e:
        raise wrapped_error(at, e, "Rig", ("position", "heading", "carries")) from None


def _targets(root: Where, tables, scene: Scene,
             settings: Settings) -> tuple[AbstractTarget, ...]:
    """The ``[[targets]]``, checked against the scene; every ``[solve] goals`` name one."""
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise root.error("targets", "expected an array of tables ([[targets]] ...), got "
                         + show(tables))
    targets = tuple(_target(Where(root.source, f"[[targets]] #{i}"), table, scene, settings.t1)
                    for i, table in enumerate(tables, 1))
    names = [t.name for t in targets]
    for goal in settings.goals:
        if goal not in names:
            raise Where(root.source, "[solve]").error(
                "goals", f"no target named {goal!r}; the targets' names are "
                f"{[n for n in names if n]} (a goal target needs a name key)")
    return targets


def _kinded_table(source: str, name: str, table) -> Where:
    """Where the table ``[name]`` is read, once it is a table (it names its kind)."""
    if not isinstance(table, dict):
        raise SceneFileError(f"{source}: {name}: expected a table [{name}] with a kind, "
                             f"got {show(table)}")
    return Where(source, f"[{name}]")


def _flow_group(source: str, name: str, table) -> AbstractPrimitive:
    at = _kinded_table(source, f"flow.{name}", table)
    kind = read_kind(at, table, FLOW_KINDS, "flow primitive")
    cls = FLOW_KINDS[kind]
    params = signature_of(cls)
    check_keys(at, table, ("kind", *params), required=required_keys(params), what=kind)
    kwargs = {}
    for key, value in table.items():
        if key == "kind":
            continue
        if key == "profile":
            kwargs[key] = read_string(at, key, value)
        elif key == "window":
            kwargs[key] = read_window(at, key, value)
        else:
            kwargs[key] = read_value(at, key, value, FLOW_WHAT.get(key, "numbers"))
    try:
        group = cls(**kwargs)
        group.validate(f"flow.{name}")
    except (ValueError, TypeError) as e:
        raise wrapped_error(at, e, kind, params) from None
    return group


def _body(source: str, table_name: str, table) -> AbstractBody:
    at = _kinded_table(source, table_name, table)
    kind = read_kind(at, table, BODY_KINDS, "body group")
    if kind == "leaves":
        return _leaves(at, table)
    return _particles(at, table)


def _seed_key(at: Where, table):
    seed = read_integer(at, "seed", table.get("seed", 0), minimum=0)
    return jax.random.key(seed)


def _leaves(at: Where, table) -> Leaves:
    check_keys(at, table, LEAF_KEYS, required=("n", "region"), what="leaves")
    n = read_integer(at, "n", table["n"], minimum=1)
    region = read_region(at, "region", table["region"])
    key = _seed_key(at, table)
    kwargs: dict[str, Any] = {}
    for k, v in table.items():
        if k in LEAF_PAIRS:
            pair = read_numbers(at, k, v, "a [low, high] pair")
            if pair.shape != (2,) or pair[0] > pair[1]:
                raise at.error(k, f"expected a [low, high] pair with low <= high, got {show(v)}")
            kwargs[k] = (float(pair[0]), float(pair[1]))
        elif k in LEAF_NUMBERS:
            kwargs[k] = read_number(at, k, v, minimum=0.0)
        elif k in LEAF_ARRAYS:
            kwargs[k] = read_numbers(at, k, v, "a number or a list of numbers per leaf")
        elif k == "flat":
            kwargs[k] = read_boolean(at, k, v)
        elif k == "normal_force":
            kwargs[k] = read_string(at, k, v, ("paper", "plate"))
    try:
        return Leaves.random(n=n, key=key, region=region, **kwargs)
    except (ValueError, TypeError) as e:
        raise wrapped_error(at, e, "Leaves", LEAF_KEYS) from None


def _particles(at: Where, table) -> Particles:
    check_keys(at, table, PARTICLE_KEYS, what="particles")
    if "positions" in table:
        for k in RANDOM_KEYS:
            if k in table:
                raise at.error(k, "not allowed with explicit positions: give either "
                               "positions or n, seed and region")
        positions = read_numbers(at, "positions", table["positions"],
                             "a list of N [x, y, z] positions")
    else:
        for k in ("n", "region"):
            if k not in table:
                raise at.error(k, "missing: give n and region (and seed) to place the "
                               "particles at random, or positions = [[x, y, z], ...]")
        n = read_integer(at, "n", table["n"], minimum=1)
        region = read_region(at, "region", table["region"])
        try:
            positions = np.asarray(region.sample(_seed_key(at, table), n), np.float64)
        except TypeError as e:
            raise at.error("region", str(e)) from None
    kwargs = {}
    for k, what in (("velocities", "a list of N [x, y, z] velocities"),
                    ("mass", "a number or a list of N numbers"),
                    ("drag", "a number or a list of N numbers")):
        if k in table:
            kwargs[k] = read_numbers(at, k, table[k], what)
    try:
        return Particles(positions, **kwargs)
    except (ValueError, TypeError) as e:
        raise wrapped_error(at, e, "Particles", PARTICLE_KEYS) from None


def _ground(at: Where, table) -> Ground:
    if not isinstance(table, dict):
        raise SceneFileError(f"{at.source}: ground: expected a table [ground], got "
                             f"{show(table)}")
    params = signature_of(Ground)
    check_keys(at, table, params, what="the ground")
    kwargs: dict[str, Any] = {k: read_boolean(at, k, v) if k == "deflect"
                              else read_number(at, k, v) for k, v in table.items()}
    try:
        return Ground(**kwargs)
    except (ValueError, TypeError) as e:
        raise wrapped_error(at, e, "Ground", params) from None


def _obstacle(source: str, name: str, table) -> AbstractObstacle:
    """``[obstacles.NAME]``: its ``kind`` (plane, sphere, box, cylinder, bin, mesh), the
    class's arguments (a position may be a track table) and an optional ``contact`` table
    of :class:`Contact`'s."""
    at = _kinded_table(source, f"obstacles.{name}", table)
    kind = read_kind(at, table, OBSTACLE_KINDS, "obstacle")
    cls = OBSTACLE_KINDS[kind]
    params = signature_of(cls)
    check_keys(at, table, ("kind", *params), required=required_keys(params),
               what=f"a {kind} obstacle")
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key == "kind":
            continue
        if key == "contact":
            contact = as_table(at, key, value)
            contact_params = signature_of(Contact)
            check_keys(at, contact, contact_params, what="a contact", prefix=key)
            try:
                kwargs[key] = Contact(**{k: read_number(at, f"{key}.{k}", v)
                                         for k, v in contact.items()})
            except (ValueError, TypeError) as e:
                raise wrapped_error(at, e, "Contact", contact_params, key) from None
        elif key in ("closed", "deflect", "capped"):
            kwargs[key] = read_boolean(at, key, value)
        elif key == "panel_size":
            kwargs[key] = read_number(at, key, value)
        elif key == "shape":
            kwargs[key] = read_string(at, key, value, ("round", "square"))
        elif key == "faces":
            faces = read_numbers(at, key, value, "a list of F [i, j, k] vertex indices")
            if not np.array_equal(faces, np.round(faces)):
                raise at.error(key, f"expected integer vertex indices, got {show(value)}")
            kwargs[key] = faces.astype(np.int64)
        elif key in ("centre", "point"):  # a position: numbers or a track table
            kwargs[key] = read_value(at, key, value, OBSTACLE_WHAT[key])
        else:
            kwargs[key] = read_numbers(at, key, value, OBSTACLE_WHAT.get(key, "a number"))
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as e:
        raise wrapped_error(at, e, cls.__name__, params) from None


def _positive(at: Where, key: str, v) -> float:
    return read_number(at, key, v, positive=True)


def _count(at: Where, key: str, v) -> int:
    return read_integer(at, key, v, minimum=1)


def _choice(*choices: str):
    def read(at: Where, key: str, v) -> str:
        return read_string(at, key, v, choices)

    return read


def _seeds(at: Where, key: str, seeds) -> tuple[int, ...]:
    if not isinstance(seeds, list):
        raise at.error(key, f"expected a list of seeds, got {show(seeds)}")
    return tuple(read_integer(at, key, s, minimum=0) for s in seeds)


def _goal_names(at: Where, key: str, goals) -> tuple[str, ...]:
    if not isinstance(goals, list) or not all(isinstance(g, str) for g in goals):
        raise at.error(key, f'expected a list of target names (their "name" keys), '
                       f"got {show(goals)}")
    return tuple(goals)


def _fraction(at: Where, key: str, v) -> float:
    fraction = read_number(at, key, v, positive=True)
    if fraction > 1:
        raise at.error(key, f"expected a fraction in (0, 1], got {fraction:g}")
    return fraction


# how each [solve] key is read (its Settings field)
_SOLVE_KEYS = {
    "t1": _positive, "dt": _positive, "rtol": _positive, "atol": _positive,
    "frame_rate": _positive, "shadow_rate": _positive,
    "regularisation": lambda at, key, v: read_number(at, key, v, minimum=0.0),
    "save_every": _count, "substeps": _count, "max_steps": _count, "patience": _count,
    "polish": lambda at, key, v: read_integer(at, key, v, minimum=0),
    "solver": _choice(*sorted(SOLVERS)),
    "jac": _choice("auto", "fwd", "bwd"),
    "gradients": _choice("exact", "shadow"),
    "checkpoint": _choice("nested", "step", "none"),
    "ensemble": _seeds,
    "goals": _goal_names,
    "goal_fraction": _fraction,
}
assert set(_SOLVE_KEYS) == {f.name for f in dataclasses.fields(Settings)}


def _solve_settings(at: Where, table) -> Settings:
    if not isinstance(table, dict):
        raise SceneFileError(f"{at.source}: solve: expected a table [solve], got "
                             f"{show(table)}")
    check_keys(at, table, list(_SOLVE_KEYS), required=("t1", "dt"), what="[solve]")
    settings = Settings(**{k: _SOLVE_KEYS[k](at, k, v) for k, v in table.items()})
    t1, dt = settings.t1, settings.dt
    n_steps = round(t1 / dt)
    if n_steps < 1 or abs(n_steps * dt - t1) > 1e-6 * max(1.0, t1):
        raise at.error("dt", f"t1 = {t1:g} s is not a whole number of steps "
                       f"dt = {dt:g} s (t1 / dt = {t1 / dt:.6g})")
    if n_steps % settings.save_every:
        raise at.error("save_every", f"must divide the {n_steps} steps of t1 / dt, "
                       f"got {settings.save_every}")
    return settings


def _obstacle_region(at: Where, key: str, v: str, scene: Scene) -> AbstractObstacle:
    """A target's region given as ``"obstacles.NAME"``: that obstacle of the scene."""
    prefix, _, name = v.partition(".")
    if prefix != "obstacles" or name not in scene.obstacles:
        have = ", ".join(f"obstacles.{n}" for n in scene.obstacles) or "none"
        raise at.error(key, f"a region given by name must be one of the scene's obstacles "
                       f"(\"obstacles.NAME\"; the scene has: {have}), got {v!r}")
    return scene.obstacles[name]


def _target(at: Where, table, scene: Scene, t1: float) -> AbstractTarget:
    kind = read_kind(at, table, TARGET_KINDS, "target")
    cls = TARGET_KINDS[kind]
    params = signature_of(cls)
    check_keys(at, table, ("kind", *params), required=required_keys(params), what=f"a {kind}")
    kwargs: dict[str, Any] = {}
    for key, v in table.items():
        if key == "kind":
            continue
        default = params[key].default
        if key == "bodies":
            kwargs[key] = read_string(at, key, v, sorted(scene.bodies))
        elif key == "region" and isinstance(v, str):
            kwargs[key] = _obstacle_region(at, key, v, scene)
        elif key == "region":
            kwargs[key] = read_region(at, key, v)
        elif key == "name":
            kwargs[key] = read_string(at, key, v)
        elif key == "rig":
            kwargs[key] = read_string(at, key, v, sorted(scene.rigs))
        elif key == "indices":
            if not isinstance(v, list) or not v:
                raise at.error(key, f"expected a non-empty list of body indices, got {show(v)}")
            kwargs[key] = tuple(read_integer(at, key, i, minimum=0) for i in v)
        elif key == "points":
            kwargs[key] = read_numbers(at, key, v, "a list of P [x, y, z] points")
        elif key == "times":
            kwargs[key] = read_numbers(at, key, v, "a list of P times in s")
        elif key == "normal":
            kwargs[key] = read_numbers(at, key, v, "an [x, y, z] direction")
        elif key == "velocity":
            kwargs[key] = read_numbers(at, key, v, "an [x, y, z] velocity in m/s")
        elif isinstance(default, bool):
            kwargs[key] = read_boolean(at, key, v)
        elif isinstance(default, str):
            kwargs[key] = read_string(at, key, v)
        else:  # time, by, weight, tolerance, margin, softness, ...
            kwargs[key] = read_number(at, key, v)
    if kind == "land" and "ground_height" not in kwargs and scene.ground is not None:
        kwargs["ground_height"] = float(scene.ground.height)  # landing on the scene's ground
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


def _dotted(at: Where, key: str, table) -> dict[str, Any]:
    """A table keyed by dotted names; unquoted dotted keys (nested tables) are flattened."""
    if not isinstance(table, dict):
        raise at.error(key, f'expected a table of dotted names, e.g. {{"flow.wind.velocity" '
                       f"= ...}}, got {show(table)}")
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update({f"{k}.{kk}": vv for kk, vv in _dotted(at, key, v).items()})
        else:
            out[k] = v
    return out


def _free(at: Where, table, scene: Scene) -> FreeParameters:
    if not isinstance(table, dict):
        raise SceneFileError(f"{at.source}: free: expected a table [free], got {show(table)}")
    check_keys(at, table, ("names", "bounds", "ties", "scale"), required=("names",),
                what="[free]")
    names = table["names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise at.error("names", f'expected a non-empty list of dotted names such as '
                       f'"flow.wind.velocity", got {show(names)}')
    bounds = {}
    for name, pair in _dotted(at, "bounds", table.get("bounds", {})).items():
        key = f'bounds."{name}"'
        if not isinstance(pair, list) or len(pair) != 2:
            raise at.error(key, f"expected [low, high] (inf or -inf for an open side), "
                           f"got {show(pair)}")
        lo, hi = (read_numbers(at, key, side, "[low, high] with numbers or lists of numbers",
                           allow_inf=True) for side in pair)
        # an all-infinite side is an open side
        bounds[name] = (None if np.all(lo == -np.inf) else lo,
                        None if np.all(hi == np.inf) else hi)
    ties = table.get("ties", [])
    if not isinstance(ties, list) or not all(
            isinstance(t, list) and len(t) >= 2 and all(isinstance(n, str) for n in t)
            for t in ties):
        raise at.error("ties", f'expected a list of lists of names, e.g. [["flow.a.centre", '
                       f'"flow.b.centre"]], got {show(ties)}')
    scale = {name: read_numbers(at, f'scale."{name}"', s, "a number or a list of numbers")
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
        for k in (*RANDOM_KEYS, "velocities"):
            merged.pop(k, None)
    if any(k in override for k in RANDOM_KEYS):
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
                                 f"[holdout.{name}], got {show(override)}")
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

