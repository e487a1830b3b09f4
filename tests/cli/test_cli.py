"""The `aerodiff` command, run in-process through `main(argv)`, and the README's promises."""

import contextlib
import io
import json
import re
import runpy
import sys
from pathlib import Path

import matplotlib
import matplotlib.image
import numpy as np
import pytest

import aerodiff as ad
from aerodiff import cli, scenes
from aerodiff import io as scene_io
from aerodiff.design import Outcome

matplotlib.use("Agg")


def run(argv):
    """main(argv) with its stdout and stderr captured: (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(argv)
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """`aerodiff demo leaves --small` once for the whole module."""
    folder = tmp_path_factory.mktemp("demo") / "leaves"
    status, stdout, stderr = run(["demo", "leaves", "--small", "--out", str(folder)])
    return status, stdout, stderr, folder


@pytest.fixture(scope="module")
def summary(demo):
    return json.loads((demo[3] / "summary.json").read_text())


def test_demo_succeeds_and_says_what_it_does(demo):
    status, stdout, stderr, _ = demo
    assert status == 0, stdout + stderr
    for word in ("building", "compiling", "simulat", "writing", "done"):
        assert word in stdout
    assert "8 leaves" in stdout


def test_demo_writes_a_real_picture(demo):
    png = demo[3] / "trajectories.png"
    assert png.is_file()
    image = matplotlib.image.imread(png)
    assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 600
    rgb = image[..., :3]
    assert rgb.std() > 0.05  # not blank
    # many colours: the paths, not just axes on white
    colours = np.unique((rgb.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    assert len(colours) > 50
    assert png.stat().st_size < 200_000


def _gif_frames(path):
    from PIL import Image

    with Image.open(path) as im:
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), float) / 255.0)
    return frames


def test_demo_writes_an_animation_of_the_scene(demo, summary):
    # small: 4 frames per simulated second (the full size is 12 fps)
    frames = _gif_frames(demo[3] / "animation.gif")
    duration = summary["simulation"]["t1"]
    assert len(frames) == round(duration * 4) + 1
    assert all(f.std() > 0.02 for f in frames)  # not blank
    assert np.abs(frames[-1] - frames[0]).max() > 0.2  # the leaves moved
    assert frames[0].shape[1] >= 960  # leaves of several pixels, a legend beside them
    assert "animation.gif" in demo[1]


def test_summary_has_the_scene_settings_and_results(summary):
    assert summary["scene"] == "leaves" and summary["small"] is True and summary["seed"] == 0
    simulation = summary["simulation"]
    assert simulation["t1"] == 1.0 and simulation["dt"] == pytest.approx(1 / 240)
    assert simulation["steps"] == 240
    assert simulation["frames"] == 240 // simulation["save_every"] + 1
    assert simulation["substeps"] >= 1
    assert simulation["integration_step_s"] == pytest.approx(
        simulation["dt"] / simulation["substeps"])
    flow = summary["parameters"]["flow"]
    assert flow["wind"]["type"] == "Uniform" and flow["wind"]["velocity"] == [4.0, 0.0, 0.0]
    assert flow["roller"]["type"] == "LineVortex"
    assert flow["roller"]["strength"] == [25.0] and flow["roller"]["axis"] == [0.0, 1.0, 0.0]
    leaves = summary["parameters"]["bodies"]["leaves"]
    assert leaves["type"] == "Leaves" and leaves["positions"]["shape"] == [8, 7, 3]
    assert len(leaves["triangles"]) == 6
    assert summary["parameters"]["ground"]["type"] == "Ground"
    timing = summary["timing"]
    # compile_s is 0 when this process compiled the same simulation before
    assert 0 <= timing["compile_s"] <= timing["wall_s"] <= timing["total_s"]
    assert timing["wall_s"] > 0
    assert summary["result"] == {"successful": True,
                                 "message": "successful: every saved frame is finite"}


def test_summary_motion_matches_the_trajectory(summary):
    """The numbers in summary.json are what they say: recompute them from a run of the same
    scene (compiled already, so cheap)."""
    motion = summary["bodies"]["leaves"]
    scene, settings = scenes.get("leaves", small=True)
    traj = ad.simulate(scene, **settings.simulate_kwargs())
    c = np.asarray(traj["leaves"].centroids)
    peak = c[..., 2].max(0)
    assert motion["count"] == 8
    assert motion["lift_height_m"] == 0.5
    assert motion["fraction_lifted"] == pytest.approx(np.mean(peak > 0.5))
    assert motion["max_height_m"] == pytest.approx(peak.max(), rel=1e-4)
    travel = np.linalg.norm(c[-1, :, :2] - c[0, :, :2], axis=-1)
    assert motion["mean_travel_m"] == pytest.approx(travel.mean(), rel=1e-4)
    # and they are sane: most leaves flew, up to a metre or more, and moved downstream
    assert motion["fraction_lifted"] >= 0.5 and 1.0 < motion["max_height_m"] < 10.0
    assert motion["mean_travel_m"] > 1.0 and motion["mean_turns"] > 0.5


def test_list_shows_the_scenes():
    status, stdout, _ = run(["demo", "--list"])
    assert status == 0
    assert "leaves" in stdout and scenes.describe("leaves") in stdout


def test_unknown_scene_fails_and_lists_the_valid_ones(tmp_path):
    status, _, stderr = run(["demo", "cyclone-typo", "--out", str(tmp_path)])
    assert status == 2
    assert "unknown scene 'cyclone-typo'" in stderr and "leaves" in stderr
    assert not any(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("argv, message", [
    (["demo", "--seed", "x"], "invalid int value"),
    ([], "required"),
    (["render"], "invalid choice"),
    (["demo", "--bogus"], "unrecognized arguments"),
    (["demo", "--body", "dust"], "invalid choice: 'dust'"),
    (["demo", "leaves", "--body", "particles"], "--body: the scene 'leaves' has one kind"),
])
def test_bad_arguments_give_argparse_errors(argv, message):
    status, _, stderr = run(argv)
    assert status == 2 and message in stderr and "usage:" in stderr


def test_help_and_default_scene():
    status, stdout, _ = run(["demo", "--help"])
    assert status == 0 and "--small" in stdout
    parser, _ = cli.parsers()
    assert parser.parse_args(["demo"]).name == cli.DEFAULT_DEMO == "cyclone_bin"


# --- responsiveness: parsing imports no JAX ---------------------------------------------------

@pytest.mark.parametrize("argv", [["--help"], ["solve", "--help"], ["demo", "nope"],
                                  ["demo", "leaves", "--body", "particles"], ["solve"]])
def test_parsing_imports_no_jax(argv):
    """--help and argument errors answer without importing JAX (a fresh process)."""
    import subprocess

    code = ("import sys\nfrom aerodiff.cli import main\nstatus = main(sys.argv[1:])\n"
            "print('jax' in sys.modules, status)")
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[2], check=True).stdout
    assert out.splitlines()[-1] == f"False {0 if '--help' in argv else 2}"


def test_the_parsers_scene_table_is_the_registry():
    """The parser's written-out scene names (so that it need not import the scenes)."""
    from aerodiff.cli import _main, _parser

    assert list(_parser.SCENE_NAMES) == scenes.names()
    assert [n for n in scenes.names() if _main.takes_body(n)] == list(_parser.WITH_BODY)
    assert [n for n in scenes.names() if _main.takes_solid(n)] == list(_parser.WITH_SOLID)


