"""Generators of random flows, scenes and bad inputs, shared by the property tests
(`tests/test_properties.py`, a few dozen derandomised examples) and the fuzz benchmark
(`benchmarks/bench_fuzz.py`, thousands).

Shapes come from fixed buckets (K = 2 primitives, 12 probe points, 4 particles, 2 leaves) so
that nothing recompiles from one example to the next; the values are what varies. Every
generator takes a ``numpy.random.Generator``, so that hypothesis (which draws the seed) and
the benchmark (which loops over seeds) share them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import aerodiff as ad

K = 2  # primitives per group
LINE_KINDS = ("LineSource", "LineVortex", "SpiralVortex", "LineDoublet")
POINT_KINDS = ("PointSource", "PointDoublet")
CONFIGS = ([("Uniform", None)]
           + [(k, p) for k in LINE_KINDS for p in ("compact", "lamb_oseen", "softened")]
           + [(k, p) for k in POINT_KINDS for p in ("compact", "softened")])

# the documented range of validity (docs/validity.md)
CORE_RANGE = (1e-4, 1e3)
STRENGTH_MAX = 1e4
DISTANCE_MAX = 1e6


def log_uniform(rng: np.random.Generator, lo: float, hi: float, size=None):
    return np.exp(rng.uniform(np.log(lo), np.log(hi), size))


def _strengths(rng, size) -> np.ndarray:
    """Signed strengths spread over magnitudes, with an exact zero now and then."""
    s = rng.choice([-1.0, 1.0], size) * log_uniform(rng, 1e-3, STRENGTH_MAX, size)
    return np.where(rng.uniform(size=size) < 0.1, 0.0, s)


def random_group(rng: np.random.Generator, kind: str, profile: str | None,
                 windowed: bool = False):
    """A group of K primitives of ``kind`` with random centres (within 100 m, sometimes
    coincident), axes, cores in the documented range, strengths, and optionally a window."""
    centres = rng.uniform(-100, 100, (K, 3))
    if rng.uniform() < 0.3:
        centres[1] = centres[0]  # coincident primitives
    axes = rng.normal(size=(K, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    cores = log_uniform(rng, *CORE_RANGE, K)
    window = (ad.Window(ad.Sphere(rng.uniform(-50, 50, 3), float(log_uniform(rng, 0.1, 100))),
                        falloff=float(log_uniform(rng, 0.05, 10)))
              if windowed else None)
    if kind == "Uniform":
        return ad.Uniform(rng.uniform(-20, 20, 3), window=window)
    cls = getattr(ad, kind)
    common: dict[str, Any] = dict(core_radius=cores, profile=profile, window=window)
    if kind in LINE_KINDS:
        common["axis"] = axes
    if kind == "SpiralVortex":
        return cls(centres, _strengths(rng, K), _strengths(rng, K), **common)
    if kind.endswith("Doublet"):
        m = rng.normal(size=(K, 3))
        m *= (_strengths(rng, K) / np.maximum(np.linalg.norm(m, axis=1), 1e-9))[:, None]
        return cls(centres, m, **common)
    return cls(centres, _strengths(rng, K), **common)


def adversarial_points(rng: np.random.Generator, group) -> np.ndarray:
    """12 points where formulas break first: the centres, points on the axes, a hair inside,
    on and outside a core radius, a window's edge, and the far field (float32)."""
    if isinstance(group, ad.Uniform):
        base = rng.uniform(-100, 100, (12, 3))
        return base.astype(np.float32)
    c = np.asarray(group.centre, float)
    rc = np.asarray(group.core_radius, float)
    axis = (np.asarray(group.axis, float) if getattr(group, "axis", None) is not None
            else np.array([[0.0, 0.0, 1.0]] * K))
    axis = np.broadcast_to(axis, (K, 3))
    perp = np.cross(axis, rng.normal(size=3))
    perp /= np.maximum(np.linalg.norm(perp, axis=1, keepdims=True), 1e-12)
    k = rng.integers(0, K)
    pts = [c[0], c[1], c[k] + 3.0 * axis[k]]
    for f in (1 - 1e-4, 1.0, 1 + 1e-4, 1e-3):
        pts.append(c[k] + f * rc[k] * perp[k])
    window = getattr(group, "window", None)
    if window is not None:
        centre = np.asarray(window.region.centre, float)
        radius = float(window.region.radius) + float(window.falloff) * rng.uniform()
        pts.append(centre + radius * np.array([1.0, 0.0, 0.0]))
    else:
        pts.append(c[k] + 2 * rc[k] * perp[k])
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    pts.append(c[k] + DISTANCE_MAX * direction)
    pts.append(c[k] + log_uniform(rng, 1.0, DISTANCE_MAX) * direction)
    while len(pts) < 12:
        pts.append(c[k] + rng.normal(size=3))
    return np.asarray(pts[:12], np.float32)


