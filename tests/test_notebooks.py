"""The design notebooks run top to bottom (small sizes), and are stored with the outputs of
one full-size run (``python notebooks/regenerate.py``), modest in size."""

import os
import pathlib

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
TIMEOUT_S = 150  # per cell; all of them together run in well under 3 minutes when small


def test_the_notebooks_are_found():
    """The parametrised tests below run per notebook: an empty glob would run none."""
    assert NOTEBOOKS, "no notebooks/*.ipynb found"


MAX_NOTEBOOK_KB = 500  # a notebook file with its outputs (01, four streamline plots: 400)
MAX_FIGURE_KB = 120  # one inline figure (regenerate.py draws JPEGs at 80 dpi)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_stored_with_the_outputs_of_one_run(path):
    """Every code cell ran, in order, in one run (notebooks/regenerate.py), without an error;
    the outputs are small: modest figures, no animation or video, no timings."""
    import base64

    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    counts = [c.execution_count for c in code]
    assert counts == list(range(1, len(code) + 1)), (
        f"{path.name}: not run top to bottom in one run: python notebooks/regenerate.py")
    assert any(c.outputs for c in code), f"{path.name}: stored without outputs"
    for i, cell in enumerate(code):
        assert "execution" not in cell.metadata, f"{path.name}: code cell {i}: timings stored"
        for out in cell.outputs:
            assert out.output_type != "error", f"{path.name}: code cell {i} raised"
            data = out.get("data", {})
            assert not {"image/gif", "video/mp4", "text/html"} & set(data), (
                f"{path.name}: code cell {i}: an animation or HTML embedded")
            for mime in {"image/png", "image/jpeg"} & set(data):
                kb = len(base64.b64decode(data[mime])) / 1024
                assert kb <= MAX_FIGURE_KB, f"{path.name}: code cell {i}: a {kb:.0f} KB figure"
    assert path.stat().st_size <= MAX_NOTEBOOK_KB * 1024, f"{path.name}: too big"


@pytest.fixture(scope="module")
def kernel_env():
    # The kernel is python3 from ipykernel in this environment; it imports this checkout.
    env = {"AERODIFF_SMALL": "1", "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path, kernel_env, tmp_path):
    nb = nbformat.read(path, as_version=4)
    # "python3" is ipykernel's kernel for this interpreter (sys.executable).
    client = nbclient.NotebookClient(
        nb, timeout=TIMEOUT_S, kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}})
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as e:
        pytest.fail(f"{path.name}: a cell raised:\n{e}")
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors, f"{path.name}: {errors}"
