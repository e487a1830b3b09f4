"""Where a solve iteration's time goes (issue 13): the built-in cyclone bin's leaf solve.

One Levenberg-Marquardt iteration of ``aerodiff.solve`` on ``scenes.problem("cyclone_bin")``
(six-triangle leaves, shadow gradients, its ensemble of draws) is taken apart, each part
compiled on its own and timed (median of ``--repeats`` after a warm-up):

- ``simulate``: the leaf simulation of every draw as the solve runs it (checkpointed,
  unchecked), values only;
- ``shadow``: the shadow pass over those trajectories (the smooth surrogate whose derivatives
  the solve uses);
- ``residuals``: simulation, shadow pass and the targets' residuals (the value a step needs);
- ``jacobian``: the residuals' Jacobian in the mode the solve picks (forward: one
  tangent per free value, batched);
- ``linearize``: ``jax.linearize`` of the residuals, as optimistix's Gauss-Newton step does
  in forward mode (the primal once, the tangent map kept); ``linearize_and_materialise``
  with the Jacobian built from it (one batched tangent per free value);
  ``linearize_and_transpose`` with J^T r from it (the gradient the trust region uses);
- ``linear_solve``: the damped least-squares solve of the step at the Jacobian's shape
  (lineax QR, as optimistix's Levenberg-Marquardt does);
- ``step``: the whole compiled solver step (what one iteration costs);
- ``value_and_grad``: the loss 0.5 |r|^2 and its gradient by reverse mode, for comparison.

    python benchmarks/bench_profile.py            # the built-in size (100 leaves)
    python benchmarks/bench_profile.py --small    # the test size
"""

from __future__ import annotations

import argparse
import statistics
import time

import _common as C


def timed(fn, repeats: int) -> dict:
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    median = statistics.median(times)
    return {"median_s": median, "compile_s": max(first - median, 0.0), "times_s": times}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out")
    a = ap.parse_args()

    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import lineax as lx

    import aerodiff as ad
    from aerodiff.design import program as prog
    from aerodiff.design.arguments import check_arguments
    from aerodiff.design.shadow import shadow_trajectory

    problem = ad.scenes.problem("cyclone_bin", small=a.small)
    kw = problem.solve_kwargs()
    scene, targets, free = problem.scene, problem.targets, problem.free
    args = check_arguments(scene, targets, free, kw["t1"], jac=kw["jac"],
                           gradients=kw["gradients"], shadow_rate=kw["shadow_rate"],
                           max_steps=kw["max_steps"], rtol=kw["rtol"], atol=kw["atol"],
                           regularisation=kw["regularisation"], goals=kw.get("goals"),
                           goal_fraction=kw["goal_fraction"], patience=kw["patience"],
                           polish=kw["polish"],
                           callback=None, frame_rate=kw["frame_rate"], holdout=None,
                           ensemble=kw.get("ensemble"))
    sim = prog.Simulation(kw["t1"], kw["dt"],
                          prog.frame_stride(round(kw["t1"] / kw["dt"]), kw["dt"],
                                            args.frame_rate),
                          kw["substeps"], kw["checkpoint"],
                          prog.stack_members([scene.bodies, *args.ensemble])
                          if args.ensemble else None)
    residuals = prog.residual_function(args.targets, free, sim, kw["gradients"],
                                       args.shadow_rate, kw["regularisation"])
    opt = prog.make_solver(kw["solver"], kw["rtol"], kw["atol"],
                           noisy=kw["gradients"] == "shadow")
    program = prog.step_program(opt, residuals, free, scene, kw["jac"])
    y0 = program.y0
    n_res = program.n_residuals
    C.log(f"cyclone_bin leaves: {sum(b.count for b in scene.bodies.values())} bodies x "
          f"{sim.count} draws, {free.size} free values, {n_res} residuals, "
          f"substeps {kw['substeps']}, jac {program.jac_mode}")

    sim_fn = eqx.filter_jit(lambda s: [tr.bodies for tr in sim.during(s)])
    trajs = sim.during(jax.lax.stop_gradient(free.apply(scene, y0)))
    shadow_fn = eqx.filter_jit(lambda trs, s: [shadow_trajectory(tr, s.flow, s.gravity,
                                                                 args.shadow_rate).bodies
                                               for tr in trs])
    res_fn = eqx.filter_jit(lambda y, s: residuals(y, s)[0])
    jac = jax.jacfwd if program.jac_mode == "fwd" else jax.jacrev
    jac_fn = eqx.filter_jit(lambda y, s: jac(lambda yy: residuals(yy, s)[0])(y))
    j = jac_fn(y0, scene)
    jmat = jnp.concatenate([jnp.reshape(leaf, (n_res, -1)) for leaf in jax.tree.leaves(j)],
                           axis=1)
    rvec = res_fn(y0, scene)

    @jax.jit
    def lin(jm, r):
        damped = jnp.concatenate([jm, 1e-2 * jnp.eye(jm.shape[1], dtype=jm.dtype)])
        rhs = jnp.concatenate([r, jnp.zeros(jm.shape[1], r.dtype)])
        return lx.linear_solve(lx.MatrixLinearOperator(damped), rhs, lx.QR()).value

    state = program.state0

    def linearised(y, s):  # what optimistix's Gauss-Newton step does in forward mode
        return jax.linearize(lambda yy: residuals(yy, s)[0], y)

    @eqx.filter_jit
    def linearize_only(y, s):
        return linearised(y, s)[0]

    @eqx.filter_jit
    def materialise(y, s):
        _, lin = linearised(y, s)
        return lx.FunctionLinearOperator(lin, jax.eval_shape(lambda: y)).as_matrix()

    @eqx.filter_jit
    def gradient(y, s):
        f, lin = linearised(y, s)
        return jax.linear_transpose(lin, y)(f)

    def one_step():
        return program.step(y0, state, scene)[0]

    def vg():
        return eqx.filter_value_and_grad(
            lambda y: 0.5 * jnp.sum(residuals(y, scene)[0] ** 2))(y0)

    vg_fn = eqx.filter_jit(vg)
    parts = {
        "simulate": lambda: sim_fn(free.apply(scene, y0)),
        "shadow": lambda: shadow_fn(trajs, free.apply(scene, y0)),
        "residuals": lambda: res_fn(y0, scene),
        "jacobian": lambda: jac_fn(y0, scene),
        "linearize": lambda: linearize_only(y0, scene),
        "linearize_and_materialise": lambda: materialise(y0, scene),
        "linearize_and_transpose": lambda: gradient(y0, scene),
        "linear_solve": lambda: lin(jmat, rvec),
        "step": one_step,
        "value_and_grad": vg_fn,
    }
    out = {"benchmark": "bench_profile", "started": time.strftime("%Y-%m-%d %H:%M:%S"),
           "machine": C.machine(), "problem": "cyclone_bin", "small": a.small,
           "bodies": sum(b.count for b in scene.bodies.values()), "draws": sim.count,
           "free_values": free.size, "residuals": n_res, "substeps": kw["substeps"],
           "jac_mode": program.jac_mode, "parts": {}}
    for name, fn in parts.items():
        C.log(f"{name} ...")
        out["parts"][name] = timed(fn, a.repeats)
        C.log(f"  {name}: {1e3 * out['parts'][name]['median_s']:.0f} ms "
              f"(compile {out['parts'][name]['compile_s']:.1f} s)")
    step_s = out["parts"]["step"]["median_s"]
    out["share_of_step"] = {k: v["median_s"] / step_s for k, v in out["parts"].items()}
    C.print_json(out, a.out, indent=1)


if __name__ == "__main__":
    main()
