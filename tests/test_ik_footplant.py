"""Foot planting on procedural walks (flat with skate, hills, slope, stairs) and on a real ACCAD
walk, driven by a pure-core loop (tests/_ik_drive.py), measured with the numpy FK.

Measures (module docstring of loci_ecs.ik.footplant for what the solver does):
* drift: per contact window, the horizontal path length of the foot's lowest sole point;
* gap: the lowest sole point's height above the terrain minus its flat-ground value;
* pops: per joint, the largest per-frame displacement with IK over that without IK.
"""

from __future__ import annotations

import numpy as np
import pytest

from _ik_drive import contact_windows, cycle_frames, drive, max_step, one_tread, sole_gap, sole_world, support_drift
from loci_ecs.ik import IKPose, build_rig, humanoid_rig, new_inputs, new_state, solve_ik
from loci_ecs.ik.footplant import EDGE_RAMP
from loci_ecs.procedural import cycle_info, humanoid, make_cycle
from loci_ecs.skeleton import Skeleton
from loci_ecs.terrain import FlatTerrain, hills, slope, stairs

SKEL = humanoid()
RIG = humanoid_rig(SKEL)
HOLD = humanoid_rig(SKEL, lock_drop=1.0)  # locks hold at any pelvis drop (up to max_drop)
REST = 0.021  # the sole points (Toe joint height) sit this high above the sole on flat ground
FPS = 60
DT = 1.0 / FPS
CLIP = make_cycle("walk", SKEL, frame_rate=FPS)
INFO = cycle_info("walk", SKEL, frame_rate=FPS)


def _runs(terrain, speed_factor=1.0, frames=300, rig=RIG):
    rot, root, contact = cycle_frames(CLIP, INFO, frames, DT, speed_factor)
    return (drive(SKEL, rig, terrain, rot, root, contact, DT, ik=False),
            drive(SKEL, rig, terrain, rot, root, contact, DT, ik=True))


def test_locked_feet_do_not_skate_on_flat_ground():
    # the root outruns the clip: the animated feet skate 0.2 m per contact, and holding them
    # needs the pelvis lower (the default rig lets go instead: the next test)
    base, ik = _runs(FlatTerrain(), speed_factor=1.25, rig=HOLD)
    for f in range(2):
        d0 = support_drift(base, RIG, FlatTerrain(), f)
        d1 = support_drift(ik, RIG, FlatTerrain(), f)
        assert min(d0) > 0.05, d0  # the baseline really skates (the check can fail)
        assert max(d1) <= 1e-3, d1
        gap = sole_gap(ik, RIG, FlatTerrain(), f, REST)
        assert np.abs(gap[ik.contact[:, f]]).max() <= 5e-3
        assert gap.min() >= -5e-3
    ratio = max_step(ik) / max_step(base)
    assert ratio.max() <= 1.5, (ratio.max(), SKEL.names[int(np.argmax(ratio))])
    assert np.all(np.isfinite(ik.positions))


def test_a_trailing_lock_is_let_go_before_it_pulls_the_pelvis_down():
    # the same outrun with the default rig: a lock whose hold needs the pelvis more than
    # lock_drop (3 cm) below the animated foot's own need lets go for the rest of its contact
    _base, hold = _runs(FlatTerrain(), speed_factor=1.25, rig=HOLD)
    base, ik = _runs(FlatTerrain(), speed_factor=1.25)
    own = drive(SKEL, RIG, FlatTerrain(), *cycle_frames(CLIP, INFO, 300, DT, 1.25)[:2],
                np.zeros((300, 2), bool), DT).drop  # no contacts: the animation's own need
    assert hold.drop.max() > 0.1  # holding costs a crouch (the check can fail)
    assert ik.drop.max() <= own.max() + 0.03 + 0.6 * DT, (ik.drop.max(), own.max())
    for f in range(2):
        assert max(support_drift(ik, RIG, FlatTerrain(), f)) > 0.05  # it did let go
        gap = sole_gap(ik, RIG, FlatTerrain(), f, REST)
        assert np.abs(gap[ik.contact[:, f]]).max() <= 5e-3  # still on the ground
    assert (max_step(ik) / max_step(base)).max() <= 1.5  # the let-go blends, no pop
    assert np.all(np.isfinite(ik.positions))


@pytest.mark.parametrize("terrain", [hills(amplitude=0.25, wavelength=5.0, seed=1), slope(np.radians(10.0))],
                         ids=["hills", "slope"])
def test_smooth_terrain_contact_and_penetration(terrain):
    base, ik = _runs(terrain)
    for f in range(2):
        assert max(support_drift(ik, RIG, terrain, f)) <= 1e-3
        gap = sole_gap(ik, RIG, terrain, f, REST)
        assert np.abs(gap[ik.contact[:, f]]).max() <= 5e-3
        assert gap.min() >= -5e-3
        assert sole_gap(base, RIG, terrain, f, REST).min() < -0.03  # without IK the feet sink in
    assert np.all(np.isfinite(ik.positions))


def test_slope_has_no_pops():
    terrain = slope(np.radians(10.0))
    base, ik = _runs(terrain)
    assert (max_step(ik) / max_step(base)).max() <= 1.5


