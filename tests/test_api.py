"""The public API, pinned: the names of `aerodiff` and the signatures users call.

A change here is a change users see: make it on purpose, in this file and in the docs.
"""

import ast
import importlib
import inspect
import pathlib
import subprocess
import sys
import types

import aerodiff as ad

TOP_LEVEL = [
    'AbstractBody', 'AbstractObstacle', 'AbstractPrimitive', 'AbstractRegion', 'AbstractTarget',
    'Avoid', 'Bin', 'BodyTrajectory', 'Box', 'BoxObstacle', 'Capture', 'CircleDeflected',
    'Contact', 'Cylinder',
    'CylinderObstacle', 'Deflected', 'DesignResult', 'Disk', 'Flow', 'FreeParameters', 'Ground',
    'Keyframe', 'Land', 'Leaves', 'LineDoublet', 'LineSource', 'LineVortex', 'MeshObstacle',
    'Orient', 'Outcome', 'Particles', 'Path', 'PlaneObstacle', 'Point', 'PointDoublet',
    'PointSource', 'RESULTS', 'Rig', 'Scene', 'SimulationError', 'Sphere', 'SphereDeflected',
    'SphereObstacle', 'SpiralVortex', 'Track', 'Trajectory', 'Uniform', 'Velocity', 'Window',
    'body', 'design', 'export', 'flow', 'free', 'geometry', 'io', 'leaf_template', 'obstacles',
    'plane_image', 'plot', 'report', 'rigs', 'scene', 'scenes', 'sim', 'simulate', 'solve',
    'tracks',
]

