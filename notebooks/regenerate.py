"""Run every notebook top to bottom and save it with its outputs, in place.

    python notebooks/regenerate.py                    # all of notebooks/*.ipynb, full size
    python notebooks/regenerate.py notebooks/05_design_from_scratch.ipynb

The notebooks are stored with their outputs so that a reader sees the results without
running anything; this script is the one way they are made. Each runs at full size (not
``AERODIFF_SMALL``, which the tests use) in a fresh kernel of this interpreter, importing
this checkout, in a temporary folder (what a notebook writes stays out of the repository).
Figures are inline JPEGs at 80 dpi and no execution timings are recorded, so the files stay
small and a rerun changes only what the code changed. A cell that raises stops the script
with its notebook and cell (the file is then left as it was).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 600  # per cell, at full size
# the kernel's inline figures: modest PNGs (IPython's own configuration, not the notebooks')
# (JPEG at quality 80: a streamline plot is a third of its PNG, and reads the same)
KERNEL_CONFIG = ('c.InlineBackend.figure_formats = {"jpeg"}\n'
                 'c.InlineBackend.rc = {"figure.dpi": 80}\n'
                 'c.InlineBackend.print_figure_kwargs = {"bbox_inches": "tight", '
                 '"pil_kwargs": {"quality": 80}}\n')


def regenerate(path: Path, folder: Path) -> float:
    """Execute the notebook ``path`` in ``folder`` and write it back with its outputs;
    returns the seconds it took."""
    import nbclient
    import nbformat

    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3",
                                     record_timing=False,
                                     resources={"metadata": {"path": str(folder)}})
    t0 = time.perf_counter()
    client.execute()
    seconds = time.perf_counter() - t0
    nb.metadata.pop("widgets", None)  # widget state: nothing a reader of the file can use
    nbformat.write(nb, path)
    return seconds


def main(paths: list[str]) -> int:
    notebooks = [Path(p).resolve() for p in paths] or sorted((ROOT / "notebooks").glob("*.ipynb"))
    with tempfile.TemporaryDirectory() as tmp:
        ipython_dir = Path(tmp) / "ipython"
        (ipython_dir / "profile_default").mkdir(parents=True)
        (ipython_dir / "profile_default" / "ipython_kernel_config.py").write_text(KERNEL_CONFIG)
        os.environ.pop("AERODIFF_SMALL", None)
        os.environ.pop("MPLBACKEND", None)  # the kernel's inline backend draws the figures
        os.environ["IPYTHONDIR"] = str(ipython_dir)
        os.environ["PYTHONPATH"] = os.pathsep.join(
            [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
        for path in notebooks:
            folder = Path(tmp) / path.stem
            folder.mkdir()
            print(f"{path.relative_to(ROOT)} ...", flush=True)
            seconds = regenerate(path, folder)
            print(f"  {seconds:.0f} s, {path.stat().st_size // 1024} KB", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
