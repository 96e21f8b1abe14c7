"""MatchingPlayer end to end on the procedural database: it follows desired velocities and facings,
searches about every 0.1 s, and its batched result equals one actor run alone."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.errors import LociValueError
from loci_ecs.matching import MatchingPlayer, build_database, predict_trajectory, trajectory_state, trajectory_update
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