SIGNATURES = {
    'aerodiff.Avoid': (
        "(bodies: 'str', region: 'AbstractRegion', *, indices: 'Sequence[int] |"
        " None' = None, margin: 'float' = 0.0, weight: 'float' = 1.0, name: "
        "'str | None' = None, rig: 'str | None' = None)"
    ),
    'aerodiff.Bin': (
        "(centre, radius, height, thickness=0.04, floor=None, shape: 'str' = "
        "'round', contact: 'Contact | None' = None, deflect: 'bool' = False, panel_size: "
        "'float | None' = None)"
    ),
    'aerodiff.Box': '(lo, hi)',
    'aerodiff.BoxObstacle': (
        "(centre, size, rounding=0.0, contact: 'Contact | None' = None, deflect: 'bool' = "
        "False, panel_size: 'float | None' = None)"
    ),
    'aerodiff.Capture': (
        "(bodies: 'str', region: 'AbstractRegion', by: 'float', *, indices: "
        "'Sequence[int] | None' = None, weight: 'float' = 1.0, softness: "
        "'float' = 0.01, entry_penalty: 'float' = 0.0, margin: 'float' = 0.0, "
        "name: 'str | None' = None, rig: 'str | None' = None)"
    ),
    'aerodiff.Contact': (
        '(stiffness=200000.0, damping=400.0, friction=0.5, softness=0.0005, '
        'slip_speed=0.02)'
    ),
    'aerodiff.Cylinder': '(centre, axis, radius)',
    'aerodiff.CylinderObstacle': (
        "(centre, axis, radius, contact: 'Contact | None' = None, deflect: 'bool' = False, "
        "panel_size: 'float | None' = None, capped: 'bool' = True)"
    ),
    'aerodiff.CircleDeflected': (
        "(flow: 'Flow', centre, axis, radius, base: 'AbstractField | None' = None)"
    ),
    'aerodiff.Deflected': (
        "(flow: 'Flow', point, normal=(0.0, 0.0, 1.0), *, vertical: 'bool' = False)"
    ),
    'aerodiff.Disk': '(centre, normal, radius)',
    'aerodiff.Flow': "(groups: 'dict[str, AbstractPrimitive] | None' = None, /, **named)",
    'aerodiff.Ground': (
        '(height=0.0, stiffness=20000.0, damping=100.0, friction=0.5, '
        "softness=0.0005, slip_speed=0.02, deflect: 'bool' = False)"
    ),
    'aerodiff.Keyframe': (
        "(bodies: 'str', time: 'float', region: 'AbstractRegion', *, indices: "
        "'Sequence[int] | None' = None, weight: 'float' = 1.0, name: 'str | "
        "None' = None)"
    ),
    'aerodiff.Land': (
        "(bodies: 'str', region: 'AbstractRegion', by: 'float', *, "
        "ground_height: 'float' = 0.0, height: 'float' = 0.02, tolerance: "
        "'float | None' = None, indices: 'Sequence[int] | None' = None, "
        "weight: 'float' = 1.0, name: 'str | None' = None)"
    ),
    'aerodiff.Leaves': (
        '(positions, triangles, masses, velocities=None, springs=None, '
        'rest_lengths=None, stiffness=1.0, damping=0.001, normal_drag=1.5, '
        "tangential_drag=0.2, normal_force: 'NormalForce' = 'paper', "
        "axis_vertices: 'tuple[int, int] | None' = None, spring_integration: "
        "'SpringIntegration' = 'explicit', constraint_iterations: 'int' = 4)"
    ),
    'aerodiff.LineDoublet': (
        "(centre: 'Parameter', moment: 'Parameter', axis: 'Parameter | None' = "
        "None, core_radius: 'Parameter' = 0.05, profile: 'str' = 'compact', "
        "window: 'Window | None' = None)"
    ),
    'aerodiff.LineSource': (
        "(centre: 'Parameter', strength: 'Parameter', axis: 'Parameter | None' "
        "= None, core_radius: 'Parameter' = 0.05, profile: 'str' = 'compact', "
        "window: 'Window | None' = None)"
    ),
    'aerodiff.LineVortex': (
        "(centre: 'Parameter', strength: 'Parameter', axis: 'Parameter | None' "
        "= None, core_radius: 'Parameter' = 0.05, profile: 'str' = 'compact', "
        "window: 'Window | None' = None)"
    ),
    'aerodiff.Orient': (
        "(bodies: 'str', time: 'float', normal=(0.0, 0.0, 1.0), *, flat: "
        "'bool' = False, tolerance: 'float | None' = None, indices: "
        "'Sequence[int] | None' = None, weight: 'float' = 1.0, name: 'str | "
        "None' = None)"
    ),
    'aerodiff.Particles': (
        "(positions: 'ArrayLike | Sequence[Any]', velocities: 'ArrayLike | "
        "Sequence[Any] | None' = None, mass: 'ArrayLike | Sequence[float]' = "
        "0.001, drag: 'ArrayLike | Sequence[float]' = 0.0065)"
    ),
    'aerodiff.Particles.random': (
        "(n: 'int', key, region, *, mass: 'ArrayLike | Sequence[float]' = 0.001, "
        "drag: 'ArrayLike | Sequence[float]' = 0.0065, velocities: 'ArrayLike | "
        "Sequence[Any] | None' = None) -> 'Particles'"
    ),
    'aerodiff.Path': (
        "(bodies: 'str', points, times, *, indices: 'Sequence[int] | None' = "
        "None, tolerance: 'float' = 0.25, spline: 'bool' = False, weight: "
        "'float' = 1.0, name: 'str | None' = None)"
    ),
    'aerodiff.Point': '(centre, tolerance=0.05)',
    'aerodiff.PointDoublet': (
        "(centre: 'Parameter', moment: 'Parameter', core_radius: 'Parameter' = "
        "0.05, profile: 'str' = 'compact', window: 'Window | None' = None)"
    ),
    'aerodiff.PointSource': (
        "(centre: 'Parameter', strength: 'Parameter', core_radius: 'Parameter' "
        "= 0.05, profile: 'str' = 'compact', window: 'Window | None' = None)"
    ),
    'aerodiff.MeshObstacle': (
        "(vertices, faces, thickness=None, closed: 'bool' = False, contact: "
        "'Contact | None' = None, deflect: 'bool' = False)"
    ),
    'aerodiff.PlaneObstacle': (
        "(point, normal=(0.0, 0.0, 1.0), contact: 'Contact | None' = None, deflect: "
        "'bool' = False)"
    ),
    'aerodiff.Scene': (
        "(flow: 'Flow', bodies: 'dict[str, AbstractBody]', ground: 'Ground | "
        "None' = None, gravity=(0.0, 0.0, -9.81), obstacles: 'dict[str, "
        "AbstractObstacle] | None' = None, rigs: 'dict[str, Rig] | None' = None, births: "
        "'dict[str, ArrayLike] | None' = None)"
    ),
    'aerodiff.Rig': (
        "(position: 'ArrayLike | Sequence[float] | Track' = (0.0, 0.0, 0.0), heading: "
        "'ArrayLike | Track' = 0.0, carries: 'Sequence[str]' = ())"
    ),
    'aerodiff.Sphere': '(centre, radius)',
    'aerodiff.SphereDeflected': "(flow: 'Flow', centre, radius)",
    'aerodiff.SphereObstacle': (
        "(centre, radius, contact: 'Contact | None' = None, deflect: 'bool' = False, "
        "panel_size: 'float | None' = None)"
    ),
    'aerodiff.SpiralVortex': (
        "(centre: 'Parameter', strength: 'Parameter', source_strength: "
        "'Parameter', axis: 'Parameter | None' = None, core_radius: 'Parameter'"
        " = 0.05, profile: 'str' = 'compact', window: 'Window | None' = None)"
    ),
    'aerodiff.Track': "(times, values, interpolation: 'Interpolation' = 'linear')",
    'aerodiff.Uniform': "(velocity: 'Parameter', window: 'Window | None' = None)",
    'aerodiff.Velocity': (
        "(bodies: 'str', time: 'float', velocity=None, *, speed: 'float | "
        "None' = None, tolerance: 'float | None' = None, indices: "
        "'Sequence[int] | None' = None, weight: 'float' = 1.0, name: 'str | "
        "None' = None)"
    ),
    'aerodiff.Window': "(region: 'AbstractRegion', falloff=0.5)",
    'aerodiff.plane_image': (
        "(group: 'AbstractPrimitive', point: \"Float[ArrayLike, '3']\", normal: "
        "\"Float[ArrayLike, '3']\", t: 'float | Array' = 0.0) -> 'AbstractPrimitive'"
    ),
    'aerodiff.free': (
        "(scene: 'Scene', *names: 'str', bounds: 'Mapping[str, tuple] | None' ="
        " None, ties: 'Sequence[Sequence[str]]' = (), scale: 'Mapping[str, "
        "object] | None' = None) -> 'FreeParameters'"
    ),
    'aerodiff.leaf_template': '(length=0.07, width=0.05, dome=0.003)',
    'aerodiff.report': "(targets: 'Sequence[AbstractTarget]', traj: 'Trajectory') -> 'list[dict]'",
    'aerodiff.simulate': (
        "(scene: 'Scene', t1: 'float', dt: 'float', *, save_every: 'int' = 1, "
        "substeps: 'int' = 1, checkpoint: 'Checkpoint' = 'nested', "
        "check_stability: 'bool' = True, throw: 'bool' = True) -> 'Trajectory'"
    ),
    'aerodiff.solve': (
        "(scene: 'Scene', targets: 'Sequence[AbstractTarget]', free: "
        "'FreeParameters', t1: 'float', dt: 'float', *, solver: 'str | "
        "optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser' = "
        "'levenberg_marquardt', rtol: 'float' = 0.0001, atol: 'float' = 1e-06, "
        "max_steps: 'int' = 40, substeps: 'int' = 1, frame_rate: 'float' = "
        "60.0, checkpoint: 'str' = 'nested', regularisation: 'float' = 0.0, "
        "jac: 'str' = 'auto', gradients: 'str' = 'exact', shadow_rate: 'float' "
        "= 1.0, ensemble: 'Sequence[dict] | None' = None, holdout: 'dict | "
        "None' = None, patience: 'int' = 8, polish: 'int' = 0, goals: "
        "'Sequence[int] | None' = None, goal_fraction: 'float' = 1.0, verbose: "
        "'bool' = True, callback: 'Callable[..., Any] | None' = None) -> "
        "'DesignResult'"
    ),
    'aerodiff.io.load': "(path: 'str | Path') -> 'Problem'",
    'aerodiff.io.loads': "(text: 'str', *, source: 'str' = '<string>') -> 'Problem'",
    'aerodiff.io.save': "(problem: 'Problem | Mapping[str, Any]', path: 'str | Path') -> 'Path'",
    'aerodiff.io.dumps': (
        "(problem: 'Problem | Mapping[str, Any]', *, source: 'str' = '<spec>') "
        "-> 'str'"
    ),
    'aerodiff.io.from_spec': (
        "(spec: 'Mapping[str, Any]', *, source: 'str' = '<spec>') -> 'Problem'"
    ),
    'aerodiff.io.to_spec': (
        "(scene: 'Scene', targets=(), free=None, settings=None, *, "
        "holdout=None, recipes: 'Mapping[str, Mapping[str, Any]] | None' = "
        "None) -> 'dict[str, Any]'"
    ),
    'aerodiff.io.with_solution': "(problem: 'Problem', solved) -> 'Problem'",
    'aerodiff.scenes.get': "(name: 'str', **size) -> 'tuple[Scene, Settings]'",
    'aerodiff.scenes.names': "() -> 'list[str]'",
    'aerodiff.scenes.describe': "(name: 'str') -> 'str'",
    'aerodiff.scenes.problem': "(name: 'str', **size) -> 'Problem'",
    'aerodiff.scenes.problem_names': "() -> 'list[str]'",
    'aerodiff.scenes.register': "(fn: 'SceneFactory') -> 'SceneFactory'",
    'aerodiff.scenes.register_problem': (
        "(name: 'str') -> 'Callable[[ProblemFactory], ProblemFactory]'"
    ),
    'aerodiff.scenes.stable_substeps': "(scene: 'Scene', dt: 'float') -> 'int'",
    'aerodiff.scenes.success': (
        "(report: 'list[dict[str, Any]]', goals: 'Sequence[int] | None' = None)"
        " -> 'float'"
    ),
    'aerodiff.scenes.cyclone_bin': (
        "(n: 'int | None' = None, seed: 'int' = 0, small: 'bool' = False, body:"
        " 'str' = 'leaves', solid: 'bool' = False, deflect: 'bool' = False) -> "
        "'tuple[Scene, Settings]'"
    ),
    'aerodiff.scenes.cyclone_bin_problem': (
        "(n: 'int | None' = None, seed: 'int' = 0, small: 'bool' = False, body:"
        " 'str' = 'leaves', max_steps: 'int | None' = None, solid: 'bool' = False,"
        " deflect: 'bool' = False) -> 'Problem'"
    ),
    'aerodiff.scenes.leaves': (
        "(n: 'int | None' = None, seed: 'int' = 0, small: 'bool' = False) -> "
        "'tuple[Scene, Settings]'"
    ),
    'aerodiff.scenes.slide': (
        "(n: 'int | None' = None, seed: 'int' = 0, small: 'bool' = False, body:"
        " 'str' = 'leaves', solid: 'bool' = False) -> 'tuple[Scene, Settings]'"
    ),
    'aerodiff.scenes.slide_problem': (
        "(n: 'int | None' = None, seed: 'int' = 0, small: 'bool' = False, body:"
        " 'str' = 'particles', max_steps: 'int | None' = None, solid: 'bool' = False)"
        " -> 'Problem'"
    ),
    'aerodiff.scenes.path': (
        "(n: 'int | None' = None, seed: 'int' = 0, small: 'bool' = False, body:"
        " 'str' = 'particles') -> 'tuple[Scene, Settings]'"
    ),
    'aerodiff.scenes.path_problem': (
        "(n: 'int | None' = None, seed: 'int' = 0, small: 'bool' = False, body:"
        " 'str' = 'particles', max_steps: 'int | None' = None) -> 'Problem'"
    ),
    'aerodiff.plot.trajectories': (
        "(traj: 'Trajectory', group: 'str', ax=None, *, projection: 'str' = "
        "'xz', ground: 'float | Ground | None' = 0.0, color=None, cmap: 'str' ="
        " 'viridis', linewidth: 'float' = 0.8, alpha: 'float' = 0.85, markers: "
        "'bool' = True, legend: 'bool' = True, title: 'str | None' = None, "
        'targets=None, flow=None)'
    ),
    'aerodiff.plot.regions': (
        "(items, ax=None, *, projection: 'str' = 'xz', color=None, alpha: "
        "'float' = 0.2, labels: 'bool' = True, rigs=None)"
    ),
    'aerodiff.plot.streamlines': (
        "(flow: 'Flow | AbstractPrimitive | AbstractField', plane='xy', extent=None, t: 'float'"
        " = 0.0, ax=None, *, density: 'float' = 1.2, glyphs: 'bool' = True, "
        "stagnation: 'bool' = True, psi_contours: 'bool' = False, n_contours: "
        "'int' = 24, resolution: 'int' = 160, cmap: 'str' = 'viridis', "
        "colorbar: 'bool' = True, linewidth: 'float' = 0.9, glyph_size: 'float'"
        " = 0.035, labels: 'bool' = True, title: 'str | None' = None)"
    ),
    'aerodiff.plot.stagnation_points': (
        "(flow: 'Flow | AbstractPrimitive', plane='xy', extent=None, t: 'float'"
        " = 0.0, *, resolution: 'int' = 160) -> 'np.ndarray'"
    ),
    'aerodiff.plot.leaves': (
        "(traj: 'Trajectory', group: 'str' = 'leaves', frames=None, ax=None, *,"
        " projection: 'str' = '3d', triangles=None, scale: 'float' = 1.0, "
        "light=(0.3, -0.45, 0.85), ambient: 'float' = 0.35, cmap: 'str' = "
        "'autumn', color=None, paths: 'bool' = True, ground: 'float | Ground | "
        "None' = 0.0, title: 'str | None' = None)"
    ),
    'aerodiff.plot.history': "(result, ax=None, *, title: 'str | None' = None)",
    'aerodiff.plot.before_after': (
        "(result, group: 'str', *, projection: 'str' = 'xz', targets=None, "
        "ax=None, ground: 'float | Ground | None' = 0.0, flows=None, **kwargs)"
    ),
    'aerodiff.plot.animate': (
        "(traj: 'Trajectory', group: 'str', path, *, fps: 'float' = 24, "
        "frames=None, size=(6, 4), dpi: 'int' = 100, projection: 'str' = '3d', "
        "progress: 'bool' = True, triangles=None, scale: 'float' = 1.0, trail: "
        "'bool' = True, targets=None, ground: 'float | Ground | None' = 0.0, "
        "color='tab:orange', light=(0.3, -0.45, 0.85), flow=None, min_leaf_px: "
        "'float' = 4.0, legend: 'bool' = True) -> 'pathlib.Path'"
    ),
    'aerodiff.export.export': (
        "(traj: 'Trajectory', directory: 'str | Path', fps: 'float' = 24, "
        "groups: 'Sequence[str] | None' = None, formats: 'Sequence[str]' = "
        "('npz', 'csv', 'gltf'), *, up: 'Up' = 'y', triangles=None, "
        "particle_size: 'float' = 0.01, obstacles=None) -> 'list[Path]'"
    ),
    'aerodiff.export.resample': (
        "(traj: 'Trajectory', fps: 'float' = 24, groups: 'Sequence[str] | None'"
        ' = None) -> "tuple[Float[np.ndarray, \' K\'], dict[str, Frames]]"'
    ),
    'aerodiff.export.frame_times': (
        '(t0: \'float\', t1: \'float\', fps: \'float\') -> "Float[np.ndarray, \' K\']"'
    ),
    'aerodiff.design.residual_vector': (
        "(targets: 'Sequence[AbstractTarget]', traj: 'Trajectory') -> "
        '"Float[Array, \' R\']"'
    ),
    'aerodiff.design.shadow_trajectory': (
        '(traj: \'Trajectory\', flow: \'AbstractField\', gravity: "Float[Array, \'3\']", '
        "rate: 'float' = 1.0) -> 'Trajectory'"
    ),
}


