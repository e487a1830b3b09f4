"""Solid obstacles (issue 15): what their contact costs and whether anything passes through.

    python benchmarks/bench_obstacles.py            # 100 leaves, 10,000 particles, 1,000 shots
    python benchmarks/bench_obstacles.py --quick    # 20 leaves, 1,000 particles, 100 shots

- ``bin``: the cyclone bin (``aerodiff.scenes.get("cyclone_bin")``, its leaves) with and
  without a solid open-top bin under its mouth (``Bin([0, 0, 0], 0.3, 0.9)``), forward over
  ``--t1`` s and value+gradient (mean squared distance of the final centroids from the
  mouth's centre, w.r.t. the flow's float leaves) over ``--vg-t1`` s, both at the substeps
  the stability check chooses for the scene with the bin (so the ratio is the cost per
  step); the substeps each scene would need are recorded too.
- ``mesh``: ``--particles`` particles falling through a wind onto a 200-triangle wavy sheet
  (a 10 x 10 grid of quads), with and without it, per step: forward over ``--t1`` s and
  value+gradient (mean squared distance of the final positions from (1, 0, 0.5), w.r.t.
  the flow) over ``--vg-t1`` s; ``--all-triangles`` adds the sheet measuring every
  triangle (the contact without its grid).
- ``crossings``: ``--shots`` particles per shape and speed (1, 3, 10 m/s; a quarter
  head-on, the rest up to 75 degrees off the normal) fired at both faces of the bin's wall,
  its floor from both sides, an open pyramid's faces, edges, apex and rim, and the wavy
  sheet's vertices, edges and faces from both sides (its contact through its grid), in no
  gravity (straight shots), every step saved, at the substeps the check chooses; a
  crossing is a particle that changes side of a wall's mid-surface between two saved steps
  within the wall's extent; ``touched``: the shots that were inside the solid at some step.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import _common as C  # noqa: E402

from tests.shots import fire  # noqa: E402

DT = 1 / 240
SPEEDS = (1.0, 3.0, 10.0)


def bin_scenes(n: int):
    import equinox as eqx

    import aerodiff as ad

    scene, _ = ad.scenes.get("cyclone_bin", n=n)
    with_bin = eqx.tree_at(lambda s: s.obstacles, scene,
                           {"bin": ad.Bin([0.0, 0.0, 0.0], radius=0.3, height=0.9)})
    return scene, with_bin


def timed_pair(scenes: dict, t1: float, substeps: int, repeats: int, vg_t1: float | None,
               target) -> dict:
    """Forward (and value+gradient) of each scene at the same substeps, in ``repeats``
    interleaved rounds (each round times every scene once, after one compiling call each);
    the ratios of the second and later scenes to the first are the medians of the rounds'
    ratios, with their range (a noisy neighbour then slows both sides of a ratio alike)."""
    import statistics

    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import aerodiff as ad

    calls: dict[str, dict] = {}
    out: dict[str, dict] = {}
    for name, scene in scenes.items():
        group = next(iter(scene.bodies))

        def forward(scene=scene, group=group):
            traj = ad.simulate(scene, t1, DT, substeps=substeps, save_every=4,
                               check_stability=False, throw=False)
            return jax.block_until_ready(traj[group].centroids)

        calls[name] = {"forward": forward}
        if vg_t1 is not None:
            @eqx.filter_jit
            @eqx.filter_value_and_grad
            def loss(flow, scene=scene, group=group):
                s = eqx.tree_at(lambda s: s.flow, scene, flow)
                c = ad.simulate(s, vg_t1, DT, substeps=substeps, save_every=4,
                                check_stability=False, throw=False)[group].centroids[-1]
                return jnp.mean(jnp.sum((c - jnp.asarray(target)) ** 2, -1))

            calls[name]["vg"] = lambda loss=loss, scene=scene: jax.block_until_ready(
                loss(scene.flow))
        out[name] = {"substeps_used": substeps,
                     "substeps_needed": ad.scenes.stable_substeps(scene, DT)}
        for mode, fn in calls[name].items():
            t0 = time.perf_counter()
            fn()
            out[name][f"{mode}_first_call_s"] = time.perf_counter() - t0
    times = {name: {mode: [] for mode in calls[name]} for name in scenes}
    b0, c0, wall = C.busy_s(), time.process_time(), 0.0
    for _ in range(repeats):
        for mode in calls[next(iter(scenes))]:
            for name in scenes:
                t0 = time.perf_counter()
                calls[name][mode]()
                times[name][mode].append(time.perf_counter() - t0)
                wall += times[name][mode][-1]
    background = max((C.busy_s() - b0 - (time.process_time() - c0)) / max(wall, 1e-9), 0.0)
    plain = next(iter(scenes))
    for name in scenes:
        row = out[name]
        row["background_cores"] = background
        for mode, ts in times[name].items():
            row[f"{mode}_times_s"] = ts
            row[f"{mode}_median_s"] = statistics.median(ts)
            row[f"{mode}_compile_s"] = max(row[f"{mode}_first_call_s"] - row[f"{mode}_median_s"],
                                           0.0)
            if name != plain:
                ratios = [a / b for a, b in zip(ts, times[plain][mode], strict=True)]
                row[f"{mode}_ratio"] = statistics.median(ratios)
                row[f"{mode}_ratio_range"] = [min(ratios), max(ratios)]
    return out


def _waves(x, y):
    return 0.5 + 0.1 * np.sin(2.0 * x) * np.cos(3.0 * y)


def sheet_height(x, y, n_quads: int = 10):
    """The wavy sheet's mid-surface height (m) over points (x, y) in [-1, 1]^2: linear on
    each of its triangles (a quad's diagonal runs from (i, j) to (i + 1, j + 1))."""
    s = (np.asarray(x) + 1.0) * 0.5 * n_quads
    t = (np.asarray(y) + 1.0) * 0.5 * n_quads
    i, j = (np.clip(np.floor(a), 0, n_quads - 1) for a in (s, t))
    u, v = s - i, t - j
    corner = lambda di, dj: _waves(-1.0 + 2.0 * (i + di) / n_quads,  # noqa: E731
                                   -1.0 + 2.0 * (j + dj) / n_quads)
    z00, z10, z11, z01 = corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)
    return np.where(u >= v, z00 + u * (z10 - z00) + v * (z11 - z10),
                    z00 + u * (z11 - z01) + v * (z01 - z00))


