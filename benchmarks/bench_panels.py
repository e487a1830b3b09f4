"""Source panels (issue 16, ``aerodiff.flow.panels``): v . n errors, the cost of one panel
against one point source, and the solve per re-solved step.

    python benchmarks/bench_panels.py            # meshes up to 1,280 faces (and 5,120 solved)
    python benchmarks/bench_panels.py --quick    # up to 320 faces

- ``errors``: per mesh (icospheres of radius 1 m, 80 to 1,280 faces; a 1 x 0.6 x 0.4 m
  box, 3 x 3 and 6 x 6 squares a side) and wind (``uniform``: U = (2, 0.5, 0.3) m/s;
  ``vortex``: U plus a vertical line vortex of 3 m^2/s, core 0.3 m, 2.5 m from the
  centre), |v . n| / |v_free|: at the centroids (the collocation points); at 8 random
  points per face lifted 1e-3 panel sizes along its normal (median, 99th percentile,
  max); at 4 per face with barycentric coordinates >= 0.2 (near the centroids); at 8 per
  face with a barycentric coordinate of 1% to 5% (near an edge); at the edges' midpoints
  lifted 1e-3 panel sizes along the mean of the two faces' normals (against that normal;
  higher, a curved body's own flow has a normal part there). For the spheres in the
  uniform wind, max |v - v_exact| /
  |U| against Weiss's sphere theorem (``SphereDeflected``, radius 1 m) at 1.2, 2 and 10 m.
- ``cost``: ``--points`` points (uniform in a 6 m cube) through F panels against F
  point sources (``PointSource``, compact profile), both jitted, interleaved
  ``--repeats`` rounds, medians; ns per (point, panel) and the ratio, of wall time and
  of this process's CPU time (the steadier one on a shared machine).
- ``solve``: per mesh size, the build (influence matrix + LU, jitted, compiled first) and
  the re-solve of a Track wind at one time (right-hand side + back-substitution), and one
  step's evaluation at ``--points`` points with it.
"""

from __future__ import annotations

import argparse
import statistics
import time

import _common as C
import numpy as np

U = (2.0, 0.5, 0.3)
T = 0.37  # s: the time a Track wind is re-solved at


def winds():
    import aerodiff as ad

    return {
        "uniform": ad.Flow(wind=ad.Uniform(np.asarray(U))),
        "vortex": ad.Flow(wind=ad.Uniform(np.asarray(U)),
                          vortex=ad.LineVortex([[0.0, 2.5, 0.0]], 3.0, core_radius=0.3)),
    }


def meshes(quick: bool) -> dict:
    from aerodiff.flow.panels import box_surface, icosphere

    out = {f"sphere{20 * 4**s}": icosphere(s) for s in ((1, 2) if quick else (1, 2, 3))}
    for d in (3,) if quick else (3, 6):
        out[f"box{12 * d * d}"] = box_surface((1.0, 0.6, 0.4), divisions=d)
    return out


def _stats(e: np.ndarray) -> dict:
    return dict(median=float(np.median(e)), p99=float(np.quantile(e, 0.99)),
                max=float(e.max()))


