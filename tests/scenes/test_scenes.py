"""The built-in scene registry and the `leaves` scene (paper, figs 5-6)."""

import math

import numpy as np
import pytest

import aerodiff as ad
from aerodiff import scenes, sim
from aerodiff.scenes import _registry as registry


# Building leaves of a new count compiles Leaves.random's ops once: the tests use two counts.
@pytest.fixture(scope="module")
def full():
    return scenes.get("leaves")


@pytest.fixture(scope="module")
def small():
    scene, settings = scenes.get("leaves", small=True)
    traj = ad.simulate(scene, **settings.simulate_kwargs())
    return scene, settings, traj


# --- registry -------------------------------------------------------------------------


def test_registry_lists_leaves_with_a_description():
    assert "leaves" in scenes.names()
    assert "figs 5-6" in scenes.describe("leaves")


def test_unknown_scene_lists_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown scene 'nope'.*leaves"):
        scenes.get("nope")
    with pytest.raises(ValueError, match="unknown scene"):
        scenes.describe("nope")


def test_unknown_size_argument_is_refused():
    with pytest.raises(ValueError, match=r"takes no argument 'leaves'.*n, seed, small"):
        scenes.get("leaves", leaves=3)


def test_adding_a_scene_is_one_function(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))

    @scenes.register
    def drop(n: int = 3, seed: int = 0, small: bool = False):
        """One particle group dropped in still air."""
        x = np.tile([0.0, 0.0, 1.0], (n, 1))
        scene = ad.Scene(flow=ad.Flow(still=ad.Uniform([0.0, 0.0, 0.0])),
                         bodies={"dust": ad.Particles(x)})
        return scene, scenes.Settings(t1=0.1, dt=0.01)

    assert scenes.names()[-1] == "drop"
    assert scenes.describe("drop") == "One particle group dropped in still air."
    scene, settings = scenes.get("drop", n=5)
    assert scene["dust"].count == 5
    assert settings.simulate_kwargs() == {"t1": 0.1, "dt": 0.01, "save_every": 1,
                                          "substeps": 1}
    with pytest.raises(ValueError, match="already registered"):
        scenes.register(drop)


# --- the leaves scene as built ----------------------------------------------------------


def test_leaves_sizes_and_settings(full, small):
    scene, settings, _ = small
    assert scene["leaves"].count == 8
    assert (settings.t1, settings.dt) == (1.0, 1 / 240)
    full_scene, full_settings = full
    assert full_scene["leaves"].count == 100
    assert full_settings.t1 == 4.0
    assert scenes.get("leaves", n=8, seed=5)[0]["leaves"].count == 8
    # t1 / dt is a whole number of steps that save_every divides
    steps = round(full_settings.t1 / full_settings.dt)
    assert math.isclose(steps * full_settings.dt, full_settings.t1)
    assert steps % full_settings.save_every == 0


def test_leaves_lie_flat_on_the_ground_in_the_patch(full):
    scene, _ = full
    x = np.asarray(scene["leaves"].positions)  # (L, V, 3)
    c = x.mean(1)
    assert np.all((c[:, 0] > -3.1) & (c[:, 0] < -0.4) & (np.abs(c[:, 1]) < 1.1))
    assert np.all((x[..., 2] > 0.0) & (x[..., 2] < 0.03))  # resting on, not in, the ground
    # flat: every triangle's normal is near vertical (a dome of up to 8 % of the length
    # tilts the triangles by up to ~15 degrees)
    tris = np.asarray(scene["leaves"].triangles)
    n = np.cross(x[:, tris[:, 1]] - x[:, tris[:, 0]], x[:, tris[:, 2]] - x[:, tris[:, 0]])
    cos = np.abs(n[..., 2]) / np.linalg.norm(n, axis=-1)
    assert cos.min() > math.cos(math.radians(16))
    # leaf sizes from Leaves.random's defaults: 6-8 cm long
    extent = np.linalg.norm(x[:, 1] - x[:, 4], axis=-1)
    assert np.all((extent > 0.059) & (extent < 0.081))


def test_seed_changes_the_leaves():
    a, _ = scenes.get("leaves", n=8, seed=0)
    b, _ = scenes.get("leaves", n=8, seed=1)
    assert not np.allclose(np.asarray(a["leaves"].positions), np.asarray(b["leaves"].positions))


