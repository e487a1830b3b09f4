"""Shared parts of the benchmarks: the peer scene built through aerodiff's public API, timing
in fresh subprocesses, and machine-load bookkeeping.

The peer scene (``shared/peers/scene.py`` of the workplace, re-stated here so that the
project does not depend on anything outside its repository):

    wind V = U + sum_k (a_k d + b_k perp(d)) / (2 pi (|d|^2 + rc^2)),  d = x - c_k (in-plane),
    M coincident line vortex (b_k) + line sink (a_k) pairs with the softened core, rc = 0.2;
    particles with Stokes drag alpha = 2, mass 1, gravity (0, 0, -0.5), semi-implicit Euler,
    dt = 1/240, T steps; loss = mean_i |x_i(T) - (3, 0, 1)|^2.

Peer parameter layout ``theta`` (2 + 4M): Ux, Uy, then per primitive k: cx_k, cy_k, a_k, b_k.
Default: U = (1, 0); primitive k at angle 2 pi k / M on a circle of radius 1.5, a_k = -1,
b_k = 3. Initial positions: ``numpy.random.default_rng(seed).uniform`` in the box
[-2, 2] x [-2, 2] x [1, 3] (float32), identical to the peers' ``initial_positions``.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time

import numpy as np

RC = 0.2
ALPHA = 2.0
MASS = 1.0
GRAVITY = (0.0, 0.0, -0.5)
DT = 1.0 / 240.0
TARGET = (3.0, 0.0, 1.0)
# the peers' FLOP count (scene.py): 17 per primitive evaluation + 21 per particle step
FLOPS_PER_PRIMITIVE = 17
FLOPS_PER_PARTICLE_STEP = 21
RESULT_TAG = "RESULT_JSON "


# ----------------------------------------------------------------------------- the scene
def default_theta(m: int) -> np.ndarray:
    """The peers' default parameters, (2 + 4M,) float32."""
    ang = 2.0 * np.pi * np.arange(m) / m
    prim = np.stack([1.5 * np.cos(ang), 1.5 * np.sin(ang), -np.ones(m), 3.0 * np.ones(m)], 1)
    return np.concatenate([[1.0, 0.0], prim.ravel()]).astype(np.float32)


def initial_positions(n: int, seed: int = 0) -> np.ndarray:
    """The peers' initial particle positions, (N, 3) float32."""
    rng = np.random.default_rng(seed)
    return rng.uniform([-2.0, -2.0, 1.0], [2.0, 2.0, 3.0], size=(n, 3)).astype(np.float32)


def primitive_evaluations(n: int, m: int, t: int) -> float:
    """Primitive evaluations of one forward run, counted as the peers do (N x M x T)."""
    return float(n) * m * t


def forward_flops(n: int, m: int, t: int) -> float:
    """The peers' nominal FLOPs of one forward run, N T (17 M + 21)."""
    return float(n) * t * (FLOPS_PER_PRIMITIVE * m + FLOPS_PER_PARTICLE_STEP)


FLOW_KINDS = ("pairs", "spiral")


def peer_flow(theta, kind: str = "pairs"):
    """The peers' wind as an ``ad.Flow``: uniform flow plus M coincident line vortex and line
    sink pairs with the softened core.

    ``kind="pairs"``: a ``LineVortex`` group and a ``LineSource`` group (two primitives per
    pair, as the peers' scene states it); ``kind="spiral"``: one ``SpiralVortex`` group,
    aerodiff's primitive for a vortex and a source on the same line (the paper's cyclone).
    The same field either way; the spiral shares the pair's geometry and core.
    """
    import aerodiff as ad

    if kind not in FLOW_KINDS:
        raise ValueError(f"peer_flow: kind must be one of {FLOW_KINDS}, got {kind!r}")
    theta = np.asarray(theta, np.float32)
    m = (theta.shape[0] - 2) // 4
    prim = theta[2:].reshape(m, 4)
    centre = np.stack([prim[:, 0], prim[:, 1], np.zeros(m, np.float32)], 1)
    if kind == "spiral":
        return ad.Flow(
            wind=ad.Uniform(velocity=np.array([theta[0], theta[1], 0.0], np.float32)),
            pairs=ad.SpiralVortex(centre=centre, strength=prim[:, 3],
                                  source_strength=prim[:, 2], core_radius=RC,
                                  profile="softened"),
        )
    return ad.Flow(
        wind=ad.Uniform(velocity=np.array([theta[0], theta[1], 0.0], np.float32)),
        vortices=ad.LineVortex(centre=centre, strength=prim[:, 3], core_radius=RC,
                               profile="softened"),
        sinks=ad.LineSource(centre=centre, strength=prim[:, 2], core_radius=RC,
                            profile="softened"),
    )


def peer_scene(n: int, m: int, seed: int = 0, kind: str = "pairs"):
    """The peer scene: ``peer_flow(default_theta(m), kind)`` and N particles named ``dust``."""
    import aerodiff as ad

    dust = ad.Particles(positions=initial_positions(n, seed), mass=MASS, drag=ALPHA)
    return ad.Scene(peer_flow(default_theta(m), kind), {"dust": dust}, gravity=GRAVITY)


def flow_grad_to_theta(g) -> np.ndarray:
    """Map a gradient w.r.t. ``peer_flow``'s leaves to the peers' theta layout.

    A peer centre (cx_k, cy_k) moves the coincident vortex and sink together, so its
    derivative is the sum of the two groups' centre derivatives.
    """
    gu = np.asarray(g.groups["wind"].velocity, np.float64)
    if "pairs" in g.groups:  # one SpiralVortex
        gp = g.groups["pairs"]
        gc = np.asarray(gp.centre, np.float64)
        a, b = np.asarray(gp.source_strength, np.float64), np.asarray(gp.strength, np.float64)
    else:
        gv, gs = g.groups["vortices"], g.groups["sinks"]
        gc = np.asarray(gv.centre, np.float64) + np.asarray(gs.centre, np.float64)
        a, b = np.asarray(gs.strength, np.float64), np.asarray(gv.strength, np.float64)
    prim = np.stack([gc[:, 0], gc[:, 1], a, b], 1)
    return np.concatenate([gu[:2], prim.ravel()])


