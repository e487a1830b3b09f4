"""Measure what each example scene file solves to, under every instruction set XLA compiles
for: the figures in the files' comment headers.

    python examples/measure.py [examples/bin.toml ...]      # default: every examples/*.toml

For each file and each of XLA_FLAGS=--xla_cpu_max_isa=SSE4_2, AVX, AVX2 and none (this
machine's own), a fresh process loads the file and solves it as ``aerodiff solve`` does;
prints, per target, the bodies meeting it before -> after (and held out), then the range
over the instruction sets. Takes about 15 s a run on two cores.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ISAS = ("SSE4_2", "AVX", "AVX2", None)  # None: no flag, the machine's own

_RUN = """
import json, sys, time
from aerodiff import io
problem = io.load(sys.argv[1])
t0 = time.perf_counter()
result = problem.solve(verbose=False)
holdout = result.holdout_report or [None] * len(result.report)
print(json.dumps({"solve_s": round(time.perf_counter() - t0, 1),
                  "successful": bool(result.result.successful),
                  "targets": [[b["target"], b["met"], a["met"], h and h["met"], a["total"]]
                              for b, a, h in zip(result.initial_report, result.report,
                                                 holdout)]}))
"""


def measure(path: Path, isa: str | None) -> dict:
    """Solve ``path`` in a fresh process under the instruction set ``isa``."""
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    if isa is not None:
        env["XLA_FLAGS"] = f"--xla_cpu_max_isa={isa}"
    out = subprocess.run([sys.executable, "-c", _RUN, str(path)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.splitlines()[-1])


def main(paths: list[str]) -> None:
    files = [Path(p) for p in paths] or sorted(Path(__file__).parent.glob("*.toml"))
    for path in files:
        runs = {isa or "native": measure(path, isa) for isa in ISAS}
        print(f"{path}:")
        for isa, run in runs.items():
            cells = "; ".join(f"{t[0].split(':')[0]} {t[1]} -> {t[2]}/{t[4]} (held out {t[3]})"
                              for t in run["targets"])
            print(f"  {isa:>7}: {cells}; {run['solve_s']} s, solved: {run['successful']}")
        for k, target in enumerate(next(iter(runs.values()))["targets"]):
            after = [r["targets"][k][2] for r in runs.values()]
            held = [r["targets"][k][3] for r in runs.values()]
            print(f"  {target[0].split(':')[0]}: {target[1]} -> {min(after)}-{max(after)} of "
                  f"{target[4]}, held out {min(held)}-{max(held)}")
        sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1:])
