"""The blocked IK kernel (loci_ecs/ik/fast.py) against the per-actor reference kernel.

Random walking crowds (phases, headings, places, look-at targets and weights, plant weights
off / partial / on, a few arms reaching) on flat ground, hills, stairs and a slope; each frame
both kernels start from the same state (the reference's), and the solved poses go through the
numpy local-to-model into world joints. A crowd size that is no multiple of the lane count
exercises the short last block. Also the lane maths' polynomials against ``math``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from loci_ecs.fk import local_to_model
from loci_ecs.ik import IKPose, IKState, humanoid_rig, new_inputs, new_state, solve_ik
from loci_ecs.ik import _lane
from loci_ecs.ik.fast import LANES
from loci_ecs.math import quat_rotate
from loci_ecs.procedural import cycle_info, humanoid, make_cycle
from loci_ecs.terrain import FlatTerrain, hills, slope, stairs

SKEL = humanoid()
RIG = humanoid_rig(SKEL)
FPS = 60.0
TERRAINS = {
    "flat": FlatTerrain,
    "hills": lambda: hills(size=60.0, origin=(-30.0, -30.0), resolution=0.25),
    "stairs": lambda: stairs(0.15, 0.3, origin=(-30.0, -30.0)),
    "slope": lambda: slope(math.radians(12.0), size=60.0, origin=(-30.0, -30.0)),
}


def _world_joints(rot, root, world_pos, world_yaw):
    """(n, B, 3) world joint positions of a solved bank (float64)."""
    _r, pos = local_to_model(SKEL, rot.astype(np.float64), None, root.astype(np.float64))
    h = 0.5 * world_yaw.astype(np.float64)
    yaw = np.stack([np.zeros_like(h), np.sin(h), np.zeros_like(h), np.cos(h)], axis=1)
    n, b = pos.shape[:2]
    out = quat_rotate(np.repeat(yaw, b, axis=0), pos.reshape(-1, 3)).reshape(n, b, 3)
    return out + world_pos.astype(np.float64)[:, None, :]


def _crowd(terrain_name, n, rng):
    terrain = TERRAINS[terrain_name]()
    clip = make_cycle("walk", SKEL, frame_rate=FPS)
    info = cycle_info("walk", SKEL, frame_rate=FPS)
    k = clip.n_frames - 1
    t = np.arange(k) * clip.frame_time
    contact = np.zeros((k, 2), bool)
    for f, bone in enumerate(("LeftFoot", "RightFoot")):
        down, up = info.step_times[bone]
        contact[:, f] = ((t >= down) & (t < up)) if down < up else ((t >= down) | (t < up))
    spots = rng.uniform(-20.0, 20.0, (n, 2))
    world_pos = np.zeros((n, 3), np.float32)
    world_pos[:, 0], world_pos[:, 2] = spots[:, 0], spots[:, 1]
    world_pos[:, 1] = terrain.height(spots)
    world_yaw = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
    inputs = new_inputs(RIG, n)
    inputs.look_target[:] = world_pos + rng.normal(0.0, 2.0, (n, 3)).astype(np.float32) + [0.0, 1.6, 0.0]
    inputs.look_weight[:] = rng.choice([0.0, 0.4, 1.0, 1.0, 1.0], n)
    inputs.plant_weight[:] = rng.choice([0.0, 0.5, 1.0, 1.0, 1.0, 1.0], n)
    return terrain, clip, contact, rng.integers(0, k, n), world_pos, world_yaw, inputs


@pytest.mark.parametrize("terrain_name", sorted(TERRAINS))
def test_blocked_kernel_matches_the_reference(terrain_name):
    rng = np.random.default_rng(11)
    n = 5 * LANES + 3  # a short last block
    terrain, clip, contact, phase, world_pos, world_yaw, inputs = _crowd(terrain_name, n, rng)
    k = clip.n_frames - 1
    state = new_state(RIG, n)
    reaching = rng.random(n) < 0.15
    checked_reach = 0
    for frame in range(30):
        i = (phase + frame) % k
        rot = clip.rotations[i].astype(np.float32)
        root = clip.root_positions[i].astype(np.float32)
        root[:, [0, 2]] = 0.0
        inputs.contact[:] = contact[i]
        # reach targets near each reaching actor's shoulder (well inside the arm)
        shoulder = _world_joints(rot, root, world_pos, world_yaw)[:, SKEL.index("LeftArm")]
        inputs.reach_weight[:] = 0.0
        inputs.reach_weight[reaching, 0] = 1.0
        inputs.reach_target[:, 0] = shoulder + rng.normal(0.0, 1.0, (n, 3)) * [0.15, 0.1, 0.15] + [0.0, -0.25, 0.2]
        ref_rot, ref_root = rot.copy(), root.copy()
        ref_state = IKState(*[x.copy() for x in state])
        solve_ik(RIG, terrain, IKPose(ref_rot, ref_root, world_pos, world_yaw), inputs, ref_state, 1.0 / FPS,
                 reference=True)
        solve_ik(RIG, terrain, IKPose(rot, root, world_pos, world_yaw), inputs, state, 1.0 / FPS)
        # the per-actor parts (planting, pelvis drop) run the same scalar code on the same inputs
        # (compiled apart: the fused multiply-adds may round differently)
        for name, a, b in zip(IKState._fields, state, ref_state):
            np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(root, ref_root, rtol=0.0, atol=1e-6)
        got = _world_joints(rot, root, world_pos, world_yaw)
        want = _world_joints(ref_rot, ref_root, world_pos, world_yaw)
        err = float(np.abs(got - want).max())
        assert err < 1e-4, f"frame {frame}: joints differ by {err} m"
        assert np.all(np.abs(np.linalg.norm(rot, axis=2) - 1.0) < 1e-5)
        # reach targets the arm can get to without the soft limit are met
        hand = got[:, SKEL.index("LeftHand")]
        arm = RIG.chain_length[RIG.n_feet] * RIG.chain_soft[RIG.n_feet]
        shoulder_new = got[:, SKEL.index("LeftArm")]
        inside = reaching & (np.linalg.norm(inputs.reach_target[:, 0] - shoulder_new, axis=1) < 0.95 * arm)
        checked_reach += int(inside.sum())
        miss = np.linalg.norm(hand[inside] - inputs.reach_target[inside, 0], axis=1)
        assert miss.size == 0 or float(miss.max()) < 1e-3
        state = ref_state
    assert checked_reach > 20


def test_blocked_kernel_ignores_how_actors_fall_into_blocks():
    """The same actor gives the same pose whether it sits in lane 0 or lane 13, in a full or a
    short block (the lanes do not mix)."""
    rng = np.random.default_rng(5)
    n = 2 * LANES + 5
    terrain, clip, contact, phase, world_pos, world_yaw, inputs = _crowd("hills", n, rng)
    perm = rng.permutation(n)
    i = phase % (clip.n_frames - 1)
    rot = clip.rotations[i].astype(np.float32)
    root = clip.root_positions[i].astype(np.float32)
    inputs.contact[:] = contact[i]
    a = (rot.copy(), root.copy())
    solve_ik(RIG, terrain, IKPose(a[0], a[1], world_pos, world_yaw), inputs, new_state(RIG, n), 1.0 / FPS)
    inputs_p = type(inputs)(*[x[perm].copy() for x in inputs])
    b = (rot[perm].copy(), root[perm].copy())
    solve_ik(RIG, terrain, IKPose(b[0], b[1], world_pos[perm].copy(), world_yaw[perm].copy()), inputs_p,
             new_state(RIG, n), 1.0 / FPS)
    np.testing.assert_array_equal(b[0], a[0][perm])


def test_lane_polynomials_match_math():
    rng = np.random.default_rng(2)
    for y, x in zip(rng.uniform(0.0, 3.0, 2000), rng.normal(0.0, 2.0, 2000)):
        assert abs(_lane.atan2_pos(y, x) - math.atan2(y, x)) < 1e-7
    for y, x in [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (0.0, 0.0), (1e-9, 1.0), (1e-9, -1.0)]:
        assert abs(_lane.atan2_pos(y, x) - math.atan2(y, x)) < 1e-7
    for v in np.linspace(-math.pi / 2, math.pi / 2, 1001):
        assert abs(_lane.sin_poly(v) - math.sin(v)) < 1e-9
        assert abs(_lane.cos_poly(v) - math.cos(v)) < 1e-9
    for v in np.linspace(-20.0, 0.0, 1001):
        assert abs(_lane.exp_neg(v) / math.exp(v) - 1.0) < 1e-6
    assert _lane.exp_neg(-1e9) < 3e-9
