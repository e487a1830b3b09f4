"""Emission (Scene.births): bodies released over time wait where they start, feel nothing,
and are not seen by targets before their birth; birth times are fixed."""

import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad
from aerodiff import io as scene_io

DT = 1 / 100


def _scene(births, **kw):
    body = ad.Particles(jnp.array([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [2.0, 0.0, 2.0]]),
                        drag=1e-6)
    return ad.Scene(ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0])), {"p": body},
                    births={"p": births}, **kw)


def test_a_body_waits_until_its_birth_then_falls_freely():
    """Closed form: a body born at t_b stays at its emitter, then falls as
    z = z0 - g (t - t_b)^2 / 2 (semi-implicit Euler: within one step's error)."""
    scene = _scene([0.0, 0.3, 0.6])
    traj = ad.simulate(scene, 1.0, DT, save_every=10)
    z = np.asarray(traj["p"].positions[..., 2], float)  # (F, 3)
    times = np.asarray(traj.times, float)
    for b, birth in enumerate((0.0, 0.3, 0.6)):
        before = times <= birth + 1e-9
        np.testing.assert_array_equal(z[before, b], 2.0)
        after = times[~before] - birth
        np.testing.assert_allclose(z[~before, b], 2.0 - 0.5 * 9.81 * after**2,
                                   atol=9.81 * DT * after.max() + 1e-6)
    np.testing.assert_allclose(np.asarray(traj["p"].births), [0.0, 0.3, 0.6], rtol=1e-6)


def test_targets_do_not_see_a_body_before_its_birth():
    scene = _scene([0.0, 0.0, 0.8])
    early = ad.Keyframe("p", 0.5, ad.Sphere([0.0, 0.0, 0.0], 1.0))
    with pytest.raises(ValueError, match=r"bodies \[2\] of 'p' are born after t = 0.5 s"):
        early.validate(scene, 1.0)
    ad.Keyframe("p", 0.5, ad.Sphere([0.0, 0.0, 0.0], 1.0),
                indices=[0, 1]).validate(scene, 1.0)
    # the third body waits inside the zone until 0.8 s: only its frames after count
    zone = ad.Avoid("p", ad.Box([1.5, -1.0, 1.5], [2.5, 1.0, 2.5]))
    traj = ad.simulate(scene, 0.6, DT, save_every=10)
    assert bool(zone.met(traj)[2])
    assert float(jnp.sum(zone.residuals(traj) ** 2)) == 0.0
    still = ad.simulate(_scene([0.0, 0.0, 0.0]), 0.6, DT, save_every=10)
    assert not bool(zone.met(still)[2]) and float(jnp.sum(zone.residuals(still) ** 2)) > 0


def test_births_are_checked_and_not_free():
    with pytest.raises(ValueError, match=r"Scene.births\['p'\] must give one time per body"):
        _scene([0.0, 1.0])
    with pytest.raises(ValueError, match=r"finite times >= 0"):
        _scene([0.0, -1.0, 0.0])
    with pytest.raises(ValueError, match="not a body group"):
        ad.Scene(ad.Flow(), {"p": ad.Particles(jnp.zeros((1, 3)))}, births={"q": 0.0})
    with pytest.raises(ValueError, match="birth times are fixed"):
        ad.free(_scene(0.5), "births.p")


def test_scene_files_round_trip_births():
    scene = _scene([0.0, 0.25, 0.5])
    spec = scene_io.to_spec(scene, settings=scene_io.Settings(t1=1.0, dt=0.01))
    assert spec["births"] == {"p": [0.0, 0.25, 0.5]}
    loaded = scene_io.loads(scene_io.dumps(spec))
    np.testing.assert_array_equal(np.asarray(loaded.scene.births["p"]), [0.0, 0.25, 0.5])
    bad = scene_io.dumps(spec).replace("[births]\np", "[births]\nq")
    with pytest.raises(scene_io.SceneFileError, match=r"\[births\].*q.*not a body group"):
        scene_io.loads(bad)
