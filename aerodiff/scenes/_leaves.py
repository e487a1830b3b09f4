"""The ``leaves`` scene: leaves blown along the ground and lifted by a roller (figs 5-6)."""

from __future__ import annotations

import jax
import numpy as np

from .._problem import Settings
from ..body.contact import Ground
from ..body.leaves import Leaves
from ..flow.field import Flow
from ..flow.primitives import LineVortex, Uniform
from ..geometry import Box
from ..scene import Scene
from ._bodies import LEAF_SPRINGS
from ._registry import register, stable_substeps


@register
def leaves(n: int | None = None, seed: int = 0, small: bool = False) -> tuple[Scene, Settings]:
    """Leaves blown along the ground, then lifted to fly and twirl in the air (paper, figs 5-6).

    Six-triangle leaves (:meth:`Leaves.random`, lying flat) rest on the ground in a patch
    from x = -3 m to -0.5 m, |y| < 1 m. A uniform wind of 4 m/s along +x pushes them along
    the ground toward a horizontal "roller": a line vortex along +y at x = 0, 0.5 m above the
    ground, circulation 25 m^2/s, core 0.3 m. Right-handed about +y, it blows upward on its
    upstream side (x < 0), with the wind over its top and downward behind it, so a leaf that
    slides into it is scooped off the ground, thrown up to 1-2.5 m, tumbles and lands a
    few metres downstream. At full size (100 leaves, 4 s, seed 0) 98 % of the leaves rise
    above 0.5 m, the highest to 2.3 m. The leaves' springs (30 N/m, damping 0.01 N s/m) are
    stiffer than :class:`Leaves`' default so that the roller's core flow (up to 13 m/s)
    stretches no edge by more than about 12 %.

    Arguments:
        n: number of leaves; default 100 (8 when ``small``).
        seed: random seed of the leaves' shapes, masses, stiffness and placement.
        small: a test size: 1 s, and the leaves start in the front of the patch
            (x from -1 m to -0.5 m, |y| < 0.5 m) so that they reach the roller within it.

    Returns:
        The scene and its settings: dt = 1/240 s and the fewest substeps that pass
        :func:`~aerodiff.simulate`'s stability check (4 at full size).
    """
    if n is None:
        n = 8 if small else 100
    if small:
        patch, t1 = Box(lo=[-1.0, -0.5, 0.005], hi=[-0.5, 0.5, 0.02]), 1.0
    else:
        patch, t1 = Box(lo=[-3.0, -1.0, 0.005], hi=[-0.5, 1.0, 0.02]), 4.0
    # The centroid region starts 5 mm up: a flat leaf's rim then lies just above the ground
    # (the dome puts the centroid at most ~2 mm above the rim) and settles onto it at once.
    body = Leaves.random(n=n, key=jax.random.key(seed), region=patch, flat=True,
                         **LEAF_SPRINGS)
    flow = Flow(
        wind=Uniform(velocity=np.array([4.0, 0.0, 0.0])),
        roller=LineVortex(centre=np.array([[0.0, 0.0, 0.5]]), axis=np.array([0.0, 1.0, 0.0]),
                          strength=np.array([25.0]), core_radius=0.3),
    )
    scene = Scene(flow=flow, bodies={"leaves": body}, ground=Ground(height=0.0))
    dt = 1 / 240
    return scene, Settings(t1=t1, dt=dt, save_every=4, substeps=stable_substeps(scene, dt))
