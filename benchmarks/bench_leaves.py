"""Six-triangle leaves in the peers' flow: forward and value+gradient times (issue 2).

    python benchmarks/bench_leaves.py                  # 200 leaves, T = 1000 steps of 1/240 s
    python benchmarks/bench_leaves.py --quick          # 20 leaves, T = 100

Scene: the peers' flow (``_common.peer_flow``: uniform (1, 0, 0) + 8 coincident softened line
vortex / line sink pairs) and ``ad.Leaves.random(n, key(0), Box([-2, -2, 1], [2, 2, 3]))``
with the library's default leaves (7 vertices, 6 triangles, 1-1.5 g), real gravity
(0, 0, -9.81) and the default ``ad.Ground()`` at z = 0, so leaves fall, land and slide. The
substeps are the fewest the simulator's stability check accepts at dt = 1/240 (1 for this
scene; ``--substeps`` overrides). Loss: mean |centroid_T - (3, 0, 1)|^2 over the leaves;
the gradient is w.r.t. every float leaf of the flow. Each mode runs in a fresh process:
warm-up (compile), then ``--repeats`` timed calls; median and compile_s = first - median.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import _common as C

GRAVITY = (0.0, 0.0, -9.81)
REGION = ((-2.0, -2.0, 1.0), (2.0, 2.0, 3.0))


def leaf_scene(n: int, m: int, seed: int = 0):
    import jax

    import aerodiff as ad

    leaves = ad.Leaves.random(n, jax.random.key(seed), ad.Box(lo=REGION[0], hi=REGION[1]))
    return ad.Scene(C.peer_flow(C.default_theta(m)), {"leaves": leaves}, ground=ad.Ground(),
                    gravity=GRAVITY)


def needed_substeps(scene) -> int:
    """The fewest substeps the simulator's own stability check accepts at dt = 1/240."""
    from aerodiff import sim

    return max(1, math.ceil(C.DT / sim.max_stable_dt(sim.stability_rates(scene)) - 1e-9))


def worker(mode: str, checkpoint: str, n: int, m: int, t: int, substeps: int,
           repeats: int) -> dict:
    import equinox as eqx
    import jax
    import numpy as np

    import aerodiff as ad

    scene = leaf_scene(n, m)
    substeps = substeps or needed_substeps(scene)
    leaves = scene["leaves"]
    verts = leaves.positions.shape[1]
    res = dict(impl="aerodiff", mode=mode, checkpoint=checkpoint, leaves=n, M=m, T=t,
               substeps=substeps, vertices=n * verts, triangles=n * len(leaves.triangles),
               springs=n * len(leaves.springs), repeats=repeats,
               n_flow_params=C.float_leaves(scene.flow))
    # a plain run first: it raises if the scene is refused as too stiff or turns non-finite
    traj = ad.simulate(scene, t1=t * C.DT, dt=C.DT, save_every=t, substeps=substeps,
                       checkpoint=checkpoint)
    z = np.asarray(traj["leaves"].centroids[-1][:, 2])
    res["final_centroid_z"] = dict(min=float(z.min()), median=float(np.median(z)),
                                   max=float(z.max()))
    loss = C.final_state_loss(t, checkpoint, body="leaves", substeps=substeps, centroids=True)
    if mode == "fwd":
        f = eqx.filter_jit(loss)

        def fn():
            return float(f(scene.flow, scene))
    else:
        vg = eqx.filter_jit(eqx.filter_value_and_grad(loss))

        def fn():
            return jax.block_until_ready(vg(scene.flow, scene))
    timing = C.time_calls(fn, repeats)
    out = timing.pop("out")
    res.update(timing)
    steps = t * substeps
    res["vertex_steps_per_s"] = n * verts * steps / res["median_s"]
    res["primitive_evaluations"] = float(n * verts) * m * steps  # peers' count: pairs x points
    res["evaluations_per_s"] = res["primitive_evaluations"] / res["median_s"]
    if mode == "fwd":
        res["loss"] = out
    else:
        value, g = out
        res["loss"] = float(value)
        g_all = np.concatenate([np.ravel(a) for a in
                                jax.tree.leaves(eqx.filter(g, eqx.is_inexact_array))])
        res["grad_all_finite"] = bool(np.all(np.isfinite(g_all)))
        res["grad_max_abs"] = float(np.abs(g_all).max())
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", nargs=7, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=200, help="leaves (default 200)")
    ap.add_argument("--m", type=int, default=8, help="vortex + sink pairs (default 8)")
    ap.add_argument("--t", type=int, default=1000, help="steps of 1/240 s (default 1000)")
    ap.add_argument("--substeps", type=int, default=0, help="0: as the stability check needs")
    ap.add_argument("--checkpoints", default="nested", help="e.g. nested,step")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="20 leaves, T = 100, 2 repeats")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    if a.worker:
        mode, ck, *w = a.worker
        C.emit(worker(mode, ck, *map(int, w)))
        return
    if a.quick:
        a.n, a.t = 20, 100
        a.repeats = 2 if a.repeats == 5 else a.repeats
    res = dict(benchmark="bench_leaves", started=time.strftime("%Y-%m-%d %H:%M:%S"),
               machine=C.machine(), leaves=a.n, M=a.m, T=a.t, gravity=GRAVITY,
               region=REGION, rows=[], median_ms={}, compile_s={})
    for ck in a.checkpoints.split(","):
        for mode in ("fwd", "vg"):
            C.log(f"leaves {mode} {ck} n={a.n} T={a.t}")
            r = C.spawn([sys.executable, __file__, "--worker", mode, ck, a.n, a.m, a.t,
                         a.substeps, a.repeats])
            if "error" in r:
                C.log(f"  FAILED: {r.get('stderr_tail', r['error'])[-600:]}")
            else:
                key = f"{ck} {mode}"
                res["median_ms"][key] = 1e3 * r["median_s"]
                res["compile_s"][key] = r["compile_s"]
                C.log(f"  median {1e3 * r['median_s']:.1f} ms  compile {r['compile_s']:.2f} s  "
                      f"substeps {r['substeps']}  bg {r['background_cores']:.2f} cores")
            res["rows"].append(r)
    for ck in a.checkpoints.split(","):
        f, g = res["median_ms"].get(f"{ck} fwd"), res["median_ms"].get(f"{ck} vg")
        if f and g:
            res.setdefault("vg_over_fwd", {})[ck] = g / f
    text = json.dumps(res, indent=1)
    if a.out:
        with open(a.out, "w") as fh:
            fh.write(text)
    print(text)


if __name__ == "__main__":
    main()
