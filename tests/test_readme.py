"""The documentation's Python examples run as pasted and do what the text around them says.

Every ```python block of README.md and docs/*.md runs, in order, in one namespace per file
(the blocks of a page build on each other), in a temporary folder (they write pictures).
The README's claims are then checked on what the blocks left behind.
"""

import contextlib
import io
import re
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```\s*$", re.MULTILINE | re.DOTALL)


def python_blocks(page: Path) -> list[str]:
    return BLOCK.findall(page.read_text())


def run_page(page: Path, folder: Path, monkeypatch) -> tuple[dict, str]:
    """Run the page's blocks in order in one namespace; returns it and what they printed."""
    monkeypatch.chdir(folder)
    namespace: dict = {"__name__": "__main__"}
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        for i, block in enumerate(python_blocks(page)):
            exec(compile(block, f"{page.name}, python block {i + 1}", "exec"), namespace)
    return namespace, printed.getvalue()


def test_the_readme_has_the_examples_this_file_checks():
    assert len(python_blocks(ROOT / "README.md")) == 4


def test_docs_examples_run(tmp_path, monkeypatch):
    """docs/*.md: every page's blocks run without an exception."""
    for page in PAGES[1:]:
        if python_blocks(page):
            folder = tmp_path / page.stem
            folder.mkdir()
            run_page(page, folder, monkeypatch)


def test_readme_examples_run_and_do_what_the_text_says(tmp_path, monkeypatch):
    ns, printed = run_page(ROOT / "README.md", tmp_path, monkeypatch)
    # the library: the wind at a point, 20 point leaves simulated for 2 s
    assert np.shape(ns["v"]) == (1, 3)
    assert ns["traj"].times.shape == (241,)
    x = np.asarray(ns["traj"]["leaves"].positions)
    assert x.shape == (241, 20, 3)
    # "fall at 1.5 m/s in still air": the defaults
    assert ns["leaves"].terminal_speed(9.81) == pytest.approx(1.5, rel=0.01)
    # "drift about 2 m downwind and sink about half a metre"
    drift, sink = (x[-1] - x[0]).mean(0)[[0, 2]]
    assert 1.7 < drift < 2.3 and -0.8 < sink < -0.3, (drift, sink)
    assert x[..., 2].min() > 0.0  # not on the ground
    # rigs and emission: "14 of the 20 are in the bin at 2 s", released one by one
    assert "14 of 20 leaves in the bin at 2 s" in printed
    z = np.asarray(ns["chased"]["leaves"].positions)[:, -1, 2]
    assert np.all(z[ns["chased"].times <= 1.0] == z[0])  # the last waits until 1 s
    # wind around obstacles: "draws air in through the wall at 3.6 m/s; around the bin none
    # comes through it ... 27 m/s down instead of 7"
    free, walled = (np.asarray(f(ns["points"])) for f in (ns["sink"], ns["walled"].wind))
    assert free[0, 0] < -3.0 and walled[0, 0] > 0.0
    assert walled[1, 2] < 3.0 * free[1, 2] < 0.0
    # inverse design: "none of the 20 in the ball to begin with ... brings all 20 there"
    result = ns["result"]
    assert result.result.successful, result.message
    assert [r["met"] for r in result.initial_report] == [0]
    assert [(r["met"], r["total"]) for r in result.report] == [(20, 20)]
    assert "every goal target is met by every body" in printed
    # "a stronger, steeper breeze (about 2 m/s downwind and 1.8 m/s up)", "in about 7 steps"
    wind = result.parameters["flow.wind.velocity"]
    assert 1.6 < wind[0] < 2.5 and 1.4 < wind[2] < 2.2, wind
    assert len(result.history) <= 12
    for picture in ("paths.png", "solved.png"):
        assert (tmp_path / picture).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
