"""Regions: signed distances against closed forms, inside tests, sampling, safe gradients."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aerodiff as ad

A_UNIT = np.array([1.0, 2.0, 2.0]) / 3.0  # a tilted axis
_ref = np.array([1.0, 0.0, 0.0])
E1 = _ref - _ref.dot(A_UNIT) * A_UNIT
E1 /= np.linalg.norm(E1)
E2 = np.cross(A_UNIT, E1)
C = np.array([0.3, -0.4, 0.5])


def frame_point(s, rho, theta=0.7):
    """The point at height s along A_UNIT from C, at distance rho from the axis."""
    return C + s * A_UNIT + rho * (math.cos(theta) * E1 + math.sin(theta) * E2)


def sd(region, x):
    return np.asarray(region.signed_distance(jnp.asarray(np.asarray(x), jnp.float32)),
                      np.float64)


def test_sphere_and_point():
    sphere, point = ad.Sphere(C, 0.8), ad.Point(C, tolerance=0.1)
    d = np.array([[0.0, 0, 0], [0.2, 0, 0], [0.0, -0.79, 0], [1.0, 1.0, 1.0], [0.0, 0.0, -3.0]])
    r = np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(sd(sphere, C + d), r - 0.8, atol=1e-6)
    np.testing.assert_allclose(sd(point, C + d), r - 0.1, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(sphere.contains(jnp.asarray(C + d))),
                                  [True, True, True, False, False])
    # any leading shape
    assert sphere.signed_distance(jnp.zeros((2, 4, 3))).shape == (2, 4)


def test_box():
    box = ad.Box([0.0, 0.0, 0.0], [2.0, 1.0, 3.0])
    x = np.array([
        [1.0, 0.5, 1.5],  # centre: -min half size
        [0.1, 0.5, 1.5],  # near the x = 0 face
        [1.0, 0.5, 3.4],  # outside the top face
        [2.3, 1.4, 1.0],  # beyond an edge
        [-0.1, -0.2, 3.2],  # beyond a corner
        [2.0, 1.0, 3.0],  # on a corner
        [1.0, 1.0, 1.0],  # on a face
    ])
    expected = [-0.5, -0.1, 0.4, math.hypot(0.3, 0.4), math.sqrt(0.01 + 0.04 + 0.04), 0.0, 0.0]
    np.testing.assert_allclose(sd(box, x), expected, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(box.contains(jnp.asarray(x))),
                                  [True, True, False, False, False, True, True])


def test_cylinder_tilted():
    length, radius = 2.0, 0.5
    cyl = ad.Cylinder(C, length * A_UNIT, radius)
    cases = [  # (s, rho, closed-form signed distance)
        (1.0, 0.0, -0.5),  # on the axis, mid-height: the wall is nearest
        (0.1, 0.2, -0.1),  # near the bottom cap
        (1.0, 0.9, 0.4),  # beside the wall
        (2.3, 0.2, 0.3),  # above the top cap
        (-0.4, 0.0, 0.4),  # below the bottom cap, on the axis
        (2.3, 0.9, 0.5),  # beyond the rim: hypot(0.3, 0.4)
        (0.0, 0.0, 0.0),  # the centre of the bottom cap
    ]
    x = np.stack([frame_point(s, rho) for s, rho, _ in cases])
    np.testing.assert_allclose(sd(cyl, x), [e for *_, e in cases], atol=2e-6)
    np.testing.assert_array_equal(np.asarray(cyl.contains(jnp.asarray(x, jnp.float32)))[:3],
                                  [True, True, False])


def test_disk_tilted():
    disk = ad.Disk(C, 2.5 * A_UNIT, 0.6)  # the normal need not be unit
    cases = [(0.3, 0.2, 0.3), (-0.3, 0.2, 0.3), (0.0, 0.9, 0.3), (0.4, 0.9, 0.5),
             (0.0, 0.1, 0.0)]  # (height, rho, distance to the disk)
    x = np.stack([frame_point(h, rho) for h, rho, _ in cases])
    np.testing.assert_allclose(sd(disk, x), [e for *_, e in cases], atol=2e-6)
    np.testing.assert_allclose(np.asarray(disk.height(jnp.asarray(x, jnp.float32))),
                               [h for h, *_ in cases], atol=1e-6)
    np.testing.assert_allclose(np.asarray(disk.radial_distance(jnp.asarray(x, jnp.float32))),
                               [rho for _, rho, _ in cases], atol=2e-6)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(disk.normal)), 1.0, rtol=1e-6)


REGIONS = {
    "sphere": ad.Sphere(C, 0.8),
    "point": ad.Point(C, 0.1),
    "box": ad.Box([-1.0, 0.0, 0.5], [1.0, 0.5, 2.0]),
    "cylinder": ad.Cylinder(C, 2.0 * A_UNIT, 0.5),
    "disk": ad.Disk(C, A_UNIT, 0.6),
}


_sample = jax.jit(lambda region, key: region.sample(key, 4000))


@pytest.mark.parametrize("name", list(REGIONS))
def test_samples_land_inside_and_are_uniform(name):
    region = REGIONS[name]
    x = np.asarray(_sample(region, jax.random.key(3)), np.float64)
    assert x.shape == (4000, 3)
    assert np.all(sd(region, x) <= 1e-5)
    if name == "sphere":  # an eighth of the volume lies within half the radius
        frac = np.mean(np.linalg.norm(x - C, axis=1) < 0.4)
        assert abs(frac - 1 / 8) < 0.02
    elif name == "box":
        np.testing.assert_allclose(x.mean(0), [0.0, 0.25, 1.25], atol=0.03)
        assert abs(np.mean(x[:, 0] < -0.5) - 0.25) < 0.03
    elif name in ("cylinder", "disk"):
        d = x - C
        s = d @ A_UNIT
        rho = np.linalg.norm(d - s[:, None] * A_UNIT, axis=1)
        radius = 0.5 if name == "cylinder" else 0.6
        assert abs(np.mean(rho < radius / math.sqrt(2)) - 0.5) < 0.03  # uniform in area
        if name == "cylinder":
            assert abs(np.mean(s < 1.0) - 0.5) < 0.03
        else:
            assert np.max(np.abs(s)) < 1e-5  # in the disk's plane
            angle = np.arctan2(d @ E2, d @ E1)
            assert abs(np.mean(angle > 0) - 0.5) < 0.03


@jax.jit
def _gradients(regions, at, x):
    """Gradients of each region's signed distance at its special points and at x."""
    def grads(region, pts):
        return jax.vmap(jax.grad(region.signed_distance))(pts)

    return ({n: grads(regions[n], at[n]) for n in at},
            {n: grads(regions[n], x) for n in ("sphere", "box", "cylinder")})


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_gradients_finite_at_centres_axes_and_corners(dtype):
    with jax.enable_x64(dtype == "float64"):
        corners = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (0.0, 0.5) for z in (0.5, 2.0)])
        at = {
            "sphere": [C],
            "point": [C],
            "box": np.concatenate([corners, [[0.0, 0.25, 1.25], [1.0, 0.25, 0.5]]]),
            "cylinder": [C, C + A_UNIT, C + 2 * A_UNIT, frame_point(0.0, 0.5)],
            "disk": [C, frame_point(0.0, 0.6), C + 0.2 * A_UNIT],
        }
        at = {n: jnp.asarray(np.asarray(pts), dtype) for n, pts in at.items()}
        regions = {n: jax.tree.map(lambda a: jnp.asarray(a, dtype), r)
                   for n, r in REGIONS.items()}
        x = jnp.asarray(np.random.default_rng(0).uniform(-2, 3, size=(64, 3)), dtype)
        special, generic = _gradients(regions, at, x)
        for name, g in special.items():
            assert g.dtype == dtype
            assert np.all(np.isfinite(np.asarray(g))), name
        # away from those sets the distances are exact: unit gradients (eikonal)
        for g in generic.values():
            np.testing.assert_allclose(np.linalg.norm(np.asarray(g), axis=1), 1.0, rtol=1e-5)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: ad.Sphere([0.0, 0, 0], 0.0), r"Sphere\.radius must be positive"),
        (lambda: ad.Sphere([0.0, 0], 1.0), r"Sphere\.centre must have shape \(3,\)"),
        (lambda: ad.Sphere([0.0, np.nan, 0], 1.0), r"Sphere\.centre must be finite"),
        (lambda: ad.Point([0.0, 0, 0], -0.1), r"Point\.tolerance must be positive"),
        (lambda: ad.Box([0.0, 0, 0], [1.0, -1.0, 1.0]), r"Box\.hi - Box\.lo"),
        (lambda: ad.Box([0.0, 0, 0], [[1.0, 1.0, 1.0]]), r"Box\.hi must have shape"),
        (lambda: ad.Cylinder([0.0, 0, 0], [0.0, 0, 0], 1.0),
         r"Cylinder\.axis must not contain zero-length"),
        (lambda: ad.Cylinder([0.0, 0, 0], [0.0, 0, 1], -1.0), r"Cylinder\.radius must be positive"),
        (lambda: ad.Disk([0.0, 0, 0], [0.0, 0, 0], 1.0),
         r"Disk\.normal must not contain zero-length"),
        (lambda: ad.Disk([0.0, 0, 0], [0.0, 0, 1], 0.0), r"Disk\.radius must be positive"),
    ],
)
def test_bad_regions_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_contains_needs_a_signed_distance():
    with pytest.raises(TypeError, match="cannot be sampled"):
        ad.AbstractRegion().sample(jax.random.key(0), 3)
