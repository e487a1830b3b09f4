"""Run time of each design notebook at full size, top to bottom, in a fresh kernel.

The tests run the notebooks at small size (``AERODIFF_SMALL=1``); this runs them as a user
does, at the sizes they are written for, and reports each one's wall time in JSON (the
issue's bar: under 3 minutes each). ``--out DIR`` keeps the executed notebooks (with their
pictures) there.

    python benchmarks/bench_notebooks.py
    python benchmarks/bench_notebooks.py --out /tmp/executed 03_inverse_bin
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
BAR_S = 180.0


def main(argv=None) -> dict:
    import nbclient
    import nbformat

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="notebook stems (default: all)")
    ap.add_argument("--out", type=pathlib.Path, help="folder for the executed notebooks")
    ap.add_argument("--timeout", type=float, default=600.0, help="per cell, s")
    args = ap.parse_args(argv)

    paths = sorted((ROOT / "notebooks").glob("*.ipynb"))
    if args.names:
        paths = [p for p in paths if p.stem in args.names]
        if not paths:
            raise SystemExit(f"no notebook named {args.names}")
    os.environ.pop("AERODIFF_SMALL", None)
    # the kernel's inline backend, as in Jupyter: every figure is rendered, as a user sees it
    os.environ.pop("MPLBACKEND", None)
    rows = []
    for path in paths:
        nb = nbformat.read(path, as_version=4)
        with tempfile.TemporaryDirectory() as work:
            client = nbclient.NotebookClient(nb, timeout=args.timeout, kernel_name="python3",
                                             resources={"metadata": {"path": work}})
            start = time.perf_counter()
            error = None
            try:
                client.execute()
            except nbclient.exceptions.CellExecutionError as e:
                error = str(e).splitlines()[-1] if str(e) else repr(e)
            seconds = time.perf_counter() - start
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            nbformat.write(nb, args.out / path.name)
        rows.append({"notebook": path.name, "seconds": seconds, "error": error,
                     "under_bar": error is None and seconds < BAR_S})
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    out = {"benchmark": "notebooks", "size": "full", "bar_s": BAR_S, "notebooks": rows,
           "all_under_bar": all(r["under_bar"] for r in rows)}
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    sys.exit(0 if main()["all_under_bar"] else 1)