def errors(quick: bool) -> dict:
    import jax.numpy as jnp

    from aerodiff.flow.images import SphereDeflected
    from aerodiff.flow.panels import PanelDeflected

    out = {}
    rng = np.random.default_rng(0)
    for mesh, (vertices, faces) in meshes(quick).items():
        p = vertices[faces]
        cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        area2 = np.linalg.norm(cross, axis=-1)
        n = cross / area2[:, None]
        size = np.sqrt(area2)
        # edges: midpoints, the mean normal of their two faces, their faces' size
        edge_faces: dict[tuple[int, int], list[int]] = {}
        for j, tri in enumerate(faces.tolist()):
            for k in range(3):
                a, b = tri[k], tri[(k + 1) % 3]
                edge_faces.setdefault((min(a, b), max(a, b)), []).append(j)
        ends = np.array(list(edge_faces))
        pair = np.array(list(edge_faces.values()))
        mid = vertices[ends].mean(1)
        mean_n = n[pair].sum(1)
        mean_n /= np.linalg.norm(mean_n, axis=-1, keepdims=True)
        edge_size = size[pair].mean(1)
        for wind, flow in winds().items():
            field = PanelDeflected(flow, vertices, faces)
            sets = {"collocation": (p.mean(1), n)}
            b = rng.dirichlet([1.0, 1.0, 1.0], (len(faces), 8))
            x = np.einsum("fkc,fcd->fkd", b, p) + 1e-3 * size[:, None, None] * n[:, None]
            sets["random_on_faces"] = (x.reshape(-1, 3), np.repeat(n, 8, 0))
            b = 0.2 + 0.4 * rng.dirichlet([1.0, 1.0, 1.0], (len(faces), 4))
            x = np.einsum("fkc,fcd->fkd", b, p) + 1e-3 * size[:, None, None] * n[:, None]
            sets["near_centroids"] = (x.reshape(-1, 3), np.repeat(n, 4, 0))
            # 1e-3 sizes off: a sphere's own flow there has |v . n| = 3 U lift size / R, 6e-4 U
            sets["edge_midpoints"] = (mid + 1e-3 * edge_size[:, None] * mean_n, mean_n)
            b = rng.dirichlet([1.0, 1.0, 1.0], (len(faces), 8))
            b[:, :, 0] = 0.01 + 0.04 * b[:, :, 0]  # within 5% of the height from an edge
            b /= b.sum(-1, keepdims=True)
            x = np.einsum("fkc,fcd->fkd", b, p) + 1e-3 * size[:, None, None] * n[:, None]
            sets["near_edges"] = (x.reshape(-1, 3), np.repeat(n, 8, 0))
            row = {}
            for name, (x, normal) in sets.items():
                xj = jnp.asarray(x, jnp.float32)
                v = np.asarray(field(xj), float)
                free = np.linalg.norm(np.asarray(flow(xj), float), axis=-1)
                row[name] = _stats(np.abs(np.sum(v * normal, -1)) / free)
            if mesh.startswith("sphere") and wind == "uniform":
                exact = SphereDeflected(flow, [0.0, 0.0, 0.0], 1.0)
                d = rng.normal(size=(256, 3))
                d /= np.linalg.norm(d, axis=-1, keepdims=True)
                row["vs_sphere_theorem"] = {}
                for r in (1.2, 2.0, 10.0):
                    xj = jnp.asarray(r * d, jnp.float32)
                    diff = np.linalg.norm(np.asarray(field(xj)) - np.asarray(exact(xj)), axis=-1)
                    row["vs_sphere_theorem"][f"r={r}"] = float(diff.max() / np.linalg.norm(U))
            out[f"{mesh} {wind}"] = dict(faces=len(faces), **row)
            C.log(f"errors {mesh} {wind}: collocation {row['collocation']['max']:.2e}, "
                  f"random median {row['random_on_faces']['median']:.3f}")
    return out


