"""The documented range of validity (docs/validity.md), checked in float32.

Cores from 1e-4 m to 1e3 m, distances up to 1e6 m and strengths up to 1e4 give finite
values, Jacobians and parameter gradients for every primitive kind and core profile, at the
points where a formula is most likely to break: the centre and the axis, a hair inside and
outside the core radius, and the far field.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import aerodiff as ad

CORES = np.array([1e-4, 1e-2, 1.0, 1e3])
STRENGTH = 1e4
FAR = 1e6
# lines along these unit axes through these centres (one primitive per core)
CENTRES = np.array([[0.0, 0.0, 0.0], [3.0, -2.0, 1.0], [-40.0, 25.0, 10.0],
                    [2000.0, 0.0, -500.0]])
AXES = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])

LINE_KINDS = ("LineSource", "LineVortex", "SpiralVortex", "LineDoublet")
POINT_KINDS = ("PointSource", "PointDoublet")
CONFIGS = ([(k, p) for k in LINE_KINDS for p in ("compact", "lamb_oseen", "softened")]
           + [(k, p) for k in POINT_KINDS for p in ("compact", "softened")])


def build(kind: str, profile: str, strength: float):
    k = len(CORES)
    s = np.full(k, strength) * np.array([1.0, -1.0, 1.0, -1.0])
    m = s[:, None] * np.array([1.0, 0.5, -0.25]) / np.sqrt(1.3125)
    common = dict(core_radius=CORES, profile=profile)
    if kind in LINE_KINDS:
        common["axis"] = AXES
    cls = getattr(ad, kind)
    if kind == "SpiralVortex":
        return cls(CENTRES, s, -0.5 * s, **common)
    if kind.endswith("Doublet"):
        return cls(CENTRES, m, **common)
    return cls(CENTRES, s, **common)


def adversarial_points() -> np.ndarray:
    """Centres, points on the axes, a hair either side of each core radius, the far field."""
    out = [CENTRES, CENTRES + 7.0 * AXES]  # on each line's axis (for points: 7 m away)
    perp = np.cross(AXES, np.array([0.3, -0.7, 0.2]))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    for f in (1.0 - 1e-4, 1.0, 1.0 + 1e-4, 1e-3):
        out.append(CENTRES + f * CORES[:, None] * perp)
    far = FAR * np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.6, 0.8],
                          [-0.48, 0.6, -0.64]])
    out.append(far)
    return np.concatenate(out).astype(np.float32)


def finite(tree) -> bool:
    return all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(tree))


def test_values_jacobians_and_parameter_gradients_are_finite():
    """Every kind and profile as one flow (one compile); checked group by group."""
    with jax.enable_x64(False):
        groups = {f"{kind}_{profile}": build(kind, profile, STRENGTH) for kind, profile in CONFIGS}
        x = jnp.asarray(adversarial_points())

        def per_group(flow, xi):
            return jnp.stack([g(xi) for g in flow.groups.values()])  # (G, 3)

        flow = ad.Flow(groups)
        v = jax.vmap(per_group, (None, 0))(flow, x)
        # forward mode along one direction: a NaN in any entry of dv/dx shows in it
        direction = jnp.broadcast_to(jnp.array([0.6, -0.48, 0.64], x.dtype), x.shape)
        jac = jax.jvp(lambda y: jax.vmap(per_group, (None, 0))(flow, y), (x,), (direction,))[1]
        # per point and group (a sum could hide a NaN behind an overflow elsewhere)
        grads = jax.vmap(lambda xi: eqx.filter_grad(
            lambda f: jnp.sum(per_group(f, xi)))(flow))(x)
        assert v.dtype == jnp.float32
        bad = {}
        for i, name in enumerate(groups):
            checks = {"velocity": v[:, i], "jacobian": jac[:, i]}
            for field in ("centre", "core_radius", "strength", "moment", "source_strength"):
                leaf = getattr(grads.groups[name], field, None)
                if leaf is not None:
                    checks[f"d/d {field}"] = leaf
            for what, arr in checks.items():
                arr = np.asarray(arr).reshape(len(x), -1)
                rows = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
                if len(rows):
                    bad[f"{name}: {what}"] = rows.tolist()
        assert not bad, f"non-finite at points {bad}"


def test_far_from_a_tiny_core_the_gradient_is_finite():
    """The reproducer of the issue: 3 km from a 1 mm vortex core."""
    with jax.enable_x64(False):
        flow = ad.Flow(v=ad.LineVortex([[0.0, 0, 0]], strength=[1.0], core_radius=1e-3))
        x = jnp.array([3000.0, 0, 0])
        g = eqx.filter_grad(lambda f: f.velocity(x)[1])(flow).groups["v"]
        assert np.isfinite(np.asarray(g.core_radius)).all()
        # outside the core the compact field is exactly singular: no core dependence
        assert float(g.core_radius[0]) == 0.0
        np.testing.assert_allclose(float(g.strength[0]), 1 / (2 * np.pi * 3000.0), rtol=1e-5)
