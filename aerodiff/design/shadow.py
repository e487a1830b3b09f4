"""Shadow particles: smooth sensitivities for bodies whose exact ones are chaotic.

A six-triangle leaf tumbling for seconds is a chaotic system: the derivative of where it ends
up with respect to the flow grows by many orders of magnitude over a 4 s flight (it
overflows float32), so exact gradients say nothing about which way to change the design,
even though the *fraction* of leaves a design catches changes smoothly with it.

A shadow particle follows one body's centroid. In the forward pass it is exactly the body's
centroid, frame by frame (the simulated body moves it, with all its forces); its derivatives
are those of a point particle with linear drag at ``rate`` toward the flow, moving along the
body's own path:

    dv/dt = rate (u(x, t) - v) + g,   dx/dt = v,

so a change of the flow at the places and times the body passed moves it by what a
particle with a relaxation time of 1 / rate would feel. That is a smoothed, biased but
stable sensitivity: it grows like a particle's (by factors of 1-10), whatever the leaf does.
A small rate (slow relaxation) remembers the flow along a long stretch of the path; the
default, 1 1/s, is a relaxation time of a quarter of the cyclone bin's 4 s horizon, the rate
that solved that problem best over four draws of its leaves.

Targets see centroids only, so a shadow trajectory gives every target its exact value with
the shadow's slope. :func:`~aerodiff.solve` uses it with ``gradients="shadow"``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._checks import positive_number
from ..flow.primitives import AbstractField
from ..sim import Trajectory

DEFAULT_SHADOW_RATE = 1.0
"""1/s: the shadow particles' default drag rate (relaxation time 1 s)."""


def check_shadow_rate(rate, where: str = "shadow_rate") -> float:
    """``rate`` as a float, or a ValueError naming ``where`` unless finite and > 0."""
    return positive_number(where, rate, "(1/s)")


def shadow_trajectory(traj: Trajectory, flow: AbstractField, gravity: Float[Array, "3"],
                      rate: float = DEFAULT_SHADOW_RATE) -> Trajectory:
    """``traj`` with each body's centroid replaced by its shadow particle.

    Arguments:
        traj: a simulated trajectory (its values are kept; its derivatives are dropped).
        flow: the flow whose parameters the derivatives are taken with respect to (the same
            wind that moved ``traj``'s bodies: the scene's ``wind``, deflected or not).
        gravity: (3,) m/s^2.
        rate: the shadow particles' drag rate in 1/s (> 0).

    Returns:
        A :class:`~aerodiff.Trajectory` equal to ``traj`` in value; its ``centroids``
        (F, B, 3) have the shadow particles' derivatives, its rigs' poses their own (a rig
        is keyframed, not chaotic), everything else none. Positions,
        velocities and orientations are those of ``traj``, detached.
    """
    rate = check_shadow_rate(rate)
    rigs = traj.rigs  # the rigs' poses are no flight: they keep their exact derivatives
    traj = jax.lax.stop_gradient(traj)
    times = traj.times
    if times.shape[0] < 2:
        return traj
    h = times[1:] - times[:-1]  # (F - 1,)
    bodies = {}
    for name, body in traj.bodies.items():
        x_frames = body.centroids  # (F, B, 3)
        v_frames = (x_frames[1:] - x_frames[:-1]) / h[:, None, None]  # over each frame step

        def step(carry, k, x_frames=x_frames, v_frames=v_frames):
            x, v = carry
            dt = h[k]
            u = flow(x, times[k])  # (a Flow's or a deflected wind's velocity at x, t)
            v_new = v + dt * (rate * (u - v) + gravity[None])
            # Forward values are the body's own; the corrections carry no derivatives.
            v_new = v_new + jax.lax.stop_gradient(v_frames[k] - v_new)
            x_new = x + dt * v_new
            x_new = x_new + jax.lax.stop_gradient(x_frames[k + 1] - x_new)
            return (x_new, v_new), x_new

        carry0 = (x_frames[0], v_frames[0])
        _, xs = jax.lax.scan(step, carry0, jnp.arange(times.shape[0] - 1))
        centroids = jnp.concatenate([x_frames[:1], xs])
        bodies[name] = eqx.tree_at(lambda b: b.centroids, body, centroids)
    return eqx.tree_at(lambda t: (t.bodies, t.rigs), traj, (bodies, rigs))


__all__ = ["DEFAULT_SHADOW_RATE", "check_shadow_rate", "shadow_trajectory"]
