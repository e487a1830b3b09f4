"""Wind around deflecting obstacles (issue 16): how exact the joint panel system is, and
what it costs.

    python benchmarks/bench_deflection.py            # every measurement (a few minutes)
    python benchmarks/bench_deflection.py --quick    # smaller meshes, fewer points, 1 round

Accuracy (float32, this package's defaults unless said): |v . n| over the local free-stream
speed |v_free(x)| (the undeflected flow's at the same point):

- ``sphere``: point sources inside a sphere (radius 0.5 m) in a uniform 2 m/s wind with a
  line vortex 1 m off it (Weiss's theorem does not cover the vortex), per icosphere
  subdivision: at the collocation points and at random points on the true sphere; in a
  uniform wind alone against Weiss's exact field at 1.2 radii.
- ``box``: source panels on a 1 x 0.6 x 0.4 m box in the same wind and vortex, per
  ``panel_size``: at the centroids, at random points of the faces' middles (within 60% of
  the half sizes: the exact flow is singular at a box's edges) and over whole faces.
- ``bin_on_ground``: a deflecting bin (radius 0.3 m, height 0.9 m, a 4 cm wall) standing on a
  deflecting ground under the cyclone bin's flow: |v . n| at the collocation points, at
  random points of the wall's mid-surface (where its doublet sheet stands) and on the
  ground; and, for a point sink alone in the bin, the fraction of its flux that comes in
  through the mouth (1 for an impermeable wall).
- ``moving``: a box on a turning rig: |v . n - u_surface . n| at the collocation points.

Cost: one unknown's evaluation (a source panel, a point source, a sheet's vortex segment)
against one point-source primitive, per point, from timing 4,096 points against each; the
re-solve of a time-dependent system (the bin's, with a Track in the flow) per step; and the
cyclone bin's forward simulation (``scenes.cyclone_bin(solid=True)``, particles and leaves)
with the bin and ground deflecting against the same scene without, medians over
interleaved rounds at the substeps the stability check chooses for the deflecting scene.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import _common as C  # noqa: E402


def _relative(field, free, x, n):
    import jax.numpy as jnp

    v = np.asarray(field(jnp.asarray(x, jnp.float32)))
    u = np.asarray(free(jnp.asarray(x, jnp.float32)))
    return np.abs(np.sum(v * n, -1)) / np.maximum(np.linalg.norm(u, axis=-1), 1e-6)


def _summary(err) -> dict:
    return {"median": float(np.median(err)), "p95": float(np.percentile(err, 95)),
            "max": float(np.max(err))}


def sphere(quick: bool) -> dict:
    import jax.numpy as jnp

    import aerodiff as ad
    from aerodiff.flow.deflection import ObstacleDeflected, surface_of

    rng = np.random.default_rng(0)
    centre, radius = np.array([0.0, 0.0, 1.0]), 0.5
    flow = ad.Flow(wind=ad.Uniform([2.0, 0.0, 0.0]),
                   swirl=ad.LineVortex(centre=[[0.0, 1.5, 1.0]], strength=[2.0]))
    u = rng.normal(size=(1000 if quick else 4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    out = {}
    for panel_size in ((0.3,) if quick else (0.5, 0.3, 0.15)):
        ball = ad.SphereObstacle(centre, radius, deflect=True, panel_size=panel_size)
        field = flow.deflected([ball])
        assert isinstance(field, ObstacleDeflected)
        c, n = (np.asarray(a) for a in field.collocation())
        uniform = ad.Flow(wind=ad.Uniform([2.0, 0.0, 0.0]))
        exact = ad.SphereDeflected(uniform, centre, radius)
        # the scene would take Weiss's theorem for a uniform wind: build the sources' field
        ours = ObstacleDeflected(uniform, [surface_of("ball", ball)])
        y = centre + 1.2 * radius * u
        diff = np.linalg.norm(np.asarray(ours(jnp.asarray(y, jnp.float32)))
                              - np.asarray(exact(jnp.asarray(y, jnp.float32))), axis=-1) / 2.0
        out[f"panel_size {panel_size}"] = {
            "unknowns": field.panel_count(),
            "collocation": _summary(_relative(field, flow, c, n)),
            "on the sphere": _summary(_relative(field, flow, centre + radius * u, u)),
            "uniform wind vs Weiss at 1.2 radii, |dv| / |U|": _summary(diff),
        }
    return out


def box(quick: bool) -> dict:
    import aerodiff as ad

    rng = np.random.default_rng(1)
    size = np.array([1.0, 0.6, 0.4])
    half = size / 2
    centre = np.array([0.0, 0.0, 1.0])
    flow = ad.Flow(wind=ad.Uniform([2.0, 0.6, 0.4]),
                   swirl=ad.LineVortex(centre=[[0.0, 1.5, 1.0]], strength=[2.0]))
    count = 1000 if quick else 4000
    out = {}
    for panel_size in ((0.25,) if quick else (0.25, 0.125, 0.0833)):
        field = flow.deflected([ad.BoxObstacle(centre, size, deflect=True,
                                               panel_size=panel_size)])
        c, n = (np.asarray(a) for a in field.collocation())
        row = {"unknowns": field.panel_count(),
               "collocation": _summary(_relative(field, flow, c, n))}
        for label, reach in (("face middles (60%)", 0.6), ("whole faces", 0.999)):
            axis = rng.integers(0, 3, count)
            sign = rng.choice([-1.0, 1.0], count)
            x = rng.uniform(-reach, reach, (count, 3)) * half
            x[np.arange(count), axis] = sign * half[axis] * (1 + 1e-6)
            normal = np.zeros((count, 3))
            normal[np.arange(count), axis] = sign
            row[label] = _summary(_relative(field, flow, centre + x, normal))
        out[f"panel_size {panel_size}"] = row
    return out


def bin_on_ground(quick: bool) -> dict:
    import jax.numpy as jnp

    import aerodiff as ad
    from aerodiff import scenes
    from aerodiff.scenes._cyclone_bin import BIN

    rng = np.random.default_rng(2)
    scene, _ = scenes.cyclone_bin(body="particles", n=10, solid=True)
    out = {}
    for panel_size in ((None,) if quick else (None, 0.08)):
        deflecting = ad.Bin(BIN.centre, BIN.radius, BIN.height, BIN.thickness,
                            deflect=True, panel_size=panel_size)
        ground = ad.Ground(deflect=True)
        field = scene.flow.deflected({"bin": deflecting}, ground=ground)
        free = scene.flow
        c, n = (np.asarray(a) for a in field.collocation())
        middle = float(BIN.radius + 0.5 * BIN.thickness)
        count = 1000 if quick else 4000
        theta = rng.uniform(0, 2 * np.pi, count)
        z = rng.uniform(0.05, float(BIN.height) - 0.05, count)
        wall = np.stack([middle * np.cos(theta), middle * np.sin(theta), z], -1)
        radial = np.stack([np.cos(theta), np.sin(theta), 0 * z], -1)
        ground_points = rng.uniform([-3, -3, 0], [3, 3, 0], (count, 3))
        sink = ad.Flow(sink=ad.PointSource(centre=[[0.0, 0.0, 0.5]], strength=[-1.0],
                                           core_radius=0.05))
        sunk = sink.deflected({"bin": deflecting}, ground=ground)
        xs = np.linspace(-middle, middle, 160)
        gx, gy = np.meshgrid(xs, xs)
        inside = gx**2 + gy**2 < middle**2
        disk = np.stack([gx[inside], gy[inside], np.full(inside.sum(), 0.75)], -1)
        flux = -float(np.sum(np.asarray(sunk(jnp.asarray(disk, jnp.float32))[:, 2]))) \
            * (xs[1] - xs[0]) ** 2
        out[f"panel_size {panel_size}"] = {
            "unknowns": field.panel_count(),
            "collocation": _summary(_relative(field, free, c, n)),
            "wall mid-surface": _summary(_relative(field, free, wall, radial)),
            "ground |w| max m/s": float(np.max(np.abs(np.asarray(
                field(jnp.asarray(ground_points, jnp.float32)))[:, 2]))),
            "sink's flux in through the mouth (1: none through the wall)": flux,
        }
    return out


def moving() -> dict:
    import jax.numpy as jnp

    import aerodiff as ad

    rig = ad.Rig(position=ad.Track(times=[0.0, 2.0], values=[[0.0, 0.0, 1.0], [2.0, 1.0, 1.0]]),
                 heading=ad.Track(times=[0.0, 2.0], values=[0.0, 1.5]),
                 carries=("obstacles.box",))
    box_ = ad.BoxObstacle([0.5, 0.0, 0.0], [0.5, 0.4, 0.3], deflect=True, panel_size=0.1)
    flow = ad.Flow(wind=ad.Uniform([2.0, 0.0, 0.0]))
    field = flow.deflected({"box": box_}, rigs={"cart": rig})
    out = {"unknowns": field.panel_count()}
    for t in (0.5, 1.5):
        c, n = field.collocation(t)
        vn = jnp.sum(field.at(t)(c, t) * n, -1)
        material = jnp.stack(rig.point_velocity((c[:, 0], c[:, 1], c[:, 2]), t), -1)
        out[f"t {t}: max |v.n - u_surface.n| m/s"] = float(
            jnp.max(jnp.abs(vn - jnp.sum(material * n, -1))))
    return out


def _time(fn, rounds=5) -> float:
    fn()
    best = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        best.append(time.perf_counter() - t0)
    return statistics.median(best)


def cost(quick: bool) -> dict:
    import jax
    import jax.numpy as jnp

    import aerodiff as ad
    from aerodiff.flow.deflection import point_sources_velocity
    from aerodiff.flow.panels import panels_velocity, sheet_velocity

    rng = np.random.default_rng(3)
    p = 4096
    x = jnp.asarray(rng.uniform(-2, 2, (p, 3)), jnp.float32)
    k = 256
    sources = ad.PointSource(centre=rng.uniform(-0.5, 0.5, (k, 3)), strength=np.ones(k))
    flow_fn = jax.jit(lambda xx: sources(xx))
    base = _time(lambda: flow_fn(x).block_until_ready())
    from aerodiff.flow.panels import icosphere, sheet_edges
    v, f = icosphere(2)
    v = jnp.asarray(v, jnp.float32)
    faces = tuple(map(tuple, f.tolist()))
    sigma = jnp.ones(len(faces), jnp.float32)
    panels = _time(lambda: panels_velocity(v, faces, sigma, x).block_until_ready())
    points = _time(lambda: point_sources_velocity(v, jnp.ones(v.shape[0], jnp.float32),
                                           x).block_until_ready())
    edges, _ = sheet_edges(f)
    gamma = jnp.ones(edges.shape[0], jnp.float32)
    core = jnp.full((edges.shape[0],), 0.02, jnp.float32)
    sheet_fn = jax.jit(lambda xx: sheet_velocity(v, edges, gamma, core, xx))
    sheet = _time(lambda: sheet_fn(x).block_until_ready())
    per = {"point-source primitive": base / k, "source panel": panels / len(faces),
           "point source (desingularised)": points / v.shape[0],
           "sheet edge (vortex segment)": sheet / edges.shape[0]}
    return {"per element, relative to one point-source primitive": {
        name: value / per["point-source primitive"] for name, value in per.items()},
        "points": p, "seconds for 4096 points": {
            "256 point sources": base, f"{len(faces)} source panels": panels,
            f"{v.shape[0]} point sources": points, f"{edges.shape[0]} sheet edges": sheet}}


def resolve(quick: bool) -> dict:
    import jax
    import jax.numpy as jnp

    import aerodiff as ad
    from aerodiff.scenes._cyclone_bin import BIN

    flow = ad.Flow(wind=ad.Uniform(ad.Track(times=[0.0, 4.0],
                                            values=[[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])),
                   sink=ad.PointSource(centre=[[0.0, 0.0, 0.5]], strength=[-5.0]))
    field = flow.deflected({"bin": ad.Bin(BIN.centre, BIN.radius, BIN.height, BIN.thickness,
                                          deflect=True)}, ground=ad.Ground(deflect=True))
    solve = jax.jit(lambda t: field._solve(t))
    seconds = _time(lambda: solve(jnp.asarray(1.0, jnp.float32)).block_until_ready(), 20)
    return {"unknowns": field.panel_count(), "re-solve per step, ms": 1e3 * seconds}


def scene_cost(quick: bool, rounds: int) -> dict:
    import jax

    import aerodiff as ad
    from aerodiff import scenes
    from aerodiff.scenes._cyclone_bin import BIN
    from aerodiff.sim import max_stable_dt, stability_rates

    out = {}
    for body, n in (("particles", 300), ("leaves", 100)):
        if quick:
            n = n // 5
        solid, settings = scenes.cyclone_bin(body=body, n=n, solid=True)
        deflecting = ad.Scene(flow=solid.flow, bodies=solid.bodies,
                              ground=ad.Ground(height=0.0, deflect=True),
                              obstacles={"bin": ad.Bin(BIN.centre, BIN.radius, BIN.height,
                                                       BIN.thickness, deflect=True)})
        h_max = max_stable_dt(stability_rates(deflecting))
        dt = settings.dt
        substeps = max(settings.substeps, int(np.ceil(dt / h_max - 1e-9)))
        t1 = 1.0 if quick else 4.0

        def run(scene, substeps=substeps, t1=t1, dt=dt, settings=settings):
            traj = ad.simulate(scene, t1=t1, dt=dt, substeps=substeps,
                               save_every=settings.save_every)
            jax.block_until_ready(traj.times)
            return traj

        times = {"solid": [], "deflecting": []}
        for scene in (solid, deflecting):
            run(scene)  # compile
        for _ in range(rounds):
            for name, scene in (("solid", solid), ("deflecting", deflecting)):
                t0 = time.perf_counter()
                run(scene)
                times[name].append(time.perf_counter() - t0)
        med = {k: statistics.median(v) for k, v in times.items()}
        out[f"{body} ({n})"] = {"substeps": substeps, "simulated s": t1,
                                "unknowns": deflecting.wind.panel_count(),
                                "seconds (median)": med,
                                "ratio deflecting / solid": med["deflecting"] / med["solid"]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out")
    a = parser.parse_args()
    result = {"benchmark": "deflection", "quick": a.quick, "machine": C.machine(),
              "load": C.machine_load(1.0)}
    for name, fn in (("sphere", lambda: sphere(a.quick)), ("box", lambda: box(a.quick)),
                     ("bin_on_ground", lambda: bin_on_ground(a.quick)), ("moving", moving),
                     ("cost", lambda: cost(a.quick)), ("resolve", lambda: resolve(a.quick)),
                     ("scene", lambda: scene_cost(a.quick, 1 if a.quick else a.rounds))):
        C.log(name)
        result[name] = fn()
    result["load after"] = C.machine_load(1.0)
    C.print_json(result, a.out)


if __name__ == "__main__":
    main()
