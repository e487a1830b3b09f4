"""Scene files (aerodiff.io): exact round trips, what the file says is what is built, and an
error naming file, table and key for every kind of bad input."""

import copy
import re
import tomllib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff import io
from aerodiff.design import FreeParameters
from aerodiff.design.targets import Avoid, Capture, Keyframe, Path

# Every kind of table and value a scene file can hold (leaves small: Leaves.random compiles).
FULL = """
description = "Wejchert & Haumann: \\"leaves\\" — a test"
gravity = [0.0, 0.0, -9.5]

[flow.wind]
kind = "Uniform"
velocity = [1.0, 0.0, 0.0]
window = {region = {box = {lo = [-5.0, -5.0, 0.0], hi = [5.0, 5.0, 3.0]}}, falloff = 0.5}

[flow.cyclone]
kind = "LineVortex"
centre = [[4.0, 0.0, 0.8]]
strength = {times = [0.0, 0.25, 0.5], values = [[2.0], [3.0], [6.0]], interpolation = "monotone"}
core_radius = 0.3
axis = [0.0, 0.0, 1.0]

[flow.inhale]
kind = "PointSource"
centre = [[4.0, 0.0, 0.8]]
strength = [-2.0]
profile = "softened"

[flow.spiral]
kind = "SpiralVortex"
centre = [[-4.0, 0.0, 0.0], [-4.0, 1.0, 0.0]]
strength = 1.0
source_strength = [-0.5, -0.25]

[flow.line]
kind = "LineSource"
centre = [[0.0, 9.0, 0.0]]
strength = 0.5
axis = [[1.0, 0.0, 0.0]]

[flow.sphere]
kind = "PointDoublet"
centre = [[0.0, -9.0, 1.0]]
moment = [[0.1, 0.0, 0.0]]
core_radius = [0.2]

[flow.post]
kind = "LineDoublet"
centre = [[0.0, -9.0, 0.0]]
moment = [[0.1, 0.0, 0.0]]

[bodies.dust]
kind = "particles"
n = 4
seed = 3
region = {box = {lo = [0.0, -0.5, 1.0], hi = [0.5, 0.5, 1.5]}}
mass = 1e-3
drag = [0.01, 0.02, 0.03, 0.04]

[bodies.seeds]
kind = "particles"
positions = [[0.0, 0.0, 2.0], [0.1, 0.0, 2.0]]
velocities = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]

[bodies.leaves]
kind = "leaves"
n = 2
seed = 0
region = {cylinder = {centre = [-2.0, 0.0, 0.005], axis = [0.0, 0.0, 0.01], radius = 0.5}}
flat = true
length = [0.06, 0.07]
stiffness = 30.0
damping = 0.01
normal_force = "plate"

[ground]
height = 0.0
friction = 0.4

[[targets]]
kind = "capture"
bodies = "leaves"
region = {disk = {centre = [4.0, 0.0, 0.8], normal = [0.0, 0.0, 1.0], radius = 0.3}}
by = 0.5
softness = 0.02

[[targets]]
kind = "keyframe"
bodies = "dust"
time = 0.25
region = {sphere = {centre = [1.0, 0.0, 1.0], radius = 0.5}}
indices = [0, 2]
weight = 2.0

[[targets]]
kind = "path"
bodies = "seeds"
points = [[0.0, 0.0, 2.0], [0.5, 0.0, 2.0], [1.0, 0.0, 2.0]]
times = [0.1, 0.3, 0.5]
tolerance = 0.3
spline = true

[[targets]]
kind = "avoid"
bodies = "dust"
region = {point = {centre = [2.0, 0.0, 1.0], tolerance = 0.2}}
margin = 0.1

[free]
names = ["flow.wind.velocity", "flow.cyclone.strength", "flow.inhale.strength"]
bounds = {"flow.inhale.strength" = [-inf, 0.0], "flow.wind.velocity" = [[-5.0, -5.0, -5.0], 5.0]}
ties = [["flow.cyclone.centre", "flow.inhale.centre"]]
scale = {"flow.cyclone.strength" = 4.0}

[solve]
t1 = 0.5
dt = 0.004166666666666667
substeps = 2
solver = "gauss_newton"
max_steps = 7
regularisation = 0.01
ensemble = [1, 2]

[holdout.dust]
seed = 11

[holdout.seeds]
positions = [[0.0, 0.1, 2.0], [0.1, 0.1, 2.0]]
"""

