"""aerodiff against the hand-written peers on the peers' scene (issue 2, "Performance").

    python benchmarks/bench_peers.py --peers ../shared/peers --peers-python $PEERS_VENV/bin/python
    python benchmarks/bench_peers.py --quick ...          # smoke run: small size, 2 repeats
    python benchmarks/bench_peers.py --no-peers           # aerodiff only

The scene (``_common.peer_scene``) is built through aerodiff's public API only. Every
measurement runs in a fresh subprocess, one at a time: a warm-up call (it compiles), then
``--repeats`` timed calls; the median is reported and compile_s = first call - median.

aerodiff rows, for each variant (``--checkpoints``): ``simulate``'s checkpoint mode
(nested, step), then optionally ``/spiral`` (the pairs as one SpiralVortex group instead of a
LineVortex and a LineSource group) and ``/theta`` (differentiate only what the peers' theta
holds: wind, centres, strengths; the core radii stay fixed, as the peers' constant rc):
  fwd  jitted loss(flow) (``eqx.filter_jit``; simulate traced inside, as the peers jit theirs)
  vg   jitted ``eqx.filter_value_and_grad`` of the loss w.r.t. every float leaf of the flow
       (core radii included) or, with ``/theta``, w.r.t. the peers' parameters
and once per size ``api``: a plain ``ad.simulate(scene, ...)`` call on a concrete scene
(its Python checks, stability check and result check included) plus the loss.
Peer rows (the peers' own ``Sim`` classes, through their ``run_all.py --worker bench``, run
with ``--peers-python`` in the peers' folder): jax fwd (unrolled), jax_ckpt vg, warp fwd and
vg. Agreement: loss and theta-gradient of aerodiff against the peers' JAX at a small size
(``--check-size``) and at every benchmark size.

Prints one JSON object on stdout (``--out`` also writes it to a file); progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import _common as C
import numpy as np

HERE = os.path.abspath(__file__)
CONFIGS = [(1000, 8, 1000), (10000, 8, 1000)]
QUICK_CONFIGS = [(500, 8, 200)]
CHECK_SIZE = (256, 8, 240)
PEER_ROWS = [("jax", "fwd"), ("jax_ckpt", "vg"), ("warp", "fwd"), ("warp", "vg")]
# the bars: aerodiff fwd <= jax fwd, vg <= jax_ckpt vg; warp/aerodiff >= 3 fwd, >= 2 vg
WARP_BAR = {"fwd": 3.0, "vg": 2.0}


# ----------------------------------------------------------------------------- worker
def variant(name: str) -> tuple[str, str, bool]:
    """``"step"``, ``"step/spiral"``, ``"step/spiral/theta"``, ...: (simulate's checkpoint
    mode, the flow's kind, whether only the peers' theta parameters are differentiated)."""
    checkpoint, *rest = name.split("/")
    flows = [r for r in rest if r in C.FLOW_KINDS]
    return checkpoint, (flows or ["pairs"])[0], "theta" in rest


def theta_only(flow):
    """(differentiated, fixed) parts of ``flow``: the core radii are fixed."""
    import equinox as eqx
    import jax

    spec = jax.tree.map(eqx.is_inexact_array, flow)
    spec = eqx.tree_at(lambda f: [g.core_radius for g in f.groups.values()
                                  if hasattr(g, "core_radius")], spec,
                       replace_fn=lambda _: False)
    return eqx.partition(flow, spec)


def worker(kind: str, name: str, n: int, m: int, t: int, repeats: int) -> dict:
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import aerodiff as ad

    t0 = time.perf_counter()
    checkpoint, flow, only_theta = variant(name)
    scene = C.peer_scene(n, m, kind=flow)
    loss = C.final_state_loss(t, checkpoint)
    res = dict(impl="aerodiff", mode=kind, checkpoint=name, flow=flow, N=n, M=m, T=t,
               repeats=repeats, n_flow_params=C.float_leaves(scene.flow))
    if kind == "api":
        target = jnp.asarray(C.TARGET, jnp.float32)

        def fn():
            traj = ad.simulate(scene, t1=t * C.DT, dt=C.DT, save_every=t, checkpoint=checkpoint)
            x = traj["dust"].positions[-1]
            return float(jnp.mean(jnp.sum((x - target) ** 2, -1)))
    elif kind == "fwd":
        f = eqx.filter_jit(loss)

        def fn():
            return float(f(scene.flow, scene))
    elif only_theta:
        diff, fixed = theta_only(scene.flow)
        res["n_flow_params"] = C.float_leaves(diff)

        @eqx.filter_jit
        def vg(diff, fixed, scene):
            return eqx.filter_value_and_grad(lambda d: loss(eqx.combine(d, fixed), scene))(diff)

        def fn():
            value, g = jax.block_until_ready(vg(diff, fixed, scene))
            return value, eqx.combine(g, jax.tree.map(jnp.zeros_like, fixed))
    else:
        vg = eqx.filter_jit(eqx.filter_value_and_grad(loss))

        def fn():
            return jax.block_until_ready(vg(scene.flow, scene))
    res["setup_s"] = time.perf_counter() - t0
    timing = C.time_calls(fn, repeats)
    out = timing.pop("out")
    res.update(timing)
    if kind == "vg":
        value, g = out
        res["loss"] = float(value)
        res["grad"] = C.flow_grad_to_theta(g).tolist()
        g_all = np.concatenate([np.ravel(a) for a in
                                jax.tree.leaves(eqx.filter(g, eqx.is_inexact_array))])
        res["grad_all_finite"] = bool(np.all(np.isfinite(g_all)))
    else:
        res["loss"] = float(out)
    if kind in ("fwd", "vg"):
        fun = jax.jit(loss if kind == "fwd" else jax.value_and_grad(loss))
        mem = fun.lower(scene.flow, scene).compile().memory_analysis()
        if mem is not None:
            res["xla_temp_mb"] = mem.temp_size_in_bytes / 2**20
    return res


def worker_check(n: int, m: int, t: int, flow: str = "pairs") -> dict:
    """Loss and theta-gradient at a small size (both checkpoint modes give the same)."""
    import equinox as eqx

    scene = C.peer_scene(n, m, kind=flow)
    loss = C.final_state_loss(t, "nested")
    value, g = eqx.filter_jit(eqx.filter_value_and_grad(loss))(scene.flow, scene)
    return dict(impl="aerodiff", flow=flow, N=n, M=m, T=t, loss_vg=float(value),
                loss_fwd=float(eqx.filter_jit(loss)(scene.flow, scene)),
                grad=C.flow_grad_to_theta(g).tolist())


# ----------------------------------------------------------------------------- driver
class Runner:
    def __init__(self, a):
        self.a = a
        self.peers = os.path.abspath(a.peers) if a.peers else None
        self.peers_python = a.peers_python

    def aerodiff(self, *args):
        return C.spawn([sys.executable, HERE, "--worker", *args], wait_quiet_s=self.a.wait_quiet,
                       taskset=self.a.taskset)

    def peer(self, *args):
        return C.spawn([self.peers_python, os.path.join(self.peers, "run_all.py"), "--worker",
                        *args], cwd=self.peers, wait_quiet_s=self.a.wait_quiet,
                       taskset=self.a.taskset)


def rate_fields(r: dict) -> None:
    """Evaluations per second and nominal GFLOP/s (forward FLOPs; x3 for value+grad)."""
    if "error" in r:
        return
    n, m, t = r["N"], r["M"], r["T"]
    r["primitive_evaluations"] = C.primitive_evaluations(n, m, t)
    r["evaluations_per_s"] = r["primitive_evaluations"] / r["median_s"]
    nominal = C.forward_flops(n, m, t) * (1.0 if r["mode"] in ("fwd", "api") else 3.0)
    r["gflops_nominal"] = nominal / r["median_s"] / 1e9


def row_key(r):
    return r["impl"] if r["impl"] != "aerodiff" else f"aerodiff[{r['checkpoint']}]"


def check(runner: Runner, size) -> dict:
    n, m, t = size
    out = dict(N=n, M=m, T=t)
    ref = None
    if runner.peers:
        C.log(f"check peers' jax {n},{m},{t}")
        ref = runner.peer("check", "jax", n, m, t)
        out["jax_ref"] = ref
    for flow in C.FLOW_KINDS:
        C.log(f"check aerodiff ({flow}) {n},{m},{t}")
        ours = runner.aerodiff("check", flow, n, m, t, 0)
        row = dict(aerodiff=ours)
        if ref is not None and "error" not in ref and "error" not in ours:
            row["loss_rel_vs_jax"] = abs(ours["loss_vg"] - ref["loss_vg"]) / abs(ref["loss_vg"])
            row["grad_relinf_vs_jax"] = C.rel_inf(ours["grad"], ref["grad"])
            row["pass"] = row["loss_rel_vs_jax"] < 1e-5 and row["grad_relinf_vs_jax"] < 1e-3
        out[flow] = row
    return out


def bench(runner: Runner, configs, checkpoints, repeats, rounds: int = 1) -> list[dict]:
    """Every row of every size, ``rounds`` times over (each row a fresh process each round)."""
    rows = []
    for rnd in range(rounds):
        for r in bench_round(runner, configs, checkpoints, repeats):
            r["round"] = rnd
            rows.append(r)
    return rows


def bench_round(runner: Runner, configs, checkpoints, repeats) -> list[dict]:
    rows = []
    for n, m, t in configs:
        # forward rows first, then value+grad rows, peers interleaved with aerodiff
        plan = []
        for mode in ("fwd", "vg"):
            plan += [("peer", impl, mode) for impl, md in PEER_ROWS if md == mode]
            # the forward pass has no parameters to choose: /theta only changes the gradient
            plan += [("aerodiff", ck, mode) for ck in checkpoints
                     if not (mode == "fwd" and variant(ck)[2])]
        plan.append(("aerodiff", checkpoints[0], "api"))
        for who, what, mode in plan:
            if who == "peer" and not runner.peers:
                continue
            C.log(f"bench {who} {what} {mode} {n},{m},{t}")
            if who == "peer":
                r = runner.peer("bench", what, mode, n, m, t, repeats)
                r.update(impl=what, mode=mode, N=n, M=m, T=t)
            else:
                r = runner.aerodiff(mode, what, n, m, t, repeats)
                r.update(impl="aerodiff", checkpoint=what, mode=mode, N=n, M=m, T=t)
            if "error" in r:
                C.log(f"  FAILED: {r.get('stderr_tail', '')[-600:]}")
            else:
                rate_fields(r)
                C.log(f"  median {1e3 * r['median_s']:.1f} ms  compile {r['compile_s']:.2f} s  "
                      f"loss {r['loss']:.7g}  bg {r['background_cores']:.2f} cores")
            rows.append(r)
    return rows


def round_ratios(sel: dict, checkpoints) -> tuple[dict, dict]:
    """Ratios to the peers and agreement, from one round's rows keyed (row key, mode)."""
    ratios, agreement = {}, {}
    jax_fwd, jax_vg = sel.get(("jax", "fwd")), sel.get(("jax_ckpt", "vg"))
    for ck in checkpoints:
        for mode, ref in (("fwd", jax_fwd), ("vg", jax_vg)):
            ours = sel.get((f"aerodiff[{ck}]", mode))
            if ours is None:
                continue
            name = f"{ck} {mode}"
            if ref is not None:
                ratios[f"aerodiff/jax_ref {name}"] = ours["median_s"] / ref["median_s"]
                agreement[f"loss_rel_vs_jax {name}"] = (
                    abs(ours["loss"] - ref["loss"]) / abs(ref["loss"]))
                if mode == "vg":
                    agreement[f"grad_relinf_vs_jax {name}"] = C.rel_inf(ours["grad"], ref["grad"])
            warp = sel.get(("warp", mode))
            if warp is not None:
                ratios[f"warp/aerodiff {name}"] = warp["median_s"] / ours["median_s"]
    return ratios, agreement


