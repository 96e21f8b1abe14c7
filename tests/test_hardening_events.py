"""Event and root-motion kernels terminate, and stay sane, for any dt or speed.

The loop-count fix-ups of ``find_crossings`` used to step k one at a time until exact; once the
count passed 2**53 (dt or speed around 1e20 and up) ``k + 1 == k`` and they never ended. Every
call that could hang runs in a forked child with a deadline (``call_bounded``), so a regression
fails instead of freezing the run.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from _bounded import call_bounded
from _reference import brute
from loci_ecs.events import MAX_CROSSINGS_PER_LEAF, MAX_DROPPED, MarkerTable, find_crossings
from loci_ecs.rootmotion import RootTracks, root_deltas

CAP = MAX_CROSSINGS_PER_LEAF + 8


def crossings(prev, cur, duration=1.0, marker=0.5, loop=True):
    """find_crossings for one actor, one leaf, one marker: (found, dropped, times)."""
    table = MarkerTable(1, [0], [marker], [duration])
    bufs = [np.empty(CAP, np.int64), np.empty(CAP, np.int64), np.empty(CAP, np.int64), np.empty(CAP)]
    found, dropped = find_crossings(table.start, table.time, table.marker_id, table.duration,
                                    np.array([0], np.int32), np.array([loop]), np.array([[prev]], np.float64),
                                    np.array([[cur]], np.float64), np.ones((1, 1), np.float32), 0.25, 1, *bufs)
    return int(found), int(dropped), bufs[3][: min(found, CAP)].copy()


def setup_module():
    crossings(0.0, 1.0)  # compile in the parent, so the children's deadline measures the call only


@pytest.mark.parametrize("prev,cur", [
    (0.0, 1e20), (1e20, 0.0), (0.0, 2.0**53 + 7), (2.0**53, 2.0**53 + 64), (0.0, 1e300), (-1e300, 1e300),
    (1e300, -1e300), (1e300, 1e300 * (1 + 1e-12)), (-1.7e308, 1.7e308),
])
def test_huge_windows_terminate_with_capped_finite_output(prev, cur):
    found, dropped, times = call_bounded(crossings, prev, cur, timeout=30)
    assert 0 <= found <= MAX_CROSSINGS_PER_LEAF and 0 <= dropped <= MAX_DROPPED
    assert np.isfinite(times).all()
    lo, hi = min(prev, cur), max(prev, cur)
    span = (hi - lo) / 1.0
    if span > 2 * MAX_CROSSINGS_PER_LEAF:  # the window holds more than the cap: it is full
        assert found == MAX_CROSSINGS_PER_LEAF and dropped > 0
    # reported times lie in the window (up to the rounding of numbers this large)
    tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
    assert ((times >= lo - tol) & (times <= hi + tol)).all()


def test_count_past_int64_saturates():
    found, dropped, _ = call_bounded(crossings, 0.0, 1e300, timeout=30)
    assert found == MAX_CROSSINGS_PER_LEAF and dropped == MAX_DROPPED


def test_moderate_huge_count_is_exact():
    # 1e7 loops of a 1 s clip: still far below 2**52, so the count is exact (negative control for the cap)
    found, dropped, times = crossings(0.0, 1e7)
    assert found + dropped == 10_000_000
    np.testing.assert_array_equal(times, 0.5 + np.arange(MAX_CROSSINGS_PER_LEAF))


def test_tiny_duration_overflowing_the_quotient_terminates():
    # (b - t) / d overflows to inf: the count is not representable, everything is dropped or capped
    found, dropped, times = call_bounded(crossings, 0.0, 1e10, 1e-300, 0.0, timeout=30)
    assert found <= MAX_CROSSINGS_PER_LEAF and dropped == MAX_DROPPED and np.isfinite(times).all()


@pytest.mark.parametrize("prev,cur", [(0.0, np.inf), (np.inf, 0.0), (-np.inf, np.inf), (0.0, np.nan), (np.nan, 1.0)])
def test_non_finite_playheads_fire_nothing(prev, cur):
    assert call_bounded(crossings, prev, cur, timeout=30)[:2] == (0, 0)


def test_clamped_leaves_with_huge_times_fire_once():
    assert crossings(-1e300, 1e300, loop=False)[:2] == (1, 0)
    assert crossings(1e300, -1e300, loop=False)[:2] == (1, 0)


@settings(max_examples=60, deadline=None)
@given(a=st.floats(-1e6, 1e6), span=st.floats(0.0, 50.0), d=st.floats(0.05, 3.0), m=st.floats(0.0, 1.0),
       back=st.booleans())
def test_bounded_fixups_still_match_brute_force(a, span, d, m, back):
    # the rewrite keeps the comparisons t + k*d vs the window ends as the source of truth
    b = a + span
    prev, cur = (b, a) if back else (a, b)
    found, dropped, times = crossings(prev, cur, d, m * d)
    want = brute(np.array([0]), np.array([m * d]), np.array([d]), np.array([0]), np.array([True]),
                 np.array([[prev]]), np.array([[cur]]), np.ones((1, 1)), 0.25)
    assert dropped == 0 and found == len(want)
    np.testing.assert_allclose(np.sort(times), [w[3] for w in want], rtol=0, atol=1e-9 * max(1.0, abs(a)))


def _root_delta(t0, t1, loop=True):
    n = 31
    xz = np.stack([np.zeros(n), np.linspace(0.0, 1.4, n)], 1)
    yaw = np.linspace(0.0, 0.3, n)
    tr = RootTracks([0], [n], [1 / 30], [1.0], xz, yaw)
    out = np.zeros((1, 3))
    root_deltas(tr.offset, tr.n_frames, tr.frame_time, tr.duration, tr.cycle, tr.root_xz, tr.root_yaw, tr.root_cs,
                np.array([0], np.int32), np.array([loop]), np.ones(1, np.bool_), np.array([[t0]]), np.array([[t1]]),
                np.ones((1, 1), np.float32), 1, out)
    return out[0].copy()


@pytest.mark.parametrize("t0,t1", [(0.0, 1e20), (1e20, 0.0), (0.0, 1e300), (-1e300, 1e300), (0.0, 2.0**63 * 3)])
def test_root_deltas_terminate_for_huge_steps(t0, t1):
    _root_delta(0.0, 1.0)
    for loop in (True, False):
        out = call_bounded(_root_delta, t0, t1, loop, timeout=30)
        assert out.shape == (3,)  # terminates; the values of such a step are not meaningful