# A small valid file that the error tests break one line at a time.
BASE = """
[flow.wind]
kind = "Uniform"
velocity = [0.5, 0.0, 0.0]

[flow.cyclone]
kind = "LineVortex"
centre = [[4.0, 0.0, 0.0]]
strength = [6.0]

[bodies.dust]
kind = "particles"
positions = [[0.0, 0.0, 1.0], [0.0, 0.2, 1.0]]

[[targets]]
kind = "keyframe"
bodies = "dust"
time = 0.5
region = {sphere = {centre = [1.0, 0.0, 1.0], radius = 0.3}}

[free]
names = ["flow.wind.velocity"]

[solve]
t1 = 0.5
dt = 0.01
"""


def write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    path = tmp_path_factory.mktemp("full") / "full.toml"
    path.write_text(FULL)
    return io.load(path)


def test_the_problem_is_what_the_file_says(full):
    scene = full.scene
    assert set(scene.flow.groups) == {"wind", "cyclone", "inhale", "spiral", "line", "sphere",
                                      "post"}
    cyclone = scene.flow["cyclone"]
    assert isinstance(cyclone, ad.LineVortex) and isinstance(cyclone.strength, ad.Track)
    assert cyclone.strength.interpolation == "monotone"
    np.testing.assert_array_equal(cyclone.strength.times, [0.0, 0.25, 0.5])
    np.testing.assert_array_equal(cyclone.strength.values, [[2.0], [3.0], [6.0]])
    np.testing.assert_array_equal(cyclone.core_radius, np.float32([0.3]))
    assert scene.flow["inhale"].profile == "softened"
    np.testing.assert_array_equal(scene.flow["spiral"].strength, [1.0, 1.0])  # shared number
    assert isinstance(scene.flow["wind"].window.region, ad.Box)
    np.testing.assert_array_equal(scene.gravity, [0.0, 0.0, -9.5])
    assert float(scene.ground.friction) == pytest.approx(0.4)

    dust = scene["dust"]
    box_lo, box_hi = np.array([0.0, -0.5, 1.0]), np.array([0.5, 0.5, 1.5])
    x = np.asarray(dust.positions)
    assert x.shape == (4, 3) and np.all((x >= box_lo) & (x <= box_hi))
    np.testing.assert_allclose(dust.drag, [0.01, 0.02, 0.03, 0.04])
    seeds = scene["seeds"]
    np.testing.assert_array_equal(seeds.velocities, [[0, 0, 0], [1.0, 0, 0]])
    leaves = scene["leaves"]
    assert isinstance(leaves, ad.Leaves) and leaves.count == 2
    assert leaves.normal_force == "plate"
    # flat = true: every triangle's normal is vertical; length in [6, 7] cm (tip to stem
    # vertex: the template's full length)
    p = np.asarray(leaves.positions)
    tri = np.asarray(leaves.triangles)
    n = np.cross(p[:, tri[:, 1]] - p[:, tri[:, 0]], p[:, tri[:, 2]] - p[:, tri[:, 0]])
    assert np.all(np.abs(n[..., 2]) / np.linalg.norm(n, axis=-1) > 0.95)
    tip_to_stem = np.linalg.norm(p[:, 1] - p[:, 4], axis=-1)
    assert np.all((tip_to_stem >= 0.06 - 1e-6) & (tip_to_stem <= 0.07 + 1e-6))

    kinds = [type(t) for t in full.targets]
    assert kinds == [Capture, Keyframe, Path, Avoid]
    assert full.targets[1].indices == (0, 2) and full.targets[1].weight == 2.0
    assert full.targets[2].spline is True
    assert isinstance(full.free, FreeParameters)
    assert set(full.free.names) >= {"flow.wind.velocity", "flow.cyclone.strength"}
    s = full.settings
    assert (s.t1, s.dt, s.substeps, s.solver, s.max_steps, s.regularisation, s.ensemble) == (
        0.5, 1 / 240, 2, "gauss_newton", 7, 0.01, (1, 2))
    assert s.rtol == io.SolveSettings(1, 1).rtol  # unset: the default