def test_the_roller_blows_upward_upstream_and_with_the_wind_on_top(small):
    """The flow is the docstring's: uniform 4 m/s plus a right-handed line vortex along +y
    at (0, 0, 0.5) m of circulation 25 m^2/s; outside its 0.3 m core the vortex is exactly
    b / (2 pi r) around its axis, so at (x, 0, z): u = 4 + b (z - h) / (2 pi r^2),
    w = -b x / (2 pi r^2)."""
    scene = small[0]
    b, h = 25.0, 0.5
    pts = np.array([[-1.0, 0.3, 0.0], [-0.5, -0.7, 0.0], [0.0, 0.0, 1.2], [1.0, 0.0, 0.0]])
    assert np.all(np.hypot(pts[:, 0], pts[:, 2] - h) > 0.3)  # outside the core
    r2 = pts[:, 0] ** 2 + (pts[:, 2] - h) ** 2
    u = 4.0 + b * (pts[:, 2] - h) / (2 * math.pi * r2)
    w = -b * pts[:, 0] / (2 * math.pi * r2)
    v = np.asarray(scene.flow.velocity(pts, 0.0))
    np.testing.assert_allclose(v[:, 0], u, rtol=1e-5)
    np.testing.assert_allclose(v[:, 1], 0.0, atol=1e-6)
    np.testing.assert_allclose(v[:, 2], w, rtol=1e-5)
    assert w[0] > 2.0 and w[1] > 3.0  # strong upwash where the leaves arrive
    assert w[3] < 0.0  # and a downdraught behind the roller, where they land


def test_the_settings_pass_the_stability_check_and_need_their_substeps(full, small):
    for scene, settings in (full, small[:2]):
        h_max = sim.max_stable_dt(sim.stability_rates(scene))
        assert settings.dt / settings.substeps <= h_max
        # one substep fewer would not be stable: the substeps are needed, and refused
        # before anything is traced
        assert settings.substeps > 1
        assert settings.dt / (settings.substeps - 1) > h_max
        with pytest.raises(ValueError, match="too stiff"):
            ad.simulate(scene, settings.t1, settings.dt, save_every=settings.save_every,
                        substeps=settings.substeps - 1)


# --- the leaves scene in motion (small size) --------------------------------------------


def test_small_leaves_run_finite(small):
    _, settings, traj = small
    assert bool(np.all(np.asarray(traj.finite)))
    assert traj.result == ad.RESULTS.successful
    assert np.asarray(traj.times)[-1] == pytest.approx(settings.t1)


def test_small_leaves_are_lifted_into_the_air(small):
    """Measured at seed 0: all 8 leaves rise above 0.5 m, the highest to 2.03 m (over seeds
    0-7 at least 6 of 8 and 1.78 m). The bars leave a margin for float and platform noise."""
    _, _, traj = small
    z = np.asarray(traj["leaves"].centroids)[..., 2]
    lifted = np.mean(z.max(0) > 0.5)
    assert lifted >= 0.5, f"only {lifted:.0%} of the leaves rose above 0.5 m"
    assert z.max() > 1.2
    # the ground holds them (a penalty contact: impacts sink vertices by a few cm at most)
    assert np.asarray(traj["leaves"].positions)[..., 2].min() > -0.06


def test_small_leaves_travel_downstream_and_keep_their_shape(small):
    scene, _, traj = small
    c = np.asarray(traj["leaves"].centroids)
    dx = c[-1, :, 0] - c[0, :, 0]
    assert dx.mean() > 1.5 and np.median(dx) > 1.0  # measured: mean 3.0 m in 1 s
    # springs keep the leaves whole: every edge within 15 % of its rest length at every
    # frame (measured: 4 %; 9 % at worst over seeds 0-7)
    x = np.asarray(traj["leaves"].positions)  # (F, L, V, 3)
    springs = np.asarray(scene["leaves"].springs)
    lengths = np.linalg.norm(x[:, :, springs[:, 1]] - x[:, :, springs[:, 0]], axis=-1)
    rest = np.asarray(scene["leaves"].rest_lengths)
    assert np.max(np.abs(lengths / rest[None] - 1.0)) < 0.15


def test_small_leaves_twirl(small):
    """The leaves tumble as they fly: each turns through more than half a turn in all
    (measured: median 2.3 turns; 1.5 at worst over seeds 0-7)."""
    _, _, traj = small
    q = np.asarray(traj["leaves"].orientations)
    dot = np.clip(np.abs(np.sum(q[1:] * q[:-1], -1)), 0.0, 1.0)
    turns = np.sum(2 * np.arccos(dot), 0) / (2 * math.pi)
    assert np.median(turns) > 0.5
