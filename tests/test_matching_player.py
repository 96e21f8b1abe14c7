"""MatchingPlayer end to end on the procedural database: it follows desired velocities and facings,
searches about every 0.1 s, and its batched result equals one actor run alone."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.errors import LociValueError
from loci_ecs.matching import (MatchingPlayer, build_database, predict_trajectory, sync_character, sync_params,
                               trajectory_state, trajectory_update)
from loci_ecs.matching.player import ActorState
from loci_ecs.procedural import humanoid, locomotion_clips


@pytest.fixture(scope="module")
def db():
    s = humanoid()
    return build_database(locomotion_clips(s), s, scheduler="serial", tags={"idle": "idle"})


def test_walks_where_it_is_told(db):
    p = MatchingPlayer(db, 3, positions=np.zeros((3, 2)), yaws=np.zeros(3))
    p.desired_velocity[:] = [[0.0, 1.4], [0.0, 0.0], [2.5 * np.sin(0.5), 2.5 * np.cos(0.5)]]
    p.desired_yaw[:] = [0.0, 0.0, 0.5]
    searched = 0
    for _ in range(240):
        p.step(1 / 60)
        searched += p.n_searched
    xz = p.state.root_xz
    assert 4.0 < xz[0, 1] < 6.5 and abs(xz[0, 0]) < 0.6          # about 1.4 m/s straight for 4 s
    assert np.linalg.norm(xz[1]) < 0.3                            # told to stand: stays put
    assert db.frame_clip[p.frame[1]] == db.clip_names.index("idle")
    assert np.linalg.norm(xz[2]) > 6.0                            # told to run, heading 0.5 rad
    assert abs(np.arctan2(xz[2, 0], xz[2, 1]) - 0.5) < 0.25
    assert 3 * 40 * 0.8 < searched < 3 * 240 / 2                  # ~every 0.1 s, plus sharp changes
    assert np.all(np.isfinite(p.local_rotations)) and np.allclose(np.linalg.norm(p.local_rotations, axis=-1), 1, atol=1e-5)


def test_batched_equals_alone(db):
    rng = np.random.default_rng(2)
    n = 6
    vel = rng.uniform(-2, 2, (n, 2))
    yaw = rng.uniform(-np.pi, np.pi, n)
    many = MatchingPlayer(db, n)
    many.desired_velocity[:] = vel
    many.desired_yaw[:] = yaw
    alone = []
    for a in range(n):
        one = MatchingPlayer(db, 1)
        one.state.timer[:] = many.state.timer[a]
        one.desired_velocity[:] = vel[a]
        one.desired_yaw[:] = yaw[a]
        alone.append(one)
    for _ in range(90):
        many.step(1 / 60)
        for one in alone:
            one.step(1 / 60)
    for a, one in enumerate(alone):
        assert many.frame[a] == one.frame[0]
        np.testing.assert_array_equal(many.local_rotations[a], one.local_rotations[0])
        np.testing.assert_array_equal(many.state.root_xz[a], one.state.root_xz[0])


def test_switches_read_the_rates_the_shown_pose_has_then(db):
    """The per-frame sampling leaves the shown pose's rates alone and a switch fills them first
    (``shown_rates``): a player doing so plays bit for bit as one whose rates are filled after every
    frame, through switches that land while earlier offsets still decay."""
    from loci_ecs.matching import shown_rates

    rng = np.random.default_rng(8)
    n = 8
    lazy, eager = MatchingPlayer(db, n), MatchingPlayer(db, n)
    switched = 0
    every = np.ones(n, bool)
    for f in range(150):
        if f % 9 == 0:   # sharp changes, faster than the offsets settle
            vel = rng.uniform(-3, 3, (n, 2))
            yaw = rng.uniform(-np.pi, np.pi, n)
            for p in (lazy, eager):
                p.desired_velocity[:] = vel
                p.desired_yaw[:] = yaw
        lazy.step(1 / 60)
        eager.step(1 / 60)
        shown_rates(db.playback, eager.state.playhead, eager.offsets, eager._all, n, every, eager.shown)
        switched += lazy.n_switched
        np.testing.assert_array_equal(lazy.local_rotations, eager.local_rotations)
    assert switched > 3 * n and np.abs(lazy.offsets.rot_offset_vel).max() > 0.5


def test_tag_mask_keeps_actor_in_tagged_frames(db):
    p = MatchingPlayer(db, 1)
    p.tag_mask[:] = db.tag_mask("idle")
    p.desired_velocity[:] = [0.0, 3.0]
    for _ in range(60):
        p.step(1 / 60)
    assert db.frame_clip[p.frame[0]] == db.clip_names.index("idle")


def test_trajectory_prediction_matches_stepping():
    """The closed-form prediction at t equals stepping the spring in small steps (independent path)."""
    st = trajectory_state(2)
    dv = np.array([[1.0, 2.0], [-1.5, 0.3]])
    dy = np.array([1.0, -2.5])
    h = np.full(2, 0.27)
    pos = np.zeros((2, 3, 2))
    yw = np.zeros((2, 3))
    predict_trajectory(st, dv, dy, h, h, np.array([1 / 3, 2 / 3, 1.0]), pos, yw)
    for _ in range(60):
        trajectory_update(st, dv, dy, h, h, 1 / 60)
    np.testing.assert_allclose(st.position, pos[:, 2], atol=1e-9)
    np.testing.assert_allclose(st.yaw, yw[:, 2], atol=1e-9)


def test_bad_arguments(db):
    with pytest.raises(LociValueError):
        MatchingPlayer(db, 0)
    with pytest.raises(LociValueError):
        MatchingPlayer(db, 2, start_frame=10 ** 6)
    p = MatchingPlayer(db, 1)
    with pytest.raises(LociValueError):
        p.step(float("nan"))


def _sync_reference(sim_xz, sim_yaw, xz, yaw, root, p, dt):
    """Plain per-actor loop of Holden's adjust-by-velocity then clamp (independent of the kernel)."""
    xz, yaw, sim_xz = xz.copy(), yaw.copy(), sim_xz.copy()
    for a in range(len(yaw)):
        gap = sim_xz[a] - xz[a]
        g = np.linalg.norm(gap)
        adj = gap * max(g - p.dead_distance, 0) / max(g, 1e-12) * (1 - 0.5 ** (dt / (p.position_halflife + 1e-8)))
        cap = p.max_position_ratio * np.hypot(root[a, 1], root[a, 2]) * dt
        if np.linalg.norm(adj) > cap:
            adj = adj / np.linalg.norm(adj) * cap
        xz[a] += adj
        d = np.angle(np.exp(1j * (sim_yaw[a] - yaw[a])))
        d = np.sign(d) * max(abs(d) - p.dead_angle, 0)
        r = np.clip(d * (1 - 0.5 ** (dt / (p.rotation_halflife + 1e-8))), -p.max_rotation_ratio * abs(root[a, 3]) * dt,
                    p.max_rotation_ratio * abs(root[a, 3]) * dt)
        yaw[a] += r
        off = xz[a] - sim_xz[a]
        if np.linalg.norm(off) > p.max_distance:
            xz[a] = sim_xz[a] + off / np.linalg.norm(off) * p.max_distance
        dy = np.angle(np.exp(1j * (yaw[a] - sim_yaw[a])))
        if abs(dy) > p.max_angle:
            yaw[a] = sim_yaw[a] + np.sign(dy) * p.max_angle
        off = sim_xz[a] - xz[a]
        if np.linalg.norm(off) > p.sim_max_distance:
            sim_xz[a] = xz[a] + off / np.linalg.norm(off) * p.sim_max_distance
    return xz, yaw, sim_xz