def test_seeds_draw_the_bodies(full):
    """A body group is its recipe: the same seed gives the same bodies, another seed others,
    both inside the region; held-out groups override only the keys they give."""
    again = io.from_spec(copy.deepcopy(full.spec))
    assert eqx.tree_equal(again.scene.bodies, full.scene.bodies)
    held = full.holdout
    assert set(held) == {"dust", "seeds", "leaves"}
    assert held["leaves"] is full.scene["leaves"]  # not overridden: the scene's own
    x, y = np.asarray(held["dust"].positions), np.asarray(full.scene["dust"].positions)
    assert not np.allclose(x, y)
    assert np.all((x >= [0.0, -0.5, 1.0]) & (x <= [0.5, 0.5, 1.5]))
    np.testing.assert_array_equal(held["dust"].drag, full.scene["dust"].drag)  # inherited
    np.testing.assert_array_equal(held["seeds"].positions,
                                  np.float32([[0, 0.1, 2.0], [0.1, 0.1, 2.0]]))
    # ensemble: one bodies dict per extra seed; explicit positions stay as they are
    assert len(full.ensemble) == 2
    a, b = (np.asarray(m["dust"].positions) for m in full.ensemble)
    assert not np.allclose(a, b) and not np.allclose(a, y)
    assert full.ensemble[0]["seeds"] is full.scene["seeds"]


def test_save_load_round_trip_is_exact(full, tmp_path):
    path = io.save(full, tmp_path / "again.toml")
    again = io.load(path)
    assert again == full
    # field by field, to say what equal means
    assert eqx.tree_equal(again.scene, full.scene)
    assert eqx.tree_equal(again.targets, full.targets)
    assert eqx.tree_equal(again.free, full.free)
    assert again.settings == full.settings and again.spec == full.spec
    # and the file is readable: one line per value, groups as tables
    text = path.read_text()
    assert "[flow.cyclone]\n" in text and "centre = [[4.0, 0.0, 0.8]]\n" in text
    assert "[[targets]]\n" in text and "-inf" in text
    assert max(len(line) for line in text.splitlines()) <= 100


def test_spec_round_trip_is_exact(tmp_path):
    spec = tomllib.loads(FULL)
    spec["solve"]["dt"] = 1 / 240  # floats that print long
    spec["flow"]["wind"]["velocity"] = [0.1, 1 / 3, 2e-7]
    spec["bodies"]["seeds"]["positions"] = [[0.1 * i, 1 / 7, 2.0] for i in range(30)]
    spec["bodies"]["seeds"]["velocities"] = [[0.0, 0.0, 0.0]] * 30
    spec["description"] = 'quotes " and \\ and tabs\t, ünïcode, and a DEL \x7f'
    path = io.save(copy.deepcopy(spec), tmp_path / "spec.toml")
    assert io.load(path).spec == spec
    assert tomllib.loads(path.read_text()) == spec
    # a spec built in code: tuples and numpy numbers are plain TOML data once saved
    spec2 = copy.deepcopy(spec)
    spec2["flow"]["wind"]["velocity"] = (np.float64(0.1), 1 / 3, 2e-7)
    assert io.load(io.save(spec2, tmp_path / "spec2.toml")).spec == spec


def test_saved_solution_loads_as_the_solved_scene(tmp_path):
    problem = io.loads(BASE.replace('strength = [6.0]', 'strength = {times = [0.0, 0.5], '
                                    'values = [[6.0], [7.0]]}'), source="base.toml")
    solved = eqx.tree_at(lambda s: s.flow.groups["wind"].velocity, problem.scene,
                         jnp.array([1.3878140449523926, -0.1, 1e-8], jnp.float32))
    solved = eqx.tree_at(lambda s: s.flow.groups["cyclone"].strength.values, solved,
                         jnp.array([[6.1], [7.2]], jnp.float32))
    solved = eqx.tree_at(lambda s: s.bodies["dust"].drag, solved, jnp.array([0.01, 0.03]))
    out = io.with_solution(problem, solved)
    # float32 values are written as their shortest decimal, which reads back exactly
    assert out.spec["flow"]["cyclone"]["strength"]["values"] == [[6.1], [7.2]]
    again = io.load(io.save(out, tmp_path / "solved.toml"))
    assert eqx.tree_equal(again.scene, solved)  # float32 values, exactly
    assert again.spec == out.spec
    # unchanged values are written as they were
    assert again.spec["flow"]["cyclone"]["centre"] == [[4.0, 0.0, 0.0]]
    assert again.spec["bodies"]["dust"]["positions"] == [[0.0, 0.0, 1.0], [0.0, 0.2, 1.0]]
    assert "interpolation" not in again.spec["flow"]["cyclone"]["strength"]
    # random particles that moved are written explicitly
    random = io.loads(BASE.replace(
        'positions = [[0.0, 0.0, 1.0], [0.0, 0.2, 1.0]]',
        'n = 2\nseed = 5\nregion = {sphere = {centre = [0.0, 0.0, 1.0], radius = 0.1}}'))
    moved = eqx.tree_at(lambda s: s.bodies["dust"].positions, random.scene,
                        random.scene["dust"].positions + 1.0)
    table = io.with_solution(random, moved).spec["bodies"]["dust"]
    assert "seed" not in table and "region" not in table and len(table["positions"]) == 2