def test_stairs_contact_and_penetration():
    terrain = stairs(0.15, 0.35, origin=(0.0, 1.0))
    base, ik = _runs(terrain)
    for f in range(2):
        gap = sole_gap(ik, RIG, terrain, f, REST)
        assert gap.min() >= -5e-3  # never into a tread, at any frame
        assert sole_gap(base, RIG, terrain, f, REST).min() < -0.1
        # contact height where heel, ball and toes stand on one tread (a foot landing across an
        # edge toe-up cannot put its heel down without the toes entering the step above)
        flat = one_tread(ik, RIG, terrain, f, EDGE_RAMP)
        sel = ik.contact[:, f] & flat
        assert sel.sum() > 50
        assert np.abs(gap[sel]).max() <= 5e-3
        # skate: windows whose whole contact is on one tread
        drift = support_drift(ik, RIG, terrain, f)
        windows = [w for w in contact_windows(ik.contact[:, f]) if w[1] - w[0] >= 2]
        clean = [d for d, (s, e) in zip(drift, windows) if flat[s:e].all()]
        assert clean and max(clean) <= 1e-3
    assert np.all(np.isfinite(ik.positions))


def test_out_of_reach_feet_give_straight_legs_and_no_nan():
    # a deep pit under the actor and no pelvis drop allowed: the legs cannot reach the ground
    rig = humanoid_rig(SKEL, max_drop=0.0)
    rot, root, contact = cycle_frames(CLIP, INFO, 60, DT)
    terrain = FlatTerrain(-1.0)
    n = rot.shape[0]
    lr = rot.astype(np.float32)
    rp = root.astype(np.float32)
    inputs = new_inputs(rig, n)
    inputs.contact[:] = contact
    wp = np.zeros((n, 3), np.float32)  # base stays at 0: the terrain is a metre below
    solve_ik(rig, terrain, IKPose(lr, rp, wp, np.zeros(n, np.float32)), inputs, new_state(rig, n), DT)
    assert np.all(np.isfinite(lr))
    from loci_ecs.fk import local_to_model

    _, pos = local_to_model(SKEL, lr.astype(np.float64), None, rp.astype(np.float64))
    for f, side in enumerate(("Left", "Right")):
        # feet in contact reach for the pit floor at once; swing feet change height at most
        # swing_rate m/s, so they go straight only once they have come down to it
        down = contact[:, f]
        a, b, c = (pos[down, SKEL.index(side + s)] for s in ("UpLeg", "Leg", "Foot"))
        u1 = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
        u2 = (c - b) / np.linalg.norm(c - b, axis=1, keepdims=True)
        assert np.degrees(np.arccos(np.clip(np.sum(u1 * u2, 1), -1, 1))).max() < 2.0
        assert np.all(c[:, 1] > -0.2)  # reaching down, but nowhere near the pit floor


def test_batched_equals_per_actor():
    rot, root, contact = cycle_frames(CLIP, INFO, 40, DT, 1.2)
    n = 3
    offs = [0, 11, 23]
    terrain = hills(seed=2)
    state = new_state(RIG, n)
    singles = [new_state(RIG, 1) for _ in range(n)]
    inputs = new_inputs(RIG, n)
    one = new_inputs(RIG, 1)
    inputs.look_weight[:] = one.look_weight[:] = 1.0
    for i in range(15):
        k = [i + o for o in offs]
        lr = rot[k].astype(np.float32)
        rp = root[k].astype(np.float32)
        wp = np.zeros((n, 3), np.float32)
        yaw = np.array([0.0, 1.0, -2.0], np.float32)
        inputs.contact[:] = contact[k]
        inputs.look_target[:] = [[1.0, 1.5, 3.0]]
        batch_lr = lr.copy()
        solve_ik(RIG, terrain, IKPose(batch_lr, rp.copy(), wp, yaw), inputs, state, DT)
        for a in range(n):
            one.contact[:] = contact[k[a]]
            one.look_target[:] = inputs.look_target[a]
            s_lr = lr[a : a + 1].copy()
            solve_ik(RIG, terrain, IKPose(s_lr, rp[a : a + 1].copy(), wp[a : a + 1], yaw[a : a + 1]), one, singles[a], DT)
            np.testing.assert_array_equal(s_lr[0], batch_lr[a])


def _accad(bvh_dir):
    from loci_ecs import load_bvh
    from loci_ecs.contacts import foot_contacts

    path = bvh_dir / "accad_Female1_B03_Walk1.bvh"
    if not path.exists():
        pytest.skip(f"{path} not found")
    m = load_bvh(path)
    sk = m.skeleton
    metres = Skeleton(sk.names, sk.parents, sk.rest_offsets * 0.01, sk.bind_rotations)
    feet, contact = foot_contacts(sk, m.clip)
    assert [f.bone for f in feet] == ["LeftFoot", "RightFoot"]
    legs = [(s + "UpLeg", s + "Leg", s + "Foot") for s in ("Left", "Right")]
    return metres, build_rig(metres, legs=legs), m.clip.rotations, m.clip.root_positions * 0.01, contact, m.clip.frame_time


def test_accad_walk_feet_stay_planted(bvh_dir):
    sk, rig, rot, root, contact, dt = _accad(bvh_dir)
    terrain = FlatTerrain()
    base = drive(sk, rig, terrain, rot, root, contact, dt, ik=False)
    ik = drive(sk, rig, terrain, rot, root, contact, dt, ik=True)
    assert np.all(np.isfinite(ik.positions))
    for f in range(2):
        d0 = support_drift(base, rig, terrain, f)
        d1 = support_drift(ik, rig, terrain, f)
        assert max(d0) > 2e-3, d0  # real capture slides a few millimetres or more per contact
        assert max(d1) <= 1e-3, d1
    ratio = max_step(ik) / np.maximum(max_step(base), 1e-9)
    assert ratio.max() <= 1.5, (ratio.max(), sk.names[int(np.argmax(ratio))])
