"""Gradients through the simulator against central finite differences, in float64.

Error measure: max |g - g_fd| / max |g_fd|, over all parameters and per part of the scene.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

import aerodiff as ad

TOL = 1e-5


def _final_distance(scene, group, target, t1, dt):
    """Mean squared distance (m^2) of a group's final centroids to ``target`` (3,)."""
    traj = ad.simulate(scene, t1=t1, dt=dt, save_every=5)
    final = traj[group].centroids[-1]
    return jnp.mean(jnp.sum((final - target[None]) ** 2, -1))


# Module-level compiled functions: tests whose scenes share a structure share the compile.
@eqx.filter_jit
def _value_and_grad(params, static, target, t1, dt, group):
    return eqx.filter_value_and_grad(
        lambda p: _final_distance(eqx.combine(p, static), group, target, t1, dt))(params)


@eqx.filter_jit
def _losses(batched_params, static, target, t1, dt, group):
    return jax.vmap(lambda p: _final_distance(eqx.combine(p, static), group, target, t1, dt))(
        batched_params)


def _fd_check(scene, run, free=None, directions=0, rel_step=1e-6):
    """jax gradient and central differences of the loss w.r.t. the inexact arrays of ``scene``.

    ``run`` = (target, t1, dt, group) of :func:`_final_distance`. ``free`` (scene -> part)
    limits the coordinate-wise differences to that part (the gradient is taken w.r.t.
    everything); ``directions`` random directions over all parameters are checked as well.
    All perturbed losses are evaluated in one vmapped call. Returns the loss, the gradient, the
    differences (pytrees like the differentiated part of ``scene``, NaN where not computed)
    and, per direction, (g . d, central difference along d).
    """
    params, static = eqx.partition(scene, eqx.is_inexact_array)
    value, grad = _value_and_grad(params, static, *run)
    flat, unravel = ravel_pytree(params)
    n = flat.shape[0]
    if free is None:
        index = np.arange(n)
    else:
        marks = eqx.tree_at(free, jax.tree.map(jnp.zeros_like, params),
                            replace_fn=lambda part: jax.tree.map(jnp.ones_like, part))
        index = np.flatnonzero(np.asarray(ravel_pytree(marks)[0]))
    steps = rel_step * jnp.maximum(1e-2, jnp.abs(flat[index]))
    rows = jnp.zeros((index.size, n), flat.dtype).at[np.arange(index.size), index].set(steps)
    dirs = jnp.asarray(np.random.default_rng(0).standard_normal((directions, n)))
    dirs = dirs * jnp.maximum(1e-3, jnp.abs(flat))[None]  # each coordinate scaled to its size
    rows = jnp.concatenate([rows, rel_step * dirs])
    points = jnp.concatenate([flat[None] + rows, flat[None] - rows])
    values = _losses(jax.vmap(unravel)(points), static, *run)
    m = rows.shape[0]
    diff = (values[:m] - values[m:]) / 2
    fd = jnp.full((n,), jnp.nan, flat.dtype).at[index].set(diff[: index.size] / steps)
    g = ravel_pytree(grad)[0]
    along = [(float(g @ d), float(diff[index.size + i] / rel_step)) for i, d in enumerate(dirs)]
    return value, grad, unravel(fd), along


def _error(g, fd):
    g, fd = ravel_pytree(g)[0], ravel_pytree(fd)[0]
    done = ~jnp.isnan(fd)
    return float(jnp.max(jnp.abs(jnp.where(done, g - fd, 0.0)))
                 / jnp.max(jnp.abs(jnp.where(done, fd, 0.0))))


def _check_parts(grad, fd, parts):
    """The error over everything and per named part (sub-pytrees picked by ``parts``)."""
    assert all(bool(jnp.all(jnp.isfinite(a))) for a in jax.tree.leaves(grad))
    errors = {"all": _error(grad, fd)}
    for name, pick in parts.items():
        errors[name] = _error(pick(grad), pick(fd))
    assert max(errors.values()) < TOL, errors
    return errors


AXIS_POINT = (0.1, -0.05, 0.0)  # the vortex's centre: one particle starts exactly on its axis


def _particle_scene():
    flow = ad.Flow(
        wind=ad.Uniform([0.5, 0.2, 0.0]),
        cyclone=ad.LineVortex(
            [AXIS_POINT], core_radius=0.15,
            strength=ad.Track([0.013, 0.157, 0.331], [[2.0], [3.5], [1.0]],
                              interpolation="monotone")),
        drain=ad.LineSource(
            ad.Track([0.021, 0.27], [[[0.5, 0.3, 0.0]], [[0.4, 0.1, 0.0]]]), [-1.0],
            axis=[[0.1, 0.0, 1.0]], core_radius=0.2),
        lift=ad.PointSource([[0.0, 0.3, -0.2]], [0.4], core_radius=0.1),
    )
    x0 = np.array([[AXIS_POINT[0], AXIS_POINT[1], 0.2], [0.3, 0.1, 0.0], [-0.2, 0.25, 0.1],
                   [0.0, -0.3, 0.3], [0.45, 0.3, -0.1]])
    dust = ad.Particles(x0, np.full_like(x0, 0.1), mass=np.linspace(1e-3, 2e-3, 5),
                        drag=np.linspace(2e-3, 6e-3, 5))
    return ad.Scene(flow, {"dust": dust}, gravity=[0.0, 0.0, -9.81])