def test_solution_with_leaf_vertices_changed_is_refused(full):
    moved = eqx.tree_at(lambda s: s.bodies["leaves"].positions, full.scene,
                        full.scene["leaves"].positions + 0.1)
    with pytest.raises(ValueError, match=r"bodies\.leaves\.positions changed"):
        io.with_solution(full, moved)


def test_problem_solve_needs_targets_and_free():
    problem = io.loads(BASE.replace("[free]\nnames = [\"flow.wind.velocity\"]\n", ""))
    assert problem.free is None
    with pytest.raises(io.SceneFileError, match=r"no \[free\] table"):
        problem.solve()


# ---- errors: file, table and key in every message ---------------------------------------


def test_example_message_of_the_issue(tmp_path):
    path = write(tmp_path, BASE.replace("strength = [6.0]", 'strength = "strong"'))
    with pytest.raises(io.SceneFileError) as e:
        io.load(path)
    assert str(e.value) == (f'{path}: [flow.cyclone] strength: expected a number or a list '
                            'of K numbers, got "strong"')


def test_missing_file_and_syntax_error(tmp_path):
    with pytest.raises(io.SceneFileError, match=r"nowhere\.toml: no such scene file"):
        io.load(tmp_path / "nowhere.toml")
    path = write(tmp_path, BASE.replace("kind = \"Uniform\"", "kind = Uniform"))
    with pytest.raises(io.SceneFileError, match=r"scene\.toml: not valid TOML: .*line 3"):
        io.load(path)


def _sub(old, new):
    assert old in BASE, old
    return BASE.replace(old, new)


