"""Gradient memory against the number of steps (issue 2: T = 10,000 within 4x of T = 1,000).

    python benchmarks/bench_memory.py                       # N = 10000, T = 1000 and 10000, nested
    python benchmarks/bench_memory.py --n 1000 --checkpoints nested,step --steps 1000 10000

The peer scene (``_common.peer_scene``) with a final-state loss, mean |x_T - (3, 0, 1)|^2;
value and gradient w.r.t. every float leaf of the flow. For each (checkpoint, T) a fresh
process lowers and compiles ``jax.jit(jax.value_and_grad(loss))`` (nothing is run) and
reports XLA's ``memory_analysis()``: temp_size_in_bytes is the scratch memory of the whole
program, the residuals that reverse mode keeps included. Prints JSON with the ratio of each
T's temp memory to the smallest T's.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import _common as C

BAR = 4.0  # the limit on temp(T = 10,000) / temp(T = 1,000)


def worker(checkpoint: str, n: int, m: int, t: int) -> dict:
    import jax

    scene = C.peer_scene(n, m)
    loss = C.final_state_loss(t, checkpoint)
    t0 = time.perf_counter()
    lowered = jax.jit(jax.value_and_grad(loss)).lower(scene.flow, scene)
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    state_bytes = 6 * 4 * n  # x and v of N particles, float32
    out = dict(checkpoint=checkpoint, N=n, M=m, T=t, compile_s=compile_s,
               state_mb=state_bytes / 2**20)
    if mem is None:
        return dict(out, error="memory_analysis() unavailable on this backend")
    out.update(temp_bytes=int(mem.temp_size_in_bytes),
               argument_bytes=int(mem.argument_size_in_bytes),
               output_bytes=int(mem.output_size_in_bytes),
               generated_code_bytes=int(mem.generated_code_size_in_bytes))
    out["temp_mb"] = out["temp_bytes"] / 2**20
    out["temp_in_states"] = out["temp_bytes"] / state_bytes  # how many (x, v) copies
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=10000, help="particles (default 10000)")
    ap.add_argument("--m", type=int, default=8, help="vortex + sink pairs (default 8)")
    ap.add_argument("--steps", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--checkpoints", default="nested", help="e.g. nested,step")
    ap.add_argument("--quick", action="store_true", help="N = 1000, T = 100 and 1000")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    if a.worker:
        ck, *w = a.worker
        C.emit(worker(ck, *map(int, w)))
        return
    if a.quick:
        a.n, a.steps = 1000, [100, 1000]
    steps = sorted(a.steps)
    res = dict(benchmark="bench_memory", started=time.strftime("%Y-%m-%d %H:%M:%S"),
               machine=C.machine(), N=a.n, M=a.m, steps=steps, rows=[], ratios={})
    for ck in a.checkpoints.split(","):
        by_t = {}
        for t in steps:
            C.log(f"memory {ck} N={a.n} M={a.m} T={t}")
            r = C.spawn([sys.executable, __file__, "--worker", ck, a.n, a.m, t])
            if "error" in r:
                C.log(f"  FAILED: {r.get('stderr_tail', r['error'])[-600:]}")
            else:
                C.log(f"  temp {r['temp_mb']:.2f} MiB ({r['temp_in_states']:.1f} states), "
                      f"compile {r['compile_s']:.1f} s")
                by_t[t] = r
            res["rows"].append(r)
        if steps[0] in by_t:
            base = by_t[steps[0]]["temp_bytes"]
            for t, r in by_t.items():
                if t == steps[0]:
                    continue
                ratio = r["temp_bytes"] / base if base else math.inf
                res["ratios"][f"{ck} T={t}/T={steps[0]}"] = ratio
                if (steps[0], t) == (1000, 10000):
                    res.setdefault("meets_issue_bar", {})[ck] = ratio <= BAR
    res["bar"] = f"temp(T=10000) / temp(T=1000) <= {BAR} with checkpoint='nested'"
    text = json.dumps(res, indent=1)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text)
    print(text)


if __name__ == "__main__":
    main()
