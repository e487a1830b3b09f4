"""`aerodiff demo NAME --save-toml FILE`: a built-in design problem written as a scene file."""

import subprocess
import sys

import pytest

from aerodiff import io as scene_io
from aerodiff import scenes

from .test_cli import run


@pytest.mark.parametrize("name, size", [("cyclone_bin", {"seed": 2}),  # leaves: a recipe
                                        ("slide", {"body": "particles"}),  # stored explicitly
                                        ("cyclone_bin", {"body": "particles", "solid": True})])
def test_save_toml_writes_the_problem_and_solves_nothing(name, size, tmp_path, monkeypatch):
    """The file loads back to the built-in problem at the same size; nothing else is
    written, and the command says where the file is and how to solve it."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "sub" / f"{name}.toml"
    argv = ["demo", name, "--small", "--save-toml", str(path)]
    for key, value in size.items():
        argv += [f"--{key}"] if value is True else [f"--{key}", str(value)]
    status, stdout, stderr = run(argv)
    assert status == 0, stdout + stderr
    assert f"wrote {path}" in stdout and f"aerodiff solve {path}" in stdout
    assert "solving" not in stdout.lower() and "iteration" not in stdout
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == [path.name]
    loaded, built_in = scene_io.load(path), scenes.problem(name, small=True, **size)
    assert loaded == built_in  # scene, targets, free parameters, held-out bodies, settings
    assert loaded.settings == built_in.settings


@pytest.mark.parametrize("argv, message", [
    (["demo", "leaves", "--save-toml", "x.toml"], "the scene 'leaves' is not a design problem"),
    (["demo", "path", "--save-toml", "."], "is a folder"),
    (["demo", "path", "--solid", "--save-toml", "x.toml"],
     "--solid: the scene 'path' has no obstacle to make solid"),
])
def test_save_toml_refuses_what_it_cannot_write_without_jax(argv, message, tmp_path):
    """A forward scene or a folder is refused at parsing (status 2), before JAX is imported."""
    code = ("import sys\nfrom aerodiff.cli import main\nstatus = main(sys.argv[1:])\n"
            "print('jax' in sys.modules, status)")
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                         cwd=tmp_path, check=True)
    assert out.stdout.splitlines()[-1] == "False 2"
    assert message in out.stderr and "usage:" in out.stderr
    assert not (tmp_path / "x.toml").exists()


def test_save_toml_says_why_it_cannot_write(tmp_path):
    (tmp_path / "file").write_text("")
    status, _, stderr = run(["demo", "path", "--small", "--save-toml",
                             str(tmp_path / "file" / "p.toml")])
    assert status == 1 and "--save-toml: cannot write" in stderr


def test_parsers_problem_names_are_the_registry():
    from aerodiff.cli import _parser

    assert list(_parser.PROBLEM_NAMES) == scenes.problem_names()
