"""Rigs: rigid keyframed frames that carry flow groups, obstacles and their targets.

A :class:`Rig` is a frame with an origin ``position`` (m) and a ``heading`` (rad, turned
counter-clockwise about +z seen from above), each a constant or a
:class:`~aerodiff.Track`. A scene names its rigs (``Scene(rigs={"cart": Rig(...)})``) and
each rig names what it carries by the scene's dotted names (``"flow.cyclone"``,
``"obstacles.bin"``): those are written in the rig's coordinates, and move and turn with it,
as an object parented to another in a DCC tool. A carried group's window is in the same
coordinates, so it follows its primitives. One rig carries a bin's cyclone, its bounding
window, its walls and (through the Capture that names the rig) its mouth.

The flow of a moving primitive is its field moved with it (the paper's "primitives move"):
at a point x and time t a carried group's velocity is R(t) v_local(R(t)^T (x - p(t)), t).
Positions, headings and their keyframe times are array leaves, free as
``rigs.<name>.position`` (``.times``) and ``rigs.<name>.heading``.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._checks import as_float_array
from .tracks import Track, as_param, evaluate, param_keyframe_values

Components = tuple[Array, Array, Array]
CARRIED_OWNERS = ("flow", "obstacles")


class Rig(eqx.Module):
    """A rigid frame that moves and turns in time, carrying named parts of a scene.

    Arguments:
        position: the frame's origin in m, shape (3,), or a Track of them (values (M, 3)).
        heading: the frame's turn about +z in rad (counter-clockwise seen from above), a
            number or a Track of them (values (M,)); default 0.
        carries: the dotted names of what the rig carries, ``"flow.<group>"`` or
            ``"obstacles.<name>"`` (static); their coordinates are the rig's.

    Example::

        cart = Rig(Track([0.0, 3.0], [[0, 0, 0], [4, 0, 0]]),
                   carries=("flow.cyclone", "obstacles.bin"))
        scene = Scene(flow, bodies, rigs={"cart": cart}, obstacles={"bin": Bin(...)})
    """

    position: Float[Array, "3"] | Track
    heading: Float[Array, ""] | Track
    carries: tuple[str, ...] = eqx.field(static=True)

    def __init__(self, position: ArrayLike | Sequence[float] | Track = (0.0, 0.0, 0.0),
                 heading: ArrayLike | Track = 0.0, carries: Sequence[str] = ()):
        if not isinstance(position, Track):
            position = as_float_array("Rig.position", position)
        self.position = as_param("Rig.position", position, (3,))
        if not isinstance(heading, Track):
            heading = as_float_array("Rig.heading", heading)
        self.heading = as_param("Rig.heading", heading, ())
        if isinstance(carries, str):
            carries = (carries,)
        carries = tuple(carries)
        for name in carries:
            parts = name.split(".") if isinstance(name, str) else []
            if len(parts) != 2 or parts[0] not in CARRIED_OWNERS or not parts[1]:
                raise ValueError(
                    f"Rig.carries names 'flow.<group>' or 'obstacles.<name>', got {name!r}")
        if len(set(carries)) != len(carries):
            raise ValueError(f"Rig.carries names a part twice: {carries!r}")
        self.carries = carries

    def pose(self, t) -> tuple[Float[Array, "3"], Float[Array, ""]]:
        """The origin (3,) m and heading () rad at time ``t`` s."""
        return evaluate(self.position, t), evaluate(self.heading, t)

    def rates(self, t) -> tuple[Float[Array, "3"], Float[Array, ""]]:
        """The origin's velocity (3,) m/s and the turn rate () rad/s at time ``t`` s."""
        dtype = jnp.result_type(self.pose(0.0)[0].dtype, float)
        t = jnp.asarray(t, dtype)
        return jax.jvp(self.pose, (t,), (jnp.ones_like(t),))[1]

    def to_local(self, X: Components, t) -> Components:
        """World points given as components (X, Y, Z) (any shape) in the rig's coordinates."""
        p, psi = self.pose(t)
        return in_frame(X, (p[0], p[1], p[2]), psi)

    def vector_to_world(self, V: Components, t) -> Components:
        """A vector's rig components (u, v, w) turned into world components."""
        psi = evaluate(self.heading, t)
        c, s = jnp.cos(psi), jnp.sin(psi)
        return c * V[0] - s * V[1], s * V[0] + c * V[1], V[2]

    def vector_to_local(self, V: Components, t) -> Components:
        """A vector's world components turned into the rig's."""
        psi = evaluate(self.heading, t)
        c, s = jnp.cos(psi), jnp.sin(psi)
        return c * V[0] + s * V[1], c * V[1] - s * V[0], V[2]

    def to_world(self, points: Float[Array, "... 3"], t) -> Float[Array, "... 3"]:
        """Points (..., 3) in the rig's coordinates as world points at time ``t`` s."""
        points = jnp.asarray(points)
        p, _ = self.pose(t)
        turned = self.vector_to_world((points[..., 0], points[..., 1], points[..., 2]), t)
        return jnp.stack([c + p[i] for i, c in enumerate(turned)], -1)

    def point_velocity(self, X: Components, t) -> Components:
        """The velocity (world components, m/s) of the rig's material at world points X:
        the origin's velocity plus the turn rate about +z times the offset."""
        p, _ = self.pose(t)
        v, omega = self.rates(t)
        return v[0] - omega * (X[1] - p[1]), v[1] + omega * (X[0] - p[0]), v[2] + 0 * X[2]

    def keyframe_times(self) -> np.ndarray:
        """Every keyframe time of the position and heading, sorted (s; empty if constant)."""
        times = [np.asarray(p.times, float) for p in (self.position, self.heading)
                 if isinstance(p, Track)]
        return np.unique(np.concatenate(times)) if times else np.zeros(0)

    def positions(self) -> np.ndarray:
        """Every origin the rig takes at its position keyframes, (M, 3) m (for extents)."""
        return np.asarray(param_keyframe_values(self.position), float)

    def path(self, times) -> tuple[Float[Array, "F 3"], Float[Array, " F"]]:
        """Origins (F, 3) m and headings (F,) rad at ``times`` (F,) s: what plots draw."""
        return jax.vmap(self.pose)(jnp.asarray(times))


def in_frame(X: Components, origin: Components, heading) -> Components:
    """World points as components (X, Y, Z) in the frame at ``origin`` (components) turned
    by ``heading`` rad about +z; every argument broadcasts (a rig at one time, or the poses
    a trajectory saved per frame)."""
    c, s = jnp.cos(heading), jnp.sin(heading)
    dx, dy = X[0] - origin[0], X[1] - origin[1]
    return c * dx + s * dy, c * dy - s * dx, X[2] - origin[2]


def carried_by(rigs: dict[str, Rig], owner: str) -> dict[str, str]:
    """``{part name: rig name}`` for the parts of ``owner`` (``"flow"`` or ``"obstacles"``)
    that the ``rigs`` carry."""
    return {name.split(".", 1)[1]: rig_name for rig_name, rig in rigs.items()
            for name in rig.carries if name.split(".", 1)[0] == owner}
