"""The robustness protocol: one solve per instruction set x seed, and the spread of its outcome.

A solved design is a statistic of bodies it never saw, and the float rounding of another CPU
is enough to send a tumbling leaf elsewhere. So every figure a solve produces is measured
here over the instruction sets XLA:CPU compiles for (``XLA_FLAGS=--xla_cpu_max_isa=...``:
SSE4_2, AVX, AVX2 and the machine's own) and over seeds 0-4 of the problem's bodies, each
run in a fresh subprocess. Per run: the initial and solved goal fraction, the held-out
fraction (the problem's held-out bodies, seed + 1) and the fraction of ``--fresh`` freshly
drawn held-out bodies (default 1,000, seed 1000 + seed), the solver's steps, its outcome,
seconds and the machine's load. Per problem: the range of each figure, the largest spread of
the caught fraction across the instruction sets of one seed, and whether the bars hold
(every run >= 95% caught and held out, spread <= 3 points).

    python benchmarks/bench_robust.py                  # the whole protocol (about an hour)
    python benchmarks/bench_robust.py --quick          # 2 instruction sets x 2 seeds
    python benchmarks/bench_robust.py --problems cyclone_bin:particles --seeds 0 1
    python benchmarks/bench_robust.py --worker --problem cyclone_bin --body leaves --seed 0

Problems are ``name[+solid|+deflect][:body]`` of :func:`aerodiff.scenes.problem` (``+solid``:
with ``solid=True``; ``+deflect``: with ``deflect=True``, the cyclone bin's bin solid and
deflecting the wind); ``second_bin`` is a bin
problem written in this file from the documentation, as a user would (another bin position,
leaf patch and draft flow), so that the bars are not met by tuning one problem.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import emit, log, machine, machine_load, print_json, spawn

ISAS = ("SSE4_2", "AVX", "AVX2", "native")
PROBLEMS = ("cyclone_bin:leaves", "cyclone_bin:particles", "second_bin:leaves",
            "second_bin:particles")
QUICK = dict(isas=("AVX2", "native"), seeds=(0, 1))
BAR_CAUGHT = 0.95
BAR_SPREAD = 0.03


# ----------------------------------------------------------------------------- problems
def second_bin(body: str = "leaves", seed: int = 0, n: int = 100, small: bool = False):
    """A bin problem of a user's own, written from the README and the docstrings: a bin at
    (3, 1.5) m with its mouth 0.8 m up, leaves lying in a patch 2.5-5.5 m to its -x, -y side,
    a diagonal breeze, an updraft over the patch and a cyclone of a spiral vortex and a sink
    at the bin. Returns ``(problem, make_bodies)``: the problem as a :class:`scenes.Problem`
    and a function ``(n, seed) -> bodies`` that draws more bodies like the problem's."""
    import jax

    import aerodiff as ad
    from aerodiff import scenes

    centre = np.array([3.0, 1.5, 0.0])
    mouth = ad.Disk(centre=centre + [0, 0, 0.8], normal=[0, 0, 1], radius=0.35)
    patch = ad.Box(lo=[-1.5, -2.5, 0.005], hi=[1.0, -0.5, 0.02])
    flow = ad.Flow(
        breeze=ad.Uniform(velocity=[2.0, 1.0, 0.0]),
        draft=ad.Uniform(velocity=[0.0, 0.0, 3.0],
                         window=ad.Window(ad.Box(lo=[-2.0, -3.0, -1.0], hi=[1.5, 0.0, 1.2]),
                                          falloff=0.5)),
        cyclone=ad.SpiralVortex(centre=[centre + [0, 0, 0.4]], strength=[3.0],
                                source_strength=[-40.0], core_radius=0.5,
                                window=ad.Window(ad.Box(lo=[-20, -20, 0.8], hi=[20, 20, 20]),
                                                 falloff=0.3)),
        inhale=ad.PointSource(centre=[centre + [0, 0, 0.4]], strength=[-20.0],
                              core_radius=0.5),
    )

    def make_bodies(count, s):
        key = jax.random.key(s)
        if body == "leaves":
            return {"leaves": ad.Leaves.random(n=count, key=key, region=patch, flat=True,
                                               **scenes.LEAF_SPRINGS)}
        k_pos, k_mass, k_fall = jax.random.split(key, 3)
        mass = jax.random.uniform(k_mass, (count,), minval=1e-3, maxval=1.5e-3)
        fall = jax.random.uniform(k_fall, (count,), minval=1.4, maxval=2.6)
        return {"leaves": ad.Particles(patch.sample(k_pos, count), mass=mass,
                                       drag=mass * 9.81 / fall)}

    n = (12 if body == "leaves" else 30) if small else n
    scene = ad.Scene(flow=flow, bodies=make_bodies(n, seed), ground=ad.Ground(height=0.0))
    bounds = {
        "flow.breeze.velocity": ([0.0, 0.0, -1e-3], [5.0, 5.0, 1e-3]),
        "flow.draft.velocity": ([-1e-3, -1e-3, 0.5], [1e-3, 1e-3, 7.0]),
        "flow.cyclone.strength": (-20.0, 20.0),
        "flow.cyclone.source_strength": (-100.0, 0.0),
        "flow.inhale.strength": (-100.0, 0.0),
        "flow.inhale.centre": (list(centre + [-0.3, -0.3, 0.2]),
                               list(centre + [0.3, 0.3, 0.6])),
    }
    ties = [("flow.inhale.centre", "flow.cyclone.centre")]
    free = ad.free(scene, *bounds, bounds=bounds, ties=ties)
    strongest = ad.Scene(flow=ad.Flow(
        breeze=ad.Uniform(velocity=[5.0, 5.0, 0.0]),
        draft=ad.Uniform(velocity=[0.0, 0.0, 7.0], window=flow.groups["draft"].window),
        cyclone=ad.SpiralVortex(centre=[centre + [0, 0, 0.2]], strength=[20.0],
                                source_strength=[-100.0], core_radius=0.5,
                                window=flow.groups["cyclone"].window),
        inhale=ad.PointSource(centre=[centre + [0, 0, 0.2]], strength=[-100.0],
                              core_radius=0.5),
    ), bodies=scene.bodies, ground=scene.ground)
    dt = 1 / 240
    substeps = max(scenes.stable_substeps(s, dt) for s in (scene, strongest))
    # as the docs advise for tumbling leaves: shadow gradients, a second draw, a margin
    leaves = body == "leaves"
    seeds = (seed + 2,) if leaves else ()
    problem = scenes.Problem(
        scene=scene,
        targets=(ad.Capture("leaves", mouth, by=4.0, name="mouth",
                            margin=0.1 if leaves else 0.0),),
        free=free,
        settings=scenes.Settings(
            t1=4.0, dt=dt, save_every=4, substeps=substeps, max_steps=40, goal_fraction=0.95,
            ensemble=seeds, **({"gradients": "shadow", "patience": 40} if leaves else {})),
        holdout=make_bodies(n, seed + 1),
        ensemble=tuple(make_bodies(n, s) for s in seeds),
    )
    return problem, make_bodies