def test_lazy_names_are_the_type_checkers_names():
    """aerodiff's and aerodiff.cli's lazy tables name what their TYPE_CHECKING imports do."""
    import ast

    for module, table in ((ad, ad.__all__), (cli, cli._LAZY)):
        tree = ast.parse(Path(module.__file__).read_text())
        guarded = next(n for n in tree.body if isinstance(n, ast.If))
        names = {a.asname for n in guarded.body if isinstance(n, ast.ImportFrom)
                 for a in n.names}
        assert names == set(table), module.__name__


def test_python_dash_m_aerodiff(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["aerodiff", "demo", "--list"])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module("aerodiff", run_name="__main__")
    assert exit_info.value.code == 0
    assert "leaves" in capsys.readouterr().out


# --- the README's promises -----------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[2]
MAIN_JOB = "python3 -m pip install -e . && aerodiff demo"
TEST_JOB = 'python3 -m pip install -e ".[test]" && python3 -m pytest'


def test_readme_gives_two_set_up_commands_and_ci_runs_the_test_one_verbatim():
    readme = (ROOT / "README.md").read_text()
    assert MAIN_JOB in readme and TEST_JOB in readme
    ci = (ROOT / ".ci" / "run").read_text()
    assert ci.startswith("#!/usr/bin/env bash") and "set -euo pipefail" in ci
    assert any(line.startswith(TEST_JOB) for line in ci.splitlines())
    assert "ruff check ." in ci