def cost(points: int, repeats: int, quick: bool) -> dict:
    import jax
    import jax.numpy as jnp

    import aerodiff as ad
    from aerodiff.flow.panels import PanelDeflected

    x = jnp.asarray(np.random.default_rng(1).uniform(-3, 3, (points, 3)), jnp.float32)
    out = {}
    for mesh, (vertices, faces) in meshes(quick).items():
        if not mesh.startswith("sphere"):
            continue
        field = PanelDeflected(ad.Flow(wind=ad.Uniform(np.zeros(3))), vertices, faces)
        c = np.asarray(field.collocation()[0])
        sources = ad.PointSource(c, np.full(len(faces), 0.1), core_radius=0.01)
        # the panels alone (panel_velocity), as the sources alone
        fns = {"panels": jax.jit(lambda y, f=field: f.panel_velocity(y)),
               "sources": jax.jit(lambda y, s=sources: s(y))}
        for fn in fns.values():
            jax.block_until_ready(fn(x))
        times: dict[str, list[float]] = {k: [] for k in fns}
        cpu: dict[str, list[float]] = {k: [] for k in fns}
        for _ in range(repeats):
            for k, fn in fns.items():
                t0, c0 = time.perf_counter(), time.process_time()
                jax.block_until_ready(fn(x))
                times[k].append(time.perf_counter() - t0)
                cpu[k].append(time.process_time() - c0)
        med = {k: statistics.median(v) for k, v in times.items()}
        pairs = points * len(faces)
        ratios = [a / b for a, b in zip(times["panels"], times["sources"], strict=True)]
        # CPU seconds of this process: less disturbed by other processes than wall time
        cpu_ratios = [a / b for a, b in zip(cpu["panels"], cpu["sources"], strict=True)]
        out[mesh] = dict(faces=len(faces), points=points,
                         panels_ns_per_pair=med["panels"] / pairs * 1e9,
                         sources_ns_per_pair=med["sources"] / pairs * 1e9,
                         ratio=statistics.median(ratios),
                         ratio_range=[min(ratios), max(ratios)],
                         cpu_ratio=statistics.median(cpu_ratios),
                         cpu_ratio_range=[min(cpu_ratios), max(cpu_ratios)],
                         loadavg=C.loadavg())
        C.log(f"cost {mesh}: ratio {out[mesh]['ratio']:.2f}, cpu {out[mesh]['cpu_ratio']:.2f}")
    return out


def solve(points: int, repeats: int, quick: bool) -> dict:
    import jax
    import jax.numpy as jnp

    import aerodiff as ad
    from aerodiff.flow.panels import PanelDeflected, icosphere

    track = ad.Track([0.0, 1.0], [[2.0, 0.5, 0.3], [0.5, 2.0, -0.3]])
    flow = ad.Flow(wind=ad.Uniform(track),
                   vortex=ad.LineVortex([[0.0, 2.5, 0.0]], 3.0, core_radius=0.3))
    x = jnp.asarray(np.random.default_rng(2).uniform(-3, 3, (points, 3)), jnp.float32)
    out = {}
    for s in (1, 2) if quick else (1, 2, 3, 4):
        vertices, faces = icosphere(s)
        build = jax.jit(lambda v, f=faces: PanelDeflected(flow, v, f))
        v0 = jnp.asarray(vertices, jnp.float32)
        b = C.time_calls(lambda build=build, v0=v0: jax.block_until_ready(build(v0).matrix),
                         max(1, repeats // 2))
        field = build(v0)
        resolve = jax.jit(lambda t, f=field: f.solve(t))
        r = C.time_calls(lambda g=resolve: jax.block_until_ready(g(T)), repeats)
        row = dict(faces=len(faces), build_ms=b["median_s"] * 1e3,
                   build_compile_s=b["compile_s"], resolve_ms=r["median_s"] * 1e3)
        if s <= 3:  # one step's evaluation (re-solve + field) at the points
            step = jax.jit(lambda y, t, f=field: f(y, t))
            e = C.time_calls(lambda g=step: jax.block_until_ready(g(x, T)), repeats)
            row.update(step_ms=e["median_s"] * 1e3, step_points=points)
        out[f"sphere{len(faces)}"] = row
        C.log(f"solve {len(faces)} faces: build {row['build_ms']:.1f} ms, "
              f"re-solve {row['resolve_ms']:.2f} ms")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=2000, help="points evaluated (cost, step)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip", default="", help="comma list of: errors, cost, solve")
    ap.add_argument("--quick", action="store_true", help="meshes up to 320 faces")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    skip = set(filter(None, a.skip.split(",")))
    res: dict = dict(benchmark="panels", date=time.strftime("%Y-%m-%d"), quick=a.quick,
                     machine=C.machine(), dtype="float32")
    if "errors" not in skip:
        res["errors"] = errors(a.quick)
    if "cost" not in skip:
        res["cost"] = cost(a.points, a.repeats, a.quick)
    if "solve" not in skip:
        res["solve"] = solve(a.points, a.repeats, a.quick)
    res["loadavg_after"] = C.loadavg()
    C.print_json(res, a.out, indent=1)


if __name__ == "__main__":
    main()