def build(name: str, body: str, seed: int, small: bool = False):
    """``(problem, make_bodies)`` for a built-in problem (``NAME+solid``: with
    ``solid=True``, its bin or slide a solid obstacle; ``NAME+deflect``: with
    ``deflect=True``) or :func:`second_bin`."""
    if name == "second_bin":
        return second_bin(body=body, seed=seed, small=small)
    from aerodiff import scenes

    name, _, variant = name.partition("+")
    options = {variant: True} if variant in ("solid", "deflect") else {}
    problem = scenes.problem(name, seed=seed, body=body, small=small, **options)

    def make_bodies(count, s):
        return scenes.get(name, n=count, seed=s, body=body)[0].bodies

    return problem, make_bodies


# ----------------------------------------------------------------------------- one run
def worker(args) -> dict:
    import equinox as eqx
    import jax

    import aerodiff as ad

    if args.leaf_ensemble is not None:  # experiment: further leaf draws of the built-in bin
        from aerodiff.scenes import _cyclone_bin
        _cyclone_bin.LEAF_ENSEMBLE = args.leaf_ensemble
    problem, make_bodies = build(args.problem, args.body, args.seed, small=args.small)
    kwargs = problem.solve_kwargs()
    warm = None
    if args.warm:  # experiment: start from the design solved for particle leaves
        warm = warm_start(args, problem)
        problem = warm.pop("problem")
    if args.max_steps:
        kwargs["max_steps"] = args.max_steps
    for item in args.set or ():  # experiments: solve() options as JSON values
        key, _, value = item.partition("=")
        kwargs[key] = json.loads(value)
    load = machine_load(0.5)
    t0 = time.perf_counter()
    result = ad.solve(problem.scene, problem.targets, problem.free, **kwargs,
                      verbose=args.verbose)
    seconds = time.perf_counter() - t0
    polish = None
    if args.polish:  # experiment: go on from the design with the fair mouth residual
        polish = json.loads(args.polish)
        first = result
        polished = restart(problem, first.scene.flow, first.parameters,
                           polish.get("inset", 0.005))
        from aerodiff.design.targets import fair_capture
        targets = tuple(fair_capture(t, polish.get("inside_rate", 60.0),
                                     polish.get("robust_scale", 0.1)) if k == 0 else t
                        for k, t in enumerate(polished.targets))
        pkw = {**kwargs, **polish.get("set", {})}
        t1 = time.perf_counter()
        result = ad.solve(polished.scene, targets, polished.free, **pkw, verbose=args.verbose)
        seconds += time.perf_counter() - t1
        polish["polished_caught"] = problem.success(result.report)
        if polish["polished_caught"] < problem.success(first.report):
            result = first  # the polish ranks on its own (nudged) start: keep the better
        polish.update(first_caught=problem.success(first.report),
                      first_held_out=problem.success(first.holdout_report),
                      first_steps=first.stats["iterations"],
                      polish_outcome=result.result.name)
        result_before = first.initial_report
    out = {
        "problem": args.problem, "body": args.body, "seed": args.seed,
        "isa": os.environ.get("XLA_FLAGS", "native"),
        "before": problem.success(result_before if polish else result.initial_report),
        "caught": problem.success(result.report),
        "held_out": problem.success(result.holdout_report) if result.holdout_report else None,
        "ensemble": result.stats.get("goal_fraction", {}).get("ensemble"),
        "steps": result.stats["iterations"], "outcome": result.result.name,
        **({"warm": warm} if warm else {}), **({"polish": polish} if polish else {}),
        "seconds": seconds, "load_cores": load,
        "parameters": {k: np.asarray(v).tolist() for k, v in result.parameters.items()},
    }
    if args.fresh:
        s = problem.settings
        fresh = eqx.tree_at(lambda q: q.bodies, result.scene,
                            make_bodies(args.fresh, 1000 + args.seed))
        t1 = time.perf_counter()
        traj = ad.simulate(fresh, s.t1, s.dt, save_every=s.save_every, substeps=s.substeps,
                           check_stability=False, throw=False)
        out["fresh"] = problem.success(ad.report(problem.targets, traj))
        out["fresh_count"] = args.fresh
        out["fresh_seconds"] = time.perf_counter() - t1
    del jax
    return out


