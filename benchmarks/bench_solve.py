"""Time to solution of a built-in design problem, against scipy L-BFGS-B with finite differences.

aerodiff's solve() (Levenberg-Marquardt, autodiff Jacobians, compile included) against the
baseline a user without autodiff has: scipy.optimize.minimize(method="L-BFGS-B") on the same
loss 0.5 |r(y)|^2 over the same dimensionless variables y, gradients by 2-point finite
differences of a compiled forward simulation. Both in the same sitting, in this process.

Reported (JSON on stdout): aerodiff's iterations, seconds, seconds per iteration, compile time,
final and held-out success rates; scipy's success rate at aerodiff's time budget and the time it
took to reach aerodiff's final success rate (or null), and the ratio.

    python benchmarks/bench_solve.py                      # cyclone_bin, six-triangle leaves
    python benchmarks/bench_solve.py --small              # a quick smoke run
    python benchmarks/bench_solve.py --problem path --budget-factor 2
    python benchmarks/bench_solve.py --body particles     # point leaves
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import print_json


def _success(problem, scene) -> float:
    import aerodiff as ad

    s = problem.settings
    traj = ad.simulate(scene, s.t1, s.dt, save_every=_stride(s), substeps=s.substeps)
    return problem.success(ad.report(problem.targets, traj))


def _stride(settings) -> int:
    from aerodiff.design.program import frame_stride

    return frame_stride(round(settings.t1 / settings.dt), settings.dt, 60.0)


def run_aerodiff(problem, max_steps):
    import aerodiff as ad

    kwargs = {**problem.solve_kwargs(), "verbose": True}
    if max_steps:
        kwargs["max_steps"] = max_steps
    t0 = time.perf_counter()
    result = ad.solve(problem.scene, problem.targets, problem.free, **kwargs)
    wall = time.perf_counter() - t0
    frac = problem.success(result.report)
    held = (problem.success(result.holdout_report)
            if result.holdout_report else None)
    return result, {
        "seconds": wall,
        "iterations": result.stats["iterations"],
        "first_step_s": result.stats["first_step_s"],
        "seconds_per_iteration": result.stats["seconds_per_iteration"],
        "initial_success": problem.success(result.initial_report),
        "success": frac,
        "holdout_success": held,
        "outcome": result.result.name,
        "parameters": {k: np.asarray(v).tolist() for k, v in result.parameters.items()},
    }


def run_scipy(problem, budget_s, goal, fd_step=1e-4):
    """L-BFGS-B with 2-point finite differences (step ``fd_step`` in the dimensionless
    variables) on 0.5 |r|^2, stopped at the time budget."""
    import scipy.optimize

    import aerodiff as ad
    from aerodiff.design import residual_vector

    s = problem.settings
    free, scene, targets = problem.free, problem.scene, problem.targets
    y0 = free.initial()
    flat0, unravel = ravel_pytree(y0)
    stride = _stride(s)

    @jax.jit
    def loss(flat):
        sc = free.apply(scene, unravel(flat))
        tr = ad.simulate(sc, s.t1, s.dt, save_every=stride, substeps=s.substeps,
                         check_stability=False, throw=False, checkpoint="none")
        r = residual_vector(targets, tr)
        r = jnp.where(jnp.isfinite(r), r, 1e3)
        return 0.5 * jnp.sum(r * r)

    t0 = time.perf_counter()
    jax.block_until_ready(loss(flat0))
    compile_s = time.perf_counter() - t0
    trace = []
    evaluations = [0]
    start = time.perf_counter()

    class Budget(Exception):
        pass

    def fun(x):
        if time.perf_counter() - start > budget_s:
            raise Budget
        evaluations[0] += 1
        return float(loss(jnp.asarray(x, flat0.dtype)))

    def callback(xk):
        trace.append((time.perf_counter() - start, np.array(xk)))

    x = np.asarray(flat0, np.float64)
    try:
        out = scipy.optimize.minimize(fun, x, method="L-BFGS-B", callback=callback,
                                      options={"maxiter": 10_000, "eps": fd_step})
        x = out.x
    except Budget:
        if trace:
            x = trace[-1][1]
    # success along the way (each iterate's design), and at the end of the budget
    reached = None
    for t, xk in trace:
        if _success(problem, free.apply(scene, unravel(jnp.asarray(xk, flat0.dtype)))) >= goal:
            reached = t
            break
    final = _success(problem, free.apply(scene, unravel(jnp.asarray(x, flat0.dtype))))
    return {"compile_s": compile_s, "iterations": len(trace), "evaluations": evaluations[0],
            "fd_step": fd_step, "budget_s": budget_s,
            "success_at_budget": final, "seconds_to_goal": reached}


def main(argv=None):
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--problem", default="cyclone_bin")
    parser.add_argument("--small", action="store_true")
    parser.add_argument("--body", default=None, choices=["leaves", "particles"],
                        help="the problem's body kind (default: the problem's own)")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="override the problem's max_steps")
    parser.add_argument("--budget-factor", type=float, default=1.0,
                        help="scipy's time budget as a multiple of aerodiff's time")
    parser.add_argument("--no-scipy", action="store_true")
    parser.add_argument("--fd-step", type=float, default=1e-4,
                        help="scipy's finite-difference step in the dimensionless variables")
    parser.add_argument("--out")
    args = parser.parse_args(argv)
    from aerodiff import scenes

    size = {"small": args.small} | ({"body": args.body} if args.body else {})
    problem = scenes.problem(args.problem, **size)
    _, ours = run_aerodiff(problem, args.max_steps)
    out = {"problem": args.problem, "small": args.small, "body": args.body, "aerodiff": ours,
           "cpu_count": jax.local_device_count(), "backend": jax.default_backend()}
    if not args.no_scipy:
        theirs = run_scipy(problem, args.budget_factor * ours["seconds"], ours["success"],
                           args.fd_step)
        out["scipy_lbfgsb_fd"] = theirs
        if theirs["seconds_to_goal"]:
            out["time_ratio_scipy_over_aerodiff"] = theirs["seconds_to_goal"] / ours["seconds"]
    print_json(out, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
