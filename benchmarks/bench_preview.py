"""Latency of the live preview: what one slider change costs in a notebook.

A change runs ``Preview.update`` (the compiled simulation, the compiled streamline tracer and
the artists' update) and then the figure's rendering to PNG, which is what the notebook's
inline display (and ``Preview.widget``) does with the figure after each change. Both are
timed, separately and together, over a sweep of slider values, after a warm-up change; the
median and the worst are reported in JSON.

    python benchmarks/bench_preview.py                    # cyclone_bin, 100 point leaves
    python benchmarks/bench_preview.py --body leaves      # 100 six-triangle leaves
    python benchmarks/bench_preview.py --no-streamlines
    python benchmarks/bench_preview.py --body leaves --springs xpbd   # Leaves(spring_integration)

The issue's bar: 200 ms per change at 100 leaves.
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import sys
import time

import matplotlib

matplotlib.use("Agg")

import numpy as np

import aerodiff as ad
from aerodiff.preview import Preview


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--body", choices=("particles", "leaves"), default="particles")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--changes", type=int, default=12)
    ap.add_argument("--no-streamlines", action="store_true")
    ap.add_argument("--springs", choices=("explicit", "implicit", "xpbd"), default=None,
                    help="the six-triangle leaves' spring_integration (default as drawn)")
    args = ap.parse_args(argv)

    scene, settings = ad.scenes.get("cyclone_bin", n=args.n, body=args.body)
    if args.springs is not None and args.body == "leaves":
        import dataclasses

        import equinox as eqx

        leaves = dataclasses.replace(scene["leaves"], spring_integration=args.springs)
        scene = eqx.tree_at(lambda s: s.bodies["leaves"], scene, leaves)
    params = {"flow.cyclone.strength": (-10.0, 10.0), "flow.wind.velocity[0]": (0.0, 6.0)}
    t0 = time.perf_counter()
    pv = Preview(scene, params, t1=settings.t1, dt=settings.dt,
                 streamlines=not args.no_streamlines)
    pv.figure.savefig(io.BytesIO(), format="png")
    build_s = time.perf_counter() - t0

    rng = np.random.default_rng(0)
    sim, update, render, total = [], [], [], []
    for i in range(args.changes + 1):
        name = list(params)[i % 2]
        lo, hi = params[name]
        start = time.perf_counter()
        pv.update(**{name: float(rng.uniform(lo, hi))})
        mid = time.perf_counter()
        pv.figure.savefig(io.BytesIO(), format="png")
        end = time.perf_counter()
        if i == 0:  # warm-up: the first change after construction
            continue
        sim.append(pv.last_simulate_s)
        update.append(mid - start)
        render.append(end - mid)
        total.append(end - start)

    def ms(xs):
        return {"median": 1e3 * statistics.median(xs), "max": 1e3 * max(xs)}

    out = {
        "benchmark": "preview",
        "scene": "cyclone_bin",
        "body": args.body,
        "springs": args.springs,
        "substeps": pv.substeps,
        "n": args.n,
        "streamlines": not args.no_streamlines,
        "steps": round(settings.t1 / settings.dt) * pv.substeps,
        "changes": args.changes,
        "build_and_compile_s": build_s,
        "simulate_ms": ms(sim),
        "update_ms": ms(update),
        "render_png_ms": ms(render),
        "change_ms": ms(total),
        "bar_ms": 200.0,
        "meets_bar": 1e3 * statistics.median(total) <= 200.0,
    }
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
