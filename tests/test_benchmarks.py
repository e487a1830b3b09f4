"""The benchmarks' bookkeeping (not their timings): how rounds of rows become ratios."""

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
bench_peers = pytest.importorskip("bench_peers")


def _row(impl, mode, seconds, rnd, checkpoint=None):
    row = dict(impl=impl, mode=mode, N=100, M=8, T=10, median_s=seconds, compile_s=0.5,
               loss=1.0, grad=[1.0, 2.0], background_cores=0.0, loadavg_before=[0.1, 0, 0],
               round=rnd)
    if checkpoint:
        row["checkpoint"] = checkpoint
    return row


def test_ratios_are_medians_of_the_rounds_ratios():
    # round 0: aerodiff 1.2x the peer; round 1: 0.9x; round 2: 1.0x (and the peer slower
    # in round 1, so the median of the times alone would tell another story)
    times = [(0.30, 0.25), (0.27, 0.30), (0.26, 0.26)]
    rows = []
    for rnd, (ours, peer) in enumerate(times):
        rows += [_row("jax_ckpt", "vg", peer, rnd), _row("warp", "vg", 3 * ours, rnd),
                 _row("aerodiff", "vg", ours, rnd, checkpoint="step")]
    (s,) = bench_peers.summarise(rows, [(100, 8, 10)], ["step"])
    assert s["rounds"] == 3
    assert s["ratios"]["aerodiff/jax_ref step vg"] == pytest.approx(1.0)
    assert s["ratio_range"]["aerodiff/jax_ref step vg"] == pytest.approx([0.9, 1.2])
    assert s["ratios"]["warp/aerodiff step vg"] == pytest.approx(3.0)
    assert s["median_ms"]["aerodiff[step] vg"] == pytest.approx(270.0)
    assert s["meets_issue_bar"] == {"aerodiff/jax_ref step vg": True,
                                    "warp/aerodiff step vg": True}


def test_failed_rows_are_left_out():
    rows = [_row("jax_ckpt", "vg", 0.25, 0), _row("aerodiff", "vg", 0.30, 0, "step"),
            dict(error="rc=1", impl="aerodiff", checkpoint="step", mode="vg", N=100, M=8,
                 T=10, round=1),
            _row("jax_ckpt", "vg", 0.25, 1)]
    (s,) = bench_peers.summarise(rows, [(100, 8, 10)], ["step"])
    assert s["ratios"]["aerodiff/jax_ref step vg"] == pytest.approx(1.2)
    assert s["meets_issue_bar"]["aerodiff/jax_ref step vg"] is False
