"""Fuzzing at scale: the property tests' generators (tests/fuzz.py) by the thousand.

Counts, printed as JSON:

- flows: random primitive groups of every kind and profile (cores 1e-4-1e3 m, strengths up
  to 1e4, windows now and then) probed at 12 adversarial points each (centres, axes, a hair
  either side of the core radius, window edges, 1e6 m away): the groups and points where a
  value, a Jacobian or a parameter gradient is not finite ("silent non-finite");
- simulations: random particle and leaf scenes (a wind, a vortex/sink pair with cores from
  5 mm to 2 m): refused by the stability check, flagged (the result says non-finite),
  sound (successful, finite gradient), silent (a broken promise: accepted but too stiff, a
  non-finite state reported successful, or a non-finite gradient of a successful run);
- bad inputs: one bad argument for every public constructor and function parameter
  (random magnitudes and draws): clear (a TypeError/ValueError naming the parameter),
  unclear (without the name, an array repr, or from inside JAX), accepted.

Bars: 0 silent non-finite in the documented range, 0 silent simulations, 0 accepted and 0
unclear bad inputs.

    python benchmarks/bench_fuzz.py                 # 2,000 flows, 200 simulations, 10 draws
    python benchmarks/bench_fuzz.py --flows 100 --simulations 10 --bad-draws 1   # smoke
"""

from __future__ import annotations

import argparse
import collections
import pathlib
import sys
import time
import warnings

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import print_json  # noqa: E402

from tests import fuzz  # noqa: E402


def fuzz_flows(n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    silent, by_config = [], collections.Counter()
    points = 0
    for _ in range(n):
        kind, profile = fuzz.CONFIGS[rng.integers(len(fuzz.CONFIGS))]
        group = fuzz.random_group(rng, kind, profile, windowed=bool(rng.uniform() < 0.3))
        x = fuzz.adversarial_points(rng, group)
        points += len(x)
        probe = fuzz.probe_group(group, x, f"{kind}-{profile}")
        by_config[probe.label] += 1
        if probe.nonfinite:
            silent.append({"group": probe.label, "nonfinite": probe.nonfinite})
    return {"groups": n, "points": points, "silent_nonfinite": len(silent),
            "examples": silent[:10], "per_config": dict(by_config)}


def fuzz_simulations(n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed + 1)
    out: dict[str, dict] = {}
    for body, count in (("particles", n - n // 4), ("leaves", n // 4)):
        counts, silent = collections.Counter(), []
        for _ in range(count):
            probe = fuzz.probe_simulation(fuzz.random_scene(rng, body))
            counts[probe.outcome] += 1
            if probe.outcome == "silent":
                silent.append(probe.detail)
        out[body] = {"scenes": count, **{k: counts.get(k, 0) for k in
                                         ("refused", "flagged", "sound", "silent")},
                     "silent_examples": silent[:5]}
    return out


def fuzz_bad_inputs(draws: int, seed: int) -> dict:
    counts, examples = collections.Counter(), collections.defaultdict(list)
    cases = 0
    for k in range(draws):
        for case in fuzz.bad_inputs(np.random.default_rng(seed + 100 + k)):
            cases += 1
            probe = fuzz.probe_bad_input(case)
            counts[probe.outcome] += 1
            if probe.outcome != "clear" and len(examples[probe.outcome]) < 10:
                examples[probe.outcome].append(f"{case.label}: {probe.detail}")
    return {"probes": cases, **{k: counts.get(k, 0) for k in ("clear", "unclear", "accepted")},
            "examples": dict(examples)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--flows", type=int, default=2000)
    parser.add_argument("--simulations", type=int, default=200)
    parser.add_argument("--bad-draws", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")  # guardrail warnings of random scenes are expected
    t0 = time.perf_counter()
    result: dict = {"seed": args.seed}
    for name, run, size in (("flows", fuzz_flows, args.flows),
                            ("simulations", fuzz_simulations, args.simulations),
                            ("bad_inputs", fuzz_bad_inputs, args.bad_draws)):
        t = time.perf_counter()
        print(f"{name}: {size} ...", file=sys.stderr, flush=True)
        result[name] = run(size, args.seed)
        result[name]["seconds"] = round(time.perf_counter() - t, 1)
    sims = result["simulations"]
    result["bars"] = {
        "silent_nonfinite_flows": result["flows"]["silent_nonfinite"] == 0,
        "silent_simulations": all(sims[body]["silent"] == 0 for body in ("particles", "leaves")),
        "accepted_bad_inputs": result["bad_inputs"]["accepted"] == 0,
        "unclear_bad_inputs": result["bad_inputs"]["unclear"] == 0,
    }
    result["seconds"] = round(time.perf_counter() - t0, 1)
    print_json(result, args.out)
    return 0 if all(result["bars"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
