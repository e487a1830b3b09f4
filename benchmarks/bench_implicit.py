"""Implicit and constraint leaf springs against the explicit reference on the cyclone bin
(issue 13).

    python benchmarks/bench_implicit.py                 # 100 leaves timed, 1,000 for statistics
    python benchmarks/bench_implicit.py --quick         # 20 leaves timed, 100 for statistics

Scene: ``aerodiff.scenes.get("cyclone_bin")`` (its leaves: 30 N/m springs, 0.01 N s/m
damping), 4 s at dt = 1/240 s, frames every 4 steps. Modes: the leaves as drawn
(``spring_integration="explicit"``, the reference) at the scene's substeps; the same leaves
with ``spring_integration="implicit"`` at the fewest substeps the stability check accepts
for them, and at one substep (``check_stability=False``); ``spring_integration="xpbd"``
(constraints and implicit drag) at the substeps the check accepts (one). Forward: every
mode compiled first, then ``--repeats`` interleaved rounds, medians. Value+gradient: mean squared
distance of the final centroids from the mouth's centre w.r.t. the flow's float leaves,
over ``--vg-t1`` s (default checkpointing). Statistics over ``--stats-n`` leaves (seed 0):
lift fraction (centroid above 0.5 m at some frame), caught fraction (the cyclone_bin
problem's "mouth" target through ``aerodiff.report``) and mean distance travelled (path
length of the centroid over the frames; also the final displacement).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import _common as C

DT = 1 / 240
T1 = 4.0


def with_springs(scene, mode):
    import equinox as eqx

    leaves = dataclasses.replace(scene["leaves"], spring_integration=mode)
    return eqx.tree_at(lambda s: s.bodies["leaves"], scene, leaves)


def modes(scene, settings):
    from aerodiff import scenes

    implicit = with_springs(scene, "implicit")
    xpbd = with_springs(scene, "xpbd")
    return {
        "explicit": (scene, settings.substeps, True),
        "implicit_checked": (implicit, scenes.stable_substeps(implicit, DT), True),
        "implicit_1": (implicit, 1, False),
        "xpbd_checked": (xpbd, scenes.stable_substeps(xpbd, DT), True),
    }


def simulate(scene, substeps, checked, t1=T1, **kw):
    import aerodiff as ad

    return ad.simulate(scene, t1, DT, save_every=4, substeps=substeps,
                       check_stability=checked, throw=False, **kw)


def forward_times(n: int, repeats: int) -> dict:
    import jax

    import aerodiff as ad

    scene, settings = ad.scenes.get("cyclone_bin", n=n)
    runs = modes(scene, settings)
    out = {name: {"substeps": sub, "compile_s": 0.0, "times_s": []}
           for name, (_, sub, _) in runs.items()}
    for name, (sc, sub, checked) in runs.items():
        t0 = time.perf_counter()
        jax.block_until_ready(simulate(sc, sub, checked).finite)
        out[name]["compile_s"] = time.perf_counter() - t0
    for _ in range(repeats):
        for name, (sc, sub, checked) in runs.items():
            t0 = time.perf_counter()
            traj = simulate(sc, sub, checked)
            jax.block_until_ready(traj.finite)
            out[name]["times_s"].append(time.perf_counter() - t0)
            out[name]["finite"] = bool(traj.finite.all())
    for row in out.values():
        row["median_s"] = statistics.median(row["times_s"])
        row["compile_s"] -= row["median_s"]
    ref = out["explicit"]["median_s"]
    for row in out.values():
        row["speedup_vs_explicit"] = ref / row["median_s"]
    return out


def value_and_grad_times(n: int, t1: float, repeats: int) -> dict:
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import aerodiff as ad

    scene, settings = ad.scenes.get("cyclone_bin", n=n)
    runs = modes(scene, settings)
    mouth = jnp.asarray([0.0, 0.0, 0.9])
    fns = {}
    for name, (sc, sub, checked) in runs.items():
        def loss(flow, sc=sc, sub=sub, checked=checked):
            s = eqx.tree_at(lambda s: s.flow, sc, flow)
            traj = simulate(s, sub, checked, t1=t1)
            return jnp.mean(jnp.sum((traj["leaves"].centroids[-1] - mouth) ** 2, -1))

        fwd = eqx.filter_jit(loss)
        vg = eqx.filter_jit(eqx.filter_value_and_grad(loss))
        fns[name] = (sc.flow, fwd, vg)
    out = {}
    for name, (flow, fwd, vg) in fns.items():
        t0 = time.perf_counter()
        _, g = jax.block_until_ready(vg(flow))
        out[name] = {"vg_compile_s": time.perf_counter() - t0, "vg": [], "fwd": [],
                     "grad_finite": bool(all(jnp.all(jnp.isfinite(a)) for a in
                                             jax.tree.leaves(eqx.filter(g, eqx.is_array))))}
        jax.block_until_ready(fwd(flow))
    for _ in range(repeats):
        for name, (flow, fwd, vg) in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fwd(flow))
            out[name]["fwd"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            jax.block_until_ready(vg(flow))
            out[name]["vg"].append(time.perf_counter() - t0)
    for row in out.values():
        row["fwd_median_s"] = statistics.median(row.pop("fwd"))
        row["vg_median_s"] = statistics.median(row.pop("vg"))
        row["vg_over_fwd"] = row["vg_median_s"] / row["fwd_median_s"]
    ref = out["explicit"]["vg_median_s"]
    for row in out.values():
        row["vg_speedup_vs_explicit"] = ref / row["vg_median_s"]
    return out


def motion_statistics(n: int) -> dict:
    import numpy as np

    import aerodiff as ad

    scene, settings = ad.scenes.get("cyclone_bin", n=n)
    mouth = [t for t in ad.scenes.problem("cyclone_bin").targets if t.name == "mouth"]
    out = {}
    for name, (sc, sub, checked) in modes(scene, settings).items():
        traj = simulate(sc, sub, checked)
        c = np.asarray(traj["leaves"].centroids, np.float64)  # (F, L, 3)
        finite = np.all(np.isfinite(c), axis=(0, 2))
        rep = ad.report(mouth, traj)[0]
        path = np.linalg.norm(np.diff(c, axis=0), axis=-1).sum(0)
        out[name] = {
            "substeps": sub, "finite_leaves": int(finite.sum()),
            "lift_fraction": float(np.mean(np.nanmax(c[..., 2], 0) > 0.5)),
            "caught_fraction": float(rep["fraction"]) if "fraction" in rep else rep,
            "mean_path_m": float(np.mean(path[finite])),
            "mean_displacement_m": float(np.mean(np.linalg.norm(c[-1] - c[0], axis=-1)[finite])),
        }
    ref = out["explicit"]
    for row in out.values():
        row["lift_points_vs_explicit"] = 100 * (row["lift_fraction"] - ref["lift_fraction"])
        if isinstance(row["caught_fraction"], float):
            row["caught_points_vs_explicit"] = 100 * (row["caught_fraction"]
                                                      - ref["caught_fraction"])
        row["path_rel_vs_explicit"] = row["mean_path_m"] / ref["mean_path_m"] - 1
    return out


def _load() -> list[float]:
    """The 1, 5 and 15 minute load averages (as uptime prints them)."""
    import os

    return [round(x, 2) for x in os.getloadavg()]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=100, help="leaves timed (default 100)")
    ap.add_argument("--stats-n", type=int, default=1000, help="leaves for the statistics")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--vg-t1", type=float, default=1.0, help="s simulated for value+gradient")
    ap.add_argument("--vg-repeats", type=int, default=3)
    ap.add_argument("--skip", default="", help="comma list of: fwd, vg, stats")
    ap.add_argument("--quick", action="store_true", help="20 leaves, 100 for statistics")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    if a.quick:
        a.n, a.stats_n, a.repeats, a.vg_repeats, a.vg_t1 = 20, 100, 2, 1, 0.25
    skip = set(filter(None, a.skip.split(",")))
    res = {"benchmark": "bench_implicit", "started": time.strftime("%Y-%m-%d %H:%M:%S"),
           "load_start": _load(),
           "machine": C.machine(), "scene": "cyclone_bin", "t1": T1, "dt": DT,
           "leaves": a.n, "stats_leaves": a.stats_n}
    if "fwd" not in skip:
        C.log(f"forward, {a.n} leaves, {a.repeats} interleaved rounds")
        res["forward"] = forward_times(a.n, a.repeats)
        for k, r in res["forward"].items():
            C.log(f"  {k}: substeps {r['substeps']} median {1e3 * r['median_s']:.0f} ms "
                  f"({r['speedup_vs_explicit']:.2f}x)")
    if "vg" not in skip:
        C.log(f"value+gradient, {a.n} leaves over {a.vg_t1} s")
        res["value_and_grad"] = value_and_grad_times(a.n, a.vg_t1, a.vg_repeats)
        for k, r in res["value_and_grad"].items():
            C.log(f"  {k}: vg {1e3 * r['vg_median_s']:.0f} ms = {r['vg_over_fwd']:.2f}x fwd")
    if "stats" not in skip:
        C.log(f"motion statistics, {a.stats_n} leaves")
        res["statistics"] = motion_statistics(a.stats_n)
        for k, r in res["statistics"].items():
            C.log(f"  {k}: {r}")
    res["load_end"] = _load()
    C.print_json(res, a.out, indent=1)


if __name__ == "__main__":
    main()
