"""loci_ecs.pose: bind pose, the root rotation as a view of rotations[0], translations, channels."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.pose import Pose
from loci_ecs.skeleton import BonePose, SkeletonBuilder


def _skeleton():
    b = SkeletonBuilder("hips", BonePose(offset=(0.0, 0.9, 0.0), rotation=(0, 90, 0)))
    spine = b.add_bone(b.root(), "spine", BonePose(length=0.3, rotation=(10, 0, 0)))
    b.add_bone(spine, "head", BonePose(length=0.25))
    b.add_bone(b.root(), "leg", BonePose(offset=(0.1, -0.45, 0.0), rotation=(0, 0, -20)))
    return b.build()


def _random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


# ---------------------------------------------------------------- invalid inputs first

def test_rejects_bad_shapes():
    s = _skeleton()
    with pytest.raises(ValueError, match=r"\(3,\), got \(2,\)"):
        Pose(s, root_position=[0, 1])
    with pytest.raises(ValueError, match=r"\(4, 4\), got \(3, 4\)"):
        Pose(s, rotations=np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"\(4, 4\), got \(4, 3\)"):
        Pose(s, rotations=np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"\(4, 3\), got \(4, 4\)"):
        Pose(s, translations=np.zeros((4, 4)))


def test_bind_pose():
    s = _skeleton()
    p = Pose.bind(s)
    np.testing.assert_allclose(p.root_position, [0.0, 0.9, 0.0])
    np.testing.assert_allclose(p.rotations, s.bind_rotations)
    np.testing.assert_allclose(p.rotations[0], Rotation.from_euler("y", 90, degrees=True).as_quat())
    assert p.translations is None and p.channels == {}
    np.testing.assert_allclose(p.local_translations(), s.rest_offsets)
    # the pose owns its arrays: editing it never touches the (read-only) skeleton
    p.rotations[1] = [0, 0, 0, 1]
    p.root_position[:] = 5.0
    np.testing.assert_allclose(s.bind_rotations[1], Rotation.from_euler("x", 10, degrees=True).as_quat())
    np.testing.assert_allclose(s.rest_offsets[0], [0.0, 0.9, 0.0])


def test_root_rotation_is_rotations_zero():
    s = _skeleton()
    p = Pose(s)
    assert np.shares_memory(p.root_rotation, p.rotations)
    np.testing.assert_array_equal(p.root_rotation, p.rotations[0])
    p.rotations[0] = [0.0, 0.0, 1.0, 0.0]
    np.testing.assert_array_equal(p.root_rotation, [0.0, 0.0, 1.0, 0.0])
    p.root_rotation = [0.0, 2.0, 0.0, 2.0]  # normalised on the way in
    np.testing.assert_allclose(p.rotations[0], [0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)])
    np.testing.assert_allclose(p.rotations[1:], s.bind_rotations[1:])


def test_given_rotations_are_copied_and_normalised():
    rng = np.random.default_rng(11)
    s = _skeleton()
    rot = _random_rotations(rng, 4) * rng.uniform(0.5, 3.0, (4, 1))
    rot[2] = 0.0  # a zero quaternion becomes the identity, never NaN
    p = Pose(s, root_position=[1, 2, 3], rotations=rot)
    expected = rot / np.where(np.linalg.norm(rot, axis=-1, keepdims=True) > 0, np.linalg.norm(rot, axis=-1, keepdims=True), 1)
    expected[2] = [0, 0, 0, 1]
    np.testing.assert_allclose(p.rotations, expected, atol=1e-15)
    rot[:] = 7.0
    assert not np.shares_memory(p.rotations, rot)
    np.testing.assert_allclose(np.linalg.norm(p.rotations, axis=-1), 1.0)


def test_translations_replace_rest_offsets_except_root():
    rng = np.random.default_rng(12)
    s = _skeleton()
    t = rng.normal(size=(4, 3))
    p = Pose(s, root_position=[4.0, 5.0, 6.0], translations=t)
    expected = t.copy()
    expected[0] = [4.0, 5.0, 6.0]
    np.testing.assert_allclose(p.local_translations(), expected)
    t[:] = 0.0  # the pose holds its own copy
    np.testing.assert_allclose(p.local_translations(), expected)
    lt = p.local_translations()
    lt[:] = -1.0  # and hands out copies
    np.testing.assert_allclose(p.local_translations(), expected)


def test_user_channels():
    s = _skeleton()
    p = Pose(s)
    w = p.add_channel("ik_weight")
    assert w.shape == (4, 1) and w.dtype == np.float64
    np.testing.assert_array_equal(w, 0.0)
    c = p.add_channel("colour", width=3, dtype=np.float32, fill=0.5)
    assert c.shape == (4, 3) and c.dtype == np.float32
    c[2] = [1.0, 0.0, 0.0]
    assert p.channel("colour") is c
    np.testing.assert_array_equal(p.channel("colour")[2], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(p.channel("colour")[1], [0.5, 0.5, 0.5])
    with pytest.raises(ValueError, match="'colour' already exists"):
        p.add_channel("colour")
    with pytest.raises(ValueError, match="width >= 1, got 0"):
        p.add_channel("empty", width=0)
    with pytest.raises(KeyError, match="No channel 'missing'.*colour.*ik_weight"):
        p.channel("missing")
    assert sorted(p.channels) == ["colour", "ik_weight"]


def test_copy_is_deep():
    rng = np.random.default_rng(13)
    s = _skeleton()
    p = Pose(s, root_position=[1, 1, 1], rotations=_random_rotations(rng, 4), translations=rng.normal(size=(4, 3)))
    p.add_channel("mask", fill=1.0)
    q = p.copy()
    np.testing.assert_array_equal(q.rotations, p.rotations)
    np.testing.assert_array_equal(q.local_translations(), p.local_translations())
    np.testing.assert_array_equal(q.channel("mask"), p.channel("mask"))
    q.rotations[:] = [0, 0, 0, 1]
    q.root_position[:] = 0.0
    q.translations[:] = 0.0
    q.channel("mask")[:] = 0.0
    assert not np.allclose(p.rotations, q.rotations)
    np.testing.assert_array_equal(p.root_position, [1, 1, 1])
    assert np.any(p.translations != 0.0)
    np.testing.assert_array_equal(p.channel("mask"), 1.0)
