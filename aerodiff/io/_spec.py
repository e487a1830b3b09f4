"""The scene-file data (the spec) of a problem built in Python: every value explicit but
random body groups, which are written as their recipe; checked to read back equal."""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from typing import Any

import equinox as eqx
import numpy as np

from .._problem import Problem, SceneFileError, Settings
from ..body.contact import Ground
from ..body.leaves import Leaves
from ..body.particles import Particles
from ..design import AbstractTarget, FreeParameters
from ..design import free as free_parameters
from ..geometry import AbstractRegion
from ..obstacles import AbstractObstacle, Contact
from ..scene import Scene
from ._encode import encode_value, number_data, plain_data
from ._read import from_spec
from ._schema import FLOW_KINDS, OBSTACLE_KINDS, TARGET_KINDS, signature_of


def problem_spec(problem: Problem) -> dict[str, Any]:
    """The scene-file data of ``problem``: what it was read from, or else :func:`to_spec`
    of its scene, targets, free parameters (in scene-file form where it has them),
    settings, held-out bodies and recipes."""
    if problem.spec is not None:
        return problem.spec
    free_params = problem.free if problem.free_spec is None else problem.free_spec
    return to_spec(problem.scene, problem.targets, free_params, problem.settings,
                   holdout=problem.holdout, recipes=problem.recipes)