def warm_start(args, problem) -> dict:
    """Solve the same problem (seed, instruction set) with particle leaves first and return
    the leaf problem started from that design (:func:`restart`)."""
    import aerodiff as ad

    particles, _ = build(args.problem, "particles", args.seed, small=args.small)
    t0 = time.perf_counter()
    first = ad.solve(particles.scene, particles.targets, particles.free,
                     **particles.solve_kwargs(), verbose=args.verbose)
    seconds = time.perf_counter() - t0
    return {"problem": restart(problem, first.scene.flow, first.parameters),
            "particle_caught": particles.success(first.report),
            "particle_held_out": particles.success(first.holdout_report),
            "particle_steps": first.stats["iterations"], "particle_seconds": seconds}


def restart(problem, flow, parameters, inset: float = 0.02):
    """``problem`` started from the design ``flow`` (its free ``parameters`` nudged
    ``inset`` of their bound intervals inside the bounds, which a new start must lie
    strictly within)."""
    import dataclasses

    import equinox as eqx

    import aerodiff as ad

    scene = eqx.tree_at(lambda s: s.flow, problem.scene, flow)
    spec = problem.free_spec
    values = {}
    for name, (lo, hi) in spec["bounds"].items():
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        values[name] = np.clip(np.asarray(parameters[name], float), lo + inset * (hi - lo),
                               hi - inset * (hi - lo))
        scene = _set(scene, name, values[name])
    for head, *others in spec["ties"]:
        for other in others:
            scene = _set(scene, other, values[head])
    fp = ad.free(scene, *spec["names"], bounds=spec["bounds"], ties=spec["ties"])
    return dataclasses.replace(problem, scene=scene, free=fp)


