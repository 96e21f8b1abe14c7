"""Foot-contact detection: the rule against a plain per-frame reference, debouncing, sloped floors,
the authored procedural markers, and real mocap walks (skipped without the shared data)."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.contacts import Foot, detect_foot_contacts, find_feet, foot_contacts, skeleton_size
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.procedural import humanoid, make_cycle
from loci_ecs.skeleton import BonePose, SkeletonBuilder


def point_foot_skeleton(names=("Hips", "Foot")):
    """Root plus one foot joint 1 unit below it; with identity rotations the foot is root - (0, 1, 0)."""
    b = SkeletonBuilder(names[0], BonePose(offset=(0.0, 1.0, 0.0)))
    b.add_bone(b.root(), names[1], BonePose(offset=(0.0, -1.0, 0.0)))
    b.add_bone(b.root(), "Head", BonePose(offset=(0.0, 0.8, 0.0)))
    return b.build()


def clip_from_foot_path(foot_xyz, frame_time):
    """A clip of point_foot_skeleton whose foot follows ``foot_xyz`` (n, 3) exactly."""
    n = foot_xyz.shape[0]
    rot = np.zeros((n, 3, 4))
    rot[..., 3] = 1.0
    return SampledClip(frame_time, rot, foot_xyz + np.array([0.0, 1.0, 0.0]))


def reference_contacts(foot_xyz, frame_time, h_thr, v_thr, min_frames):
    """The documented rule, written as a plain loop (whole-clip floor)."""
    n = foot_xyz.shape[0]
    floor = min(p[1] for p in foot_xyz)
    on = []
    for k in range(n):
        a, b = max(k - 1, 0), min(k + 1, n - 1)
        v = np.hypot(*(foot_xyz[b, [0, 2]] - foot_xyz[a, [0, 2]])) / ((b - a) * frame_time)
        on.append(foot_xyz[k, 1] - floor <= h_thr and v <= v_thr)
    runs = []  # [value, start, end)
    for k, x in enumerate(on):
        if runs and runs[-1][0] == x:
            runs[-1][2] = k + 1
        else:
            runs.append([x, k, k + 1])
    for r in runs:  # fill inner gaps
        if not r[0] and r[1] > 0 and r[2] < n and r[2] - r[1] < min_frames:
            on[r[1]:r[2]] = [True] * (r[2] - r[1])
    runs = []
    for k, x in enumerate(on):
        if runs and runs[-1][0] == x:
            runs[-1][2] = k + 1
        else:
            runs.append([x, k, k + 1])
    for r in runs:  # drop blips
        if r[0] and r[2] - r[1] < min_frames:
            on[r[1]:r[2]] = [False] * (r[2] - r[1])
    return np.array(on)


# ---- invalid inputs ----------------------------------------------------------------------------

def test_rejects_bad_inputs():
    skel = humanoid()
    clip = make_cycle("walk", skel)
    other = point_foot_skeleton()
    with pytest.raises(ValueError, match="rotations"):
        detect_foot_contacts(other, clip)
    with pytest.raises(ValueError, match="empty"):
        detect_foot_contacts(skel, clip, feet=[[]])
    with pytest.raises(ValueError, match="thresholds"):
        detect_foot_contacts(skel, clip, height_threshold=-1.0)
    with pytest.raises(KeyError):
        detect_foot_contacts(skel, clip, feet=["NoSuchBone"])


# ---- finding feet ----------------------------------------------------------------------------

def test_find_feet_on_the_humanoid():
    skel = humanoid()
    feet = find_feet(skel)
    assert [f.bone for f in feet] == ["LeftFoot", "RightFoot"]
    assert [f.side for f in feet] == ["left", "right"]
    assert [skel.names[j] for j in feet[0].joints] == ["LeftFoot", "LeftToe", "LeftToeEnd"]


@pytest.mark.parametrize("left,right", [
    ("LeftFoot", "RightFoot"), ("Foot_L", "Foot_R"), ("lFoot", "rFoot"), ("l_ankle", "r_ankle"),
    ("L_Toe", "R_Toe"), ("LFoot", "RFoot"), ("lfoot", "rfoot"), ("mixamorig:LeftToeBase", "mixamorig:RightToeBase"),
])
def test_find_feet_reads_sides_from_names(left, right):
    b = SkeletonBuilder("Hips", BonePose(offset=(0, 1, 0)))
    b.add_bone(b.root(), "Spine", BonePose(offset=(0, 0.2, 0)))
    for name, x in ((right, -0.1), (left, 0.1)):  # right first: the result is ordered by side
        b.add_bone(b.root(), name, BonePose(offset=(x, -1, 0)))
    feet = find_feet(b.build())
    assert [(f.bone, f.side) for f in feet] == [(left, "left"), (right, "right")]


def test_find_feet_falls_back_to_the_lowest_leaves():
    b = SkeletonBuilder("root", BonePose(offset=(0, 1, 0)))
    a = b.add_bone(b.root(), "a", BonePose(offset=(0.1, -0.5, 0)))
    b.add_bone(a, "a_end", BonePose(offset=(0, -0.5, 0)))
    c = b.add_bone(b.root(), "c", BonePose(offset=(-0.1, -0.5, 0)))
    b.add_bone(c, "c_end", BonePose(offset=(0, -0.45, 0)))
    b.add_bone(b.root(), "top", BonePose(offset=(0, 0.7, 0)))
    assert sorted(f.bone for f in find_feet(b.build())) == ["a_end", "c_end"]


def test_skeleton_size_is_about_the_height():
    assert skeleton_size(humanoid(1.75)) == pytest.approx(1.8, abs=0.1)


# ---- the rule -------------------------------------------------------------------------------------

def test_matches_a_plain_reference_on_random_step_paths():
    rng = np.random.default_rng(3)
    ft = 1 / 60
    skel = point_foot_skeleton()
    for _ in range(5):
        n = 240
        # alternate planted and moving spans of random length, with noise on the ground
        pos = np.zeros((n, 3))
        k, z, planted = 0, 0.0, True
        while k < n:
            span = int(rng.integers(3, 40))
            for j in range(k, min(n, k + span)):
                if planted:
                    pos[j] = (0.0, rng.uniform(0.0, 0.01), z)
                else:
                    u = (j - k + 1) / span
                    pos[j] = (0.0, 0.2 * np.sin(np.pi * u), z + 0.6 * u)
            if not planted:
                z += 0.6
            k += span
            planted = not planted
        h_thr, v_thr, min_dur = 0.03, 0.5, 0.05
        _, contact = foot_contacts(skel, clip_from_foot_path(pos, ft), feet=["Foot"], height_threshold=h_thr,
                                   speed_threshold=v_thr, min_duration=min_dur, floor_window=None)
        expect = reference_contacts(pos, ft, h_thr, v_thr, int(round(min_dur / ft)))
        np.testing.assert_array_equal(contact[:, 0], expect)


def test_markers_at_onsets_and_lift_offs_with_debounce():
    ft = 0.01
    n = 100
    pos = np.zeros((n, 3))
    pos[:, 1] = 0.3
    pos[20:50, 1] = 0.0     # contact 20..49
    pos[34, 1] = 0.3        # a one-frame glitch: filled
    pos[70:72, 1] = 0.0     # a two-frame touch: too short, dropped
    pos[:, 2] = np.arange(n) * 0.02  # moving, except where it stops around the touches
    pos[15:55, 2] = 0.4
    pos[66:76, 2] = pos[66, 2]
    skel = point_foot_skeleton()
    m = detect_foot_contacts(skel, clip_from_foot_path(pos, ft), feet=["Foot"], height_threshold=0.05,
                             speed_threshold=0.5, min_duration=0.05)
    assert [(x.name, x.bone) for x in m] == [("foot_down", "Foot"), ("foot_up", "Foot")]
    assert m[0].time == pytest.approx(0.20)
    assert m[1].time == pytest.approx(0.50)
    # with no debouncing the glitch splits the contact and the touch appears
    m = detect_foot_contacts(skel, clip_from_foot_path(pos, ft), feet=["Foot"], height_threshold=0.05,
                             speed_threshold=0.5, min_duration=0.0)
    assert sum(x.name == "foot_down" for x in m) >= 3


def test_contact_touching_the_clip_start_has_no_foot_down():
    ft = 0.02
    pos = np.zeros((50, 3))
    pos[25:, 1] = 0.5
    pos[25:, 2] = np.arange(25) * 0.05
    m = detect_foot_contacts(point_foot_skeleton(), clip_from_foot_path(pos, ft), feet=["Foot"],
                             height_threshold=0.05, speed_threshold=0.5)
    assert [x.name for x in m] == ["foot_up"]


def test_sloped_floor_needs_the_sliding_window():
    """A walk on a floor that rises 12 cm over 8 cycles: the sliding floor finds every step."""
    skel = humanoid()
    clip = make_cycle("walk", skel)
    n_cycles = 8
    steps = clip.n_frames - 1
    rot = np.concatenate([clip.rotations[:-1]] * n_cycles + [clip.rotations[-1:]])
    root = np.concatenate([clip.root_positions[:-1] + [0.0, 0.0, k * clip.root_positions[-1, 2]]
                           for k in range(n_cycles)] + [clip.root_positions[-1:] + [0, 0, (n_cycles - 1) * clip.root_positions[-1, 2]]])
    root[:, 1] += np.linspace(0.0, 0.12, root.shape[0])
    long = SampledClip(clip.frame_time, rot, root)
    downs = [x for x in detect_foot_contacts(skel, long) if x.name == "foot_down"]
    assert len(downs) == 2 * n_cycles
    flat = [x for x in detect_foot_contacts(skel, long, floor_window=None) if x.name == "foot_down"]
    assert len(flat) < len(downs)
    assert steps > 0


# ---- procedural clips -----------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["walk", "run", "turn_left", "turn_right"])
def test_detection_agrees_with_authored_markers(kind):
    skel = humanoid()
    clip = make_cycle(kind, skel)
    found = detect_foot_contacts(skel, clip)
    for bone in ("LeftFoot", "RightFoot"):
        authored = [m.time for m in clip.markers if m.name == "foot_down" and m.bone == bone]
        detected = [m.time for m in found if m.name == "foot_down" and m.bone == bone]
        assert len(detected) == len(authored) == 1
        assert abs(detected[0] - authored[0]) <= 2 * clip.frame_time + 1e-9
        up_a = [m.time for m in clip.markers if m.name == "foot_up" and m.bone == bone]
        up_d = [m.time for m in found if m.name == "foot_up" and m.bone == bone]
        assert len(up_d) == 1 and abs(up_d[0] - up_a[0]) <= 3 * clip.frame_time + 1e-9


def test_idle_has_no_steps():
    skel = humanoid()
    assert detect_foot_contacts(skel, make_cycle("idle", skel)) == []


# ---- real mocap ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name,min_steps", [
    ("accad_Female1_B03_Walk1.bvh", 10),
    ("mixamo_Standard_Walk.bvh", 2),
    ("bandai_dataset-2_walk_normal_001.bvh", 12),
    ("pymo_AV_8Walk_Meredith.bvh", 12),
])
def test_real_walks_alternate_at_a_walking_cadence(bvh_dir, name, min_steps):
    io = pytest.importorskip("loci_ecs.io")
    mocap = io.load_bvh(bvh_dir / name)
    downs = [m for m in detect_foot_contacts(mocap.skeleton, mocap.clip) if m.name == "foot_down"]
    assert len(downs) >= min_steps
    bones = [m.bone for m in downs]
    assert len(set(bones)) == 2
    assert all(a != b for a, b in zip(bones, bones[1:])), bones  # left, right, left, ...
    step = np.diff([m.time for m in downs])
    assert 0.4 <= float(np.median(step)) <= 0.8   # 75-150 steps a minute


@pytest.mark.parametrize("name", ["accad_Female1_C03_Run.bvh", "bandai_dataset-2_run_normal_001.bvh"])
def test_real_runs_step_faster_than_walks(bvh_dir, name):
    io = pytest.importorskip("loci_ecs.io")
    mocap = io.load_bvh(bvh_dir / name)
    downs = [m for m in detect_foot_contacts(mocap.skeleton, mocap.clip) if m.name == "foot_down"]
    bones = [m.bone for m in downs]
    assert len(downs) >= 3 and all(a != b for a, b in zip(bones, bones[1:]))
    assert 0.25 <= float(np.median(np.diff([m.time for m in downs]))) <= 0.45


def test_feet_argument_accepts_groups_and_foot_objects():
    skel = humanoid()
    clip = make_cycle("walk", skel)
    a = detect_foot_contacts(skel, clip)
    b = detect_foot_contacts(skel, clip, feet=[["LeftFoot", "LeftToe", "LeftToeEnd"],
                                               ["RightFoot", "RightToe", "RightToeEnd"]])
    c = detect_foot_contacts(skel, clip, feet=find_feet(skel))
    assert a == b == c
    ankle_only = detect_foot_contacts(skel, clip, feet=["LeftFoot"])
    assert {m.bone for m in ankle_only} == {"LeftFoot"}
    # the ankle alone lifts at heel-off, before the toes do
    up_group = next(m.time for m in a if m.name == "foot_up" and m.bone == "LeftFoot")
    up_ankle = next(m.time for m in ankle_only if m.name == "foot_up")
    assert up_ankle < up_group
    assert isinstance(find_feet(skel)[0], Foot)


def test_contact_scale_uses_the_moving_figure_not_a_static_top_joint(bvh_dir):
    """Bandai skeletons hang the body under a static joint_Root: the size that scales the contact
    thresholds is the moving figure's own (from the motion root down)."""
    from loci_ecs.contacts import skeleton_size
    from loci_ecs.io import load_bvh
    from loci_ecs.motion.library import detect_motion_root

    m = load_bvh(bvh_dir / "bandai_dataset-2_walk_normal_001.bvh")
    root = detect_motion_root(m.skeleton, m.clip)
    assert root > 0 and m.skeleton.names[root] != m.skeleton.names[0]
    body = skeleton_size(m.skeleton, root)
    assert 0 < body <= skeleton_size(m.skeleton)
    assert skeleton_size(m.skeleton, 0) == skeleton_size(m.skeleton)