CASES = [
    # unknown keys, listing the allowed ones
    (_sub("strength = [6.0]", "strength = [6.0]\nstrenght = 1.0"),
     r"\[flow\.cyclone\] strenght: unknown key \(did you mean 'strength'\?\); the keys of "
     r"LineVortex are: axis, centre, core_radius, kind, profile, strength, window"),
    ("colour = 1\n" + BASE, r"colour: unknown key; the keys of a scene file are"),
    (_sub('kind = "particles"', 'kind = "particles"\nsize = 2'),
     r"\[bodies\.dust\] size: unknown key"),
    (_sub("time = 0.5", "time = 0.5\nwhen = 0.5"), r"\[\[targets\]\] #1 when: unknown key"),
    (_sub("dt = 0.01", "dt = 0.01\nsteps = 3"), r"\[solve\] steps: unknown key"),
    (_sub('names = ["flow.wind.velocity"]', 'names = ["flow.wind.velocity"]\nbound = {}'),
     r"\[free\] bound: unknown key \(did you mean 'bounds'\?\)"),
    (_sub("radius = 0.3", "radius = 0.3, r = 1"),
     r"\[\[targets\]\] #1 region\.sphere\.r: unknown key; the keys of a sphere are"),
    (_sub("strength = [6.0]", "strength = {times = [0.0], values = [[6.0]], mode = 1}"),
     r"\[flow\.cyclone\] strength\.mode: unknown key; the keys of a track are"),
    # missing required keys
    (_sub("strength = [6.0]", ""), r"\[flow\.cyclone\] strength: missing \(required in "
     r"LineVortex\)"),
    (_sub("t1 = 0.5", ""), r"\[solve\] t1: missing"),
    (BASE.split("[solve]")[0], r"solve: missing \(required in a scene file\)"),
    (_sub('kind = "LineVortex"\n', ""), r"\[flow\.cyclone\] kind: missing"),
    (_sub("positions = [[0.0, 0.0, 1.0], [0.0, 0.2, 1.0]]", "n = 2"),
     r"\[bodies\.dust\] region: missing: give n and region"),
    (_sub("time = 0.5\n", ""), r"\[\[targets\]\] #1 time: missing \(required in a keyframe\)"),
    # unknown kinds
    (_sub('"LineVortex"', '"Vortex"'),
     r"\[flow\.cyclone\] kind: unknown flow primitive \"Vortex\" \(did you mean 'LineVortex'"),
    (_sub('"particles"', '"dust"'), r"\[bodies\.dust\] kind: unknown body group \"dust\""),
    (_sub('"keyframe"', '"arrive"'), r"\[\[targets\]\] #1 kind: unknown target \"arrive\""),
    (_sub("{sphere = {", "{ball = {"),
     r"\[\[targets\]\] #1 region: expected a region: a table with one key of point, sphere"),
    # wrong types
    (_sub("positions = [[0.0, 0.0, 1.0], [0.0, 0.2, 1.0]]",
          'n = "two"\nregion = {sphere = {centre = [0.0, 0.0, 1.0], radius = 0.1}}'),
     r"\[bodies\.dust\] n: expected an integer, got \"two\""),
    (_sub("velocity = [0.5, 0.0, 0.0]", "velocity = [0.5, true, 0.0]"),
     r"\[flow\.wind\] velocity: expected an \[x, y, z\] vector, got \[0\.5, true, 0\.0\]"),
    (_sub("centre = [[4.0, 0.0, 0.0]]", "centre = [[4.0, 0.0], [1.0, 2.0, 3.0]]"),
     r"\[flow\.cyclone\] centre: expected a list of K \[x, y, z\] points, got a ragged list"),
    (_sub('bodies = "dust"', "bodies = 3"),
     r"\[\[targets\]\] #1 bodies: expected a string, got 3"),
    (_sub("dt = 0.01", 'dt = "1/100"'), r"\[solve\] dt: expected a finite number, got \"1/100\""),
    (_sub("dt = 0.01", "dt = 0.01\nmax_steps = 2.5"), r"\[solve\] max_steps: expected an integer"),
    (_sub("dt = 0.01", 'dt = 0.01\nsolver = "newton"'),
     r"\[solve\] solver: must be one of .*'levenberg_marquardt'"),
    (_sub("dt = 0.01", 'dt = 0.01\ngradients = "smooth"'),
     r"\[solve\] gradients: must be one of .*'exact', 'shadow'"),
    (_sub("dt = 0.01", "dt = 0.01\nshadow_rate = -0.5"),
     r"\[solve\] shadow_rate: .*positive"),
    (_sub('names = ["flow.wind.velocity"]', 'names = "flow.wind.velocity"'),
     r"\[free\] names: expected a non-empty list of dotted names"),
    (_sub('names = ["flow.wind.velocity"]',
          'names = ["flow.wind.velocity"]\nbounds = {"flow.wind.velocity" = [0.0]}'),
     r"\[free\] bounds\.\"flow\.wind\.velocity\": expected \[low, high\]"),
    (_sub("velocity = [0.5, 0.0, 0.0]", "velocity = [0.5, nan, 0.0]"),
     r"\[flow\.wind\] velocity: must be finite"),
    # the library's own checks, with file, table and key
    (_sub("centre = [[4.0, 0.0, 0.0]]", "centre = [4.0, 0.0, 0.0]"),
     r"\[flow\.cyclone\] centre: LineVortex\.centre must have shape \(K, 3\), got \(3,\) "
     r"\(for one primitive write \[\[x, y, z\]\]\)"),
    (_sub("strength = [6.0]", "strength = [6.0]\ncore_radius = -0.1"),
     r"\[flow\.cyclone\] core_radius: LineVortex\.core_radius must be positive"),
    (_sub("strength = [6.0]", 'strength = [6.0]\nprofile = "gaussian"'),
     r"\[flow\.cyclone\] profile: LineVortex\.profile must be one of"),
    (_sub("strength = [6.0]", "strength = [6.0, 7.0]"),
     r"\[flow\.cyclone\]: LineVortex: parameters disagree on the number of primitives"),
    (_sub("strength = [6.0]", "strength = {times = [1.0, 0.0], values = [[6.0], [7.0]]}"),
     r"\[flow\.cyclone\] strength: Track\.times must be strictly increasing"),
    (_sub('kind = "particles"', 'kind = "particles"\nmass = -1.0'),
     r"\[bodies\.dust\] mass: Particles\.mass must be positive"),
    (_sub("radius = 0.3", "radius = 0.0"),
     r"\[\[targets\]\] #1 region\.sphere\.radius: Sphere\.radius must be positive"),
    (_sub("time = 0.5", "time = 0.7"),
     r"\[\[targets\]\] #1 time: Keyframe\(dust, Sphere, t=0\.7 s\): time = 0\.7 s is outside "
     r"the simulated span \(0, 0\.5\] s"),
    (_sub('bodies = "dust"', 'bodies = "leaves"'),
     r"\[\[targets\]\] #1 bodies: must be one of 'dust'; got \"leaves\""),
    (_sub('names = ["flow.wind.velocity"]', 'names = ["flow.wind.speed"]'),
     r"\[free\] names: .*flow\.wind\.speed.*flow\.wind\.velocity"),
    (_sub('names = ["flow.wind.velocity"]',
          'names = ["flow.cyclone.strength"]\nbounds = {"flow.cyclone.strength" = [-inf, 0.0]}'),
     r"\[free\] bounds: "),
    (_sub("dt = 0.01", "dt = 0.03"),
     r"\[solve\] dt: t1 = 0\.5 s is not a whole number of steps dt = 0\.03 s"),
    (_sub("positions = [[0.0, 0.0, 1.0], [0.0, 0.2, 1.0]]",
          "positions = [[0.0, 0.0, 1.0]]\nn = 1"),
     r"\[bodies\.dust\] n: not allowed with explicit positions"),
    (BASE + "\n[holdout.leaves]\nseed = 1\n",
     r"\[holdout\] leaves: not a body group of \[bodies\]; .*dust"),
    (BASE + "\n[holdout.dust]\nspeed = 1\n", r"\[holdout\.dust\] speed: unknown key"),
    (_sub("region = {sphere = {centre = [1.0, 0.0, 1.0], radius = 0.3}}",
          'region = "obstacles.bin"'),
     r"\[\[targets\]\] #1 region: a region given by name must be one of the scene's "
     r"obstacles \(\"obstacles\.NAME\"; the scene has: none\), got 'obstacles\.bin'"),
]