@pytest.mark.parametrize("kw", [{}, {"max_distance": 0.3, "max_angle": 0.4}, {"sim_max_distance": 0.25},
                                {"dead_distance": 0.2, "dead_angle": 0.1, "max_position_ratio": 2.0}])
def test_sync_character_matches_plain_loop(kw):
    rng = np.random.default_rng(7)
    n = 40
    params = sync_params(**kw)
    traj = trajectory_state(n, rng.normal(0, 0.6, (n, 2)), rng.uniform(-np.pi, np.pi, n))
    state = ActorState(np.zeros(n), np.zeros(n, np.int32), np.zeros(n), rng.normal(0, 0.6, (n, 2)),
                       rng.uniform(-np.pi, np.pi, n), np.zeros((n, 2)), np.zeros(n))
    root = rng.normal(0, 1.5, (n, 4)).astype(np.float32)
    root[:5, 1:] = 0.0  # standing still: no adjustment at all
    want = _sync_reference(traj.position, traj.yaw, state.root_xz, state.root_yaw, root.astype(np.float64), params,
                           1 / 60)
    before = state.root_xz[:5].copy(), state.root_yaw[:5].copy()
    sync_character(traj, state, root, params, 1 / 60)
    np.testing.assert_allclose(state.root_xz, want[0], atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (state.root_yaw - want[1]))), 0, atol=1e-9)
    np.testing.assert_allclose(traj.position, want[2], atol=1e-9)
    if not kw:
        np.testing.assert_array_equal(state.root_xz[:5], before[0])
        np.testing.assert_array_equal(state.root_yaw[:5], before[1])


def _one_second_error(db, sync, seconds=6.0):
    p = MatchingPlayer(db, 1, sync=sync)
    n = int(seconds * 60)
    pred, root = np.zeros((n, 2)), np.zeros((n, 2))
    pos, yw = np.zeros((1, 1, 2)), np.zeros((1, 1))
    for i in range(n):
        p.desired_velocity[0] = (0.0, 1.4)
        p.step(1 / 60)
        predict_trajectory(p.trajectory, p.desired_velocity, p.desired_yaw, p.position_halflife,
                           p.rotation_halflife, np.array([1.0]), pos, yw)
        pred[i], root[i] = pos[0, 0], p.state.root_xz[0]
    return float(np.linalg.norm(pred[120:-60] - root[180:], axis=1).mean())


def test_character_catches_up_with_its_simulation(db):
    """A start from idle lags (no start clips): without adjustment the simulation stays ~0.85 m ahead
    for good; adjustment by velocity closes the gap, so the 1 s prediction comes true."""
    assert _one_second_error(db, sync_params()) < 0.15
    assert _one_second_error(db, sync_params(max_position_ratio=0, max_rotation_ratio=0)) > 0.5  # control


def test_tight_simulation_clamp_stalls_without_start_clips(db):
    """Why the simulation clamp is off by default: pinned within 0.2 m of a standing character, the
    query's trajectory never outweighs the pose features that keep it in idle (a fixed point)."""
    p = MatchingPlayer(db, 1, sync=sync_params(0, 0, 0, 0, sim_max_distance=0.2))
    for _ in range(180):
        p.desired_velocity[0] = (0.0, 1.4)
        p.step(1 / 60)
    assert db.frame_clip[p.frame[0]] == db.clip_names.index("idle")
    with pytest.raises(LociValueError):
        sync_params(max_distance=-1.0)
    with pytest.raises(LociValueError):
        MatchingPlayer(db, 1, sync=(0.1, 0.2))
