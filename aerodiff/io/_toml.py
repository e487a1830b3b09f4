"""A readable TOML writer whose output reads back exactly: ``tomllib.loads(to_toml(d)) == d``.

Tables become ``[header]`` sections (and lists of tables ``[[header]]`` sections) where they
are top-level, listed in ``grouped`` one level down, or too long for a line; other tables
are written inline, ``{ key = value }``. A list that does not fit on a line is written one
row (or as many numbers as fit) a line. Floats are written in their shortest exact form
(``repr``), ``inf``, ``-inf`` and ``nan`` included; strings as basic strings with every
control character escaped. Plain data only: dicts with string keys, lists, str, bool, int, float.
"""

from __future__ import annotations

import re
from collections.abc import Collection

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}


def to_toml(data: dict, *, grouped: Collection[str] = (), width: int = 100) -> str:
    """TOML text of ``data`` (plain data, as ``tomllib`` gives).

    Arguments:
        data: the document: a dict of str keys to dicts, lists, str, bool, int or float.
        grouped: top-level tables whose sub-tables each get a ``[header]`` section (a
            scene file's ``flow``, ``bodies``, ``holdout``).
        width: the longest line the writer makes where it can (inline tables and long
            strings can be longer: TOML writes them on one line).

    Raises:
        TypeError: for a value that is not TOML data (None, a tuple, an array, ...).
        ValueError: for a string that holds a lone surrogate (no TOML or UTF-8 form).
    """
    out: list[str] = []
    _Emitter(frozenset(grouped), width).table(out, data, [])
    return "\n".join(out).lstrip("\n") + "\n"


def string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters
    escaped, other characters (non-ASCII too) as they are."""
    out = []
    for ch in text:
        code = ord(ch)
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        elif 0xD800 <= code <= 0xDFFF:
            raise ValueError(f"not TOML data: the string {text!r} holds a lone surrogate")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def key(name: str) -> str:
    """A TOML key: bare when it can be, else quoted."""
    return name if _BARE_KEY.fullmatch(name) else string(name)


def inline(value) -> str:
    """A value on one line: scalars, ``[...]`` arrays, ``{ ... }`` inline tables."""
    if isinstance(value, dict):
        if not value:
            return "{}"
        return "{ " + ", ".join(f"{key(_str_key(k))} = {inline(x)}"
                                for k, x in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(inline(x) for x in value) + "]"
    return _scalar(value)


def _scalar(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # the shortest exact form; inf, -inf and nan are TOML too
    if isinstance(value, str):
        return string(value)
    raise TypeError(f"not TOML data: {value!r} ({type(value).__name__})")


def _str_key(k) -> str:
    if not isinstance(k, str):
        raise TypeError(f"not TOML data: the key {k!r} is not a string")
    return k


def _is_table_array(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(x, dict) for x in value)


class _Emitter:
    def __init__(self, grouped: frozenset[str], width: int):
        self.grouped, self.width = grouped, width

    def is_header(self, path: list[str], line: str) -> bool:
        """Whether a table at ``path`` gets its own [header] rather than an inline line."""
        depth = len(path)
        if depth == 1 or (depth == 2 and path[0] in self.grouped):
            return True
        return len(line) > self.width

    def table(self, out: list[str], table: dict, path: list[str], array: bool = False) -> None:
        """Append the lines of ``table`` at ``path``: its header (unless it only holds
        tables), its values, then its sub-tables."""
        literals, tables = [], []  # tables: (key, table, in an array of tables), in order
        for k, v in table.items():
            name = key(_str_key(k))
            if isinstance(v, dict):
                line = f"{name} = {inline(v)}"
                if self.is_header([*path, k], line):
                    tables.append((k, v, False))
                else:
                    literals.append(line)
            elif _is_table_array(v):
                tables += [(k, x, True) for x in v]
            else:
                literals.append(f"{name} = {self.literal(v, len(name) + 3)}")
        header = ".".join(key(p) for p in path)
        if array:
            out += ["", f"[[{header}]]"]
        elif path and (literals or not tables):
            out += ["", f"[{header}]"]
        out += literals
        for k, v, in_array in tables:
            self.table(out, v, [*path, k], array=in_array)

    def literal(self, value, indent: int) -> str:
        """A value after ``key = ``: one line if it fits, else one row (or as many numbers as
        fit) a line."""
        one = inline(value)
        if not isinstance(value, list) or indent + len(one) <= self.width or not value:
            return one
        items = [inline(x) for x in value]
        if all(isinstance(x, list | str) for x in value):
            rows = items
        else:  # as many numbers a line as fit
            rows = [items[0]]
            for item in items[1:]:
                if len(rows[-1]) + len(item) + 7 <= self.width:  # "    " + ", " + ","
                    rows[-1] += ", " + item
                else:
                    rows.append(item)
        return "[\n" + "".join(f"    {row},\n" for row in rows) + "]"