@pytest.mark.parametrize("text, message", CASES, ids=[f"case{i}" for i in range(len(CASES))])
def test_bad_scene_files_name_file_table_and_key(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(io.SceneFileError, match=rf"^{re.escape(str(path))}: {message}"):
        io.load(path)


def test_errors_are_value_errors_and_specs_are_checked_before_saving(tmp_path):
    assert issubclass(io.SceneFileError, ValueError)
    spec = tomllib.loads(BASE)
    spec["flow"]["cyclone"]["strength"] = "strong"
    with pytest.raises(io.SceneFileError, match=r"\[flow\.cyclone\] strength"):
        io.save(spec, tmp_path / "bad.toml")
    assert not (tmp_path / "bad.toml").exists()
    with pytest.raises(io.SceneFileError, match="expected a table"):
        io.from_spec({"bodies": [], "solve": {"t1": 1.0, "dt": 0.1}})


def test_base_is_valid_and_the_particles_are_particles():
    problem = io.loads(BASE)
    assert isinstance(problem.scene["dust"], ad.Particles)
    assert problem.holdout is None and problem.ensemble == ()
    assert problem.scene.ground is None  # no [ground]: no ground
    np.testing.assert_array_equal(problem.scene.gravity, np.float32([0.0, 0.0, -9.81]))
    # a seeded random placement is a sample of the region with that seed
    p = io.loads(_sub("positions = [[0.0, 0.0, 1.0], [0.0, 0.2, 1.0]]",
                      "n = 3\nseed = 4\nregion = {sphere = {centre = [0.0, 0.0, 1.0], "
                      "radius = 0.1}}"))
    x = np.asarray(p.scene["dust"].positions)
    assert x.shape == (3, 3) and np.all(np.linalg.norm(x - [0.0, 0.0, 1.0], axis=-1) <= 0.1)
    expected = ad.Sphere([0.0, 0.0, 1.0], 0.1).sample(jax.random.key(4), 3)
    np.testing.assert_array_equal(x, expected)


# ---- to_spec: scenes built in Python ----------------------------------------------------


def _python_scene():
    """A small scene with a Track, a Window, ground, particles and a leaves group."""
    box = ad.Box(lo=[0.0, -0.5, 1.0], hi=[0.5, 0.5, 1.5])
    flow = ad.Flow(
        wind=ad.Uniform(velocity=[1.0, 0.0, 0.0],
                        window=ad.Window(ad.Box(lo=[-5.0, -5.0, 0.0], hi=[5.0, 5.0, 3.0]),
                                         falloff=0.5)),
        cyclone=ad.LineVortex(centre=[[4.0, 0.0, 0.8]], axis=[0.0, 0.0, 1.0],
                              strength=ad.Track([0.0, 0.5, 1.0], [[2.0], [3.0], [6.0]],
                                                "monotone"), core_radius=0.3),
        inhale=ad.PointSource(centre=[[4.0, 0.0, 0.8]], strength=[-2.0], profile="softened"))
    recipe = {"kind": "leaves", "n": 2, "seed": 1, "region": box, "flat": True,
              "stiffness": 30.0, "damping": 0.01}
    leaves = ad.Leaves.random(n=2, key=jax.random.key(1), region=box, flat=True,
                              stiffness=30.0, damping=0.01)
    dust = ad.Particles(np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]]), mass=1e-3,
                        drag=[0.01, 0.02])
    scene = ad.Scene(flow, {"leaves": leaves, "dust": dust},
                     ground=ad.Ground(height=0.1, friction=0.3), gravity=[0.0, 0.0, -9.5])
    targets = [Capture("dust", ad.Disk(centre=[4.0, 0.0, 0.8], normal=[0.0, 0.0, 1.0],
                                       radius=0.3), by=1.0),
               Keyframe("leaves", 0.5, ad.Sphere(centre=[1.0, 0.0, 1.0], radius=0.5),
                        indices=[0]),
               Path("dust", [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]], [0.5, 1.0], tolerance=0.2),
               Avoid("dust", box, margin=0.1)]
    return scene, targets, {"leaves": recipe}


