"""Procedural humanoid and locomotion cycles: structure, exact loops, root motion, planted feet, markers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.fk import local_to_model
from loci_ecs.procedural import (
    CYCLE_INFO,
    HUMANOID_BONES,
    KINDS,
    cycle_info,
    humanoid,
    locomotion_clips,
    make_cycle,
    two_bone_ik,
)
from loci_ecs.skeleton import SkeletonBuilder

LOCOMOTION = ("walk", "run", "turn_left", "turn_right")


@pytest.fixture(scope="module")
def skel():
    return humanoid()


@pytest.fixture(scope="module")
def clips(skel):
    return locomotion_clips(skel)


def world(skel, clip):
    _, pos = local_to_model(skel, clip.rotations, None, clip.root_positions)
    return pos


def same_rotation(a, b):
    """Angle between rotation sets, sign-independent, via scipy."""
    return (Rotation.from_quat(a.reshape(-1, 4)).inv() * Rotation.from_quat(b.reshape(-1, 4))).magnitude()


def twist_about_y(q):
    """Heading as the root-motion system defines it: the twist of q about +Y (q = swing * twist)."""
    q = np.asarray(q)
    return 2.0 * np.arctan2(q[..., 1], q[..., 3])


# ---- invalid inputs ----------------------------------------------------------------------------

@pytest.mark.parametrize("h", [0.0, -1.0, float("nan"), float("inf")])
def test_humanoid_rejects_bad_height(h):
    with pytest.raises(ValueError, match="height"):
        humanoid(h)


def test_make_cycle_rejects_bad_arguments(skel):
    with pytest.raises(ValueError, match="kind"):
        make_cycle("jog", skel)
    with pytest.raises(ValueError, match="speed"):
        make_cycle("walk", skel, speed=9.0)
    with pytest.raises(ValueError, match="speed"):
        make_cycle("idle", skel, speed=1.0)
    with pytest.raises(ValueError, match="frame_rate"):
        make_cycle("walk", skel, frame_rate=0.0)
    with pytest.raises(ValueError, match="n_frames"):
        make_cycle("walk", skel, n_frames=2)
    other = SkeletonBuilder("root").build()
    with pytest.raises(ValueError, match="humanoid"):
        make_cycle("walk", other)


# ---- the skeleton --------------------------------------------------------------------------------

def test_humanoid_structure(skel):
    assert skel.n_bones == 31
    assert skel.names == HUMANOID_BONES
    assert len(skel.levels) == 9  # depth 8 below the root
    assert skel.names[0] == "Hips"
    for side in ("Left", "Right"):
        leg = [side + b for b in ("UpLeg", "Leg", "Foot", "Toe", "ToeEnd")]
        for parent, child in zip(leg, leg[1:]):
            assert skel.names[skel.parents[skel.index(child)]] == parent
        assert skel.names[skel.parents[skel.index(side + "UpLeg")]] == "Hips"
        arm = [side + b for b in ("Shoulder", "Arm", "ForeArm", "Hand")]
        for parent, child in zip(arm, arm[1:]):
            assert skel.names[skel.parents[skel.index(child)]] == parent
        assert skel.names[skel.parents[skel.index(side + "Shoulder")]] == "Spine2"
    # exactly two legs and two arms: Hips has 3 children, Spine2 has 3 (neck + 2 shoulders)
    assert np.sum(skel.parents == 0) == 3
    assert np.sum(skel.parents == skel.index("Spine2")) == 3


def test_humanoid_proportions_and_orientation(skel):
    _, pos = local_to_model(skel, skel.bind_rotations)
    y = pos[:, 1]
    assert 1.65 < y.max() < 1.76                   # head top near the standing height
    assert 0.0 < y[skel.index("LeftToe")] < 0.05   # feet on the ground
    assert pos[skel.index("LeftHand"), 0] > 0.5 and pos[skel.index("RightHand"), 0] < -0.5  # left is +X
    assert pos[skel.index("LeftToeEnd"), 2] > pos[skel.index("LeftFoot"), 2]  # faces +Z
    span = pos[skel.index("LeftHandIndex"), 0] - pos[skel.index("RightHandIndex"), 0]
    assert 0.9 * 1.75 < span < 1.1 * 1.75
    big = humanoid(3.5)
    np.testing.assert_allclose(big.rest_offsets, 2.0 * skel.rest_offsets, atol=1e-12)


# ---- loops and root motion ---------------------------------------------------------------------

@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n_frames", [None, 121])
def test_cycle_loops_exactly(skel, kind, n_frames):
    clip = make_cycle(kind, skel, n_frames=n_frames)
    info = cycle_info(kind, skel, n_frames=n_frames)
    if n_frames is not None:
        assert clip.n_frames == n_frames
    assert clip.duration == pytest.approx(info.period, abs=1e-12)
    first, last = clip.rotations[0], clip.rotations[-1]
    assert same_rotation(first[1:], last[1:]).max() < 1e-6
    # root: last = yaw(cycle_yaw) * first, i.e. same pitch/roll, heading advanced exactly
    expect = Rotation.from_rotvec([0.0, info.cycle_yaw, 0.0]) * Rotation.from_quat(first[0])
    assert (expect.inv() * Rotation.from_quat(last[0])).magnitude() < 1e-6
    assert clip.root_positions[-1, 1] == pytest.approx(clip.root_positions[0, 1], abs=1e-6)
    # planar displacement in the first frame's heading frame
    h0 = twist_about_y(first[0])
    d = clip.root_positions[-1] - clip.root_positions[0]
    local = Rotation.from_rotvec([0.0, -h0, 0.0]).apply(d)
    np.testing.assert_allclose(local[[0, 2]], info.cycle_displacement[[0, 2]], atol=1e-6)


def test_cycle_info_values(skel):
    assert CYCLE_INFO["idle"].cycle_distance == 0.0 and CYCLE_INFO["idle"].cycle_yaw == 0.0
    assert CYCLE_INFO["walk"].speed == pytest.approx(1.4)
    assert CYCLE_INFO["run"].speed == pytest.approx(3.5)
    assert CYCLE_INFO["turn_left"].cycle_yaw == pytest.approx(math.pi / 4)
    assert CYCLE_INFO["turn_right"].cycle_yaw == pytest.approx(-math.pi / 4)
    for kind in ("walk", "run"):
        info = CYCLE_INFO[kind]
        assert info.cycle_distance == pytest.approx(info.speed * info.period)
        np.testing.assert_allclose(info.cycle_displacement, [0.0, 0.0, info.cycle_distance], atol=1e-12)
    # a turn's chord is the arc's chord, up to the pelvis sway (a couple of centimetres)
    for kind in ("turn_left", "turn_right"):
        info = CYCLE_INFO[kind]
        r = info.speed / info.yaw_rate
        chord = np.array([r * (1 - math.cos(info.cycle_yaw)), r * math.sin(info.cycle_yaw)])
        assert np.linalg.norm(info.cycle_displacement[[0, 2]] - chord) < 0.03
        assert np.sign(info.cycle_displacement[0]) == np.sign(info.cycle_yaw)  # left turns towards +X


@pytest.mark.parametrize("kind", ["walk", "run"])
def test_straight_root_motion_integrates_to_n_times_distance(clips, kind):
    clip, info = clips[kind], CYCLE_INFO[kind]
    z = clip.root_positions[:, 2] - clip.root_positions[0, 2]
    assert z[-1] == pytest.approx(info.cycle_distance, abs=1e-9)
    assert np.all(np.diff(z) > 0.0)  # always moving forward
    # stitch n cycles by offsetting each copy by the previous cycle's end: continuous, n * d
    n = 5
    track = np.concatenate([z[:-1] + k * z[-1] for k in range(n)] + [z[-1:] + (n - 1) * z[-1]])
    assert track[-1] == pytest.approx(n * info.cycle_distance)
    assert np.max(np.diff(track)) < 2.0 * np.max(np.diff(z)) + 1e-12
    # mean speed matches, heights only bob
    assert (z[-1] / clip.duration) == pytest.approx(info.speed)
    assert np.ptp(clip.root_positions[:, 0]) < 0.05


@pytest.mark.parametrize("kind", ["turn_left", "turn_right"])
def test_turn_root_motion_follows_the_heading(clips, kind):
    clip, info = clips[kind], CYCLE_INFO[kind]
    rot = Rotation.from_quat(clip.rotations[:, 0])
    fwd = rot.apply([0.0, 0.0, 1.0])
    heading = np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 2]))
    t = np.arange(clip.n_frames) * clip.frame_time
    # constant yaw rate up to the pelvis's own small twist
    assert np.max(np.abs(heading - heading[0] - info.yaw_rate * t)) < math.radians(12)
    vel = np.diff(clip.root_positions[:, [0, 2]], axis=0)
    move = np.arctan2(vel[:, 0], vel[:, 1])
    mid = 0.5 * (heading[1:] + heading[:-1])
    assert np.max(np.abs(np.angle(np.exp(1j * (move - mid))))) < math.radians(25)
    # eight 45-degree cycles, each starting where the last ended: back home, facing +Z again
    delta = info.cycle_displacement[[0, 2]]
    pos, yaw = np.zeros(2), 0.0
    for _ in range(8):
        c, s = math.cos(yaw), math.sin(yaw)
        pos = pos + np.array([c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]])
        yaw += info.cycle_yaw
    np.testing.assert_allclose(pos, 0.0, atol=1e-9)
    assert abs(yaw) == pytest.approx(2 * math.pi)


def test_idle_stays_put(clips, skel):
    clip = clips["idle"]
    assert clip.markers == []
    np.testing.assert_allclose(clip.root_positions[-1], clip.root_positions[0], atol=1e-9)
    pos = world(skel, clip)
    for foot in ("LeftFoot", "RightFoot", "LeftToe", "RightToe"):
        assert np.ptp(pos[:, skel.index(foot)], axis=0).max() < 1e-9


def test_tracks_are_hemisphere_continuous(clips):
    for clip in clips.values():
        assert np.all(np.sum(clip.rotations[1:] * clip.rotations[:-1], axis=-1) >= 0.0)


# ---- plausible motion ----------------------------------------------------------------------------

def _stance_frames(clip, bone):
    down = next(m.time for m in clip.markers if m.name == "foot_down" and m.bone == bone)
    up = next(m.time for m in clip.markers if m.name == "foot_up" and m.bone == bone)
    t = np.arange(clip.n_frames) * clip.frame_time
    inside = ((t - down) % clip.duration) < ((up - down) % clip.duration)
    return inside


@pytest.mark.parametrize("kind", LOCOMOTION)
def test_feet_plant_and_swing(clips, skel, kind):
    clip = clips[kind]
    pos = world(skel, clip)
    for side in ("Left", "Right"):
        stance = _stance_frames(clip, side + "Foot")
        ball = pos[:, skel.index(side + "Toe")]
        ground = ball[:, 1].min()
        down = ball[:, 1] < ground + 1e-9
        # the ball of the foot is down for most of the stance (after the heel rocks it flat),
        # never outside it, and does not slide while down (runs split at the seam)
        assert not np.any(down & ~stance)
        assert down.sum() >= 0.8 * stance.sum()
        t = np.flatnonzero(down)
        for run in np.split(t, np.flatnonzero(np.diff(t) > 1) + 1):
            assert np.ptp(ball[run], axis=0).max() < 1e-6
        assert ball[~stance, 1].max() > ground + 0.05  # the foot lifts in swing
        assert 0.3 < stance.mean() < 0.7


@pytest.mark.parametrize("kind", ["walk", "run"])
def test_knees_bend_arms_counter_swing_hips_bob(clips, skel, kind):
    clip = clips[kind]
    for side in ("Left", "Right"):
        knee = Rotation.from_quat(clip.rotations[:, skel.index(side + "Leg")]).as_rotvec()
        # a hinge about +X, folding backwards only, well bent in swing
        assert np.all(knee[:, 0] > 0.0)
        assert np.max(np.abs(knee[:, 1:])) < 1e-6
        assert np.degrees(knee[:, 0].max()) > 60.0
    pos = world(skel, clip)
    rel = pos - clip.root_positions[:, None, :]
    ankle_l, hand_l = rel[:, skel.index("LeftFoot"), 2], rel[:, skel.index("LeftHand"), 2]
    assert np.corrcoef(ankle_l, hand_l)[0, 1] < -0.8
    assert np.ptp(clip.root_positions[:, 1]) > 0.01


def test_run_has_a_flight_phase_and_walk_double_support(clips, skel):
    def grounded(kind):
        clip = clips[kind]
        pos = world(skel, clip)
        feet = {}
        for side in ("Left", "Right"):
            joints = [skel.index(side + b) for b in ("Foot", "Toe", "ToeEnd")]
            low = pos[:, joints, 1].min(axis=1)
            feet[side] = low < pos[:, :, 1].min() + 0.01
        return feet["Left"], feet["Right"]

    left, right = grounded("run")
    assert np.any(~left & ~right)
    left, right = grounded("walk")
    assert np.any(left & right) and not np.any(~left & ~right)
    assert CYCLE_INFO["run"].speed > 2 * CYCLE_INFO["walk"].speed


@pytest.mark.parametrize("kind", LOCOMOTION)
def test_markers_at_plausible_times(clips, skel, kind):
    clip = clips[kind]
    names = sorted((m.name, m.bone) for m in clip.markers)
    assert names == sorted([("foot_down", "LeftFoot"), ("foot_up", "LeftFoot"),
                            ("foot_down", "RightFoot"), ("foot_up", "RightFoot")])
    assert all(0.0 < m.time < clip.duration for m in clip.markers)
    assert [m.time for m in clip.markers] == sorted(m.time for m in clip.markers)
    down = {m.bone: m.time for m in clip.markers if m.name == "foot_down"}
    half = (down["LeftFoot"] - down["RightFoot"]) % clip.duration
    assert half == pytest.approx(clip.duration / 2, abs=1e-9)
    pos = world(skel, clip)
    for bone, t in down.items():
        k = int(math.ceil(t / clip.frame_time - 1e-9)) % (clip.n_frames - 1)
        ankle = pos[:, skel.index(bone), 1]
        assert ankle[k] < ankle.min() + 0.03   # on (or just above) the ground at foot_down
        assert ankle[(k - 4) % (clip.n_frames - 1)] > ankle[k] + 0.005  # and coming down before it


def test_cycles_work_for_other_heights_and_speeds():
    small = humanoid(1.2)
    for kind, speed in (("walk", 1.0), ("run", 2.5), ("turn_left", None)):
        clip = make_cycle(kind, small, frame_rate=60.0, speed=speed)
        assert clip.frame_time == pytest.approx(1 / 60)
        assert same_rotation(clip.rotations[0, 1:], clip.rotations[-1, 1:]).max() < 1e-6
        info = cycle_info(kind, small, frame_rate=60.0, speed=speed)
        assert info.speed == (speed if speed is not None else 1.4)
        pos = world(small, clip)
        assert pos[:, :, 1].min() > 0.0


# ---- two-bone IK ---------------------------------------------------------------------------------

def test_two_bone_ik_reaches_targets_and_bends_to_the_pole():
    rng = np.random.default_rng(7)
    l1, l2 = 0.45, 0.4
    n = 200
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    dist = rng.uniform(0.1, 0.84, size=n)
    hip = np.array([0.1, -0.05, 0.0])
    target = hip + direction * dist[:, None]
    pole = rng.normal(size=(n, 3))
    upper, lower, reached = two_bone_ik(hip, target, pole, l1, l2)
    assert reached.all()
    ru, rl = Rotation.from_quat(upper), Rotation.from_quat(lower)
    knee = hip + ru.apply([0.0, -l1, 0.0])
    ankle = knee + (ru * rl).apply([0.0, -l2, 0.0])
    np.testing.assert_allclose(ankle, target, atol=1e-9)
    # the knee sits on the pole's side of the hip-target line
    d = direction
    side = (knee - hip) - np.sum((knee - hip) * d, axis=1, keepdims=True) * d
    pole_perp = pole - np.sum(pole * d, axis=1, keepdims=True) * d
    assert np.all(np.sum(side * pole_perp, axis=1) > 0.0)
    # the lower bone is a hinge about the upper bone's local X
    np.testing.assert_allclose(rl.as_rotvec()[:, 1:], 0.0, atol=1e-12)
    far = hip + np.array([[0.0, -2.0, 0.0]])
    _, _, ok = two_bone_ik(hip, far, np.array([[0.0, 0.0, 1.0]]), l1, l2)
    assert not ok[0]