def to_spec(scene: Scene, targets=(), free=None, settings=None, *, holdout=None,
            recipes: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """The spec (plain TOML data, what :func:`from_spec` reads) of a scene built in Python.

    Arguments:
        scene: the :class:`~aerodiff.Scene`. Flow groups, the ground and gravity are written
            explicitly; Particles groups as their positions, velocities, mass and drag (or
            their recipe, if ``recipes`` has one); Leaves groups as their recipe.
        targets: Keyframe, Path, Capture, Avoid, Orient, Velocity or Land targets (or
            one target).
        free: the free parameters, either in scene-file form, a dict ``{"names": [...],
            "bounds": {name: (lo, hi)}, "ties": [[...], ...], "scale": {...}}`` (None, inf or
            -inf for an open side; what was passed to :func:`~aerodiff.free`),
            or a :class:`~aerodiff.FreeParameters` (its bounds and scales are
            recovered from its reparametrisation, in its float precision); None for none.
        settings: the ``[solve]`` table (t1 and dt in s required): a dict, a
            :class:`Settings` (its values other than the defaults are written), or any
            object with ``t1``, ``dt`` (and ``substeps``).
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
        spec["gravity"] = encode_value(scene.gravity)
    spec["flow"] = {name: _flow_table(name, group)
                    for name, group in scene.flow.groups.items()}
    spec["bodies"] = {name: _body_table(f"bodies.{name}", body, recipes.get(name))
                      for name, body in scene.bodies.items()}
    if scene.ground is not None:
        spec["ground"] = _ground_table(scene.ground)
    if scene.obstacles:
        spec["obstacles"] = {name: _obstacle_table(f"obstacles.{name}", obstacle)
                             for name, obstacle in scene.obstacles.items()}
    if scene.rigs:
        spec["rigs"] = {name: _rig_table(rig) for name, rig in scene.rigs.items()}
    if scene.births:
        spec["births"] = {name: encode_value(t) for name, t in scene.births.items()}
    if targets:
        spec["targets"] = [_target_table(k, t, scene) for k, t in enumerate(targets)]
    if free is not None:
        spec["free"] = _free_table(scene, free)
    spec["solve"] = _solve_table(settings)
    if holdout is not None:
        spec["holdout"] = _holdout_table(scene, spec["bodies"], holdout, recipes)
    spec = plain_data(spec)
    _check_reads_back(spec, scene, targets, free, holdout, recipes)
    return spec


def _check_reads_back(spec: dict[str, Any], scene: Scene, targets: list, free_params,
                      holdout, recipes: Mapping) -> None:
    """Raise ValueError naming the first part of the problem that ``spec`` does not build
    back exactly."""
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
    if isinstance(free_params, FreeParameters):
        if not bool(eqx.tree_equal(built.free, free_params)):
            raise ValueError(f"to_spec: free ({', '.join(free_params.names)}) does not read "
                             "back equal; pass it in scene-file form, {'names': ..., "
                             "'bounds': ...}")
    if holdout is not None:
        assert built.holdout is not None  # the spec has a [holdout] table
        for name, body in holdout.items():
            if not bool(eqx.tree_equal(built.holdout[name], body)):
                raise ValueError(f"to_spec: holdout.{name} does not read back equal"
                                 + _recipe_hint(f"holdout.{name}", recipes))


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
    if set(a.obstacles) != set(b.obstacles):
        return "obstacles"
    for name, obstacle in b.obstacles.items():
        if not bool(eqx.tree_equal(a.obstacles[name], obstacle)):
            return f"obstacles.{name}"
    if set(a.births) != set(b.births) or not bool(eqx.tree_equal(a.births, b.births)):
        return "births"
    if set(a.rigs) != set(b.rigs):
        return "rigs"
    for name, rig in b.rigs.items():
        if not bool(eqx.tree_equal(a.rigs[name], rig)):
            return f"rigs.{name}"
    if not bool(eqx.tree_equal(a, b)):
        return "gravity"
    return None


def _flow_table(name: str, group) -> dict[str, Any]:
    cls = type(group)
    if FLOW_KINDS.get(cls.__name__) is not cls:
        raise ValueError(f"to_spec: flow.{name} is a {cls.__name__}, which a scene file "
                         f"cannot hold; the kinds are: {', '.join(FLOW_KINDS)}")
    table: dict[str, Any] = {"kind": cls.__name__}
    for key, param in signature_of(cls).items():
        value = getattr(group, key)
        if value is None:  # axis None: the fixed vertical; no window
            continue
        if key == "profile":
            if value != param.default:
                table[key] = value
        else:
            table[key] = encode_value(value)
    return table


def _body_table(where: str, body, recipe) -> dict[str, Any]:
    if recipe is not None:
        if not isinstance(recipe, Mapping):
            raise ValueError(f"to_spec: recipes for {where} must be a scene-file table "
                             f"(dict), got {type(recipe).__name__}")
        kind = "leaves" if isinstance(body, Leaves) else "particles"
        table = {"kind": kind, **recipe}
        return {k: encode_value(v) if isinstance(v, AbstractRegion) else v
                for k, v in table.items()}
    if isinstance(body, Particles):
        return {"kind": "particles",
                **{k: encode_value(getattr(body, k))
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
    table = {"height": number_data(ground.height)}
    for f in dataclasses.fields(ground):
        if f.name == "deflect":
            if ground.deflect:
                table[f.name] = True
            continue
        v = number_data(getattr(ground, f.name))
        if f.name != "height" and v != number_data(getattr(default, f.name)):
            table[f.name] = v
    return table


def _obstacle_table(where: str, obstacle) -> dict[str, Any]:
    """``[obstacles.NAME]``: the kind, every argument, the contact's values that differ
    from the defaults."""
    kind = next((k for k, cls in OBSTACLE_KINDS.items() if type(obstacle) is cls), None)
    if kind is None:
        raise ValueError(f"to_spec: {where} is a {type(obstacle).__name__}, which a scene "
                         f"file cannot hold; the kinds are: {', '.join(OBSTACLE_KINDS)}")
    table: dict[str, Any] = {"kind": kind}
    for key in signature_of(type(obstacle)):
        value = getattr(obstacle, key)
        if key == "faces":
            table[key] = [list(face) for face in value]
        elif key in ("closed", "deflect"):
            if value:
                table[key] = True
        elif key == "panel_size":
            if value is not None:
                table[key] = float(value)
        elif key == "capped":
            if not value:
                table[key] = False
        elif key == "shape":
            if value != "round":
                table[key] = value
        elif key == "contact":
            default = Contact()
            contact = {f.name: number_data(getattr(value, f.name))
                       for f in dataclasses.fields(value)
                       if number_data(getattr(value, f.name))
                       != number_data(getattr(default, f.name))}
            if contact:
                table[key] = contact
        else:
            table[key] = encode_value(value)  # numbers, or a track table for a position
    return table


def _rig_table(rig) -> dict[str, Any]:
    """``[rigs.NAME]``: its position and heading (numbers or track tables), what it
    carries."""
    return {"position": encode_value(rig.position), "heading": encode_value(rig.heading),
            "carries": list(rig.carries)}


def _target_table(k: int, target, scene: Scene) -> dict[str, Any]:
    kind = next((name for name, cls in TARGET_KINDS.items() if type(target) is cls), None)
    if kind is None:
        raise ValueError(f"to_spec: targets[{k}] is a {type(target).__name__}, which a scene "
                         f"file cannot hold; the kinds are: {', '.join(TARGET_KINDS)}")
    table: dict[str, Any] = {"kind": kind}
    for key, param in signature_of(type(target)).items():
        value = getattr(target, key)
        if key == "indices" and value is not None:
            table[key] = [int(i) for i in value]
            continue
        if value is None or (param.default is not inspect.Parameter.empty
                             and isinstance(value, bool | int | float | str)
                             and value == param.default):
            continue
        if isinstance(value, AbstractObstacle):
            table[key] = _obstacle_reference(k, target, value, scene)
        elif isinstance(value, AbstractRegion):
            table[key] = encode_value(value)
        elif isinstance(value, bool | str):
            table[key] = value
        elif isinstance(value, int | float):
            table[key] = float(value)
        else:
            table[key] = encode_value(value)
    return table


def _obstacle_reference(k: int, target, obstacle, scene: Scene) -> str:
    """``"obstacles.NAME"``: the scene's obstacle that a target's region is."""
    for name, o in scene.obstacles.items():
        if o is obstacle or eqx.tree_equal(o, obstacle) is True:
            return f"obstacles.{name}"
    raise ValueError(f"to_spec: targets[{k}] ({target.label}) has an obstacle for its region "
                     "that is not one of the scene's obstacles; a scene file names it "
                     "(region = \"obstacles.NAME\"), so put it in Scene(obstacles=...)")


def _side(value, open_side: float):
    """A bound side as TOML data: inf for an open side, a number when all equal."""
    if value is None:
        return open_side
    arr = np.asarray(value)
    if arr.size and np.all(arr == arr.flat[0]):
        return number_data(arr.flat[0])
    return number_data(arr)


def _free_table(scene: Scene, fp) -> dict[str, Any]:
    """The ``[free]`` table of free parameters in scene-file form or of FreeParameters."""
    if isinstance(fp, Mapping):
        return _free_table_of_mapping(fp)
    if isinstance(fp, FreeParameters):
        return _free_table_of_parameters(scene, fp)
    raise TypeError(f"to_spec: free must be a FreeParameters or a dict in scene-file "
                    f"form, got {type(fp).__name__}")


def _free_table_of_mapping(fp: Mapping) -> dict[str, Any]:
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


def _free_table_of_parameters(scene: Scene, fp: FreeParameters) -> dict[str, Any]:
    """Bounds and ties recovered from the parameters; a scale only where it differs from
    the automatic one."""
    table: dict[str, Any] = {"names": list(fp.names)}
    bounds = {}
    for name, p in zip(fp.names, fp.params, strict=True):
        if p.lo is not None or p.hi is not None:
            bounds[name] = [_side(p.lo, -math.inf), _side(p.hi, math.inf)]
    if bounds:
        table["bounds"] = bounds
    ties = [list(t) for t in fp.tied if len(t) > 1]
    if ties:
        table["ties"] = ties

    def side(s):
        return None if isinstance(s, float) and math.isinf(s) else s

    auto = free_parameters(
        scene, *fp.names, ties=ties,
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
    if isinstance(settings, Settings):
        table: dict[str, Any] = {}
        for f in dataclasses.fields(Settings):
            v = getattr(settings, f.name)
            if f.name in ("t1", "dt") or v != f.default:
                table[f.name] = list(v) if isinstance(v, tuple) else v
        return table
    if not (hasattr(settings, "t1") and hasattr(settings, "dt")):
        raise TypeError(f"to_spec: settings must be a dict, a Settings or have t1 and dt, "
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
        out[name] = {k: v for k, v in plain_data(table).items() if plain_data(base).get(k) != v}
        if "positions" in out[name]:  # new positions drop the base's velocities
            out[name].update({k: table[k] for k in ("velocities",) if k in table})
    return out

