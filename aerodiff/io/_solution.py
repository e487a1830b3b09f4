"""A solved design written back into its problem's scene-file data."""

from __future__ import annotations

import copy
import dataclasses

import equinox as eqx

from .._problem import Problem
from ..body.leaves import Leaves
from ..body.particles import Particles
from ..scene import Scene
from ._encode import encode_value, number_data
from ._read import from_spec
from ._schema import LEAF_ARRAYS, PARTICLE_KEYS, RANDOM_KEYS
from ._spec import problem_spec


def with_solution(problem: Problem, solved) -> Problem:
    """The problem with its initial design replaced by a solved one, ready to :func:`save`.

    ``problem`` is a scene file's problem or a built-in one (written from its values and
    recipes); ``solved`` is a :class:`~aerodiff.DesignResult` or a Scene of the same
    structure as ``problem.scene``. Every flow, ground and obstacle value and gravity that differs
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
            or set(scene.bodies) != set(old.bodies)
            or set(scene.obstacles) != set(old.obstacles)):
        raise ValueError("with_solution: the solved scene has other flow or body groups or "
                         "obstacles than the problem's")
    spec = copy.deepcopy(problem_spec(problem))
    _write_flow(spec, scene, old)
    for name, body in scene.bodies.items():
        _write_body(spec["bodies"][name], name, body, old.bodies[name])
    return from_spec(spec, source=problem.source)


def _write_flow(spec: dict, scene: Scene, old: Scene) -> None:
    """Every flow value, ground value, obstacle value and gravity of ``scene`` that differs
    from ``old`` into ``spec``."""
    for name, group in scene.flow.groups.items():
        table = spec["flow"][name]
        for field, value in _changed(group, old.flow.groups[name]):
            table[field] = encode_value(value, table.get(field))
    if scene.ground is not None and old.ground is not None:
        for field, value in _changed(scene.ground, old.ground):
            spec["ground"][field] = number_data(value)
    for name, obstacle in scene.obstacles.items():
        table = spec["obstacles"][name]
        for field, value in _changed(obstacle, old.obstacles[name]):
            if field == "contact":
                contact = table.setdefault("contact", {})
                for f, v in _changed(value, old.obstacles[name].contact):
                    contact[f] = number_data(v)
            else:
                table[field] = encode_value(value, table.get(field))
    if not bool(eqx.tree_equal(scene.gravity, old.gravity)):
        spec["gravity"] = encode_value(scene.gravity)


def _write_body(table: dict, name: str, body, old) -> None:
    """The changed values of a body group into its table; explicit particle positions
    replace a random placement."""
    for field, value in _changed(body, old):
        if isinstance(body, Particles) and field in PARTICLE_KEYS:
            if field == "positions":
                for k in RANDOM_KEYS:
                    table.pop(k, None)
            table[field] = encode_value(value)
        elif isinstance(body, Leaves) and field in LEAF_ARRAYS:
            table[field] = encode_value(value)
        else:
            raise ValueError(
                f"with_solution: bodies.{name}.{field} changed, but a scene file stores "
                f"{type(body).__name__.lower()} as their recipe and cannot hold it")


def _changed(new, old):
    """(field, new value) for every dataclass field of a module that differs."""
    for f in dataclasses.fields(new):
        if f.metadata.get("static", False):
            continue
        a, b = getattr(new, f.name), getattr(old, f.name)
        if not bool(eqx.tree_equal(a, b)):
            yield f.name, a

