"""The ``aerodiff`` command (also ``python -m aerodiff``).

``aerodiff demo [NAME]`` simulates a built-in scene (:mod:`aerodiff.scenes`) and writes a
picture of the bodies' paths (``trajectories.png``) and a summary (``summary.json``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from . import scenes

# The scene `aerodiff demo` runs without a NAME. Issue 3 makes this the cyclone-bin solve
# (inverse design); until then it is the forward leaves demo.
DEFAULT_DEMO = "leaves"
LIFT_HEIGHT = 0.5  # m above the ground: a leaf that rose above it counts as lifted


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser, demo_parser = _parsers()
    try:
        args = parser.parse_args(argv)
        if args.command == "demo" and not args.list and args.name not in scenes.names():
            demo_parser.error(
                f"unknown scene {args.name!r}; the built-in scenes are: "
                f"{', '.join(scenes.names())} (see aerodiff demo --list)"
            )
    except SystemExit as e:  # argparse's errors and --help: give the status back to the caller
        return e.code if isinstance(e.code, int) else int(e.code is not None)
    # one command so far; issue 3 adds `aerodiff solve scene.toml`
    if args.list:
        return _list_scenes()
    return demo(args.name, out=args.out, small=args.small, seed=args.seed)


def _parsers() -> tuple[argparse.ArgumentParser, argparse.ArgumentParser]:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="aerodiff",
        description="Differentiable Animation Aerodynamics (Wejchert & Haumann, SIGGRAPH 1991).",
    )
    parser.add_argument("--version", action="version", version=f"aerodiff {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    demo_parser = commands.add_parser(
        "demo", help="simulate a built-in scene and write pictures and a summary",
        description="Simulate a built-in scene; write trajectories.png and summary.json.",
    )
    demo_parser.add_argument(
        "name", nargs="?", default=DEFAULT_DEMO, metavar="NAME",
        help=f"built-in scene: {', '.join(scenes.names())} (default {DEFAULT_DEMO})",
    )
    demo_parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                             help="output folder (default ./aerodiff-out/NAME)")
    demo_parser.add_argument("--small", action="store_true",
                             help="a small, quick version of the scene (the test size)")
    demo_parser.add_argument("--seed", type=int, default=0, metavar="N",
                             help="random seed of the scene's bodies (default 0)")
    demo_parser.add_argument("--list", action="store_true", help="list the built-in scenes")
    return parser, demo_parser


def _list_scenes() -> int:
    width = max(len(n) for n in scenes.names())
    print("built-in scenes (aerodiff demo NAME):")
    for name in scenes.names():
        default = " (default)" if name == DEFAULT_DEMO else ""
        print(f"  {name:<{width}}  {scenes.describe(name)}{default}")
    return 0


def _say(text: str) -> None:
    print(text, flush=True)


def demo(name: str = DEFAULT_DEMO, *, out: Path | str | None = None, small: bool = False,
         seed: int = 0) -> int:
    """Simulate the built-in scene ``name``; write ``trajectories.png`` and ``summary.json``
    into ``out`` (default ``./aerodiff-out/NAME``). Returns 0 on success, 1 if the run
    turned non-finite (the files are written either way)."""
    from . import __version__
    from .sim import RESULTS, simulate

    out = Path("aerodiff-out") / name if out is None else Path(out)
    t_start = time.perf_counter()
    _say(f"aerodiff {__version__}: demo {name!r}: {scenes.describe(name)}")
    _say(f"building the scene ({'small' if small else 'full'} size, seed {seed}) ...")
    scene, settings = scenes.get(name, small=small, seed=seed)
    build_s = time.perf_counter() - t_start
    groups = ", ".join(f"{k} ({type(g).__name__})" for k, g in scene.flow.groups.items())
    bodies = ", ".join(f"{k}: {b.count} {type(b).__name__.lower()}"
                       for k, b in scene.bodies.items())
    _say(f"  {bodies}; flow: {groups} ({build_s:.1f} s)")

    n_steps = round(settings.t1 / settings.dt)
    n_frames = n_steps // settings.save_every + 1
    _say(f"compiling and simulating {settings.t1:g} s: {n_steps} steps of {settings.dt:.4g} s "
         f"x {settings.substeps} substeps, {n_frames} frames ...")
    t0 = time.perf_counter()
    with _compile_timer() as compile_s:
        traj = simulate(scene, **settings.simulate_kwargs(), throw=False)
        finite = np.asarray(traj.finite)  # waits for the run to finish
    wall_s = time.perf_counter() - t0
    compile_time = compile_s()
    ok = bool(finite.all())
    _say(f"  compiled in {compile_time:.1f} s, simulated in {max(wall_s - compile_time, 0):.1f} s"
         + ("" if ok else f"; {RESULTS[traj.result]}"))

    ground = 0.0 if scene.ground is None else float(scene.ground.height)
    motion = {k: _motion(traj[k], ground) for k in scene.bodies}
    for k, m in motion.items():
        _say(f"  {k}: {m['fraction_lifted']:.0%} rose above {LIFT_HEIGHT} m, max height "
             f"{m['max_height_m']:.2f} m, mean travel {m['mean_travel_m']:.2f} m")

    out.mkdir(parents=True, exist_ok=True)
    png, summary_path = out / "trajectories.png", out / "summary.json"
    _say(f"writing {png} and {summary_path} ...")
    _write_picture(png, traj, scene, name, settings)
    summary = {
        "scene": name,
        "description": scenes.describe(name),
        "aerodiff_version": __version__,
        "seed": seed,
        "small": small,
        "simulation": {**dataclasses.asdict(settings), "steps": n_steps, "frames": n_frames,
                       "integration_step_s": settings.dt / settings.substeps},
        "parameters": describe_scene(scene),
        "bodies": motion,
        "timing": {"build_s": round(build_s, 3), "compile_s": round(compile_time, 3),
                   "wall_s": round(wall_s, 3),
                   "total_s": round(time.perf_counter() - t_start, 3)},
        "result": {"successful": ok, "message": RESULTS[traj.result] or "successful"},
    }
    summary_path.write_text(_json(summary) + "\n")
    _say("done." if ok else "the simulation did not succeed: see summary.json")
    return 0 if ok else 1


def _motion(body_traj, ground: float) -> dict:
    """How far and how high the bodies of one group went (centroids, finite frames only)."""
    c = np.asarray(body_traj.centroids, dtype=float)  # (F, B, 3)
    height = c[..., 2] - ground
    peak = np.nanmax(np.where(np.isfinite(height), height, np.nan), axis=0)  # (B,)
    travel = np.linalg.norm(c[-1, :, :2] - c[0, :, :2], axis=-1)
    m = {
        "count": int(c.shape[1]),
        "lift_height_m": LIFT_HEIGHT,
        "fraction_lifted": float(np.mean(peak > LIFT_HEIGHT)),
        "max_height_m": _num(np.nanmax(peak)),
        "mean_travel_m": _num(np.mean(travel)),
    }
    if body_traj.orientations is not None:
        # total rotation angle between successive frames, in turns: how much the leaves twirl
        q = np.asarray(body_traj.orientations, dtype=float)
        dot = np.clip(np.abs(np.sum(q[1:] * q[:-1], -1)), 0.0, 1.0)
        m["mean_turns"] = _num(np.mean(np.sum(2 * np.arccos(dot), 0)) / (2 * math.pi))
    return m


def _write_picture(path: Path, traj, scene, name: str, settings) -> None:
    """Side and top views of every body group's paths, panels sized to the data."""
    from matplotlib.figure import Figure  # no pyplot: works without a display or backend

    from . import plot

    c = np.concatenate([np.asarray(traj[k].centroids).reshape(-1, 3) for k in scene.bodies])
    c = c[np.all(np.isfinite(c), axis=-1)]
    span = np.ptp(c, axis=0) + 0.4 if c.size else np.ones(3)  # m, with a margin
    width = 10.0
    heights = width * 0.92 * span[[2, 1]] / span[0]  # inches that keep x and z/y at one scale
    heights = np.clip(heights, 1.4, 6.0)
    fig = Figure(figsize=(width, float(heights.sum()) + 1.6), layout="constrained")
    side, top = fig.subplots(2, 1, height_ratios=tuple(heights))
    for i, k in enumerate(scene.bodies):
        plot.trajectories(traj, k, ax=side, projection="xz", ground=scene.ground,
                          title="side view (x-z)", legend=i == 0)
        plot.trajectories(traj, k, ax=top, projection="xy", ground=None,
                          title="top view (x-y)", legend=False)
    counts = ", ".join(f"{b.count} {k}" for k, b in scene.bodies.items())
    fig.suptitle(f"aerodiff demo '{name}': paths of {counts} over {settings.t1:g} s")
    fig.savefig(path, dpi=80)
    _shrink_png(path)