def summarise(rows, configs, checkpoints) -> list[dict]:
    """Per size: the medians, the ratios to the peers and the agreement at that size.

    With several rounds a ratio is the median of the rounds' ratios (each round's rows ran
    close together in time, so a ratio within a round is what the noisy machine measures
    best); ``ratio_range`` gives the rounds' lowest and highest, ``median_ms`` the median of
    the rounds' medians.
    """
    out = []
    for n, m, t in configs:
        mine = [r for r in rows if (r["N"], r["M"], r["T"]) == (n, m, t) and "error" not in r]
        rounds = sorted({r.get("round", 0) for r in mine})
        by_round = [{(row_key(r), r["mode"]): r for r in mine if r.get("round", 0) == rnd}
                    for rnd in rounds]
        keys = sorted({k for sel in by_round for k in sel}, key=str)
        ms = {f"{k[0]} {k[1]}": 1e3 * float(np.median([sel[k]["median_s"] for sel in by_round
                                                        if k in sel])) for k in keys}
        comp = {f"{k[0]} {k[1]}": float(np.median([sel[k]["compile_s"] for sel in by_round
                                                   if k in sel])) for k in keys}
        per_round = [round_ratios(sel, checkpoints) for sel in by_round]
        values: dict[str, list[float]] = {}  # each ratio over the rounds that have it
        agreement: dict[str, float] = {}  # the worst round's
        for ratios, agree in per_round:
            for name, v in ratios.items():
                values.setdefault(name, []).append(v)
            for name, v in agree.items():
                agreement[name] = max(v, agreement.get(name, v))
        s = dict(N=n, M=m, T=t, rounds=len(rounds), median_ms=ms, compile_s=comp,
                 background_cores_max=max([r["background_cores"] for r in mine], default=None),
                 loadavg_before_max=max([r["loadavg_before"][0] for r in mine
                                         if r.get("loadavg_before")], default=None),
                 ratios={name: float(np.median(v)) for name, v in sorted(values.items())},
                 ratio_range={name: [min(v), max(v)] for name, v in sorted(values.items())},
                 agreement=dict(sorted(agreement.items())))
        bars = {}
        for name, v in s["ratios"].items():
            mode = name.split()[-1]
            bars[name] = v <= 1.0 if name.startswith("aerodiff/") else v >= WARP_BAR[mode]
        s["meets_issue_bar"] = bars
        out.append(s)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument("--peers", help="the peers' folder (with run_all.py, jax_ref.py, warp_ref.py)")
    ap.add_argument("--peers-python", default=None,
                    help="python with jax, warp-lang for the peers (default: this python)")
    ap.add_argument("--no-peers", action="store_true", help="time aerodiff only")
    ap.add_argument("--configs", nargs="*", help="N,M,T ... (default 1000,8,1000 10000,8,1000)")
    ap.add_argument("--checkpoints",
                    default="nested,step,nested/spiral,step/spiral,step/spiral/theta",
                    help="aerodiff variants: simulate's checkpoint mode, then optionally /spiral "
                    "(the pairs as one SpiralVortex group) and /theta (differentiate the "
                    "peers' parameters only)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=1,
                    help="run every row this many times over, interleaved; ratios are the "
                    "median of the rounds' ratios")
    ap.add_argument("--check-size", default=",".join(map(str, CHECK_SIZE)), help="N,M,T")
    ap.add_argument("--no-check", action="store_true", help="skip the small-size agreement check")
    ap.add_argument("--check-only", action="store_true", help="only the agreement check")
    ap.add_argument("--quick", action="store_true", help="smoke run: 500,8,200, 2 repeats")
    ap.add_argument("--wait-quiet", type=float, default=0.0,
                    help="before each worker wait up to this many s for < 0.25 busy cores")
    ap.add_argument("--taskset", help="pin every worker to this CPU list (taskset -c)")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()

    if a.worker:
        kind, *w = a.worker
        if kind == "check":
            C.emit(worker_check(*map(int, w[1:4]), flow=w[0]))
        else:
            C.emit(worker(kind, w[0], *map(int, w[1:5])))
        return

    if a.rounds < 1:
        ap.error(f"--rounds must be at least 1, got {a.rounds}")
    if a.no_peers:
        a.peers = None
    elif a.peers is None:
        C.log("no --peers folder given: timing aerodiff only")
    if a.peers and a.peers_python is None:
        a.peers_python = sys.executable
    configs = ([tuple(map(int, c.split(","))) for c in a.configs] if a.configs
               else QUICK_CONFIGS if a.quick else CONFIGS)
    repeats = 2 if a.quick and a.repeats == 5 else a.repeats
    checkpoints = a.checkpoints.split(",")
    check_size = tuple(map(int, a.check_size.split(",")))
    if a.quick and a.check_size == ",".join(map(str, CHECK_SIZE)):
        check_size = (64, 8, 48)

    runner = Runner(a)
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    res = dict(benchmark="bench_peers", started=started, machine=C.machine(),
               peers=runner.peers, peers_python=runner.peers_python, repeats=repeats,
               rounds=a.rounds,
               note="timings on a shared machine: see background_cores / loadavg_before per row")
    if not a.no_check:
        res["check"] = check(runner, check_size)
    rows = [] if a.check_only else bench(runner, configs, checkpoints, repeats, a.rounds)
    res["summary"] = [] if a.check_only else summarise(rows, configs, checkpoints)
    res["rows"] = rows
    res["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    text = json.dumps(res, indent=1)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text)
    print(text)


if __name__ == "__main__":
    main()