def final_state_loss(t_steps: int, checkpoint: str, body: str = "dust", substeps: int = 1,
                     centroids: bool = False):
    """loss(flow, scene) = mean |x_T - TARGET|^2 over the bodies of ``scene[body]``.

    ``scene`` is passed as an argument (not closed over) so that its arrays are inputs of the
    compiled program, as the peers pass x0. Only ``flow`` is differentiated.
    """
    import equinox as eqx
    import jax.numpy as jnp

    import aerodiff as ad

    target = jnp.asarray(TARGET, jnp.float32)

    def loss(flow, scene):
        scene = eqx.tree_at(lambda s: s.flow, scene, flow)
        traj = ad.simulate(scene, t1=t_steps * DT, dt=DT, save_every=t_steps,
                           substeps=substeps, checkpoint=checkpoint)
        b = traj[body]
        x = (b.centroids if centroids else b.positions)[-1]
        x = x.reshape(-1, 3)
        return jnp.mean(jnp.sum((x - target[None]) ** 2, axis=-1))

    return loss


def float_leaves(tree):
    """Number of float array elements in a pytree (the parameters a gradient covers)."""
    import equinox as eqx
    import jax

    return int(sum(a.size for a in jax.tree.leaves(eqx.filter(tree, eqx.is_inexact_array))))


# ----------------------------------------------------------------------------- machine load
def loadavg() -> list[float]:
    """/proc/loadavg's 1, 5 and 15 minute averages (all processes, not just ours)."""
    try:
        with open("/proc/loadavg") as f:
            return [float(x) for x in f.read().split()[:3]]
    except OSError:
        return []


def busy_s() -> float:
    """CPU seconds spent by the whole machine so far (all processes, all cores)."""
    with open("/proc/stat") as f:
        t = [int(x) for x in f.readline().split()[1:9]]
    return (t[0] + t[1] + t[2] + t[5] + t[6] + t[7]) / os.sysconf("SC_CLK_TCK")


def machine_load(seconds: float = 1.0) -> float:
    """Cores kept busy by other processes while we sleep ``seconds``."""
    b0 = busy_s()
    time.sleep(seconds)
    return (busy_s() - b0) / seconds


def wait_quiet(max_wait_s: float, threshold: float = 0.25) -> float:
    """Wait up to ``max_wait_s`` for the machine to use < ``threshold`` cores; return the load."""
    t0 = time.time()
    load = machine_load()
    while load > threshold and time.time() - t0 < max_wait_s:
        time.sleep(5)
        load = machine_load()
    return load


# ----------------------------------------------------------------------------- timing
def time_calls(fn, repeats: int) -> dict:
    """Warm-up call (compiles), then ``repeats`` timed calls; median, compile = first - median.

    ``fn()`` must block until its result is ready. Also records the process's CPU use
    (cores_used) and the CPU the rest of the machine used meanwhile (background_cores).
    """
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    times, cpus = [], []
    b0, c_all = busy_s(), time.process_time()
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    other = (busy_s() - b0 - (time.process_time() - c_all)) / max(sum(times), 1e-9)
    med = statistics.median(times)
    return dict(out=out, times_s=times, median_s=med, first_call_s=first,
                compile_s=max(first - med, 0.0), cores_used=statistics.median(cpus) / med,
                background_cores=max(other, 0.0),
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def print_json(result: dict, out: str | None = None, indent: int = 2) -> None:
    """Print a benchmark's result as JSON on stdout, and also write it to ``out``."""
    text = json.dumps(result, indent=indent)
    print(text)
    if out:
        with open(out, "w") as f:
            f.write(text)


def emit(result: dict) -> None:
    """Print a worker's result on the line the parent reads."""
    print(RESULT_TAG + json.dumps(result), flush=True)


def spawn(cmd: list[str], *, cwd: str | None = None, env: dict | None = None,
          wait_quiet_s: float = 0.0, taskset: str | None = None, timeout: float = 3600) -> dict:
    """Run one worker in a fresh process; return its result (or the failure) with the load."""
    before = dict(loadavg_before=loadavg(), load_before_cores=wait_quiet(wait_quiet_s))
    cmd = (["taskset", "-c", taskset] if taskset else []) + [str(c) for c in cmd]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout,
                           env=dict(os.environ, **(env or {})))
    except subprocess.TimeoutExpired:
        return dict(error=f"timeout after {timeout} s", cmd=cmd, **before)
    for line in p.stdout.splitlines()[::-1]:
        if line.startswith(RESULT_TAG):
            return dict(json.loads(line[len(RESULT_TAG):]), **before)
    return dict(error=f"rc={p.returncode}", stderr_tail=(p.stderr + p.stdout)[-2000:], cmd=cmd,
                **before)


def rel_inf(a, ref) -> float:
    """max|a - ref| / max|ref|."""
    a, ref = np.asarray(a, float), np.asarray(ref, float)
    return float(np.abs(a - ref).max() / np.abs(ref).max())


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for p in ("aerodiff", "jax", "jaxlib", "equinox", "numpy"):
        try:
            out[p] = version(p)
        except PackageNotFoundError:
            out[p] = None
    return out


def machine() -> dict:
    return dict(cpus=os.cpu_count(), loadavg=loadavg(), versions=versions())
