"""Reading one value of a scene file: numbers, strings, regions, tracks and windows, checked,
with messages that name the file, the table and the key (:class:`Where`)."""

from __future__ import annotations

import difflib
import json
import math
import re
from collections.abc import Mapping
from typing import cast

import numpy as np

from .._problem import SceneFileError
from ..flow.window import Window
from ..geometry import AbstractRegion
from ..tracks import Interpolation, Track
from ._schema import REGION_KINDS, REGION_WHAT, required_keys, signature_of


class Where:
    """A table of the file, for messages: ``scene.toml: [flow.cyclone] strength: ...``."""

    def __init__(self, source: str, table: str):
        self.source, self.table = source, table

    def error(self, key: str | None, message: str) -> SceneFileError:
        where = f" {self.table}" if self.table else ""
        if key:
            return SceneFileError(f"{self.source}:{where} {key}: {message}")
        return SceneFileError(f"{self.source}:{where}: {message}")


def show(value) -> str:
    """A value as the file would write it, shortened."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def join_key(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def check_keys(at: Where, table: Mapping, allowed, *, required=(), what: str,
                prefix: str = "") -> None:
    """Unknown keys and missing required keys are errors."""
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.7)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise at.error(join_key(prefix, key),
                           f"unknown key{hint}; the keys of {what} are: "
                           f"{', '.join(sorted(allowed))}")
    for key in required:
        if key not in table:
            raise at.error(join_key(prefix, key), f"missing (required in {what})")


def as_table(at: Where, key: str, value) -> dict:
    if not isinstance(value, dict):
        raise at.error(key, f"expected a table, got {show(value)}")
    return value


def is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def read_number(at: Where, key: str, v, *, minimum: float | None = None,
            positive: bool = False) -> float:
    if not is_number(v) or not math.isfinite(v):
        raise at.error(key, f"expected a finite number, got {show(v)}")
    if positive and v <= 0:
        raise at.error(key, f"must be positive, got {show(v)}")
    if minimum is not None and v < minimum:
        raise at.error(key, f"must be >= {minimum}, got {show(v)}")
    return float(v)


def read_integer(at: Where, key: str, v, *, minimum: int | None = None) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise at.error(key, f"expected an integer, got {show(v)}")
    if minimum is not None and v < minimum:
        raise at.error(key, f"must be >= {minimum}, got {show(v)}")
    return v


def read_boolean(at: Where, key: str, v) -> bool:
    if not isinstance(v, bool):
        raise at.error(key, f"expected true or false, got {show(v)}")
    return v


def read_string(at: Where, key: str, v, choices=None) -> str:
    if not isinstance(v, str):
        raise at.error(key, f"expected a string, got {show(v)}")
    if choices is not None and v not in choices:
        raise at.error(key, f"must be one of {', '.join(map(repr, choices))}; got {show(v)}")
    return v


def read_numbers(at: Where, key: str, v, what: str, *, allow_inf: bool = False) -> np.ndarray:
    """A number or a rectangular (nested) list of numbers, as a float64 array."""

    def numeric(x) -> bool:
        return is_number(x) or (isinstance(x, list) and all(numeric(y) for y in x))

    if not numeric(v):
        raise at.error(key, f"expected {what}, got {show(v)}")
    try:
        arr = np.asarray(v, dtype=np.float64)
    except ValueError:
        raise at.error(key, f"expected {what}, got a ragged list {show(v)}") from None
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise at.error(key, f"must be finite, got {show(v)}")
    return arr


def wrapped_error(at: Where, error: Exception, owner: str, keys,
                  prefix: str = "") -> SceneFileError:
    """A library error, prefixed with the file and table, and with the key when the message
    names one of ``keys`` as ``Owner.key``."""
    message = str(error)
    match = re.search(rf"\b{re.escape(owner)}\.(\w+)", message)
    key = match.group(1) if match and match.group(1) in keys else None
    return at.error(join_key(prefix, key) if key else (prefix or None), message)



def read_kind(at: Where, table: Mapping, kinds, what: str) -> str:
    if "kind" not in table:
        raise at.error("kind", f"missing: the kind of {what}, one of {', '.join(kinds)}")
    kind = table["kind"]
    if kind not in kinds:
        close = difflib.get_close_matches(str(kind), list(kinds), n=1, cutoff=0.7)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise at.error("kind", f"unknown {what} {show(kind)}{hint}; the kinds are: "
                       f"{', '.join(kinds)}")
    return kind


def read_region(at: Where, key: str, v) -> AbstractRegion:
    example = "{box = {lo = [x, y, z], hi = [x, y, z]}}"
    if not isinstance(v, dict) or len(v) != 1 or next(iter(v)) not in REGION_KINDS:
        raise at.error(key, f"expected a region: a table with one key of "
                       f"{', '.join(REGION_KINDS)}, e.g. {example}; got {show(v)}")
    (kind, args), = v.items()
    prefix = f"{key}.{kind}"
    cls = REGION_KINDS[kind]
    if not isinstance(args, dict):
        raise at.error(prefix, f"expected a table of the {kind}'s arguments, got {show(args)}")
    params = signature_of(cls)
    check_keys(at, args, params, required=required_keys(params), what=f"a {kind}", prefix=prefix)
    values = {k: read_numbers(at, f"{prefix}.{k}", a, REGION_WHAT.get(k, "numbers"))
              for k, a in args.items()}
    try:
        return cls(**values)
    except (ValueError, TypeError) as e:
        raise wrapped_error(at, e, cls.__name__, params, prefix) from None


def read_value(at: Where, key: str, v, what: str):
    """A flow value: numbers, or a track table {times, values, interpolation}."""
    if not isinstance(v, dict):
        return read_numbers(at, key, v, what)
    check_keys(at, v, ("times", "values", "interpolation"), required=("times", "values"),
                what="a track", prefix=key)
    times = read_numbers(at, f"{key}.times", v["times"], "a list of M keyframe times in s")
    values = read_numbers(at, f"{key}.values", v["values"], f"a list of M values, each {what}")
    interpolation = read_string(at, f"{key}.interpolation", v.get("interpolation", "linear"),
                            ("linear", "monotone"))
    try:
        return Track(times, values, cast(Interpolation, interpolation))  # checked above
    except (ValueError, TypeError) as e:
        raise at.error(key, str(e)) from None


def read_window(at: Where, key: str, v) -> Window:
    if not isinstance(v, dict):
        raise at.error(key, f"expected a window table {{region = ..., falloff = 0.5}}, "
                       f"got {show(v)}")
    check_keys(at, v, ("region", "falloff"), required=("region",), what="a window",
                prefix=key)
    region = read_region(at, f"{key}.region", v["region"])
    kwargs = {}
    if "falloff" in v:
        kwargs["falloff"] = read_number(at, f"{key}.falloff", v["falloff"], positive=True)
    return Window(region, **kwargs)