def _set(scene, name: str, value):
    import equinox as eqx
    import jax.numpy as jnp

    from aerodiff.design.catalogue import Catalogue, value_at

    path = Catalogue.of(scene).path(name)
    old = value_at(scene, path)
    return eqx.tree_at(lambda s: value_at(s, path), scene,
                       jnp.asarray(value, dtype=jnp.asarray(old).dtype).reshape(jnp.shape(old)))


# ----------------------------------------------------------------------------- protocol
def isa_env(isa: str) -> dict:
    return {} if isa == "native" else {"XLA_FLAGS": f"--xla_cpu_max_isa={isa}"}


def summarise(runs: list[dict]) -> dict:
    """Per problem: ranges of the figures, the largest across-ISA spread of one seed, the bars."""
    out = {}
    for key in sorted({(r["problem"], r["body"]) for r in runs}):
        rows = [r for r in runs if (r.get("problem"), r.get("body")) == key and "caught" in r]
        if not rows:
            continue
        summary = {}
        for fig in ("before", "caught", "held_out", "fresh", "steps", "seconds"):
            vals = [r[fig] for r in rows if r.get(fig) is not None]
            if vals:
                summary[fig] = {"min": min(vals), "median": statistics.median(vals),
                                "max": max(vals)}
        spread = 0.0
        for seed in {r["seed"] for r in rows}:
            c = [r["caught"] for r in rows if r["seed"] == seed]
            spread = max(spread, max(c) - min(c))
        summary["isa_spread"] = spread
        summary["runs"] = len(rows)
        summary["bars"] = {
            "caught_all_ge_95": all(r["caught"] >= BAR_CAUGHT for r in rows),
            "held_out_all_ge_95": all((r["held_out"] or 0) >= BAR_CAUGHT for r in rows),
            "isa_spread_le_3_points": spread <= BAR_SPREAD + 1e-9,
        }
        out[f"{key[0]}:{key[1]}"] = summary
    return out


