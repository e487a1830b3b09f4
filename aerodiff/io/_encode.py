"""Values as scene-file data: plain TOML data from Python and numpy values, flow values
(numbers, tracks, windows, regions) as the tables a scene file writes."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from ..flow.window import Window
from ..geometry import AbstractRegion
from ..tracks import Track
from ._schema import REGION_KINDS, signature_of


def plain_data(value: Any) -> Any:
    """Plain TOML data: tuples to lists, numpy numbers and arrays to Python, dicts copied."""
    if isinstance(value, Mapping):
        return {str(k): plain_data(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain_data(v) for v in value]
    if isinstance(value, np.ndarray | jax.Array):
        return np.asarray(value).tolist()
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def encode_value(value, before=None):
    """A flow value as TOML data: numbers, a track table, a window table, a region table;
    ``before``, the value's table before, keeps a track's interpolation key."""
    if isinstance(value, Track):
        out = {"times": encode_value(value.times), "values": encode_value(value.values)}
        had = isinstance(before, dict) and "interpolation" in before
        if had or value.interpolation != "linear":
            out["interpolation"] = value.interpolation
        return out
    if isinstance(value, Window):
        return {"region": encode_value(value.region), "falloff": number_data(value.falloff)}
    if isinstance(value, AbstractRegion):
        kind = next(k for k, cls in REGION_KINDS.items() if isinstance(value, cls))
        args = {k: encode_value(getattr(value, k)) for k in signature_of(type(value))}
        return {kind: args}
    if value is None:
        raise ValueError("with_solution: a value became None")
    return number_data(value)


def number_data(value):
    """Numbers as TOML data (floats, nested lists); a float32 value as its shortest decimal,
    which reads back to the same float32."""
    arr = np.asarray(value)
    if arr.dtype == np.float32:
        return np.vectorize(lambda x: float(str(np.float32(x))), otypes=[np.float64])(arr).tolist()
    return np.asarray(arr, dtype=np.float64).tolist()