@dataclasses.dataclass
class FlowProbe:
    """Where a group's value, Jacobian or parameter gradient is not finite (empty: sound)."""

    label: str
    nonfinite: dict[str, list[int]]


def probe_group(group, points: np.ndarray, label: str = "") -> FlowProbe:
    """Values, Jacobians (one direction) and parameter gradients of ``group`` per point."""
    x = jnp.asarray(points)

    def at(g, xi):
        return g(xi)

    v = jax.vmap(at, (None, 0))(group, x)
    direction = jnp.broadcast_to(jnp.array([0.6, -0.48, 0.64], x.dtype), x.shape)
    jac = jax.jvp(lambda y: jax.vmap(at, (None, 0))(group, y), (x,), (direction,))[1]
    import equinox as eqx

    grads = jax.vmap(lambda xi: eqx.filter_grad(lambda g: jnp.sum(at(g, xi)))(group))(x)
    bad: dict[str, list[int]] = {}
    checks = {"velocity": v, "jacobian": jac}
    for leaf_path, leaf in jax.tree_util.tree_leaves_with_path(grads):
        checks["d/d" + jax.tree_util.keystr(leaf_path)] = leaf
    for what, arr in checks.items():
        arr = np.asarray(arr).reshape(len(points), -1)
        rows = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        if len(rows):
            bad[what] = rows.tolist()
    return FlowProbe(label, bad)


# --- scenes -------------------------------------------------------------------------------


def random_scene(rng: np.random.Generator, body: str):
    """A scene of a random wind, a random line vortex / sink pair (cores from 5 mm to 2 m,
    strengths up to 30 m^2/s) and 4 particles or 2 leaves placed anywhere near them."""
    core = log_uniform(rng, 5e-3, 2.0, K)
    centres = rng.uniform(-1, 1, (K, 3))
    flow = ad.Flow(
        wind=ad.Uniform(rng.uniform(-5, 5, 3)),
        swirl=ad.SpiralVortex(centres, rng.uniform(-30, 30, K), rng.uniform(-30, 30, K),
                              core_radius=core),
    )
    region = ad.Box(centres.min(0) - 0.5, centres.max(0) + 0.5)
    key = jax.random.key(int(rng.integers(2**31)))
    if body == "particles":
        bodies = ad.Particles(region.sample(key, 4), mass=float(log_uniform(rng, 1e-4, 1e-1)),
                              drag=float(log_uniform(rng, 1e-5, 1e-1)))
    else:
        bodies = ad.Leaves.random(2, key, region)
    gravity = (0.0, 0.0, -float(rng.uniform(0, 10)))
    return ad.Scene(flow, {"b": bodies}, ground=ad.Ground() if rng.uniform() < 0.5 else None,
                    gravity=gravity)


T1, DT = 0.25, 1 / 120


def loss(scene, substeps: int):
    traj = ad.simulate(scene, T1, DT, substeps=substeps, save_every=30, check_stability=False,
                       checkpoint="step", throw=False)
    return jnp.sum(traj["b"].centroids[-1] ** 2), traj


