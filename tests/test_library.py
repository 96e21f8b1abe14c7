"""ClipLibrary: packing, lookups, in-place root motion and root tracks, markers, resampling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.math import heading_angle, quat_from_axis_angle, quat_multiply
from loci_ecs.motion import ClipLibrary, KeyedMotion, Marker, SampledClip
from loci_ecs.skeleton import Skeleton

BONES = ("hips", "spine", "head", "arm")
PARENTS = (-1, 0, 1, 1)


def skel():
    return Skeleton(BONES, PARENTS, np.array([[0, 1.0, 0], [0, 0.2, 0], [0, 0.3, 0], [0.2, 0.1, 0]]))


def unit(rng, shape):
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def turning_clip(frames=90, turns=1.75):
    """A root that walks a circle while turning ``turns`` times and tilting (pitch stays in the pose)."""
    t = np.linspace(0, 1, frames)
    yaw = 2 * np.pi * turns * t
    tilt = Rotation.from_rotvec(np.stack([0.2 * np.sin(7 * t), np.zeros(frames), np.zeros(frames)], -1))
    root_rot = (Rotation.from_rotvec(np.stack([np.zeros(frames), yaw, np.zeros(frames)], -1)) * tilt).as_quat()
    rng = np.random.default_rng(0)
    rot = unit(rng, (frames, len(BONES)))
    rot[:, 0] = root_rot
    pos = np.stack([np.sin(yaw), 1.0 + 0.05 * np.sin(9 * t), np.cos(yaw)], -1)
    return SampledClip(1 / 30, rot, pos, markers=[Marker("step", 0.5, "arm", {"k": 1}), Marker("go", 0.1)]), yaw


# -- validation first -------------------------------------------------------------------------
def test_invalid_inputs():
    s = skel()
    q = unit(np.random.default_rng(1), (3, 3))
    with pytest.raises(ValueError, match="non-empty mapping"):
        ClipLibrary(s, {})
    with pytest.raises(ValueError, match="3 bones, the skeleton has 4"):
        ClipLibrary(s, {"x": SampledClip(0.1, q, np.zeros((3, 3)))})
    with pytest.raises(ValueError, match="SampledClip or a Motion"):
        ClipLibrary(s, {"x": 42})
    good = unit(np.random.default_rng(2), (3, 4))
    with pytest.raises(ValueError, match="unknown bone 'tail'"):
        ClipLibrary(s, {"x": SampledClip(0.1, good, np.zeros((3, 3)), markers=[Marker("m", 0.1, "tail")])})
    with pytest.raises(ValueError, match="outside"):
        ClipLibrary(s, {"x": SampledClip(0.1, good, np.zeros((3, 3)), markers=[Marker("m", 5.0)])})
    with pytest.raises(ValueError, match="resample_rate"):
        ClipLibrary(s, {"x": SampledClip(0.1, good, np.zeros((3, 3)))}, resample_rate=0)


def test_clip_id_error_lists_close_names():
    lib = ClipLibrary(skel(), {"walk": turning_clip()[0], "run": turning_clip(20)[0]})
    assert lib.clip_id("run") == 1 and "walk" in lib and len(lib) == 2
    with pytest.raises(KeyError, match=r"Did you mean \['walk'\]"):
        lib.clip_id("wlak")


# -- packing ----------------------------------------------------------------------------------
def test_packed_layout_and_as_is_storage():
    rng = np.random.default_rng(3)
    clips = {n: SampledClip(ft, unit(rng, (f, 4)), rng.normal(size=(f, 3))) for n, f, ft in
             (("a", 5, 0.1), ("b", 1, 0.5), ("c", 12, 1 / 24))}
    lib = ClipLibrary(skel(), clips, root_motion=False)
    assert lib.rotations.dtype == np.float32 and lib.rotations.shape == (18, 4, 4)
    assert lib.root_positions.dtype == np.float32 and lib.root_positions.shape == (18, 3)
    assert lib.offset.tolist() == [0, 5, 6] and lib.n_frames.tolist() == [5, 1, 12]
    np.testing.assert_allclose(lib.frame_time, [0.1, 0.5, 1 / 24])
    np.testing.assert_allclose(lib.duration, [0.4, 0.0, 11 / 24])
    for k, c in enumerate(clips.values()):
        sl = lib.frames(k)
        got = lib.rotations[sl].astype(float)
        # same rotations up to sign, and made hemisphere-continuous along each bone's track
        np.testing.assert_allclose(np.abs(np.sum(got * c.rotations, -1)), 1.0, atol=1e-6)
        assert np.all(np.sum(got[1:] * got[:-1], -1) >= 0)
        np.testing.assert_allclose(lib.root_positions[sl], c.root_positions, atol=1e-6)
        np.testing.assert_allclose(lib.root_xz[sl], c.root_positions[:, [0, 2]])
    np.testing.assert_allclose(lib.rest_rotations, skel().bind_rotations)
    np.testing.assert_allclose(lib.rest_root, [0, 1, 0])


def test_in_place_root_motion_and_root_tracks():
    clip, yaw = turning_clip()
    lib = ClipLibrary(skel(), {"turn": clip})
    stored = lib.rotations[:, 0].astype(float)
    # no heading left in the stored root; reattaching the twist gives the original rotation
    np.testing.assert_allclose(heading_angle(stored), 0.0, atol=1e-6)
    twist = quat_from_axis_angle(np.broadcast_to([0.0, 1.0, 0.0], (yaw.size, 3)), lib.root_yaw)
    back = quat_multiply(twist, stored)
    np.testing.assert_allclose(np.abs(np.sum(back * clip.rotations[:, 0], -1)), 1.0, atol=1e-6)
    # the tilt (pitch) stays in the pose
    assert np.abs(Rotation.from_quat(stored).as_rotvec()[:, 0]).max() > 0.15
    # the yaw track is unwrapped: it keeps turning past pi
    np.testing.assert_allclose(lib.root_yaw, yaw, atol=1e-9)
    assert lib.root_yaw[-1] > 3 * np.pi
    # root position: height only, world x/z kept in the root track
    np.testing.assert_allclose(lib.root_positions[:, [0, 2]], 0.0)
    np.testing.assert_allclose(lib.root_positions[:, 1], clip.root_positions[:, 1], atol=1e-6)
    np.testing.assert_allclose(lib.root_xz, clip.root_positions[:, [0, 2]])
    assert lib.root_xz.dtype == np.float64 and lib.root_yaw.dtype == np.float64
    # the other bones are untouched
    np.testing.assert_allclose(np.abs(np.sum(lib.rotations[:, 1:] * clip.rotations[:, 1:], -1)), 1.0, atol=1e-6)


def test_markers_are_packed_sorted_with_ids_bones_and_payloads():
    c1, _ = turning_clip()
    c2 = SampledClip(0.1, unit(np.random.default_rng(4), (11, 4)), np.zeros((11, 3)),
                     markers=[Marker("step", 0.9), Marker("go", 0.2, "head", "x")])
    lib = ClipLibrary(skel(), {"a": c1, "b": c2})
    assert lib.marker_names == ["go", "step"]
    assert lib.marker_clip.dtype == np.int32 and lib.marker_bone.dtype == np.int32
    assert lib.marker_clip.tolist() == [0, 0, 1, 1]
    np.testing.assert_allclose(lib.marker_time, [0.1, 0.5, 0.2, 0.9])
    assert [lib.marker_names[i] for i in lib.marker_name_id] == ["go", "step", "go", "step"]
    assert lib.marker_bone.tolist() == [-1, 3, 2, -1]
    assert lib.marker_payload == [None, {"k": 1}, "x", None]
    assert lib.n_markers == 4


def test_keyed_and_user_motions_are_resampled():
    rng = np.random.default_rng(5)
    km = KeyedMotion([0.0, 0.3, 1.05], unit(rng, (3, 4)), rng.normal(size=(3, 3)), interpolation="slerp",
                     markers=[Marker("k", 0.3)])

    class Wave:
        duration = 0.5
        n_bones = 4
        markers = ()

        def sample(self, time, out_rotations, out_root):
            out_rotations[:] = quat_from_axis_angle([0, 0, 1], time)
            out_root[:] = (0, 1, time)

    lib = ClipLibrary(skel(), {"keyed": km, "wave": Wave()}, root_motion=False, resample_rate=60)
    assert lib.n_frames.tolist() == [64, 31]  # ceil(1.05 * 60) + 1, 0.5 * 60 + 1
    np.testing.assert_allclose(lib.duration, [1.05, 0.5])
    out = np.zeros((4, 4))
    root = np.zeros(3)
    for k in range(64):
        km.sample(k * lib.frame_time[0], out, root)
        np.testing.assert_allclose(np.abs(np.sum(lib.rotations[k] * out, -1)), 1.0, atol=1e-6)
        np.testing.assert_allclose(lib.root_positions[k], root, atol=1e-6)
    np.testing.assert_allclose(lib.root_positions[lib.frames("wave"), 2], np.linspace(0, 0.5, 31), atol=1e-6)
    assert lib.marker_time.tolist() == [0.3]


def test_real_bvh_clips_pack_with_their_root_tracks(bvh_dir):
    io = pytest.importorskip("loci_ecs.io")
    walk = io.load_bvh(bvh_dir / "accad_Female1_B09_WalkTurnLeft90.bvh")
    other = io.load_bvh(bvh_dir / "accad_Female1_B03_Walk1.bvh")
    lib = ClipLibrary(walk.skeleton, {"turn": walk.clip, "walk": other.clip})
    assert lib.n_frames.tolist() == [walk.clip.n_frames, other.clip.n_frames]
    sl = lib.frames("turn")
    np.testing.assert_allclose(lib.root_xz[sl], walk.clip.root_positions[:, [0, 2]])
    # a 90-degree left turn: the unwrapped heading changes by roughly a quarter turn
    dyaw = lib.root_yaw[sl][-1] - lib.root_yaw[sl][0]
    assert 0.3 * np.pi < abs(dyaw) < 0.8 * np.pi
    np.testing.assert_allclose(heading_angle(lib.rotations[sl, 0].astype(float)), 0.0, atol=1e-5)
