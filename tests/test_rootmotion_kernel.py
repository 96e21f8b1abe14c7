"""Root-motion deltas: exact over loops, frame-rate independent, reversible, blend-weighted."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from loci_ecs.rootmotion import RootTracks, integrate_root_motion, root_deltas


def arc_clip(n_frames=31, frame_time=1 / 30, speed=1.4, turn=0.0, sway=0.05):
    """A root path moving forward at ``speed`` and turning ``turn`` rad over the cycle, with lateral sway."""
    t = np.arange(n_frames) * frame_time
    dur = t[-1]
    yaw = turn * t / dur
    # integrate the heading-frame velocity (sway, speed) exactly enough with a fine sub-grid
    fine = np.linspace(0, dur, 4001)
    fy = turn * fine / dur
    vx = sway * np.cos(2 * np.pi * fine / dur) * 2 * np.pi / dur
    wx = vx * np.cos(fy) + speed * np.sin(fy)
    wz = -vx * np.sin(fy) + speed * np.cos(fy)
    px = np.concatenate([[0], np.cumsum((wx[1:] + wx[:-1]) / 2 * np.diff(fine))])
    pz = np.concatenate([[0], np.cumsum((wz[1:] + wz[:-1]) / 2 * np.diff(fine))])
    xz = np.stack([np.interp(t, fine, px), np.interp(t, fine, pz)], 1)
    return xz, yaw, dur


def tracks_for(*clips):
    xz = np.concatenate([c[0] for c in clips])
    yaw = np.concatenate([c[1] for c in clips])
    nf = np.array([len(c[1]) for c in clips])
    off = np.concatenate([[0], np.cumsum(nf)[:-1]])
    ft = np.array([c[2] / (len(c[1]) - 1) for c in clips])
    return RootTracks(off, nf, ft, np.array([c[2] for c in clips]), xz, yaw)


def simulate(tracks, leaf_clip, leaf_loop, dts, weights=None, speed=1.0):
    n_leaves = len(leaf_clip)
    time = np.zeros((1, n_leaves))
    prev = np.zeros((1, n_leaves))
    w = np.full((1, n_leaves), 1.0 / n_leaves, np.float32) if weights is None else weights
    pos = np.zeros((1, 3))
    heading = np.zeros(1)
    lin = np.zeros((1, 3), np.float32)
    yr = np.zeros(1, np.float32)
    out = np.zeros((1, 3))
    for dt in dts:
        prev[:] = time
        time += dt * speed
        root_deltas(tracks.offset, tracks.n_frames, tracks.frame_time, tracks.duration, tracks.cycle, tracks.root_xz,
                    tracks.root_yaw, tracks.root_cs, np.asarray(leaf_clip, np.int32), np.asarray(leaf_loop),
                    np.ones(len(leaf_clip), np.bool_), prev, time, w, 1, out)
        integrate_root_motion(out, dt, 1, pos, heading, lin, yr)
    return pos[0], heading[0]


def test_straight_walk_travels_n_cycles():
    clip = arc_clip(speed=1.4, turn=0.0, sway=0.0)
    tr = tracks_for(clip)
    d = tr.cycle[0, 1]
    n = 7
    steps = int(round(n * clip[2] * 60))
    pos, heading = simulate(tr, [0], [True], [clip[2] * n / steps] * steps)
    assert abs(np.hypot(pos[0], pos[2]) - n * d) <= 1e-3 * d
    assert abs(heading) < 1e-12


def test_turn_clip_turns_by_its_yaw_per_cycle():
    clip = arc_clip(turn=np.pi / 4)
    tr = tracks_for(clip)
    _, heading = simulate(tr, [0], [True], [clip[2] / 20] * 60)  # 3 cycles
    assert abs(heading - 3 * np.pi / 4) < 1e-9


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_frame_rate_independent_across_loop_seams(seed):
    rng = np.random.default_rng(seed)
    clip = arc_clip(turn=rng.uniform(-1, 1), sway=0.05)
    tr = tracks_for(clip)
    total = rng.uniform(0.1, 6.0) * clip[2]
    cuts = np.sort(rng.uniform(0, total, rng.integers(1, 40)))
    dts = np.diff(np.concatenate([[0], cuts, [total]]))
    p1, h1 = simulate(tr, [0], [True], dts)
    p2, h2 = simulate(tr, [0], [True], [total])
    np.testing.assert_allclose(p1, p2, atol=1e-9)
    assert abs(h1 - h2) < 1e-9


def test_reverse_playback_returns_to_start():
    clip = arc_clip(turn=0.7)
    tr = tracks_for(clip)
    pos, heading = simulate(tr, [0], [True], [0.05] * 40 + [-0.05] * 40)
    np.testing.assert_allclose(pos, 0, atol=1e-9)
    assert abs(heading) < 1e-9


def test_leaving_a_turn_stops_turning():
    walk = arc_clip(turn=0.0, sway=0.0)
    turn = arc_clip(turn=np.pi / 2, sway=0.0)
    tr = tracks_for(walk, turn)
    w = np.array([[0.0, 1.0]], np.float32)
    _, h_turn = simulate(tr, [0, 1], [True, True], [walk[2] / 10] * 10, weights=w)
    assert abs(h_turn - np.pi / 2) < 1e-9
    # continue from zero with the turn weight at 0: the heading no longer changes
    w0 = np.array([[1.0, 0.0]], np.float32)
    _, h_after = simulate(tr, [0, 1], [True, True], [walk[2] / 10] * 25, weights=w0)
    assert abs(h_after) < 1e-12


def test_clamped_leaf_stops_at_the_end():
    clip = arc_clip(sway=0.0)
    tr = tracks_for(clip)
    p_end, _ = simulate(tr, [0], [False], [clip[2]])
    p_more, _ = simulate(tr, [0], [False], [clip[2] / 4] * 12)
    np.testing.assert_allclose(p_end, p_more, atol=1e-12)


def test_parallel_variant_matches_serial():
    from loci_ecs.rootmotion import root_deltas_parallel

    rng = np.random.default_rng(5)
    tr = tracks_for(arc_clip(turn=0.4), arc_clip(turn=-0.9, speed=3.0))
    n = 3000
    prev = rng.uniform(-5, 5, (n, 2))
    cur = prev + rng.normal(0, 1.5, (n, 2))
    w = rng.dirichlet([1, 1], n).astype(np.float32)
    args = (tr.offset, tr.n_frames, tr.frame_time, tr.duration, tr.cycle, tr.root_xz, tr.root_yaw, tr.root_cs,
            np.array([0, 1], np.int32), np.array([True, False]), np.ones(2, np.bool_), prev, cur, w, n)
    a = root_deltas(*args, np.zeros((n, 3)))
    b = root_deltas_parallel(*args, np.zeros((n, 3)))
    np.testing.assert_array_equal(a, b)
    from loci_ecs.rootmotion import integrate_root_motion_parallel

    outs = []
    for kernel in (integrate_root_motion, integrate_root_motion_parallel):
        rng = np.random.default_rng(6)  # the same start for both
        pos, head = rng.normal(size=(n, 3)), rng.uniform(-3, 3, n)
        lin, yr = np.zeros((n, 3), np.float32), np.zeros(n, np.float32)
        kernel(a, 1 / 60, n, pos, head, lin, yr)
        outs.append((pos, head, lin, yr))
    for x, y in zip(*outs):
        np.testing.assert_array_equal(x, y)


@settings(max_examples=60, deadline=None)
@given(turn=st.floats(-40.0, 40.0), t0=st.floats(0.0, 1.0), span=st.floats(0.0, 1.0))
def test_the_tabled_heading_turn_matches_cos_and_sin(turn, t0, span):
    """The kernels turn deltas by the heading from tabled cos / sin and a polynomial of the step
    fraction (``_cos_sin_at``); heading steps from 0 to 1.3 rad per frame (over SMALL_TURN: the
    cos / sin fallback) give what R(-yaw(t0)) computed with numpy's cos and sin gives."""
    xz, yaw, dur = arc_clip(turn=turn)
    tr = tracks_for((xz, yaw, dur))
    a = t0 * dur
    b = min(a + span * dur, dur)
    out = np.zeros((1, 3))
    root_deltas(tr.offset, tr.n_frames, tr.frame_time, tr.duration, tr.cycle, tr.root_xz, tr.root_yaw, tr.root_cs,
                np.array([0], np.int32), np.array([False]), np.ones(1, np.bool_), np.array([[a]]), np.array([[b]]),
                np.ones((1, 1), np.float32), 1, out)
    t = np.arange(len(yaw)) * tr.frame_time[0]
    x0, z0, y0 = np.interp(a, t, xz[:, 0]), np.interp(a, t, xz[:, 1]), np.interp(a, t, yaw)
    x1, z1, y1 = np.interp(b, t, xz[:, 0]), np.interp(b, t, xz[:, 1]), np.interp(b, t, yaw)
    dx, dz = x1 - x0, z1 - z0
    want = (dx * np.cos(y0) - dz * np.sin(y0), dx * np.sin(y0) + dz * np.cos(y0), y1 - y0)
    np.testing.assert_allclose(out[0], want, rtol=0, atol=1e-10)