def wavy_sheet(n_quads: int = 10):
    """A 2 m x 2 m sheet at z = 0.5 m with 0.1 m waves: 2 n^2 triangles."""
    import aerodiff as ad

    u = np.linspace(-1.0, 1.0, n_quads + 1)
    xx, yy = np.meshgrid(u, u, indexing="ij")
    zz = _waves(xx, yy)
    vertices = np.stack([xx, yy, zz], -1).reshape(-1, 3)
    faces = []
    for i in range(n_quads):
        for j in range(n_quads):
            a, b = i * (n_quads + 1) + j, (i + 1) * (n_quads + 1) + j
            faces += [[a, b, b + 1], [a, b + 1, a + 1]]
    return ad.MeshObstacle(vertices, faces)


def mesh_scenes(n: int, all_triangles: bool = False) -> dict:
    """The particles without and with the sheet; with ``all_triangles`` also with a sheet
    whose contact measures every triangle (no grid: what the contact cost before it)."""
    import aerodiff as ad
    from aerodiff import obstacles

    rng = np.random.default_rng(0)
    x0 = rng.uniform([-1.0, -1.0, 0.7], [1.0, 1.0, 1.5], (n, 3))
    flow = ad.Flow(wind=ad.Uniform([0.5, 0.0, 0.0]))
    body = {"dust": ad.Particles(x0)}
    out = {"without": ad.Scene(flow, body),
           "with_mesh": ad.Scene(flow, body, obstacles={"sheet": wavy_sheet()})}
    if all_triangles:
        least = obstacles.GRID_MIN_FACES
        obstacles.GRID_MIN_FACES = 10**9  # a sheet built now gets no grid
        try:
            out["with_mesh_all_triangles"] = ad.Scene(flow, body,
                                                      obstacles={"sheet": wavy_sheet()})
        finally:
            obstacles.GRID_MIN_FACES = least
    return out