def test_to_spec_round_trips_a_python_scene(tmp_path):
    scene, targets, recipes = _python_scene()
    fp = ad.free(scene, "flow.cyclone.strength", "flow.cyclone.strength.times",
                 "flow.inhale.centre", "flow.wind.velocity",
                 bounds={"flow.cyclone.strength": (0.0, None),
                         "flow.cyclone.strength.times": (-0.1, 1.1)},
                 ties=[("flow.inhale.centre", "flow.cyclone.centre")],
                 scale={"flow.wind.velocity": 2.0})
    held = {"dust": eqx.tree_at(lambda d: d.positions, scene.bodies["dust"],
                                scene.bodies["dust"].positions + 0.1)}
    spec = io.to_spec(scene, targets, fp, {"t1": 1.0, "dt": 0.01}, holdout=held,
                      recipes=recipes)
    assert spec["bodies"]["leaves"]["seed"] == 1
    assert spec["flow"]["inhale"]["profile"] == "softened"
    assert spec["flow"]["cyclone"]["strength"]["interpolation"] == "monotone"
    assert spec["free"]["bounds"]["flow.cyclone.strength"] == [0.0, float("inf")]
    assert spec["free"]["scale"] == {"flow.wind.velocity": 2.0}
    loaded = io.load(io.save(io.from_spec(spec), tmp_path / "python.toml"))
    assert eqx.tree_equal(loaded.scene, scene)
    assert eqx.tree_equal(loaded.targets, tuple(targets))
    assert eqx.tree_equal(loaded.free, fp)
    assert eqx.tree_equal(loaded.holdout["dust"], held["dust"])
    # free in scene-file form, and SolveSettings
    spec = io.to_spec(scene, targets[:1], {"names": ["flow.wind.velocity"],
                                           "bounds": {"flow.wind.velocity": (-1.0, None)}},
                      io.SolveSettings(t1=1.0, dt=0.01, max_steps=3), recipes=recipes)
    assert spec["free"] == {"names": ["flow.wind.velocity"],
                            "bounds": {"flow.wind.velocity": [-1.0, float("inf")]}}
    assert spec["solve"] == {"t1": 1.0, "dt": 0.01, "max_steps": 3}


def test_to_spec_refuses_leaves_without_a_recipe_or_with_a_wrong_one():
    scene, targets, recipes = _python_scene()
    with pytest.raises(ValueError, match=r"bodies\.leaves is a Leaves group without a recipe"):
        io.to_spec(scene, targets, None, {"t1": 1.0, "dt": 0.01})
    wrong = {"leaves": {**recipes["leaves"], "seed": 2}}
    with pytest.raises(ValueError, match=r"bodies\.leaves does not read back.*recipes"):
        io.to_spec(scene, targets, None, {"t1": 1.0, "dt": 0.01}, recipes=wrong)
    with pytest.raises(ValueError, match="settings is required"):
        io.to_spec(scene, targets, None, recipes=recipes)


