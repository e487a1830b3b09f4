"""The dotted names of a scene's parameters: which array leaves :func:`~aerodiff.free` can free.

A name is the path to an inexact array leaf of the scene, its steps joined by dots:
``flow.<group>.<field>`` (``.values`` / ``.times`` inside a Track; the plain Track name means
its values), ``bodies.<group>.<field>``, ``gravity``, ``ground.<field>``,
``obstacles.<name>.<field>`` (``obstacles.<name>.contact.<field>``). A resolved name is a
:data:`LeafPath` of ("attr", name) / ("key", name) steps, which :func:`value_at` follows.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any

import equinox as eqx

from ..flow.field import Flow
from ..scene import Scene
from ..tracks import Track

LeafPath = tuple[tuple[str, str], ...]
"""A resolved name: (("attr", "flow"), ("attr", "groups"), ("key", "g"), ("attr", ...))."""


def value_at(obj: Any, path: LeafPath) -> Any:
    """The leaf of ``obj`` (a Scene) at a resolved ``path`` of ("attr", name) / ("key", name)
    steps, as :func:`~aerodiff.free` resolves dotted names (``eqx.tree_at`` getters use it)."""
    for kind, name in path:
        obj = getattr(obj, name) if kind == "attr" else obj[name]
    return obj


def dotted(path: LeafPath) -> str:
    """The dotted name of a resolved path (``flow.g.field``: the Flow's ``groups`` step is
    not part of names)."""
    return ".".join(name for kind, name in path if name != "groups" or kind != "attr")


def in_track(scene: Scene, path: LeafPath) -> bool:
    """Whether the leaf at ``path`` is the ``values`` or ``times`` of a Track."""
    return len(path) > 1 and isinstance(value_at(scene, path[:-1]), Track)


def is_times(scene: Scene, path: LeafPath) -> bool:
    """Whether the leaf at ``path`` holds a Track's keyframe times."""
    return path[-1][1] == "times" and in_track(scene, path)


def field_name(scene: Scene, path: LeafPath) -> str:
    """The scene field a leaf belongs to: for a Track, the tracked field (``centre`` for
    ``flow.g.centre.values``), else the leaf's own name."""
    return path[-2][1] if in_track(scene, path) else path[-1][1]


@dataclasses.dataclass(frozen=True)
class Catalogue:
    """Every free-able leaf of a scene by dotted name; made by :meth:`of`.

    Attributes:
        leaves: dotted name -> resolved path of each inexact array leaf.
        aliases: a Track field's name -> the name of its values.
        nones: name of a field that is None -> why it is not a parameter.
    """

    leaves: dict[str, LeafPath]
    aliases: dict[str, str]
    nones: dict[str, str]

    @classmethod
    def of(cls, scene: Scene) -> Catalogue:
        """The catalogue of ``scene``'s leaves (static fields are not parameters)."""
        out = cls({}, {}, {})
        out._walk(scene, "", ())
        return out

    def _walk(self, obj: Any, name: str, path: LeafPath) -> None:
        if isinstance(obj, Track):
            self.leaves[name + ".values"] = (*path, ("attr", "values"))
            self.leaves[name + ".times"] = (*path, ("attr", "times"))
            self.aliases[name] = name + ".values"
        elif isinstance(obj, Flow):
            for key, group in obj.groups.items():
                self._walk(group, f"{name}.{key}", (*path, ("attr", "groups"), ("key", key)))
        elif isinstance(obj, eqx.Module):
            for f in dataclasses.fields(obj):
                if f.metadata.get("static", False):
                    continue
                sub = f"{name}.{f.name}" if name else f.name
                value = getattr(obj, f.name, None)
                if value is None:
                    self.nones[sub] = _none_reason(obj, f.name, sub)
                else:
                    self._walk(value, sub, (*path, ("attr", f.name)))
        elif isinstance(obj, dict):
            for key, value in obj.items():
                self._walk(value, f"{name}.{key}", (*path, ("key", key)))
        elif eqx.is_inexact_array(obj):
            self.leaves[name] = path

    def canonical(self, name: str) -> str:
        """The name of the leaf ``name`` stands for (a Track field: its values); a
        ValueError listing the valid names when there is none."""
        if not isinstance(name, str):
            raise TypeError(f"free: parameter names must be strings, got {name!r}")
        canonical = self.aliases.get(name, name)
        if name == "births" or name.startswith("births."):
            raise ValueError(f"free: {name}: birth times are fixed, not parameters: a body's "
                             "release is a step in time, whose derivative is zero wherever "
                             "it is defined (Scene.births)")
        if canonical in self.leaves:
            return canonical
        for fixed, reason in self.nones.items():
            if name == fixed or name.startswith(fixed + "."):
                raise ValueError(f"free: {reason}")
        valid = sorted(self.leaves)
        under = [v for v in valid if v.startswith(name + ".")]
        if under:
            raise ValueError(
                f"free: {name!r} is not an array but a part of the scene; its parameters are: "
                + ", ".join(under)
            )
        close = difflib.get_close_matches(name, valid, n=3)
        if close:
            hint = f" Did you mean {' or '.join(repr(c) for c in close)}?"
        else:  # the owners, not every name: a scene has dozens
            owners = sorted({".".join(v.split(".")[:2]) for v in valid})
            hint = (" A parameter is named <owner>.<field>; the owners are "
                    + ", ".join(owners) + ".")
        raise ValueError(f"free: the scene has no parameter {name!r}.{hint}")

    def path(self, name: str) -> LeafPath:
        """The resolved path of ``name`` (see :meth:`canonical`)."""
        return self.leaves[self.canonical(name)]


def _none_reason(owner: eqx.Module, field: str, name: str) -> str:
    if field == "axis":
        return (f"{name} is None: the lines of {type(owner).__name__} are fixed vertical "
                "(axis=None is not a parameter); give the group an explicit axis, e.g. "
                "axis=[0, 0, 1], to make its direction free")
    return f"{name} is None in this scene: there is nothing to free"
