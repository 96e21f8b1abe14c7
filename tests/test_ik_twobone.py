"""Two-bone reach (loci_ecs.ik.twobone through the frame kernel) checked with the numpy FK
(loci_ecs.fk, independent of the kernel's own FK) and scipy Rotation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.fk import local_to_model
from loci_ecs.ik import IKPose, build_rig, new_inputs, new_state, solve_ik
from loci_ecs.procedural import humanoid, make_cycle
from loci_ecs.terrain import FlatTerrain

SKEL = humanoid()
ARMS = [("LeftArm", "LeftForeArm", "LeftHand"), ("RightArm", "RightForeArm", "RightHand")]
RIG = build_rig(SKEL, reach=ARMS, hinges=[(0.0, -1.0, 0.0), (0.0, 1.0, 0.0)], soft=0.97)
IDX = [[SKEL.index(b) for b in arm] for arm in ARMS]


def _poses(n, rng):
    clip = make_cycle("walk", SKEL)
    k = rng.integers(0, clip.n_frames, n)
    rot = clip.rotations[k].astype(np.float32)
    root = clip.root_positions[k].astype(np.float32)
    root[:, [0, 2]] = 0.0
    world = np.zeros((n, 3), np.float32)
    world[:, [0, 2]] = rng.uniform(-5, 5, (n, 2))
    yaw = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
    return rot, root, world, yaw


def _world(rot, root, world, yaw):
    """World joint positions by the numpy FK plus the actor transform (scipy)."""
    yq = Rotation.from_rotvec(np.outer(yaw, [0.0, 1.0, 0.0]))
    r0 = (yq * Rotation.from_quat(rot[:, 0].astype(np.float64))).as_quat()
    lr = rot.astype(np.float64).copy()
    lr[:, 0] = r0
    rp = yq.apply(root.astype(np.float64)) + world
    return local_to_model(SKEL, lr, None, rp)


def _solve(rot, root, world, yaw, targets, weight=1.0, poles=None):
    n = rot.shape[0]
    inputs = new_inputs(RIG, n)
    inputs.reach_target[:] = targets
    inputs.reach_weight[:] = weight
    if poles is not None:
        inputs.reach_pole[:] = poles
    out = rot.copy()
    solve_ik(RIG, FlatTerrain(), IKPose(out, root.copy(), world, yaw), inputs, new_state(RIG, n), 1 / 60)
    return out


def _lengths(c):
    return np.linalg.norm(SKEL.rest_offsets[IDX[c][1]]), np.linalg.norm(SKEL.rest_offsets[IDX[c][2]])


def test_reachable_targets_are_met_within_1mm():
    rng = np.random.default_rng(10)
    n = 200
    rot, root, world, yaw = _poses(n, rng)
    _, pos = _world(rot, root, world, yaw)
    targets = np.empty((n, 2, 3), np.float32)
    for c in range(2):
        l1, l2 = _lengths(c)
        d = rng.uniform(abs(l1 - l2) + 0.02, 0.97 * (l1 + l2), n)
        v = rng.normal(size=(n, 3))
        targets[:, c] = pos[:, IDX[c][0]] + v / np.linalg.norm(v, axis=1, keepdims=True) * d[:, None]
    out = _solve(rot, root, world, yaw, targets)
    _, pos2 = _world(out, root, world, yaw)
    for c in range(2):
        err = np.linalg.norm(pos2[:, IDX[c][2]] - targets[:, c], axis=1)
        assert err.max() < 1e-3, err.max()
        # the chain keeps its lengths and the shoulder does not move
        np.testing.assert_allclose(pos2[:, IDX[c][0]], pos[:, IDX[c][0]], atol=1e-5)
    # the untouched bones keep their local rotations exactly
    others = [j for j in range(SKEL.n_bones) if j not in IDX[0][:2] + IDX[1][:2]]  # the hands keep theirs
    np.testing.assert_array_equal(out[:, others], rot[:, others])


def test_elbow_turns_about_its_hinge_only():
    rng = np.random.default_rng(11)
    n = 100
    rot, root, world, yaw = _poses(n, rng)
    _, pos = _world(rot, root, world, yaw)
    l1, l2 = _lengths(0)
    v = rng.normal(size=(n, 3))
    tg = pos[:, IDX[0][0]] + v / np.linalg.norm(v, axis=1, keepdims=True) * rng.uniform(0.1, 0.28, n)[:, None]
    targets = np.stack([tg, pos[:, IDX[1][2]]], 1).astype(np.float32)
    out = _solve(rot, root, world, yaw, targets)
    # the forearm's change of local rotation is a rotation about the animated hinge axis
    j = IDX[0][1]
    before = Rotation.from_quat(rot[:, j].astype(np.float64))
    after = Rotation.from_quat(out[:, j].astype(np.float64))
    delta = (after * before.inv()).as_rotvec()  # in the upper arm's frame
    wr, wp = _world(rot, root, world, yaw)
    up = Rotation.from_quat(wr[:, IDX[0][0]])
    hinge = up.inv().apply(np.cross(wp[:, IDX[0][1]] - wp[:, IDX[0][0]], wp[:, IDX[0][2]] - wp[:, IDX[0][1]]))
    hinge /= np.linalg.norm(hinge, axis=1, keepdims=True)
    big = np.linalg.norm(delta, axis=1) > 1e-3
    off_axis = np.linalg.norm(np.cross(delta[big], hinge[big]), axis=1) / np.linalg.norm(delta[big], axis=1)
    assert off_axis.max() < 1e-3


def test_unreachable_gives_straight_limb_pointing_at_target():
    rng = np.random.default_rng(12)
    n = 50
    rot, root, world, yaw = _poses(n, rng)
    _, pos = _world(rot, root, world, yaw)
    v = rng.normal(size=(n, 2, 3))
    v /= np.linalg.norm(v, axis=2, keepdims=True)
    shoulders = pos[:, [IDX[0][0], IDX[1][0]]]
    targets = (shoulders + v * np.array([3.0, 100.0])[None, :, None]).astype(np.float32)
    out = _solve(rot, root, world, yaw, targets)
    assert np.all(np.isfinite(out))
    _, p = _world(out, root, world, yaw)
    for c in range(2):
        a, b, e = (p[:, IDX[c][k]] for k in range(3))
        u1 = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
        u2 = (e - b) / np.linalg.norm(e - b, axis=1, keepdims=True)
        bend = np.degrees(np.arccos(np.clip(np.sum(u1 * u2, 1), -1, 1)))
        assert bend.max() < 0.5, bend.max()
        to_t = (targets[:, c] - a) / np.linalg.norm(targets[:, c] - a, axis=1, keepdims=True)
        aim = np.degrees(np.arccos(np.clip(np.sum((e - a) / np.linalg.norm(e - a, axis=1, keepdims=True) * to_t, 1), -1, 1)))
        assert aim.max() < 0.05, aim.max()


def test_degenerate_targets_stay_finite():
    rng = np.random.default_rng(13)
    rot, root, world, yaw = _poses(4, rng)
    _, pos = _world(rot, root, world, yaw)
    targets = np.stack([pos[:, IDX[0][0]], pos[:, IDX[1][1]]], 1).astype(np.float32)  # at the shoulder, at the elbow
    out = _solve(rot, root, world, yaw, targets)
    assert np.all(np.isfinite(out))
    assert np.allclose(np.linalg.norm(out, axis=2), 1.0, atol=1e-5)


def test_weight_zero_is_identity_and_is_a_real_control():
    rng = np.random.default_rng(14)
    rot, root, world, yaw = _poses(20, rng)
    _, pos = _world(rot, root, world, yaw)
    targets = (pos[:, [IDX[0][0], IDX[1][0]]] + [0.0, -0.2, 0.3]).astype(np.float32)
    out = _solve(rot, root, world, yaw, targets, weight=0.0)
    np.testing.assert_array_equal(out, rot)
    _, p = _world(out, root, world, yaw)
    assert np.linalg.norm(p[:, IDX[0][2]] - targets[:, 0], axis=1).min() > 0.01  # not met: the check can fail


def test_pole_vector_picks_the_bend_side():
    rng = np.random.default_rng(15)
    n = 60
    rot, root, world, yaw = _poses(n, rng)
    _, pos = _world(rot, root, world, yaw)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    tg = pos[:, IDX[0][0]] + v * 0.2
    targets = np.stack([tg, pos[:, IDX[1][2]]], 1).astype(np.float32)
    pole = rng.normal(size=(n, 3))
    poles = np.stack([pole, np.zeros_like(pole)], 1).astype(np.float32)
    out = _solve(rot, root, world, yaw, targets, poles=poles)
    _, p = _world(out, root, world, yaw)
    a, b = p[:, IDX[0][0]], p[:, IDX[0][1]]
    d = (tg - a) / np.linalg.norm(tg - a, axis=1, keepdims=True)
    side = b - a - np.sum((b - a) * d, 1, keepdims=True) * d
    pole_perp = pole - np.sum(pole * d, 1, keepdims=True) * d
    cosang = np.sum(side * pole_perp, 1) / np.linalg.norm(side, axis=1) / np.linalg.norm(pole_perp, axis=1)
    assert cosang.min() > 0.9999
    assert np.linalg.norm(p[:, IDX[0][2]] - tg, axis=1).max() < 1e-3


def test_batched_equals_one_actor_at_a_time():
    rng = np.random.default_rng(16)
    n = 8
    rot, root, world, yaw = _poses(n, rng)
    targets = rng.normal(0.0, 0.5, (n, 2, 3)).astype(np.float32) + world[:, None] + [0.0, 1.3, 0.0]
    batch = _solve(rot, root, world, yaw, targets)
    for i in range(n):
        one = _solve(rot[i : i + 1], root[i : i + 1], world[i : i + 1], yaw[i : i + 1], targets[i : i + 1])
        np.testing.assert_array_equal(one[0], batch[i])


def test_shape_errors():
    rot, root, world, yaw = _poses(3, np.random.default_rng(0))
    inputs = new_inputs(RIG, 2)
    with pytest.raises(ValueError, match="contact|plant_weight|look|reach"):
        solve_ik(RIG, FlatTerrain(), IKPose(rot, root, world, yaw), inputs, new_state(RIG, 3), 1 / 60)
    with pytest.raises(ValueError):
        build_rig(SKEL, reach=[("LeftArm", "LeftHand", "LeftForeArm")])
