"""What the built-in scenes share: their bodies (six-triangle or particle leaves), the
scene-file recipes of those bodies, and settings stable for every design."""

from __future__ import annotations

from typing import Any

import jax

from .._problem import Settings
from ..body import BODY_KINDS
from ..body.base import AbstractBody
from ..body.leaves import Leaves
from ..body.particles import Particles
from ..geometry import AbstractRegion
from ..scene import Scene
from ._registry import stable_substeps

LEAF_SPRINGS = {"stiffness": 30.0, "damping": 0.01}
"""The built-in scenes' leaf springs: stiffness N/m, damping N s/m (for :meth:`Leaves.random`)."""

PARTICLE_COUNT = 300
"""Particle leaves in the full-size bin scenes (``cyclone_bin``, ``chase``; six-triangle
leaves: 100). Particles are cheap, and the least-squares loss of 100 of them has a local
minimum that the solve stops in (cyclone bin: caught 79-80%, held out 74-83% on the quick
robustness protocol); over 300 it went on to 91-94% caught, 91-94% held out
(``benchmarks/README.md``, "Robustness": why)."""


def default_count(body: str, small: bool) -> int:
    """The bin scenes' number of bodies: 100 leaves or :data:`PARTICLE_COUNT` particle
    leaves; at the test size 12 leaves or 30 particles (fewer would leave a solve too few
    residuals to go on)."""
    if small:
        return 12 if body == "leaves" else 30
    return 100 if body == "leaves" else PARTICLE_COUNT


def check_body(body: str) -> str:
    """``body`` if it is a kind of body group (:data:`aerodiff.body.BODY_KINDS`)."""
    if body not in BODY_KINDS:
        raise ValueError(f"body must be one of {BODY_KINDS}, got {body!r}")
    return body


def draw_bodies(body: str, n: int, seed: int, region: AbstractRegion, *,
                flat: bool) -> AbstractBody:
    """``n`` six-triangle leaves or ``n`` particle leaves placed in ``region``.

    Leaves: :meth:`Leaves.random` (1-1.5 g, 6-8 cm) with the springs of the ``leaves`` scene
    (30 N/m, 0.01 N s/m). Particle leaves (eq 6) match them: masses 1-1.5 g and drag set
    per particle so that they fall through still air at 1.4-2.6 m/s, the range of a flat
    leaf's fall speed.
    """
    key = jax.random.key(seed)
    if check_body(body) == "leaves":
        return Leaves.random(n=n, key=key, region=region, flat=flat, **LEAF_SPRINGS)
    k_pos, k_mass, k_fall = jax.random.split(key, 3)
    mass = jax.random.uniform(k_mass, (n,), minval=1e-3, maxval=1.5e-3)
    fall = jax.random.uniform(k_fall, (n,), minval=1.4, maxval=2.6)
    # Particles' mass and drag take arrays; unannotated, their float defaults type them
    return Particles(region.sample(k_pos, n), mass=mass, drag=mass * 9.81 / fall)


def recipes(body: str, n: int, seed: int, region: AbstractRegion, *,
            flat: bool) -> dict[str, dict[str, Any]]:
    """The scene-file tables of what :func:`draw_bodies` draws for a problem's group
    "leaves" (seed) and its held-out group (seed + 1); none for particles, which a scene
    file stores explicitly."""
    if check_body(body) != "leaves":
        return {}

    def recipe(s):
        return {"kind": "leaves", "n": n, "seed": s, "region": region, "flat": flat,
                **LEAF_SPRINGS}

    return {"leaves": recipe(seed), "holdout.leaves": recipe(seed + 1)}


def stable_settings(designs: list[Scene], t1: float, dt: float, save_every: int,
                    **solve: Any) -> Settings:
    """Settings whose substeps are stable for every scene of ``designs`` (e.g. the initial
    design and the strongest one the free parameters' bounds allow); ``solve``: further
    settings (``max_steps``, ``gradients``, ...)."""
    substeps = max(stable_substeps(s, dt) for s in designs)
    return Settings(t1=t1, dt=dt, save_every=save_every, substeps=substeps, **solve)
