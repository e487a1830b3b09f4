"""docs/scene-files.md, the scene-file reference, cannot go stale: every key the reader takes
is in its table (and no other), for the kinds that take it, with the code's default; its
TOML example loads. The keys come from aerodiff.io's schema, and where the schema has no
list (tracks, windows, [free]) from the reader's own message for an unknown key."""

import dataclasses
import inspect
import json
import re
from pathlib import Path

import pytest

from aerodiff import Leaves, Particles, Window
from aerodiff import io as scene_io
from aerodiff.body.contact import Ground
from aerodiff.io import _schema

DOC = Path(__file__).resolve().parents[2] / "docs" / "scene-files.md"
EMPTY = inspect.Parameter.empty


def tables() -> dict[str, dict[str, dict[str, str]]]:
    """Each ``<!-- keys: NAME -->`` table of the page: {NAME: {key: {column: cell}}}."""
    out = {}
    lines = DOC.read_text().splitlines()
    for i, line in enumerate(lines):
        m = re.fullmatch(r"<!-- keys: (\w+) -->", line.strip())
        if not m:
            continue
        header = [c.strip() for c in lines[i + 1].strip("|").split("|")]
        rows = {}
        for row in lines[i + 3:]:
            if not row.startswith("|"):
                break
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", row.strip()[1:-1])]
            assert len(cells) == len(header), row
            key = cells[0].strip("`")
            assert key not in rows, f"{m[1]}: {key} twice"
            rows[key] = dict(zip(header, cells, strict=True))
        out[m[1]] = rows
    return out


TABLES = tables()


def reader_keys(text: str) -> set[str]:
    """The keys the reader lists for a table of ``text`` given an unknown key."""
    with pytest.raises(scene_io.SceneFileError) as e:
        scene_io.loads(text)
    listed = re.search(r"the keys of .*? are: (.*)$", str(e.value))
    assert listed, str(e.value)
    return set(listed[1].split(", "))


BASE = ('[bodies.b]\nkind = "particles"\npositions = [[0.0, 0.0, 1.0]]\n'
        "[solve]\nt1 = 1.0\ndt = 0.5\n")


def check_default(table: str, key: str, default, cell: str) -> None:
    """The doc's default cell says the code's default (numbers, strings, booleans and
    lists in TOML spelling; 'required' for none)."""
    where = f"docs/scene-files.md, {table}: {key}"
    if default is EMPTY:
        assert cell == "required", where
    elif isinstance(default, bool):
        assert cell == f"`{str(default).lower()}`", where
    elif isinstance(default, str):
        assert cell == f'`"{default}"`', where
    elif isinstance(default, int | float):
        assert cell.startswith("`") and float(cell.split("`")[1]) == default, where
    elif isinstance(default, tuple):
        assert json.loads(cell.split("`")[1]) == list(default), where
    # None: said in words (none, vertical, at rest, ...)


def check_table(table: str, params: dict) -> None:
    """The table has exactly the keys ``params`` ({key: default}), with those defaults."""
    rows = TABLES[table]
    assert set(rows) == set(params), f"docs/scene-files.md, {table}"
    for key, default in params.items():
        check_default(table, key, default, rows[key]["default"])


def defaults(fn) -> dict:
    return {k: p.default for k, p in _schema.signature_of(fn).items()}


def test_the_top_level_and_the_solve_table():
    check_table("top", {k: EMPTY if k in ("bodies", "solve") else None
                        for k in _schema.TOP_LEVEL})
    check_table("solve", {f.name: f.default for f in dataclasses.fields(scene_io.Settings)})
    assert reader_keys("zzz = 1\n" + BASE) == set(_schema.TOP_LEVEL)
    assert reader_keys(BASE + "zzz = 1\n") == set(TABLES["solve"])


def test_the_kinded_tables_list_each_kind_s_keys():
    """Flow groups, regions and targets: one table each, a kinds column per key."""
    for table, kinds in (("flow", _schema.FLOW_KINDS), ("region", _schema.REGION_KINDS),
                         ("targets", _schema.TARGET_KINDS)):
        rows = TABLES[table]
        taken = {}
        for kind, cls in kinds.items():
            params = defaults(cls)
            if table != "region":
                params = {"kind": EMPTY, **params}
            for key, default in params.items():
                assert key in rows, f"docs/scene-files.md, {table}: {key} ({kind})"
                named = {k.strip() for k in rows[key]["kinds"].split(",")}
                assert named == {"all"} or kind in named, f"{table}: {key}: {kind} not named"
                check_default(table, key, default, rows[key]["default"])
                taken.setdefault(key, set()).add(kind)
        assert set(rows) == set(taken), f"docs/scene-files.md, {table}: keys of no kind"
        for key, row in rows.items():  # a kind named takes the key; "all" means every kind
            named = {k.strip() for k in row["kinds"].split(",")}
            assert (named == {"all"} and taken[key] == set(kinds)) or named == taken[key], key


def test_the_body_and_ground_tables():
    leaf_defaults = {**defaults(Leaves), **defaults(Leaves.random)}
    check_table("leaves", {k: EMPTY if k in ("kind", "n", "region") else
                           0 if k == "seed" else leaf_defaults[k] for k in _schema.LEAF_KEYS})
    particle_defaults = {"kind": EMPTY, "seed": 0, **defaults(Particles)}
    rows = TABLES["particles"]
    assert set(rows) == set(_schema.PARTICLE_KEYS)
    for key in ("kind", "seed", "mass", "drag"):
        check_default("particles", key, particle_defaults[key], rows[key]["default"])
    check_table("ground", defaults(Ground))


def test_tracks_windows_and_free_as_the_reader_takes_them():
    flow = '[flow.w]\nkind = "Uniform"\n'
    track = reader_keys(BASE + flow + "velocity = {times = [0.0], values = [[1.0, 0.0, 0.0]], "
                        "zzz = 1}\n")
    assert set(TABLES["track"]) == track
    check_default("track", "interpolation", "linear", TABLES["track"]["interpolation"]["default"])
    window = reader_keys(BASE + flow + "velocity = [1.0, 0.0, 0.0]\n"
                         "window = {region = {sphere = {centre = [0.0, 0.0, 0.0], radius = 1.0}},"
                         " zzz = 1}\n")
    assert set(TABLES["window"]) == window
    check_default("window", "falloff", defaults(Window)["falloff"],
                  TABLES["window"]["falloff"]["default"])
    free = reader_keys(BASE + '[free]\nnames = ["gravity"]\nzzz = 1\n')
    assert set(TABLES["free"]) == free


def test_the_rig_table():
    from aerodiff import Rig

    check_table("rig", defaults(Rig))
    assert reader_keys(BASE + "[rigs.r]\nzzz = 1\n") == set(TABLES["rig"])


def test_the_toml_example_loads_as_pasted():
    blocks = re.findall(r"^```toml\n(.*?)^```", DOC.read_text(), re.MULTILINE | re.DOTALL)
    assert blocks
    for block in blocks:
        problem = scene_io.loads(block, source="docs/scene-files.md")
        assert problem.free is not None and problem.targets and problem.holdout is not None


def test_solve_help_and_the_readme_link_the_reference(capsys):
    from aerodiff import cli
    from aerodiff.cli._parser import SCENE_FILES_DOC

    assert cli.main(["solve", "--help"]) == 0
    assert "docs/scene-files.md" in capsys.readouterr().out  # on one line
    assert DOC == DOC.parents[1] / SCENE_FILES_DOC
    assert "(docs/scene-files.md)" in (DOC.parents[1] / "README.md").read_text()
