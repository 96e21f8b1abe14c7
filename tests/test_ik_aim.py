"""Look-at over Spine2 / Neck / Head (loci_ecs.ik.aim through the frame kernel), measured with
the numpy FK and scipy Rotation."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from loci_ecs.fk import local_to_model
from loci_ecs.ik import IKPose, build_rig, new_inputs, new_state, solve_ik
from loci_ecs.procedural import humanoid, make_cycle
from loci_ecs.terrain import FlatTerrain

SKEL = humanoid()
EYE = np.array([0.0, 0.09, 0.09])
LIMIT = math.radians(60.0)
CHAIN = [("Spine2", 0.2), ("Neck", 0.3), ("Head", 0.5)]
RIG = build_rig(SKEL, aim=CHAIN, aim_eye=EYE, aim_limit=LIMIT)
HEAD = SKEL.index("Head")


def _poses(n, rng):
    clip = make_cycle("idle", SKEL)
    k = rng.integers(0, clip.n_frames, n)
    rot = clip.rotations[k].astype(np.float32)
    root = clip.root_positions[k].astype(np.float32)
    return rot, root, np.zeros((n, 3), np.float32), np.zeros(n, np.float32)


def _head(rot, root):
    wr, wp = local_to_model(SKEL, rot.astype(np.float64), None, root.astype(np.float64))
    r = Rotation.from_quat(wr[:, HEAD])
    return wp[:, HEAD] + r.apply(EYE), r.apply([0.0, 0.0, 1.0])


def _solve(rot, root, world, yaw, target, weight=1.0):
    n = rot.shape[0]
    inputs = new_inputs(RIG, n)
    inputs.look_target[:] = target
    inputs.look_weight[:] = weight
    out = rot.copy()
    solve_ik(RIG, FlatTerrain(), IKPose(out, root.copy(), world, yaw), inputs, new_state(RIG, n), 1 / 60)
    return out


def _angle(u, v):
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, -1))


def test_targets_inside_the_cone_are_looked_at():
    rng = np.random.default_rng(20)
    n = 200
    rot, root, world, yaw = _poses(n, rng)
    eye, fwd = _head(rot, root)
    # targets 1-5 m away within 50 degrees of the animated forward
    axis = rng.normal(size=(n, 3))
    axis -= np.sum(axis * fwd, 1, keepdims=True) * fwd
    ang = rng.uniform(0.0, math.radians(50.0), n)
    dirs = Rotation.from_rotvec(axis / np.linalg.norm(axis, axis=1, keepdims=True) * ang[:, None]).apply(fwd)
    target = (eye + dirs * rng.uniform(1.0, 5.0, n)[:, None]).astype(np.float32)
    out = _solve(rot, root, world, yaw, target)
    eye2, fwd2 = _head(out, root)
    err = np.degrees(_angle(fwd2, target - eye2))
    assert err.max() < 0.5, err.max()  # two passes; the eye offset leaves a little parallax
    # every joint of the chain took part, in the order of its weight
    turn = {b: np.degrees(_angle(Rotation.from_quat(out[:, SKEL.index(b)]).apply([0, 0, 1]),
                                 Rotation.from_quat(rot[:, SKEL.index(b)]).apply([0, 0, 1]))) for b, _ in CHAIN}
    big = ang > math.radians(20.0)
    assert np.all(turn["Spine2"][big] > 1.0) and np.all(turn["Neck"][big] > turn["Spine2"][big])


def test_cone_limits_the_turn_and_weight_scales_it():
    rng = np.random.default_rng(21)
    n = 100
    rot, root, world, yaw = _poses(n, rng)
    eye, fwd = _head(rot, root)
    side = np.cross(fwd, [0.0, 1.0, 0.0])
    behind_side = (eye + (-0.3 * fwd + side) * 3.0).astype(np.float32)  # about 107 degrees off
    out = _solve(rot, root, world, yaw, behind_side)
    _, fwd2 = _head(out, root)
    np.testing.assert_allclose(np.degrees(_angle(fwd, fwd2)), math.degrees(LIMIT), atol=0.3)
    half = _solve(rot, root, world, yaw, behind_side, weight=0.5)
    _, fwd3 = _head(half, root)
    np.testing.assert_allclose(np.degrees(_angle(fwd, fwd3)), 0.5 * math.degrees(LIMIT), atol=0.3)


def test_straight_behind_turns_about_up_and_stays_finite():
    rng = np.random.default_rng(22)
    rot, root, world, yaw = _poses(10, rng)
    eye, fwd = _head(rot, root)
    out = _solve(rot, root, world, yaw, (eye - fwd * 2.0).astype(np.float32))
    assert np.all(np.isfinite(out))
    _, fwd2 = _head(out, root)
    assert np.allclose(np.degrees(_angle(fwd, fwd2)), math.degrees(LIMIT), atol=0.5)


def test_weight_zero_changes_nothing():
    rng = np.random.default_rng(23)
    rot, root, world, yaw = _poses(10, rng)
    out = _solve(rot, root, world, yaw, np.full((10, 3), 5.0, np.float32), weight=0.0)
    np.testing.assert_array_equal(out, rot)
    eye, fwd = _head(out, root)
    assert np.degrees(_angle(fwd, 5.0 - eye)).min() > 5.0  # the negative control: not looking at it