@dataclasses.dataclass
class SimulationProbe:
    outcome: str  # "refused", "flagged" (result not successful), "sound", "silent"
    detail: str


SUBSTEPS = 16  # one bucket: every simulation runs at this many substeps (one compile)


def probe_simulation(scene) -> SimulationProbe:
    """Refused by the stability check with a named message; or simulated with a result that
    tells the truth (a non-finite state is flagged, never reported successful) and, when
    successful, a finite gradient of a loss with respect to the flow's strengths, cores and
    centres ("silent" marks a broken promise). Every run uses :data:`SUBSTEPS`: a scene
    that needs more must be refused at it."""
    import equinox as eqx

    try:
        need = ad.scenes.stable_substeps(scene, DT)
    except ValueError as e:
        return SimulationProbe("refused", str(e)[:200])
    if need > SUBSTEPS:
        try:
            ad.simulate(scene, T1, DT, substeps=SUBSTEPS)
        except ValueError as e:
            if "too stiff" in str(e) and "substeps=" in str(e):
                return SimulationProbe("refused", f"needs {need} substeps")
            return SimulationProbe("silent", f"refused without the advice: {e}")
        return SimulationProbe("silent", f"{need} substeps needed but {SUBSTEPS} accepted")
    (_, traj), grads = eqx.filter_value_and_grad(
        lambda s: loss(s, SUBSTEPS), has_aux=True)(scene)
    finite_states = bool(np.all(np.isfinite(np.asarray(traj["b"].positions))))
    if traj.result != ad.RESULTS.successful:
        return SimulationProbe("flagged", traj.message[:120])
    if not finite_states:
        return SimulationProbe("silent", "non-finite states reported successful")
    g = grads.flow.groups["swirl"]
    leaves = [g.strength, g.source_strength, g.core_radius, g.centre]
    if not all(np.all(np.isfinite(np.asarray(a))) for a in leaves):
        return SimulationProbe("silent", "successful run with a non-finite gradient")
    return SimulationProbe("sound", f"{need} substeps needed")


# --- bad inputs ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class BadInput:
    """A call with one bad argument and the name its error must give."""

    label: str
    call: Callable[[], object]
    name: str


def _particles():
    return ad.Particles([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])


def _scene():
    return ad.Scene(ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0])), {"dust": _particles()})


def _bad_numbers(rng: np.random.Generator) -> list[tuple[str, Any]]:
    """Values that are never a valid number: text, None, a bool, non-finite."""
    return [("text", "abc"), ("None", None), ("bool", True), ("nan", float("nan")),
            ("inf", float(rng.choice([np.inf, -np.inf]))), ("dict", {"a": 1})]


def _not_positive(rng: np.random.Generator) -> list[tuple[str, Any]]:
    return [("zero", 0.0), ("negative", -float(log_uniform(rng, 1e-6, 1e6)))]


