"""The one TOML writer: its text reads back exactly (``tomllib.loads(to_toml(d)) == d``)."""

import math
import tomllib

import pytest

import aerodiff as ad
from aerodiff import io
from aerodiff.io._spec import problem_spec
from aerodiff.io._toml import string, to_toml


def _same(a, b) -> bool:
    """Equal plain data, nan equal to nan, ints and floats not mixed up."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


AWKWARD = {
    "description": 'quotes " and \\ backslashes, tabs\t, newlines\n\r, ünïcode ✓ and 🍂, '
                   "a DEL \x7f, a NUL \x00, an escape \x1b, a form feed \f and \b",
    "empty": "",
    "floats": [math.inf, -math.inf, math.nan, 1e300, -1e-300, 5e-324, 1.7976931348623157e308,
               0.1, 1 / 3, -0.0, 2e-7, 1e16, 123456789.0],
    "ints": [0, -1, 2**62, -(2**63)],
    "bools": [True, False],
    "nested": [[[1.0, 2.0], [3.0]], [], [[]], [["a", 'b"'], [True]]],
    "mixed": [1, 2.5, "three", {"four": 4}],
    "long": [i / 7 for i in range(40)],
    "rows": [[i / 3, 1.0, 2.0] for i in range(12)],
    "strings": ["x" * 60, "y" * 60],
    "empty table": {},
    "empty array": [],
    "tables": [{"a": 1}, {}, {"b": {"c": [1, 2]}, "d": [{"e": 1}, {"e": 2}]}],
    "keys": {"a.b": 1, "with space": 2, "": 3, "ünï": 4, 'quo"te': 5, "back\\slash": 6,
             "-_09AZaz": 7, "1": 8, "sub": {"deep": {"deeper": {"x": [1, {"y": 2}]}}}},
    "flow": {"wind": {"velocity": [1.0, 0.0, 0.0]}, "empty": {},
             "long": {"values": [[i * 1.5, -i * 2.5, i / 9] for i in range(20)]}},
    "inline": {"region": {"box": {"lo": [0.0, 0.0, 0.0], "hi": [1.0, 1.0, 1.0]}}},
}


def test_awkward_values_round_trip_exactly():
    text = to_toml(AWKWARD, grouped=("flow",))
    assert _same(tomllib.loads(text), AWKWARD)
    assert "[flow.wind]\n" in text and "[flow.empty]\n" in text  # grouped: a header each
    assert "🍂" in text and "\\u007F" in text and "\\u0000" in text  # raw unicode, escaped controls


def test_strings_escape_what_toml_needs():
    assert string('a"b\\c') == '"a\\"b\\\\c"'
    assert string("ünï\t\n") == '"ünï\\t\\n"'
    with pytest.raises(ValueError, match="lone surrogate"):
        string("\ud800")


def test_what_is_not_toml_data_is_refused():
    for bad in ({"a": None}, {"a": (1, 2)}, {"a": {1: 2}}, {"a": [object()]}):
        with pytest.raises(TypeError, match="not TOML data"):
            to_toml(bad)


@pytest.mark.parametrize("name, size", [("path", {}), ("slide", {}),
                                        ("cyclone_bin", {"body": "particles"}),
                                        ("cyclone_bin", {"body": "leaves", "n": 2})],
                         ids=["path", "slide", "cyclone_bin-particles", "cyclone_bin-leaves"])
def test_built_in_problems_specs_round_trip_exactly(name, size):
    problem = ad.scenes.problem(name, small=True, **size)
    text = io.dumps(problem)
    assert _same(tomllib.loads(text), problem_spec(problem))
    assert max(len(line) for line in text.splitlines()) <= 100
