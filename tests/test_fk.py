"""loci_ecs.fk against an independent per-joint recursive reference built on scipy Rotation."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loci_ecs.fk import forward_kinematics, local_to_model
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

SETTINGS = settings(max_examples=40, deadline=None)


@st.composite
def skeletons(draw, max_bones=16):
    n = draw(st.integers(1, max_bones))
    parents, path = [-1], [0]
    for i in range(1, n):  # each bone hangs off the root-to-previous path: all depth-first trees
        k = draw(st.integers(0, len(path) - 1))
        parents.append(path[k])
        path = path[: k + 1] + [i]
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    offsets = rng.normal(size=(n, 3))
    return Skeleton([f"j{i}" for i in range(n)], parents, offsets), rng


def random_rotations(rng, shape):
    q = rng.normal(size=tuple(shape) + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def reference_one(parents, local_rot, trans, root_pos):
    """One pose: local_rot (B, 4), trans (B, 3), root_pos (3,) -> (model_rot (B, 4), model_pos (B, 3))."""
    n = len(parents)
    local_rot, trans = np.array(local_rot), np.array(trans)  # scipy refuses read-only buffers
    children = [[] for _ in range(n)]
    for i in range(1, n):
        children[parents[i]].append(i)
    rots: list = [None] * n
    pos = np.zeros((n, 3))

    def visit(i, parent_rot, parent_pos):
        if i == 0:
            rots[0] = Rotation.from_quat(local_rot[0])
            pos[0] = root_pos
        else:
            rots[i] = parent_rot * Rotation.from_quat(local_rot[i])
            pos[i] = parent_pos + parent_rot.apply(trans[i])
        for c in children[i]:
            visit(c, rots[i], pos[i])

    visit(0, None, None)
    return np.stack([r.as_quat() for r in rots]), pos


def assert_same_rotations(a, b, atol=1e-10):
    d = np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    assert d.max() <= atol, d.max()


# ---------------------------------------------------------------- invalid inputs first

def test_bad_shapes_raise_naming_the_shape():
    skel = Skeleton(["a", "b", "c"], [-1, 0, 1], np.ones((3, 3)))
    ok = np.tile([0.0, 0, 0, 1], (3, 1))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 4\), got \(4, 4\)"):
        local_to_model(skel, np.tile([0.0, 0, 0, 1], (4, 1)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 4\), got \(3, 3\)"):
        local_to_model(skel, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\), got \(3, 4\)"):
        local_to_model(skel, ok, np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\), got \(2,\)"):
        local_to_model(skel, ok, None, np.zeros(2))
    with pytest.raises(ValueError, match=r"\(3, 4\) and \(3, 3\), got \(2, 4\) and \(3, 3\)"):
        local_to_model(skel, ok, out=(np.zeros((2, 4)), np.zeros((3, 3))))
    with pytest.raises(ValueError, match=r"got \(3, 4\) and \(1, 3, 3\)"):
        local_to_model(skel, ok, out=(np.zeros((3, 4)), np.zeros((1, 3, 3))))


# ---------------------------------------------------------------- against the reference

@SETTINGS
@given(skeletons())
def test_single_pose_rest_offsets(sk):
    skel, rng = sk
    rot = random_rotations(rng, (skel.n_bones,))
    model_rot, model_pos = local_to_model(skel, rot)
    ref_rot, ref_pos = reference_one(skel.parents, rot, skel.rest_offsets, skel.rest_offsets[0])
    assert model_rot.shape == (skel.n_bones, 4) and model_pos.shape == (skel.n_bones, 3)
    assert_same_rotations(model_rot, ref_rot)
    np.testing.assert_allclose(model_pos, ref_pos, atol=1e-10)


@SETTINGS
@given(skeletons(), st.booleans())
def test_batched_leading_axes_with_translations_and_root_positions(sk, with_root):
    skel, rng = sk
    n = skel.n_bones
    rot = random_rotations(rng, (2, 3, n))
    trans = rng.normal(size=(2, 3, n, 3)) * 5
    root = rng.normal(size=(2, 3, 3)) * 10 if with_root else None
    model_rot, model_pos = local_to_model(skel, rot, trans, root)
    assert model_rot.shape == (2, 3, n, 4) and model_pos.shape == (2, 3, n, 3)
    for i, j in np.ndindex(2, 3):
        rp = root[i, j] if with_root else trans[i, j, 0]  # no root positions: row 0 of translations
        ref_rot, ref_pos = reference_one(skel.parents, rot[i, j], trans[i, j], rp)
        assert_same_rotations(model_rot[i, j], ref_rot)
        np.testing.assert_allclose(model_pos[i, j], ref_pos, atol=1e-9)


@SETTINGS
@given(skeletons())
def test_broadcast_translations_and_shared_root(sk):
    skel, rng = sk
    n = skel.n_bones
    rot = random_rotations(rng, (4, n))
    trans = rng.normal(size=(n, 3))  # one set of translations for every pose
    root = rng.normal(size=3)  # one root position for every pose
    model_rot, model_pos = local_to_model(skel, rot, trans, root)
    for f in range(4):
        ref_rot, ref_pos = reference_one(skel.parents, rot[f], trans, root)
        assert_same_rotations(model_rot[f], ref_rot)
        np.testing.assert_allclose(model_pos[f], ref_pos, atol=1e-10)


def test_out_buffers_are_written_in_place():
    rng = np.random.default_rng(21)
    parents = [-1, 0, 1, 2, 1, 0, 5]
    skel = Skeleton([f"j{i}" for i in range(7)], parents, rng.normal(size=(7, 3)))
    rot = random_rotations(rng, (2, 3, 7))
    out_rot = np.full((2, 3, 7, 4), np.nan)
    out_pos = np.full((2, 3, 7, 3), np.nan)
    res_rot, res_pos = local_to_model(skel, rot, None, None, out=(out_rot, out_pos))
    assert res_rot is out_rot and res_pos is out_pos
    assert not np.any(np.isnan(out_rot)) and not np.any(np.isnan(out_pos))
    fresh_rot, fresh_pos = local_to_model(skel, rot)
    np.testing.assert_array_equal(out_rot, fresh_rot)
    np.testing.assert_array_equal(out_pos, fresh_pos)
    for i, j in np.ndindex(2, 3):
        ref_rot, ref_pos = reference_one(parents, rot[i, j], skel.rest_offsets, skel.rest_offsets[0])
        assert_same_rotations(out_rot[i, j], ref_rot)
        np.testing.assert_allclose(out_pos[i, j], ref_pos, atol=1e-10)


def test_float32_input_gives_float32_output():
    rng = np.random.default_rng(22)
    skel = Skeleton(["a", "b", "c"], [-1, 0, 0], rng.normal(size=(3, 3)))
    rot = random_rotations(rng, (5, 3)).astype(np.float32)
    model_rot, model_pos = local_to_model(skel, rot)
    assert model_rot.dtype == np.float32 and model_pos.dtype == np.float32
    ref_rot, ref_pos = local_to_model(skel, rot.astype(np.float64))
    np.testing.assert_allclose(model_pos, ref_pos, atol=1e-5)


def test_hand_computed_chain():
    # root at (0, 1, 0) turned 90 degrees about y; child 2 units along +x; grandchild 1 along +x
    skel = Skeleton(["root", "a", "b"], [-1, 0, 1], [[0, 1, 0], [2, 0, 0], [1, 0, 0]])
    quarter_y = Rotation.from_euler("y", 90, degrees=True).as_quat()
    quarter_z = Rotation.from_euler("z", 90, degrees=True).as_quat()
    rot = np.array([quarter_y, quarter_z, [0, 0, 0, 1]])
    _, pos = local_to_model(skel, rot)
    # +x turned 90 about y is -z; then the grandchild's +x goes through z then y: +x -> +y -> +y
    np.testing.assert_allclose(pos, [[0, 1, 0], [0, 1, -2], [0, 2, -2]], atol=1e-12)


# ---------------------------------------------------------------- forward_kinematics on a mocap-like object

def _mocap(with_translations):
    rng = np.random.default_rng(23)
    parents = [-1, 0, 1, 0, 3]
    skel = Skeleton([f"j{i}" for i in range(5)], parents, rng.normal(size=(5, 3)))
    frames = 6
    rot = random_rotations(rng, (frames, 5))
    root = rng.normal(size=(frames, 3))
    trans = rng.normal(size=(frames, 5, 3)) if with_translations else None
    clip = SampledClip(frame_time=1 / 30, rotations=rot, root_positions=root, translations=trans)
    return SimpleNamespace(skeleton=skel, clip=clip), parents


@pytest.mark.parametrize("with_translations", [False, True])
@pytest.mark.parametrize("frames", [None, slice(1, 5, 2), np.array([5, 0, 3])])
def test_forward_kinematics(with_translations, frames):
    mocap, parents = _mocap(with_translations)
    clip, skel = mocap.clip, mocap.skeleton
    pos = forward_kinematics(mocap, frames)
    sel = np.arange(clip.n_frames)[slice(None) if frames is None else frames]
    assert pos.shape == (len(sel), 5, 3) and pos.dtype == np.float64
    for k, f in enumerate(sel):
        trans = skel.rest_offsets if clip.translations is None else clip.translations[f]
        _, ref = reference_one(parents, clip.rotations[f], trans, clip.root_positions[f])
        np.testing.assert_allclose(pos[k], ref, atol=1e-10)