def test_top_level_names():
    """In a fresh process: importing a submodule (aerodiff.preview) adds it to dir()."""
    code = "import aerodiff; print(sorted(n for n in dir(aerodiff) if not n.startswith('_')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=pathlib.Path(__file__).resolve().parents[1]).stdout
    assert ast.literal_eval(out) == TOP_LEVEL


def _named(dotted: str):
    """What a dotted name names: its longest importable module, then attributes
    (``aerodiff.Particles.random`` is a classmethod)."""
    parts = dotted.split(".")
    for i in range(len(parts) - 1, 0, -1):
        try:
            value = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for part in parts[i:]:
            value = getattr(value, part)
        return value
    raise ImportError(dotted)


def test_signatures_users_call():
    changed = {}
    for dotted, expected in SIGNATURES.items():
        got = str(inspect.signature(_named(dotted)))
        if got != expected:
            changed[dotted] = got
    assert not changed, changed


def test_the_design_verbs_are_the_top_level_ones():
    """aerodiff.design re-exports the verbs: the same functions, pinned once above."""
    for name in ("free", "solve", "report"):
        assert getattr(ad.design, name) is getattr(ad, name)


def test_no_public_name_hides_a_module():
    """`aerodiff.design.free` must not be a function standing where a module is."""
    import pkgutil

    for info in pkgutil.walk_packages(ad.__path__, "aerodiff."):
        if info.name.endswith("__main__"):
            continue
        parent, _, leaf = info.name.rpartition(".")
        importlib.import_module(info.name)
        value = getattr(importlib.import_module(parent), leaf)
        assert isinstance(value, types.ModuleType), f"{parent}.{leaf} is not the module {info.name}"
