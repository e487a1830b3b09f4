"""Built-in scenes from the paper, by name: ``get("leaves")`` -> (Scene, Settings).

A built-in scene is one function that takes size arguments (``n``, ``seed``, ``small``) and
returns the :class:`~aerodiff.Scene` with the :class:`Settings` to simulate it. Adding a
scene is adding one such function with the ``@register`` decorator; its docstring's first
line is the description that ``aerodiff demo --list`` shows.

Example::

    scene, settings = ad.scenes.get("leaves", small=True)
    traj = ad.simulate(scene, **settings.simulate_kwargs())
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable

import jax

from .body.contact import Ground
from .body.leaves import Leaves
from .flow.field import Flow
from .flow.primitives import LineVortex, Uniform
from .geometry import Box
from .scene import Scene
from .sim import max_stable_dt, stability_rates


@dataclasses.dataclass(frozen=True)
class Settings:
    """How a built-in scene is simulated (the arguments of :func:`~aerodiff.simulate`).

    Attributes:
        t1: end time, s.
        dt: frame step, s.
        save_every: save a frame every this many steps.
        substeps: integration steps per ``dt`` (what the stability check needs).
    """

    t1: float
    dt: float
    save_every: int = 1
    substeps: int = 1

    def simulate_kwargs(self) -> dict:
        """Keyword arguments for ``simulate(scene, **settings.simulate_kwargs())``."""
        return dataclasses.asdict(self)


SceneFactory = Callable[..., tuple[Scene, Settings]]
_REGISTRY: dict[str, SceneFactory] = {}


def stable_substeps(scene: Scene, dt: float) -> int:
    """The fewest substeps per ``dt`` that pass :func:`~aerodiff.simulate`'s stability
    check for ``scene`` (its springs, ground and drag at the flow's peak speed)."""
    h_max = max_stable_dt(stability_rates(scene))
    substeps = max(1, math.ceil(dt / h_max))
    while dt / substeps > h_max:  # guard against rounding in the division
        substeps += 1
    return substeps


def register(fn: SceneFactory) -> SceneFactory:
    """Register ``fn`` as the built-in scene named ``fn.__name__``."""
    if fn.__name__ in _REGISTRY:
        raise ValueError(f"a built-in scene {fn.__name__!r} is already registered")
    _REGISTRY[fn.__name__] = fn
    return fn


def names() -> list[str]:
    """Names of the built-in scenes, in the order they were registered."""
    return list(_REGISTRY)


def describe(name: str) -> str:
    """One line that says what the built-in scene ``name`` shows."""
    doc = inspect.getdoc(_factory(name)) or ""
    return doc.splitlines()[0] if doc else ""


def get(name: str, **size) -> tuple[Scene, Settings]:
    """Build the built-in scene ``name``; ``size`` goes to its function (``n``, ``seed``,
    ``small``, ...).

    Raises:
        ValueError: for an unknown name (the message lists the built-in scenes) or a size
            argument the scene does not take.
    """
    fn = _factory(name)
    params = inspect.signature(fn).parameters
    unknown = sorted(set(size) - set(params))
    if unknown:
        raise ValueError(
            f"scene {name!r} takes no argument {', '.join(map(repr, unknown))}; "
            f"it takes {', '.join(params)}"
        )
    return fn(**size)


def _factory(name: str) -> SceneFactory:
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown scene {name!r}; the built-in scenes are: {', '.join(names())}"
        ) from None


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
                         stiffness=30.0, damping=0.01)
    flow = Flow(
        wind=Uniform(velocity=[4.0, 0.0, 0.0]),
        roller=LineVortex(centre=[[0.0, 0.0, 0.5]], axis=[0.0, 1.0, 0.0], strength=[25.0],
                          core_radius=0.3),
    )
    scene = Scene(flow=flow, bodies={"leaves": body}, ground=Ground(height=0.0))
    dt = 1 / 240
    return scene, Settings(t1=t1, dt=dt, save_every=4, substeps=stable_substeps(scene, dt))


# Issue 3 adds the paper's other scenes here (cyclone bin, slide, path), one
# @register function each.