def bad_inputs(rng: np.random.Generator) -> list[BadInput]:
    """One bad argument per public constructor and function parameter, random where the
    bad value can be (magnitudes, which primitive)."""
    cases: list[BadInput] = []

    def add(label, call, name):
        cases.append(BadInput(label, call, name))

    c1 = [[0.0, 0.0, 0.0]]
    kinds = {"LineSource": lambda **kw: ad.LineSource(**({"centre": c1, "strength": [1.0]} | kw)),
             "LineVortex": lambda **kw: ad.LineVortex(**({"centre": c1, "strength": [1.0]} | kw)),
             "SpiralVortex": lambda **kw: ad.SpiralVortex(
                 **({"centre": c1, "strength": [1.0], "source_strength": [-1.0]} | kw)),
             "LineDoublet": lambda **kw: ad.LineDoublet(
                 **({"centre": c1, "moment": [[1.0, 0, 0]]} | kw)),
             "PointSource": lambda **kw: ad.PointSource(**({"centre": c1, "strength": [1.0]} | kw)),
             "PointDoublet": lambda **kw: ad.PointDoublet(
                 **({"centre": c1, "moment": [[1.0, 0, 0]]} | kw))}
    for kind, make in kinds.items():
        for what, v in _bad_numbers(rng) + [("empty", np.zeros((0, 3))), ("a point", [0, 0, 0])]:
            add(f"{kind}.centre {what}", lambda make=make, v=v: make(centre=v), f"{kind}.centre")
        for what, v in _bad_numbers(rng) + _not_positive(rng) + [("shape", [[0.1, 0.2]])]:
            add(f"{kind}.core_radius {what}", lambda make=make, v=v: make(core_radius=v),
                f"{kind}.core_radius")
        add(f"{kind}.profile", lambda make=make: make(profile="gaussian"), f"{kind}.profile")
        add(f"{kind}.window", lambda make=make: make(window="sphere"), f"{kind}.window")
        field = "moment" if kind.endswith("Doublet") else "strength"
        for what, v in _bad_numbers(rng):
            add(f"{kind}.{field} {what}", lambda make=make, v=v, f=field: make(**{f: v}),
                f"{kind}.{field}")
        if kind in LINE_KINDS:
            add(f"{kind}.axis zero", lambda make=make: make(axis=[0.0, 0.0, 0.0]), f"{kind}.axis")
            add(f"{kind}.axis text", lambda make=make: make(axis="z"), f"{kind}.axis")
    for what, v in _bad_numbers(rng) + [("shape", [1.0, 2.0])]:
        add(f"Uniform.velocity {what}", lambda v=v: ad.Uniform(v), "Uniform.velocity")
    add("Track.times empty", lambda: ad.Track([], np.zeros((0, 1))), "Track.times")
    add("Track.times decreasing", lambda: ad.Track([1.0, 0.0], [[1.0], [2.0]]), "Track.times")
    add("Track.values rows", lambda: ad.Track([0.0, 1.0], [[1.0]]), "Track.values")
    add("Track.interpolation", lambda: ad.Track([0.0], [[1.0]], "cubic"), "Track.interpolation")
    for what, v in _bad_numbers(rng) + _not_positive(rng):
        add(f"Sphere.radius {what}", lambda v=v: ad.Sphere([0.0, 0, 0], v), "Sphere.radius")
        add(f"Window.falloff {what}", lambda v=v: ad.Window(ad.Sphere([0.0, 0, 0], 1.0), v),
            "Window.falloff")
        add(f"Particles.mass {what}", lambda v=v: ad.Particles(c1, mass=v), "Particles.mass")
        add(f"Ground.stiffness {what}", lambda v=v: ad.Ground(stiffness=v), "Ground.stiffness")
        add(f"simulate t1 {what}", lambda v=v: ad.simulate(_scene(), v, 0.01), "t1")
        add(f"simulate dt {what}", lambda v=v: ad.simulate(_scene(), 0.1, v), "dt")
    add("Window.region", lambda: ad.Window("box"), "Window.region")
    add("Box lo > hi", lambda: ad.Box([1.0, 0, 0], [0.0, 1, 1]), "Box")
    add("Cylinder.axis zero", lambda: ad.Cylinder([0.0, 0, 0], [0.0, 0, 0], 1.0), "Cylinder.axis")
    add("Particles.positions empty", lambda: ad.Particles(np.zeros((0, 3))), "Particles.positions")
    add("Particles.drag negative", lambda: ad.Particles(c1, drag=-1e-3), "Particles.drag")
    key = jax.random.key(0)
    box = ad.Box([0.0, 0, 0], [1.0, 1, 1])
    for n in (0, -2, 2.5, True, "2"):
        add(f"Leaves.random n={n!r}", lambda n=n: ad.Leaves.random(n, key, box), "n")
    add("Leaves.random region", lambda: ad.Leaves.random(2, key, "box"), "region")
    for name in ("length", "aspect", "mass"):
        lo = -float(log_uniform(rng, 1e-3, 1.0))
        add(f"Leaves.random {name} < 0", lambda name=name, lo=lo: ad.Leaves.random(
            2, key, box, **{name: (lo, 0.1)}), name)
    for av in ((1, 99), (1, 1), "ab"):
        add(f"Leaves axis_vertices {av!r}", lambda av=av: ad.Leaves.random(
            1, key, box, axis_vertices=av), "axis_vertices")
    add("Scene.flow", lambda: ad.Scene("wind", {"dust": _particles()}), "flow")
    add("Scene.bodies", lambda: ad.Scene(_scene().flow, {"dust": 3}), "dust")
    add("Scene.gravity", lambda: ad.Scene(_scene().flow, {"dust": _particles()}, gravity=[0, 0]),
        "gravity")
    for what, v in (("zero", 0), ("fraction", 2.5), ("bool", True)):
        add(f"simulate save_every {what}", lambda v=v: ad.simulate(_scene(), 0.1, 0.01,
                                                                     save_every=v), "save_every")
        add(f"simulate substeps {what}", lambda v=v: ad.simulate(_scene(), 0.1, 0.01,
                                                                   substeps=v), "substeps")
    add("simulate checkpoint", lambda: ad.simulate(_scene(), 0.1, 0.01, checkpoint="all"),
        "checkpoint")
    add("simulate scene", lambda: ad.simulate("scene", 0.1, 0.01), "scene")
    scene = _scene()
    fp = ad.free(scene, "flow.wind.velocity")
    target = ad.Keyframe("dust", 0.1, ad.Sphere([0.5, 0.0, 1.0], 0.2))
    add("free name", lambda: ad.free(scene, "flow.wnd.velocity"), "flow.wnd.velocity")
    add("free bounds", lambda: ad.free(scene, "flow.wind.velocity", bounds="0..3"), "bounds")
    add("free scale", lambda: ad.free(scene, "flow.wind.velocity",
                                      scale={"flow.wind.velocity": "big"}), "scale")
    solve_bad = {"regularisation": "a", "frame_rate": 0, "patience": "x", "max_steps": 0,
                 "callback": "print", "rtol": float("nan"), "atol": -1.0, "solver": "adam",
                 "jac": "rev", "gradients": "approx", "goals": [5], "goal_fraction": 1.5,
                 "holdout": {"p": _particles()}, "checkpoint": "all"}
    for name, v in solve_bad.items():
        add(f"solve {name}", lambda name=name, v=v: ad.solve(scene, [target], fp, 0.1, 0.01,
                                                              **{name: v}), name)
    for what, v in (("weight", -1.0), ("bodies", 3), ("region", "sphere")):
        kw = {"weight": v} if what == "weight" else {}
        add(f"Keyframe.{what}", lambda what=what, v=v, kw=kw: ad.Keyframe(
            v if what == "bodies" else "dust", 0.1,
            v if what == "region" else ad.Sphere([0.0, 0, 0], 1.0), **kw), what)
    add("report swapped", lambda: ad.report(ad.simulate(scene, 0.1, 0.01), [target]), "targets")
    return cases


@dataclasses.dataclass
class BadInputProbe:
    outcome: str  # "clear", "unclear" (raised without the name, or from inside JAX), "accepted"
    detail: str


def probe_bad_input(case: BadInput) -> BadInputProbe:
    try:
        case.call()
    except (TypeError, ValueError, KeyError) as e:
        text = str(e)
        inside_jax = any("jax" in (frame.filename or "") and "aerodiff" not in frame.filename
                         for frame in _frames(e)[-1:])
        if case.name in text and not inside_jax and "array(" not in text:
            return BadInputProbe("clear", text[:160])
        return BadInputProbe("unclear", f"{type(e).__name__}: {text[:200]}")
    except Exception as e:  # anything else is unclear by definition
        return BadInputProbe("unclear", f"{type(e).__name__}: {str(e)[:200]}")
    return BadInputProbe("accepted", "")


def _frames(e: BaseException):
    import traceback

    return traceback.extract_tb(e.__traceback__)
