"""find_crossings against a brute-force enumeration of marker occurrences."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from _reference import brute
from loci_ecs.events import MAX_CROSSINGS_PER_LEAF, MarkerTable, find_crossings


def run_kernel(marker_clip, marker_time, duration, leaf_clip, leaf_loop, prev, cur, weight, thr, cap=4):
    table = MarkerTable(len(duration), marker_clip, marker_time, duration)
    bufs = [np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap)]
    args = (table.start, table.time, table.marker_id, table.duration, leaf_clip, leaf_loop, prev, cur, weight, thr,
            prev.shape[0])
    found, dropped = find_crossings(*args, *bufs)
    if found > cap:
        bufs = [np.empty(found, np.int64), np.empty(found, np.int64), np.empty(found, np.int64), np.empty(found)]
        found, dropped = find_crossings(*args, *bufs)
    assert dropped == 0
    return sorted(zip(bufs[0][:found].tolist(), bufs[1][:found].tolist(), bufs[2][:found].tolist(),
                      bufs[3][:found].tolist()))


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([0.01, 0.3, 1.0, 5.0, 40.0]))
def test_crossings_match_brute_force(seed, scale):
    rng = np.random.default_rng(seed)
    n_clips = 3
    duration = rng.uniform(0.2, 2.0, n_clips)
    m = 7
    marker_clip = rng.integers(0, n_clips, m)
    marker_time = rng.uniform(0, 1, m) * duration[marker_clip]
    marker_time[0] = 0.0  # on the seam
    marker_time[1] = duration[marker_clip[1]]  # == 0 for loops
    leaf_clip = rng.integers(0, n_clips, 4).astype(np.int32)
    leaf_loop = rng.random(4) < 0.7
    n = 6
    prev = rng.normal(0, 3, (n, 4))
    cur = prev + rng.normal(0, scale, (n, 4))
    cur[0, 0] = prev[0, 0]  # zero dt
    weight = rng.random((n, 4)).astype(np.float32)
    got = run_kernel(marker_clip, marker_time, duration, leaf_clip, leaf_loop, prev, cur, weight, 0.25)
    want = brute(marker_clip, marker_time, duration, leaf_clip, leaf_loop, prev, cur, weight, 0.25)
    assert [g[:3] for g in got] == [w[:3] for w in want]
    np.testing.assert_allclose([g[3] for g in got], [w[3] for w in want], atol=1e-9)


def test_several_loops_in_one_step_fire_each_time():
    d = np.array([1.0])
    got = run_kernel(np.array([0]), np.array([0.5]), d, np.array([0], np.int32), np.array([True]),
                     np.array([[0.0]]), np.array([[3.2]]), np.ones((1, 1), np.float32), 0.25)
    assert [g[3] for g in got] == [0.5, 1.5, 2.5]


def test_forward_then_back_fires_once_each_way_and_resting_never_refires():
    args = (np.array([0]), np.array([0.5]), np.array([1.0]), np.array([0], np.int32), np.array([True]))
    w = np.ones((1, 1), np.float32)
    assert len(run_kernel(*args, np.array([[0.4]]), np.array([[0.5]]), w, 0.25)) == 1  # lands on it: fires
    assert len(run_kernel(*args, np.array([[0.5]]), np.array([[0.6]]), w, 0.25)) == 0  # leaving: no refire
    assert len(run_kernel(*args, np.array([[0.6]]), np.array([[0.45]]), w, 0.25)) == 1  # reverse crossing
    assert len(run_kernel(*args, np.array([[0.5]]), np.array([[0.5]]), w, 0.25)) == 0  # zero dt


def test_weight_threshold_silences_faded_leaves():
    args = (np.array([0]), np.array([0.5]), np.array([1.0]), np.array([0], np.int32), np.array([True]),
            np.array([[0.0]]), np.array([[1.0]]))
    assert run_kernel(*args, np.full((1, 1), 0.2, np.float32), 0.25) == []
    assert len(run_kernel(*args, np.full((1, 1), 0.25, np.float32), 0.25)) == 1


def test_absurd_dt_is_capped_and_reported():
    table = MarkerTable(1, [0], [0.5], [1.0])
    bufs = [np.empty(1, np.int64), np.empty(1, np.int64), np.empty(1, np.int64), np.empty(1)]
    found, dropped = find_crossings(table.start, table.time, table.marker_id, table.duration, np.array([0], np.int32),
                                    np.array([True]), np.zeros((1, 1)), np.full((1, 1), 1e7), np.ones((1, 1), np.float32),
                                    0.25, 1, *bufs)
    assert found == MAX_CROSSINGS_PER_LEAF and dropped == 10_000_000 - MAX_CROSSINGS_PER_LEAF