def time_against(args, rounds: int = 3) -> dict:
    """The solve's seconds (native instruction set, seed 0) against a baseline's: a source
    tree's (``--baseline``) or this package's with other solve() options
    (``--baseline-set``), interleaved rounds in fresh processes, each after waiting for a
    quiet machine."""
    out = {}
    for spec in args.problems:
        name, _, body = spec.partition(":")
        cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--problem", name,
               "--body", body or "leaves", "--seed", 0, "--fresh", 0]
        runs = {"this": [], "baseline": []}
        for _ in range(rounds):
            for which, env, more in (
                    ("this", {}, []),
                    ("baseline", {"PYTHONPATH": args.baseline} if args.baseline else {},
                     ["--set", *args.baseline_set] if args.baseline_set else [])):
                run = spawn(cmd + more, env=env, wait_quiet_s=60)
                runs[which].append(run)
                log(f"{spec} {which}: {run.get('seconds', run.get('error'))}")
        med = {k: statistics.median(r["seconds"] for r in v if "seconds" in r)
               for k, v in runs.items()}
        out[spec] = {"runs": runs, "median_s": med, "ratio": med["this"] / med["baseline"]}
    return {"timing": out, "baseline_src": args.baseline, "baseline_set": args.baseline_set,
            "machine": machine()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--problem", default="cyclone_bin")
    parser.add_argument("--body", default="leaves", choices=["leaves", "particles"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    parser.add_argument("--isas", nargs="+", default=list(ISAS))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(5)))
    parser.add_argument("--quick", action="store_true", help="2 instruction sets x 2 seeds")
    parser.add_argument("--fresh", type=int, default=1000,
                        help="freshly drawn held-out bodies per run (0: none)")
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--small", action="store_true", help="the problems' test sizes")
    parser.add_argument("--verbose", action="store_true", help="the solve's progress lines")
    parser.add_argument("--set", nargs="+", metavar="KEY=JSON",
                        help="override solve() options, e.g. patience=20 goals=null")
    parser.add_argument("--baseline", metavar="SRC",
                        help="time mode: the solve of seed 0 three times each, interleaved, "
                        "with this package and with the aerodiff source tree SRC (e.g. a "
                        "checkout of an earlier commit), and their ratio")
    parser.add_argument("--baseline-set", nargs="+", metavar="KEY=JSON",
                        help="time mode against this package with these solve() options "
                        "(e.g. polish=0: the solve without its polishing stage)")
    parser.add_argument("--warm", action="store_true",
                        help="experiment: solve the particle problem first and start from it")
    parser.add_argument("--leaf-ensemble", type=int, default=None, metavar="K",
                        help="experiment: the cyclone bin's LEAF_ENSEMBLE (further leaf draws)")
    parser.add_argument("--polish", metavar="JSON",
                        help='experiment: then go on with the fair mouth residual, e.g. '
                        '\'{"inside_rate": 60, "robust_scale": 0.1, "set": {"max_steps": 20}}\'')
    parser.add_argument("--out", help="also write the JSON here")
    args = parser.parse_args(argv)
    if args.worker:
        emit(worker(args))
        return 0
    if args.baseline or args.baseline_set:
        print_json(time_against(args), args.out, indent=1)
        return 0
    if args.quick:
        args.isas, args.seeds = list(QUICK["isas"]), list(QUICK["seeds"])
    runs = []
    t_start = time.time()
    for spec in args.problems:
        name, _, body = spec.partition(":")
        for seed in args.seeds:
            for isa in args.isas:
                cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--problem", name,
                       "--body", body or "leaves", "--seed", seed, "--fresh", args.fresh]
                if args.max_steps:
                    cmd += ["--max-steps", args.max_steps]
                if args.small:
                    cmd += ["--small"]
                if args.set:
                    cmd += ["--set", *args.set]
                if args.warm:
                    cmd += ["--warm"]
                if args.leaf_ensemble is not None:
                    cmd += ["--leaf-ensemble", args.leaf_ensemble]
                if args.polish:
                    cmd += ["--polish", args.polish]
                run = spawn(cmd, env=isa_env(isa))
                run["isa"] = isa
                run.setdefault("problem", name)
                run.setdefault("body", body or "leaves")
                run.setdefault("seed", seed)
                runs.append(run)
                log(f"{spec} seed {seed} {isa}: " + (
                    f"{run['before']:.2f} -> {run['caught']:.2f}, held out "
                    f"{run['held_out']:.2f}, fresh {run.get('fresh', float('nan')):.3f}, "
                    f"{run['steps']} steps, {run['outcome']}, {run['seconds']:.1f} s"
                    if "caught" in run else f"failed: {run.get('error')}"))
    print_json({"runs": runs, "summary": summarise(runs), "overrides": args.set,
                "machine": machine(), "wall_s": time.time() - t_start}, args.out, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