def _shrink_png(path: Path) -> None:
    """Re-save a PNG with a 256-colour palette: a third of the size, same look."""
    try:
        from PIL import Image  # matplotlib depends on Pillow
    except ImportError:
        return
    with Image.open(path) as im:
        small = im.convert("RGB").quantize(256)
    small.save(path, optimize=True)


def describe_scene(scene) -> dict:
    """A JSON-ready description of a scene: every flow group, body group and the ground
    with their parameters (large arrays as shape and range)."""
    return {
        "flow": {k: _describe(g) for k, g in scene.flow.groups.items()},
        "bodies": {k: _describe(b) for k, b in scene.bodies.items()},
        "ground": None if scene.ground is None else _describe(scene.ground),
        "gravity": _describe(scene.gravity),
    }


def _describe(value):
    import equinox as eqx
    import jax

    if isinstance(value, eqx.Module):
        out = {"type": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = _describe(getattr(value, f.name, None))  # None stays null (axis: z)
        return out
    if isinstance(value, jax.Array | np.ndarray | float | int):
        a = np.asarray(value)
        if a.size <= 12:
            return _num(a.tolist()) if a.ndim else _num(a.item())
        return {"shape": list(a.shape), "min": _num(a.min()), "max": _num(a.max()),
                "mean": _num(a.mean())}
    if isinstance(value, tuple):  # static topology (triangles, springs)
        return {"count": len(value)} if len(value) > 12 else [_describe(v) for v in value]
    if isinstance(value, dict):
        return {k: _describe(v) for k, v in value.items()}
    return value if isinstance(value, str | bool) or value is None else repr(value)


def _json(data) -> str:
    """Indented JSON with short lists of numbers (vectors, small matrices) on one line."""
    def one_line(match: re.Match) -> str:
        words = match.group(0).split()
        if len(words) > 40:  # long lists stay one number per line
            return match.group(0)
        return " ".join(words).replace("[ ", "[").replace(" ]", "]")

    text = json.dumps(data, indent=2)
    flat = r"[^\[\]{}\"]*"  # list content without brackets, braces or strings
    text = re.sub(rf"\[{flat}\]", one_line, text)  # innermost lists: vectors
    return re.sub(rf"\[(?:{flat}|\[{flat}\])*\]", one_line, text)  # lists of vectors


def _num(x):
    """Round floats to 6 significant digits for a readable JSON file (lists too)."""
    if isinstance(x, list):
        return [_num(v) for v in x]
    if isinstance(x, bool | int | np.integer):
        return int(x)
    x = float(x)
    return float(f"{x:.6g}") if math.isfinite(x) else None


@contextlib.contextmanager
def _compile_timer():
    """Seconds JAX spends tracing, lowering and compiling inside the block (from
    ``jax.monitoring`` events); yields a function that reads the total."""
    from jax import monitoring

    total = [0.0]

    def listener(event: str, duration: float, **_) -> None:
        if event.startswith("/jax/core/compile/"):
            total[0] += duration

    monitoring.register_event_duration_secs_listener(listener)
    try:
        yield lambda: total[0]
    finally:
        unregister = getattr(monitoring, "unregister_event_duration_listener", None)
        if unregister is not None:
            unregister(listener)


if __name__ == "__main__":
    sys.exit(main())
