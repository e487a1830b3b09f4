"""Property-based tests (hypothesis, derandomised): random flows, scenes and bad inputs.

The generators live in `tests/fuzz.py` and are shared with `benchmarks/bench_fuzz.py`, which
runs them by the thousand. Shapes come from fixed buckets, so examples after the first of
each kind reuse compiled code; the deadlines are generous because the first example of a
kind compiles.
"""

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tests import fuzz  # noqa: E402

PROFILE = settings(derandomize=True, deadline=None, database=None, print_blob=True)
seeds = st.integers(0, 2**32 - 1)


@settings(PROFILE, max_examples=20)
@given(seed=seeds, config=st.sampled_from(fuzz.CONFIGS), windowed=st.booleans())
def test_random_groups_are_finite_at_adversarial_points(seed, config, windowed):
    """Values, Jacobians and parameter gradients of any kind and profile, cores 1e-4-1e3 m,
    strengths up to 1e4, at centres, axes, core edges, window edges and 1e6 m away."""
    rng = np.random.default_rng(seed)
    group = fuzz.random_group(rng, *config, windowed=windowed)
    probe = fuzz.probe_group(group, fuzz.adversarial_points(rng, group), str(config))
    assert not probe.nonfinite, (config, probe.nonfinite, group)


@settings(PROFILE, max_examples=6)
@given(seed=seeds, body=st.sampled_from(["particles", "particles", "leaves"]))
def test_random_scenes_are_refused_flagged_or_sound(seed, body):
    """A random scene is refused by name, or its result tells the truth and a successful
    run has a finite gradient with respect to the flow."""
    probe = fuzz.probe_simulation(fuzz.random_scene(np.random.default_rng(seed), body))
    assert probe.outcome in ("refused", "flagged", "sound"), probe.detail


BAD_CASES = len(fuzz.bad_inputs(np.random.default_rng(0)))


@settings(PROFILE, max_examples=120)
@given(seed=seeds, index=st.integers(0, BAD_CASES - 1))
def test_bad_inputs_are_refused_by_name(seed, index):
    """Any public constructor or function given one bad argument raises a TypeError or
    ValueError (KeyError for lookups by name) that names it, from aerodiff's own checks."""
    case = fuzz.bad_inputs(np.random.default_rng(seed))[index]
    probe = fuzz.probe_bad_input(case)
    assert probe.outcome == "clear", (case.label, probe.outcome, probe.detail)


def test_every_bad_input_case_once():
    """Each case of the catalogue at least once (hypothesis above draws among them)."""
    unclear = []
    for case in fuzz.bad_inputs(np.random.default_rng(1)):
        probe = fuzz.probe_bad_input(case)
        if probe.outcome != "clear":
            unclear.append((case.label, probe.outcome, probe.detail))
    assert not unclear, unclear