def test_particle_gradients_match_finite_differences(x64):
    """W.r.t. everything: primitive centres (constant and keyframed), strengths (constant and
    keyframed), keyframe times, axes, cores, the wind, and the particles' own parameters."""
    scene = _particle_scene()
    run = (jnp.array([0.6, 0.2, 0.0]), 0.4, 0.01, "dust")
    _, grad, fd, _ = _fd_check(scene, run)
    cyclone = lambda s: s.flow["cyclone"]  # noqa: E731
    drain = lambda s: s.flow["drain"]  # noqa: E731
    _check_parts(grad, fd, {
        "wind": lambda s: s.flow["wind"],
        "vortex centre": lambda s: cyclone(s).centre,
        "strength keyframe values": lambda s: cyclone(s).strength.values,
        "strength keyframe times": lambda s: cyclone(s).strength.times,
        "source centre keyframe values": lambda s: drain(s).centre.values,
        "source centre keyframe times": lambda s: drain(s).centre.times,
        "source strength": lambda s: drain(s).strength,
        "point source": lambda s: s.flow["lift"],
        "particles": lambda s: s.bodies["dust"],
    })
    # the on-axis particle's own gradient is finite and non-zero
    assert float(jnp.abs(grad.bodies["dust"].positions[0]).max()) > 0


LEAF_RUN = (jnp.array([0.3, 0.1, 0.2]), 30 / 240, 1 / 240, "leaves")


def _leaf_scene(leaves, wind, strength):
    """One structure for both leaf tests (they share their compiled gradient)."""
    flow = ad.Flow(
        wind=ad.Uniform(wind),
        cyclone=ad.LineVortex([[0.05, 0.1, 0.0]], strength=ad.Track([0.01, 0.07], strength),
                              core_radius=0.2),
    )
    return ad.Scene(flow, {"leaves": leaves}, ground=ad.Ground())


def test_leaf_gradients_match_finite_differences(x64):
    leaves = ad.Leaves.random(2, jax.random.key(3), ad.Box(lo=[-0.2, -0.2, 0.3],
                                                           hi=[0.2, 0.2, 0.4]))
    scene = _leaf_scene(leaves, [1.0, 0.0, 0.5], [[1.5], [3.0]])
    # coordinate-wise w.r.t. the flow; along random directions w.r.t. everything (the leaves'
    # positions, velocities, masses, springs, drag and the ground too)
    _, grad, fd, along = _fd_check(scene, LEAF_RUN, free=lambda s: s.flow, directions=2)
    _check_parts(grad, fd, {
        "wind": lambda s: s.flow["wind"],
        "vortex centre": lambda s: s.flow["cyclone"].centre,
        "strength keyframes": lambda s: s.flow["cyclone"].strength,
    })
    for g_d, fd_d in along:
        assert abs(g_d - fd_d) < TOL * abs(fd_d), along


def test_leaf_at_rest_on_the_ground_has_finite_gradients(x64):
    """Still air and leaves resting flat on the ground: |v_rel| = 0 at every vertex."""
    verts, tris = ad.leaf_template(dome=0.0)
    ground = ad.Ground()
    k, w = float(ground.stiffness), float(ground.softness)
    z_rest = -w * np.log(np.expm1(9.81 / (k * w)))
    pos = np.stack([np.asarray(verts) + np.array([0.2 * i, 0.0, z_rest]) for i in range(2)])
    leaves = ad.Leaves(pos, tris, 2e-4)
    scene = _leaf_scene(leaves, [0.0, 0.0, 0.0], [[0.0], [0.0]])
    params, static = eqx.partition(scene, eqx.is_inexact_array)
    loss, grad = _value_and_grad(params, static, *LEAF_RUN)
    # really at rest: the centroids have not moved
    m = np.asarray(leaves.masses)[..., None]
    start = (m * pos).sum(1) / m.sum(1)
    expected = np.mean(np.sum((start - np.asarray(LEAF_RUN[0])) ** 2, -1))
    np.testing.assert_allclose(float(loss), expected, rtol=1e-12)
    assert all(bool(jnp.all(jnp.isfinite(a))) for a in jax.tree.leaves(grad))
    # the flow's gradient is there (a breeze would move the leaves): not silently zero
    assert float(jnp.abs(grad.flow["wind"].velocity).max()) > 0
    assert float(jnp.abs(grad.flow["cyclone"].strength.values).max()) > 0