@pytest.mark.parametrize("name", ["demo-leaves.png", "demo-cyclone-bin.png",
                                  "notebook-rankine-half-body.png"])
def test_readme_pictures_are_committed_and_small(name):
    assert f"docs/{name}" in (ROOT / "README.md").read_text()
    png = ROOT / "docs" / name
    assert 10_000 < png.stat().st_size < 200_000
    assert matplotlib.image.imread(png)[..., :3].std() > 0.05


def test_readme_animation_is_the_demo_s_and_small():
    assert "docs/demo-cyclone-bin.gif" in (ROOT / "README.md").read_text()
    gif = ROOT / "docs" / "demo-cyclone-bin.gif"
    assert gif.stat().st_size < 1_000_000
    frames = _gif_frames(gif)
    assert len(frames) == round(4.0 * cli.ANIMATION_FPS) + 1  # 4 s at the demo's rate
    assert np.abs(frames[-1] - frames[0]).max() > 0.2
    assert frames[0].shape[1] >= 960


# --- aerodiff solve scene.toml --------------------------------------------------------------

# Three particles in a uniform wind whose velocity is free; no gravity. drag / mass = 40 /s
# and dt = 1/120 s, so semi-implicit Euler gives, exactly, v_n = U (1 - q^n) with
# q = 1 - 40 dt = 2/3 and x_N = x_0 + U dt (N - q (1 - q^N) / (1 - q)).
SOLVE_TOML = """
gravity = [0.0, 0.0, 0.0]

[flow.wind]
kind = "Uniform"
velocity = [0.5, 0.0, 0.0]

[bodies.dust]
kind = "particles"
positions = [[0.0, 0.0, 1.0], [0.0, 0.2, 1.0], [0.0, -0.2, 1.0]]
mass = 1e-3
drag = 4e-2

[[targets]]
kind = "keyframe"
bodies = "dust"
time = 0.5
region = {sphere = {centre = [1.0, 0.0, 1.0], radius = 0.3}}

[free]
names = ["flow.wind.velocity"]

[solve]
t1 = 0.5
dt = 0.008333333333333333
max_steps = 20

[holdout.dust]
positions = [[0.0, 0.05, 1.0], [0.0, 0.25, 1.0], [0.0, -0.15, 1.0]]
"""
GOAL, RADIUS = np.array([1.0, 0.0, 1.0]), 0.3
X0 = np.array([[0.0, 0.0, 1.0], [0.0, 0.2, 1.0], [0.0, -0.2, 1.0]])


def _final_positions(wind):
    dt, n, q = 1 / 120, 60, 2 / 3
    return X0 + np.asarray(wind, float) * dt * (n - q * (1 - q**n) / (1 - q))


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """`aerodiff solve scene.toml --out DIR` once for the module."""
    folder = tmp_path_factory.mktemp("solve")
    scene_file = folder / "scene.toml"
    scene_file.write_text(SOLVE_TOML)
    status, stdout, stderr = run(["solve", str(scene_file), "--out", str(folder / "out")])
    return status, stdout, stderr, folder / "out"