def crossings(shots: int) -> dict:
    """Crossings per shape and speed (see the module docstring), and how many shots met
    the solid."""
    import equinox as eqx
    import jax.numpy as jnp

    import aerodiff as ad

    wall = ad.Bin([0.0, 0.0, 0.0], radius=0.5, height=0.6, thickness=0.04)
    pyramid_v = np.array([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0],
                          [-0.5, 0.5, 0.0], [0.0, 0.0, 0.3]])
    pyramid = ad.MeshObstacle(pyramid_v, [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    corners, apex = pyramid_v[:4], pyramid_v[4]
    ridges = 0.5 * (corners + apex)
    targets = np.concatenate([apex[None], corners, ridges,
                              0.5 * (corners + np.roll(corners, -1, 0)),
                              (corners + np.roll(corners, -1, 0) + apex) / 3])
    normals = np.asarray(pyramid.outward_normal(jnp.asarray(targets + [0, 0, 1e-3])), float)
    normals[5:9] = (ridges + [0, 0, 0.3]) / np.linalg.norm(ridges + [0, 0, 0.3], axis=-1,
                                                            keepdims=True)
    distance = eqx.filter_jit(lambda obstacle, x: obstacle.signed_distance(x))
    sheet = wavy_sheet()  # 200 triangles: its contact goes through its grid
    sv = np.asarray(sheet.vertices, float)
    sf = np.asarray(sheet.faces)
    inner = np.all(np.abs(sv[:, :2]) < 0.99, axis=1)  # not the rim: bodies would miss it
    sheet_targets = np.concatenate([sv[inner], 0.5 * (sv[sf[:, 0]] + sv[sf[:, 2]]),
                                    sv[sf].mean(1)])
    sheet_normals = np.asarray(sheet.outward_normal(jnp.asarray(sheet_targets + [0, 0, 0.03])),
                               float)
    out = {}
    for speed in SPEEDS:
        rng = np.random.default_rng(int(speed))
        th = rng.uniform(0, 2 * np.pi, shots)
        z = rng.uniform(0.1, 0.5, shots)
        radial = np.stack([np.cos(th), np.sin(th), 0 * th], -1)
        ring = lambda r, z=z, th=th: np.stack([r * np.cos(th), r * np.sin(th), z], -1)  # noqa: E731
        floor = np.stack([0.3 * np.cos(th), 0.3 * np.sin(th), 0.04 + 0 * th], -1)
        up = np.array([[0.0, 0.0, 1.0]])
        sets = {"bin wall, inner face": (wall, fire(rng, shots, ring(0.5), -radial, speed)),
                "bin wall, outer face": (wall, fire(rng, shots, ring(0.54), radial, speed)),
                "bin floor, from above": (wall, fire(rng, shots, floor, up, speed)),
                "bin floor, from below": (wall, fire(rng, shots, floor * [1, 1, 0], -up,
                                                      speed)),
                "mesh, outside": (pyramid, fire(rng, shots, targets, normals, speed)),
                "mesh, inside": (pyramid, fire(rng, shots, targets, -normals, speed)),
                "sheet (grid), from above": (sheet, fire(rng, shots, sheet_targets,
                                                         sheet_normals, speed)),
                "sheet (grid), from below": (sheet, fire(rng, shots, sheet_targets,
                                                         -sheet_normals, speed))}
        for name, (obstacle, (x0, v0)) in sets.items():
            # no gravity: a slow shot upwards from 0.1 m below would fall back short of
            # the wall (at 1 m/s it rises 5 cm), and nothing would be tested
            scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                             {"p": ad.Particles(x0, v0, drag=0.0)}, obstacles={"it": obstacle},
                             gravity=(0.0, 0.0, 0.0))
            substeps = ad.scenes.stable_substeps(scene, 0.002)
            x = np.asarray(ad.simulate(scene, 0.15, 0.002, substeps=substeps)["p"].positions,
                           float)
            if obstacle is wall:
                rho, h = np.hypot(x[..., 0], x[..., 1]), x[..., 2]
                side, within = rho < 0.52, (h > 0.0) & (h < 0.6)
                below, under = h < 0.02, rho < 0.5
                crossed = (np.any((side[1:] != side[:-1]) & within[1:] & within[:-1], 0)
                           | np.any((below[1:] != below[:-1]) & under[1:] & under[:-1], 0))
            elif obstacle is sheet:
                over = np.all(np.abs(x[..., :2]) < 1.0, axis=-1)
                above = x[..., 2] > sheet_height(x[..., 0], x[..., 1])
                crossed = np.any((above[1:] != above[:-1]) & over[1:] & over[:-1], 0)
            else:
                cheb = np.maximum(np.abs(x[..., 0]), np.abs(x[..., 1]))
                above, over = x[..., 2] > 0.3 * (1.0 - 2.0 * cheb), cheb < 0.5
                crossed = np.any((above[1:] != above[:-1]) & over[1:] & over[:-1], 0)
            # and that they met it: inside the solid at some saved step
            d = np.asarray(distance(obstacle, jnp.asarray(x.reshape(-1, 3), jnp.float32)))
            touched = np.any(d.reshape(x.shape[:2]) < 0.0, 0)
            out.setdefault(name, {})[f"{speed:g} m/s"] = {
                "shots": shots, "crossings": int(np.sum(crossed)),
                "touched": int(np.sum(touched)), "substeps": substeps}
            C.log(f"  {name} at {speed:g} m/s: {int(np.sum(crossed))} of {shots} crossed, "
                  f"{int(np.sum(touched))} touched it")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--leaves", type=int, default=100)
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--shots", type=int, default=1000, help="per shape and speed")
    ap.add_argument("--t1", type=float, default=4.0)
    ap.add_argument("--vg-t1", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3,
                    help="interleaved rounds of the timings")
    ap.add_argument("--skip", default="", help="comma list of: bin, mesh, crossings")
    ap.add_argument("--quick", action="store_true",
                    help="20 leaves, 1,000 particles, 100 shots, 0.25 s")
    ap.add_argument("--all-triangles", action="store_true",
                    help="also time the sheet measuring every triangle (no grid)")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    if a.quick:
        a.leaves, a.particles, a.shots, a.t1, a.vg_t1, a.repeats = 20, 1000, 100, 0.25, 0.1, 1
    skip = set(filter(None, a.skip.split(",")))
    res = {"benchmark": "bench_obstacles", "started": time.strftime("%Y-%m-%d %H:%M:%S"),
           "machine": C.machine(), "dt": DT, "quick": a.quick}
    if "bin" not in skip:
        import aerodiff as ad

        plain, with_bin = bin_scenes(a.leaves)
        substeps = ad.scenes.stable_substeps(with_bin, DT)
        C.log(f"cyclone bin, {a.leaves} leaves, {substeps} substeps")
        res["bin"] = timed_pair({"without": plain, "with_bin": with_bin}, a.t1, substeps,
                                a.repeats, a.vg_t1, [0.0, 0.0, 0.9])
        C.log(f"  forward {res['bin']['with_bin']['forward_ratio']:.2f}x, value+gradient "
              f"{res['bin']['with_bin']['vg_ratio']:.2f}x")
    if "mesh" not in skip:
        import aerodiff as ad

        scenes = mesh_scenes(a.particles, a.all_triangles)
        sheet = scenes["with_mesh"].obstacles["sheet"]
        substeps = ad.scenes.stable_substeps(scenes["with_mesh"], DT)
        C.log(f"{a.particles} particles, a {len(sheet.faces)}-triangle sheet ({sheet.grid}), "
              f"{substeps} substeps")
        res["mesh"] = timed_pair(scenes, a.t1, substeps, a.repeats, a.vg_t1, [1.0, 0.0, 0.5])
        res["mesh"]["grid"] = repr(sheet.grid)
        for name in list(scenes)[1:]:
            C.log(f"  {name}: forward {res['mesh'][name]['forward_ratio']:.2f}x, "
                  f"value+gradient {res['mesh'][name]['vg_ratio']:.2f}x")
    if "crossings" not in skip:
        C.log(f"crossings, {a.shots} shots per shape and speed")
        res["crossings"] = crossings(a.shots)
    C.print_json(res, a.out)


if __name__ == "__main__":
    main()
