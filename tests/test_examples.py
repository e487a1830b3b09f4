"""examples/*.toml, the scene files a user starts from: each loads, says in its header what
it shows, how to run it and what it solves to (measured over instruction sets); one is
solved here at its own size and the others' rough designs simulated (a solve costs about
10 s, most of it compiling), and the results are held to those figures with a margin."""

import re
from pathlib import Path

import pytest

import aerodiff as ad
from aerodiff import io

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FILES = sorted(EXAMPLES.glob("*.toml"))
SOLVED = "keyframe_box"  # solved here (the quickest to compile); the others simulated
MARGIN = 2  # bodies fewer than the low end measured (another CPU's rounding)
# "#   mouth: 1 -> 20-20 of 20 (held out 17-18 of 20)"
MEASURED = re.compile(r"^#\s+(\S+): (\d+) -> (\d+)-(\d+) of (\d+) \(held out (\d+)-(\d+) of \d+\)$",
                      re.MULTILINE)


def measured(path: Path) -> dict[str, tuple[int, ...]]:
    """The header's figures per target name: (before, after low, high, total, held low, high)."""
    return {m[1]: tuple(int(g) for g in m.groups()[1:]) for m in MEASURED.finditer(
        path.read_text())}


def test_the_examples_are_the_four_the_readme_names():
    assert [p.stem for p in FILES] == ["bin", "keyframe_box", "path", "slide"]


def _met(problem, traj) -> dict[str, int]:
    return {t.name: row["met"] for t, row in zip(problem.targets,
                                                 ad.design.report(problem.targets, traj),
                                                 strict=True)}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_each_example_says_what_it_shows_how_to_run_it_and_what_it_gives(path):
    """The header; a measured line per target; the rough design simulated gives the
    header's 'before' counts (within the margin)."""
    text = path.read_text()
    header = text.split("\n\n")[0]
    assert header.startswith(f"# examples/{path.name}: ")
    assert "What it shows:" in header and "Measured (" in header
    assert f"aerodiff solve examples/{path.name}" in header
    problem = io.load(path)
    names = [t.name for t in problem.targets]
    figures = measured(path)
    assert set(figures) == set(names), "a measured line per target, by its name"
    for name, (before, low, high, total, held_low, held_high) in figures.items():
        assert before <= low <= high <= total and held_low <= held_high <= total, name
        assert total == problem.scene.bodies[problem.targets[names.index(name)].bodies].count
    if path.stem != SOLVED:  # the solved one checks its rough design below
        met = _met(problem, ad.simulate(problem.scene, **problem.settings.simulate_kwargs()))
        for name, (before, *_) in figures.items():
            assert abs(met[name] - before) <= MARGIN, (name, met[name], before)


def test_an_example_solves_to_what_its_header_says():
    path = EXAMPLES / f"{SOLVED}.toml"
    problem = io.load(path)
    result = problem.solve(verbose=False)
    assert result.result.successful, result.message
    assert result.holdout_report is not None  # the file has [holdout]
    figures = measured(path)
    for target, before, after, held in zip(problem.targets, result.initial_report,
                                           result.report, result.holdout_report, strict=True):
        name = str(target.name)
        was, low, _, _, held_low, _ = figures[name]
        assert abs(before["met"] - was) <= MARGIN, name
        assert after["met"] >= low - MARGIN, (name, after["met"], low)
        assert held["met"] >= held_low - MARGIN, (name, held["met"], held_low)