@pytest.mark.parametrize("name, size", [("path", {}), ("cyclone_bin", {"body": "particles"}),
                                        ("cyclone_bin", {"body": "leaves", "n": 2}),
                                        ("cyclone_bin", {"body": "leaves", "n": 2,
                                                         "solid": True})],
                         ids=["path", "cyclone_bin-particles", "cyclone_bin-leaves",
                              "cyclone_bin-solid"])
def test_built_in_problem_saves_and_loads_back(tmp_path, name, size):
    p = ad.scenes.problem(name, small=True, **size)
    loaded = io.load(io.save(p, tmp_path / f"{name}.toml"))
    assert loaded == p
    assert eqx.tree_equal(loaded.scene, p.scene)
    assert eqx.tree_equal(loaded.targets, p.targets)
    assert eqx.tree_equal(loaded.free.initial(), p.free.initial())
    assert eqx.tree_equal(loaded.free, p.free)
    assert eqx.tree_equal(loaded.holdout, p.holdout)
    assert loaded.settings == p.settings and loaded.goals == p.goals
    # the leaf problem's shadow gradients and wall-entry charge travel with the file
    assert loaded.settings.gradients == ("shadow" if size.get("body") == "leaves" else "exact")
    assert loaded.solve_kwargs()["gradients"] == loaded.settings.gradients
    if name == "cyclone_bin" and size.get("solid"):  # the Capture names the solid bin
        assert 'region = "obstacles.bin"' in (tmp_path / f"{name}.toml").read_text()
        assert loaded.targets[0].region is loaded.scene.obstacles["bin"]
    elif name == "cyclone_bin":
        assert loaded.targets[0].entry_penalty == p.targets[0].entry_penalty
        assert (p.targets[0].entry_penalty > 0) == (size["body"] == "leaves")
    # a changed flow (as a solve gives) is written by with_solution
    group = "attractor" if name == "path" else "inhale"
    solved = eqx.tree_at(lambda s: s.flow.groups[group].strength, p.scene, jnp.array([-9.0]))
    again = io.load(io.save(io.with_solution(p, solved), tmp_path / "solved.toml"))
    assert eqx.tree_equal(again.scene, solved)


def test_orient_velocity_and_land_targets_round_trip(tmp_path):
    scene, _, recipes = _python_scene()
    pad = ad.Box([0.0, 0.0, 0.0], [1.0, 1.0, 0.0])
    targets = [ad.Orient("leaves", 0.5, flat=True, tolerance=0.3, indices=[1]),
               ad.Orient("leaves", 0.5, [0.0, 1.0, 0.0]),
               ad.Velocity("dust", 0.8, [1.0, 0.0, -0.5], tolerance=0.2),
               ad.Velocity("dust", 0.8, speed=0.3, name="slow"),
               ad.Land("dust", pad, 1.0, ground_height=0.1, height=0.05, tolerance=0.1)]
    spec = io.to_spec(scene, targets, ad.free(scene, "flow.wind.velocity"),
                      {"t1": 1.0, "dt": 0.01}, recipes=recipes)
    tables = spec["targets"]
    assert tables[0]["flat"] is True and tables[0]["normal"] == [0.0, 0.0, 1.0]
    assert tables[3] == {"kind": "velocity", "bodies": "dust", "time": 0.8, "speed": 0.3,
                         "name": "slow"}
    assert tables[4]["ground_height"] == pytest.approx(0.1)
    loaded = io.load(io.save(io.from_spec(spec), tmp_path / "timing.toml"))
    assert eqx.tree_equal(loaded.targets, tuple(targets))
    # without ground_height a land target lands on the scene's ground; Orient needs leaves
    del tables[4]["ground_height"]
    land = io.from_spec(spec).targets[4]
    assert isinstance(land, ad.Land) and land.ground_height == pytest.approx(0.1)
    tables[1]["bodies"] = "dust"
    with pytest.raises(io.SceneFileError,
                       match=r"\[\[targets\]\] #2 bodies: Orient\(dust.*no normal"):
        io.from_spec(spec)
