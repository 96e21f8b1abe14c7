"""find_crossings against a brute-force enumeration of marker occurrences."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from _reference import brute
from loci_ecs.events import MAX_CROSSINGS_PER_LEAF, MarkerTable, find_crossings, find_crossings_grouped, no_shifts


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


def run_grouped(marker_clip, marker_time, marker_step, duration, leaf_clip, leaf_loop, leaf_sync, prev, cur, weight,
                thr, cap=4, shift=None, prev_weight=None):
    """The grouped kernel; ``shift`` as brute's ``marker_shift`` (library order; None: no step table);
    ``prev_weight`` the weights at the last call (None: rows it has not seen, NaN)."""
    table = MarkerTable(len(duration), marker_clip, marker_time, duration, marker_step)
    rows = no_shifts() if shift is None else np.ascontiguousarray(shift[:, table.marker_id])
    if prev_weight is None:
        prev_weight = np.full(weight.shape, np.nan, np.float32)
    out = []
    while True:
        bufs = [np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap)]
        found, dropped = find_crossings_grouped(table.start, table.time, table.marker_id, table.step, rows,
                                                table.duration, leaf_clip, leaf_loop, leaf_sync, prev, cur, weight,
                                                prev_weight, thr, prev.shape[0], *bufs)
        if found <= cap:
            break
        cap = found
    assert dropped == 0
    out = sorted(zip(bufs[0][:found].tolist(), bufs[1][:found].tolist(), bufs[2][:found].tolist(),
                     bufs[3][:found].tolist()))
    return out


def _grouped_case(rng, scale):
    """A random library of 3 clips with 8 markers (60% footsteps), 5 leaves in up to two sync groups
    and 6 rows of playhead windows and weights: (n_leaves, n_markers, duration, marker_clip,
    marker_time, marker_step, leaf_clip, leaf_loop, leaf_sync, prev, cur, weight)."""
    n_clips, m, n_leaves, n = 3, 8, 5, 6
    duration = rng.uniform(0.2, 2.0, n_clips)
    marker_clip = rng.integers(0, n_clips, m)
    marker_time = rng.uniform(0, 1, m) * duration[marker_clip]
    marker_step = rng.random(m) < 0.6
    leaf_clip = rng.integers(0, n_clips, n_leaves).astype(np.int32)
    leaf_loop = rng.random(n_leaves) < 0.8
    leaf_sync = rng.integers(-1, 2, n_leaves).astype(np.int32)
    prev = rng.normal(0, 3, (n, n_leaves))
    cur = prev + rng.normal(0, scale, (n, n_leaves))
    weight = rng.random((n, n_leaves)).astype(np.float32)
    return n_leaves, m, duration, marker_clip, marker_time, marker_step, leaf_clip, leaf_loop, leaf_sync, prev, cur, weight


@settings(max_examples=120, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([0.01, 0.3, 1.0, 5.0]))
def test_grouped_footsteps_fire_from_the_leader_only_against_brute_force(seed, scale):
    rng = np.random.default_rng(seed)
    (n_leaves, m, duration, marker_clip, marker_time, marker_step, leaf_clip, leaf_loop, leaf_sync, prev, cur,
     weight) = _grouped_case(rng, scale)
    weight[0, :2] = 0.4  # a tie: the lower leaf leads
    got = run_grouped(marker_clip, marker_time, marker_step, duration, leaf_clip, leaf_loop, leaf_sync, prev, cur,
                      weight, 0.25)
    want = brute(marker_clip, marker_time, duration, leaf_clip, leaf_loop, prev, cur, weight, 0.25, leaf_sync,
                 marker_step)
    assert [g[:3] for g in got] == [w[:3] for w in want]
    np.testing.assert_allclose([g[3] for g in got], [w[3] for w in want], atol=1e-9)
    # no groups: exactly the per-leaf kernel
    none = np.full(n_leaves, -1, np.int32)
    assert run_grouped(marker_clip, marker_time, marker_step, duration, leaf_clip, leaf_loop, none, prev, cur,
                       weight, 0.25) == run_kernel(marker_clip, marker_time, duration, leaf_clip, leaf_loop, prev,
                                                   cur, weight, 0.25)


@settings(max_examples=120, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([0.01, 0.3, 1.0, 5.0]))
def test_step_tables_move_the_leaders_footsteps_against_brute_force(seed, scale):
    """The sync-group step table (loci_ecs.animtree.steps): a leader's footstep marker moves by the
    tables of its weighed partners at their summed fraction, weight-averaged; a member without a weighed partner and
    other markers do not move."""
    rng = np.random.default_rng(seed)
    (n_leaves, m, duration, marker_clip, marker_time, marker_step, leaf_clip, leaf_loop, leaf_sync, prev, cur,
     weight) = _grouped_case(rng, scale)
    weight[1, 1:] = 0.0  # a leader whose partners weigh nothing: no shift
    shift = rng.uniform(-0.5, 0.5, (n_leaves, m, n_leaves, 11)) * rng.uniform(0, 1)
    # the weights at the last call: the same, unseen (NaN), or changed (the footsteps move meanwhile)
    before = np.where(rng.random((weight.shape[0], 1)) < 0.5, weight,
                      (weight + rng.normal(0, 0.2, weight.shape)).clip(0, 1)).astype(np.float32)
    before[2] = np.nan
    before[3, 1:] = 0.0  # partners that weighed nothing: the marker was where the clip has it
    for prev_w in (None, before):
        got = run_grouped(marker_clip, marker_time, marker_step, duration, leaf_clip, leaf_loop, leaf_sync, prev,
                          cur, weight, 0.25, shift=shift, prev_weight=prev_w)
        want = brute(marker_clip, marker_time, duration, leaf_clip, leaf_loop, prev, cur, weight, 0.25, leaf_sync,
                     marker_step, shift, prev_w)
        assert [g[:3] for g in got] == [w[:3] for w in want]
        np.testing.assert_allclose([g[3] for g in got], [w[3] for w in want], atol=1e-9)


def test_a_footstep_that_moves_while_the_weights_change_fires_exactly_once():
    """A leader's footstep the step table moves back over the playhead as the partner's weight
    changes is still passed once (the window starts where the marker was at the last call's
    weights); without the last weights (the old rule: only where it is now) it was skipped."""
    mc, mt, ms = np.array([0, 1]), np.array([0.5, 0.5]), np.array([True, True])
    args = (mc, mt, ms, np.array([1.0, 1.0]), np.array([0, 1], np.int32), np.array([True, True]),
            np.array([0, 0], np.int32))
    shift = np.zeros((2, 2, 2, 2))
    shift[0, 0, 1] = (0.0, -0.3)  # leader 0's footstep: 0.5 with its partner silent, 0.2 with it all in
    prev, cur = np.full((1, 2), 0.40), np.full((1, 2), 0.42)
    was, now = np.array([[0.9, 0.1]], np.float32), np.array([[0.6, 0.4]], np.float32)
    # the footstep moved from 0.5 - 0.3 * 0.1 = 0.47 (ahead) to 0.5 - 0.3 * 0.4 = 0.38 (behind the
    # last playhead) while the playhead went 0.40 -> 0.42
    got = run_grouped(*args, prev, cur, now, 0.25, shift=shift, prev_weight=was)
    assert [(g[1], g[2]) for g in got] == [(0, 0)]
    np.testing.assert_allclose(got[0][3], 0.38, atol=1e-6)
    assert run_grouped(*args, prev, cur, now, 0.25, shift=shift, prev_weight=now) == []  # the old rule: skipped
    # and the next call (the marker ahead of nothing now) does not fire it again
    assert run_grouped(*args, cur, cur + 0.02, now, 0.25, shift=shift, prev_weight=now) == []
    # a marker that runs ahead of the playhead is not passed: 0.38 -> 0.47 while the playhead goes 0.40 -> 0.44
    assert run_grouped(*args, prev, np.full((1, 2), 0.44), was, 0.25, shift=shift, prev_weight=now) == []


def test_a_synced_pair_reports_one_footstep_and_both_other_markers():
    # two leaves of one group on clips with a footstep at 0.5 and a plain marker at 0.6
    mc, mt, ms = np.array([0, 0, 1, 1]), np.array([0.5, 0.6, 0.5, 0.6]), np.array([True, False, True, False])
    args = (mc, mt, ms, np.array([1.0, 1.0]), np.array([0, 1], np.int32), np.array([True, True]))
    prev, cur = np.zeros((1, 2)), np.full((1, 2), 0.7)
    got = run_grouped(*args, np.array([0, 0], np.int32), prev, cur, np.array([[0.45, 0.55]], np.float32), 0.25)
    assert [(g[1], g[2]) for g in got] == [(0, 1), (1, 2), (1, 3)]  # footstep from leaf 1 only
    free = run_grouped(*args, np.array([-1, -1], np.int32), prev, cur, np.array([[0.45, 0.55]], np.float32), 0.25)
    assert len(free) == 4  # negative control: ungrouped, both leaves step
    quiet = run_grouped(*args, np.array([0, 0], np.int32), prev, cur, np.array([[0.15, 0.2]], np.float32), 0.25)
    assert [(g[1], g[2]) for g in quiet] == [(1, 2)]  # group loud enough (0.35), leaves are not
    # a step table moving leaf 1's footstep by +0.3 s at the partner's fraction 0.45: out of the window
    shift = np.zeros((2, 4, 2, 2))
    shift[1, 2, 0] = (0.3 / 0.55, 0.0)  # value at u: (1 - u) * a, = 0.3 at u = 0.45
    moved = run_grouped(*args, np.array([0, 0], np.int32), prev, cur, np.array([[0.45, 0.55]], np.float32), 0.25,
                        shift=shift)
    assert [(g[1], g[2]) for g in moved] == [(0, 1), (1, 3)]  # the footstep now lies at 0.8, past 0.7
    back = shift.copy()
    back[1, 2, 0] = (-0.6 / 0.55, 0.0)  # to -0.1, i.e. 0.9 of the previous loop: out of the window too
    assert [(g[1], g[2]) for g in run_grouped(*args, np.array([0, 0], np.int32), prev, cur,
                                              np.array([[0.45, 0.55]], np.float32), 0.25, shift=back)] == [(0, 1), (1, 3)]


def test_parallel_crossings_equal_the_serial_kernel_in_order_and_fall_back_when_a_share_overflows():
    """find_crossings_parallel (row chunks, shares of the buffers packed in row order) gives the
    serial grouped kernel's exact output; buffers too small for one chunk's share make it run
    serially (same result, the true count for growing), and the dropped count adds up."""
    from loci_ecs.kernels.events import find_crossings_parallel
    from loci_ecs.threads import set_threads

    rng = np.random.default_rng(3)
    n_clips, m, n_leaves, n = 3, 9, 4, 3000
    duration = rng.uniform(0.3, 2.0, n_clips)
    marker_clip = rng.integers(0, n_clips, m)
    marker_time = rng.uniform(0, 1, m) * duration[marker_clip]
    table = MarkerTable(n_clips, marker_clip, marker_time, duration, rng.random(m) < 0.5)
    leaf_clip = rng.integers(0, n_clips, n_leaves).astype(np.int32)
    leaf_loop = rng.random(n_leaves) < 0.8
    prev = rng.normal(0, 3, (n + 5, n_leaves))
    cur = prev + rng.uniform(0, 0.05, (n + 5, n_leaves))
    cur[7, 0] = prev[7, 0] + 1e9 * duration[leaf_clip[0]]  # an absurd step: capped, dropped counted
    weight = rng.random((n + 5, n_leaves)).astype(np.float32)
    last_w = (weight + rng.normal(0, 0.1, weight.shape)).clip(0, 1).astype(np.float32)  # the last call's
    last_w[::7] = np.nan
    shifts = rng.uniform(-0.2, 0.2, (n_leaves, m, n_leaves, 5))  # step tables move the leaders' footsteps
    before = set_threads(2)
    try:
        for leaf_sync in (np.full(n_leaves, -1, np.int32), np.array([0, 0, -1, 1], np.int32)):
            for cap in (400_000, 40, 0):  # packed shares; a share overflows (serial); nothing fits
                outs = []
                for kernel in (find_crossings_grouped, find_crossings_parallel):
                    bufs = [np.full(cap, -7, np.int64), np.full(cap, -7, np.int64), np.full(cap, -7, np.int64),
                            np.full(cap, np.nan)]
                    found, dropped = kernel(table.start, table.time, table.marker_id, table.step, shifts,
                                            table.duration, leaf_clip, leaf_loop, leaf_sync, prev, cur, weight,
                                            last_w if (leaf_sync >= 0).any() else None, 0.25, n, *bufs)
                    k = min(found, cap)
                    outs.append((found, dropped, [b[:k].tolist() for b in bufs]))
                assert outs[0][0] > 10_000 and outs[0][1] > 0
                assert outs[0] == outs[1], (cap, leaf_sync)
    finally:
        set_threads(before)


def test_footsteps_alternate_per_foot_in_time_order():
    """alternate_footsteps: a footstep that repeats its foot's last is dropped, the row's footsteps
    taken in time order (a step over cycles lists them marker by marker), only for the synced
    leaves; other markers and other rows' states untouched; None leaves: every crossing's."""
    from loci_ecs.events import alternate_footsteps

    # library markers: 0 foot_down L, 1 foot_up L, 2 foot_down R, 3 clap
    kind = np.array([1, 2, 1, 0], np.int8)
    slot = np.array([0, 0, 1, -1], np.int64)
    synced = np.array([True, False])
    rows = np.array([0, 0, 0, 0, 0, 1, 1, 1], np.int64)
    leaf = np.array([0, 0, 0, 0, 0, 0, 1, 1], np.int64)
    mark = np.array([0, 0, 1, 1, 3, 0, 0, 0], np.int64)
    time = np.array([0.1, 1.1, 0.6, 1.6, 0.2, 0.5, 0.5, 0.7])  # row 0: L down, up, down, up over two cycles
    state = np.zeros((2, 2), np.int8)
    state[1, 0] = 1  # row 1's left foot is down already
    k = alternate_footsteps(rows, leaf, mark, time, 8, synced, kind, slot, state)
    got = list(zip(rows[:k].tolist(), leaf[:k].tolist(), mark[:k].tolist(), time[:k].tolist()))
    assert got == [(0, 0, 0, 0.1), (0, 0, 0, 1.1), (0, 0, 1, 0.6), (0, 0, 1, 1.6), (0, 0, 3, 0.2),
                   (1, 1, 0, 0.5), (1, 1, 0, 0.7)]  # row 1's leaf-0 repeat dropped; its leaf 1 is not synced
    assert state.tolist() == [[2, 0], [1, 0]]
    again = alternate_footsteps(np.array([0, 0]), None, np.array([1, 2]), np.array([0.3, 0.3]), 2, None, kind,
                                slot, state)
    assert again == 1 and state.tolist() == [[2, 1], [1, 0]]  # row 0's left foot is up already; right goes down