def test_solve_succeeds_and_shows_progress(solved):
    status, stdout, stderr, out = solved
    assert status == 0, stdout + stderr
    for words in ("solve", "compiling", "step   1", "loss", "3/3]", "0 -> 3 of 3 met", "done"):
        assert words in stdout
    assert {p.name for p in out.iterdir()} == {"solved.toml", "report.json",
                                                "trajectories.png"}


def test_ctrl_c_and_a_closed_output_do_not_cost_the_solved_design(tmp_path):
    """`aerodiff solve ... | tee log`, and Ctrl-C as the files are being written: Ctrl-C
    kills tee first, so every later line meets a broken pipe, and the interrupt reaches
    aerodiff while it writes. The solved scene file and the report are written whole all
    the same (the interrupt waits for them); only the picture may be skipped."""
    import signal
    import subprocess

    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(SOLVE_TOML)
    proc = subprocess.Popen([sys.executable, "-m", "aerodiff", "solve", str(scene_file),
                             "--out", str(tmp_path / "out")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith(b"writing "):
            break
    proc.send_signal(signal.SIGINT)
    proc.stdout.close()  # the reader is gone
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode in (0, 130), stderr.decode()[-2000:]
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["result"]["successful"] and report["files"]["solved"] == "solved.toml"
    solved = scene_io.load(tmp_path / "out" / "solved.toml")
    np.testing.assert_allclose(solved.scene.flow["wind"].velocity,
                               report["parameters"]["after"]["flow.wind.velocity"], rtol=1e-5)


def test_ctrl_c_while_drawing_keeps_the_design_and_says_so(tmp_path, monkeypatch):
    """Ctrl-C while the picture is drawn: the design files are there, the picture is not,
    the report does not list it, and the exit status is the shell's 130."""
    from aerodiff.cli import _solve

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(_solve, "write_before_after", interrupted)
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(SOLVE_TOML)
    status, stdout, stderr = run(["solve", str(scene_file), "--out", str(tmp_path / "out"),
                                  "--quiet", "--max-steps", "2"])
    assert status == 130, stdout + stderr
    assert "interrupted: not written: trajectories.png" in stderr
    assert "interrupted: the solved design is in" in stdout
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert "picture" not in report["files"] and report["files"]["solved"] == "solved.toml"
    assert (tmp_path / "out" / "solved.toml").is_file()
    assert not (tmp_path / "out" / "trajectories.png").exists()


def test_interrupts_are_held_until_a_design_file_is_whole():
    import os
    import signal

    from aerodiff.cli._safe import interrupts_held

    finished = []
    # Python's own handler for the test: a runner may start the tests with SIGINT ignored
    # (a background job, nohup), which interrupts_held must restore as it found it
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with interrupts_held():
                os.kill(os.getpid(), signal.SIGINT)
                finished.append(True)  # the block runs to its end first
        assert finished == [True]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_solved_scene_file_holds_the_solved_design(solved):
    """solved.toml loads; its wind brings every particle into the target sphere, by the
    exact discrete motion, and a simulation of the loaded scene agrees."""
    out = solved[3]
    problem = scene_io.load(out / "solved.toml")
    wind = np.asarray(problem.scene.flow["wind"].velocity, float)
    assert not np.allclose(wind, [0.5, 0.0, 0.0])
    x = _final_positions(wind)
    assert np.all(np.linalg.norm(x - GOAL, axis=-1) <= RADIUS)
    assert np.any(np.linalg.norm(_final_positions([0.5, 0, 0]) - GOAL, axis=-1) > RADIUS)
    traj = ad.simulate(problem.scene, 0.5, 1 / 120)
    np.testing.assert_allclose(traj["dust"].positions[-1], x, atol=1e-5)
    # everything else is as it was: the same targets, free names, settings, holdout
    original = scene_io.loads(SOLVE_TOML)
    assert problem.settings == original.settings and problem.free.names == ("flow.wind.velocity",)
    assert problem.spec["holdout"] == original.spec["holdout"]


def test_report_says_what_happened(solved):
    out = solved[3]
    report = json.loads((out / "report.json").read_text())
    for key in ("scene_file", "result", "targets", "parameters", "stats", "history",
                "settings", "files"):
        assert key in report
    assert report["result"]["successful"] is True
    assert report["result"]["outcome"] in ("converged", "targets_met")
    before, after = report["targets"]["before"][0], report["targets"]["after"][0]
    assert before["total"] == after["total"] == 3 and after["met"] == 3
    # the initial wind carries the particles 0.48 m of the 0.7 m they need: none met
    assert before["met"] == 0
    holdout = report["targets"]["holdout"][0]
    held = X0 + [0.0, 0.05, 0.0]
    wind = np.array(report["parameters"]["after"]["flow.wind.velocity"])
    x_held = held + _final_positions(wind) - X0
    assert holdout["met"] == int(np.sum(np.linalg.norm(x_held - GOAL, axis=-1) <= RADIUS))
    assert report["parameters"]["before"]["flow.wind.velocity"] == [0.5, 0.0, 0.0]
    solved_wind = scene_io.load(out / "solved.toml").scene.flow["wind"].velocity
    np.testing.assert_allclose(wind, solved_wind, rtol=1e-5, atol=1e-6)
    assert report["stats"]["iterations"] == len(report["history"]) >= 1
    assert report["files"] == {"solved": "solved.toml", "picture": "trajectories.png",
                               "report": "report.json"}


def test_solve_picture_shows_before_and_after(solved):
    image = matplotlib.image.imread(solved[3] / "trajectories.png")
    assert image.shape[1] > image.shape[0] > 200  # two columns side by side
    rgb = image[..., :3]
    assert rgb.std() > 0.05
    half = rgb.shape[1] // 2
    assert not np.allclose(rgb[:, :half], rgb[:, half:2 * half])  # the paths differ


def test_pictures_stretch_a_view_too_flat_to_read_at_one_scale():
    """A 100 m run 1 m wide: the top view is stretched to a readable height (and says so),
    a side view of comparable ranges stays to scale."""
    from aerodiff.cli._pictures import panel_heights

    heights, to_scale = panel_heights(np.array([100.0, 1.0, 40.0]), 5.5)
    assert heights[1] >= 1.6 and not to_scale[1]
    assert heights[0] == pytest.approx(5.5 * 40 / 100) and to_scale[0]


def test_interrupted_solve_still_writes_its_best_design(tmp_path, monkeypatch):
    """Ctrl-C during the solve: the best design so far is written, and the status says the
    solve did not succeed."""
    original = scene_io.Problem.solve

    def interrupt_at_step_two(self, **options):
        calls = []

        def callback(**info):
            calls.append(info["loss"])
            if len(calls) == 2:
                raise KeyboardInterrupt

        return original(self, callback=callback, **options)

    monkeypatch.setattr(scene_io.Problem, "solve", interrupt_at_step_two)
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(SOLVE_TOML)
    status, stdout, stderr = run(["solve", str(scene_file), "--out", str(tmp_path / "out"),
                                  "--quiet"])
    assert status == cli.EXIT_NOT_SOLVED == 3, stdout + stderr
    assert "step   1" not in stdout  # quiet
    assert "not solved: interrupted" in stdout and "exit status 3" in stdout
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["result"] == {"outcome": "interrupted", "successful": False,
                                "message": Outcome.interrupted.message}
    assert len(report["history"]) == 2
    kept = scene_io.load(tmp_path / "out" / "solved.toml").scene.flow["wind"].velocity
    np.testing.assert_allclose(kept, report["parameters"]["after"]["flow.wind.velocity"],
                               rtol=1e-5, atol=1e-6)
    assert not np.allclose(kept, [0.5, 0.0, 0.0])  # a solver step's design, not the start
    assert (tmp_path / "out" / "trajectories.png").is_file()


@pytest.mark.parametrize("change, message", [
    (lambda t: t.replace('kind = "Uniform"', "kind = Uniform"), "not valid TOML"),
    (lambda t: t.replace("max_steps = 20", "max_steps = 20\nsteps = 2"),
     "[solve] steps: unknown key"),
    (lambda t: t.split("[[targets]]")[0] + "[free]" + t.split("[free]")[1],
     "no [[targets]]: nothing to solve for"),
    (lambda t: t.replace('[free]\nnames = ["flow.wind.velocity"]\n', ""), "no [free] table"),
    (lambda t: t.replace("drag = 4e-2", "drag = 400.0"), "too stiff"),  # fails in solve()
    # refused by solve() before compiling, in the scene file's terms
    (lambda t: t.replace("max_steps = 20", "max_steps = 20\npolish = 3"),
     "[solve] polish = 3 polishes a goal Capture through a mouth"),
])
def test_bad_scene_file_fails_with_status_2_and_writes_nothing(tmp_path, change, message):
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(change(SOLVE_TOML))
    status, _, stderr = run(["solve", str(scene_file), "--out", str(tmp_path / "out")])
    assert status == 2
    assert stderr.startswith(f"aerodiff solve: error: {scene_file}") and message in stderr
    assert not (tmp_path / "out").exists()
    if message == "too stiff":  # the advice names the scene file's keys, not Python's
        assert re.search(r"\[solve\] substeps = \d+", stderr), stderr
        assert "check_stability" not in stderr and "substeps=" not in stderr


@pytest.mark.parametrize("argv, message", [
    (["solve"], "required"),
    (["solve", "scene.toml", "--max-steps", "x"], "invalid int value"),
    (["solve", "scene.toml", "--max-steps", "0"], "--max-steps must be a positive integer"),
    (["solve", "scene.toml", "--polish", "-1"], "--polish must be a whole number of steps"),
    (["solve", "missing.toml"], "missing.toml: no such scene file"),
])
def test_solve_usage_errors(argv, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status, _, stderr = run(argv)
    assert status == 2 and message in stderr
    assert not (tmp_path / "aerodiff-out").exists()


def test_solve_help_documents_the_exit_status():
    status, stdout, _ = run(["solve", "--help"])
    assert status == 0
    assert "--out" in stdout and "--max-steps" in stdout and "--quiet" in stdout
    assert "status 0" in stdout and "3: not solved" in stdout


def test_demo_solves_a_design_problem(tmp_path, capsys):
    """`aerodiff demo path --small` solves the built-in problem and writes its report."""
    out = tmp_path / "path"
    assert cli.main(["demo", "path", "--small", "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    before, after = report["targets"]["before"][0], report["targets"]["after"][0]
    assert after["met"] > before["met"]
    assert report["goals"] == [0] and report["success"]["after"] == after["fraction"]
    assert report["stats"]["iterations"] >= 1
    image = matplotlib.image.imread(out / "trajectories.png")
    assert image.std() > 0.01
    assert "solve:" in capsys.readouterr().out
    frames = _gif_frames(out / "animation.gif")  # the solved design, 4 frames per second
    assert len(frames) == round(scenes.get("path", small=True)[1].t1 * 4) + 1
    assert np.abs(frames[-1] - frames[0]).max() > 0.2


def test_demo_body_option_picks_particle_leaves(tmp_path):
    """`--body particles` on the cyclone bin: its test size has 30 particle leaves (12
    six-triangle leaves without the option)."""
    out = tmp_path / "cyclone_bin"
    argv = ["demo", "cyclone_bin", "--small", "--forward", "--no-animation", "--out", str(out)]
    assert cli.main([*argv, "--body", "particles"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bodies"]["leaves"]["count"] == 30
    assert summary["parameters"]["bodies"]["leaves"]["type"] == "Particles"


def test_demo_no_animation(tmp_path):
    out = tmp_path / "leaves"
    assert cli.main(["demo", "leaves", "--small", "--no-animation", "--out", str(out)]) == 0
    assert (out / "summary.json").is_file() and not (out / "animation.gif").exists()
