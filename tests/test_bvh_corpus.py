"""Every file of the shared BVH corpus loads (with its documented warnings) and round-trips."""

from __future__ import annotations


import numpy as np
import pytest

from conftest import SHARED_DATA
from loci_ecs.io import BvhDocument, load_bvh, save_bvh

FILES = sorted(p.name for p in (SHARED_DATA / "bvh").glob("*.bvh")) if SHARED_DATA else []

# file -> (kept frames, substrings each expected warning contains); every other file loads with none
EXPECTED_WARNINGS = {
    "assimp_Boxing_Toes_framecount_off_by_one.bvh": (3069, ["values after the declared 3069 frames"]),
    "sl_stand_qavimator_trailing_rows.bvh": (100, ["48 values after the declared 100 frames"]),
    "sl_pose_trailing_garbage_text.bvh": (2, ["after the declared 2 frames"]),
}


def quat_angle_max(a: np.ndarray, b: np.ndarray) -> float:
    return float((2 * np.arccos(np.clip(np.abs(np.sum(a * b, -1)), 0, 1))).max())


@pytest.mark.parametrize("name", FILES)
def test_corpus_file_loads_and_round_trips(name, bvh_dir, tmp_path):
    path = bvh_dir / name
    m = load_bvh(path)
    doc = BvhDocument.parse(path)
    frames, expected = EXPECTED_WARNINGS.get(name, (doc.declared_frames, []))
    assert m.clip.n_frames == frames
    assert len(m.warnings) == len(expected), m.warnings
    for w, e in zip(m.warnings, expected):
        assert e in w
    assert m.skeleton.n_bones == len(doc.joints) and doc.motion.shape == (frames, doc.n_channels)
    assert np.isfinite(m.clip.rotations).all() and np.allclose(np.linalg.norm(m.clip.rotations, axis=-1), 1)
    assert m.source == str(path)

    out = tmp_path / name
    save_bvh(m, out)
    again = load_bvh(out)
    assert again.warnings == []
    assert again.skeleton == m.skeleton and again.channels == m.channels
    assert again.end_sites.keys() == m.end_sites.keys()
    assert quat_angle_max(again.clip.rotations, m.clip.rotations) < 1e-5
    np.testing.assert_allclose(again.clip.root_positions, m.clip.root_positions, atol=1e-5)
    if m.clip.translations is not None:
        np.testing.assert_allclose(again.clip.translations, m.clip.translations, atol=1e-5)
    assert again.clip.frame_time == pytest.approx(m.clip.frame_time, rel=1e-12)

    # the parse tree writes back losslessly
    doc2 = BvhDocument.parse(doc.to_text())
    np.testing.assert_array_equal(doc2.motion, doc.motion)
    assert [(j.name, j.channels, j.parent) for j in doc2.joints] == [(j.name, j.channels, j.parent) for j in doc.joints]


def test_corpus_is_all_there(bvh_dir):
    assert len(FILES) == 79


def test_same_motion_with_crlf_and_lf_loads_identically(bvh_dir):
    a = load_bvh(bvh_dir / "bvhpython_test_mocapbank_crlf.bvh")
    b = load_bvh(bvh_dir / "bvhanim_test_mocapbank_lf.bvh")
    assert a.skeleton == b.skeleton
    np.testing.assert_array_equal(a.clip.rotations, b.clip.rotations)
    np.testing.assert_array_equal(a.clip.root_positions, b.clip.root_positions)


def test_blank_line_in_motion_is_fine(bvh_dir):
    m = load_bvh(bvh_dir / "sl_pose_blankline_in_motion.bvh")
    assert m.clip.n_frames == 2 and m.warnings == [] and m.clip.frame_time == 1.0


def test_bind_pose_from_first_frame_on_6_channel_file(bvh_dir, tmp_path):
    from loci_ecs.fk import forward_kinematics
    path = bvh_dir / "truebones_elephant_idle1_6ch.bvh"
    a = load_bvh(path)
    b = load_bvh(path, first_frame_as_bind_pose=True)
    assert a.clip.translations is not None
    np.testing.assert_allclose(b.skeleton.rest_offsets[1:], a.clip.translations[0, 1:])
    np.testing.assert_allclose(b.skeleton.bind_rotations, a.clip.rotations[0])
    np.testing.assert_allclose(forward_kinematics(a, slice(0, 20)), forward_kinematics(b, slice(0, 20)))
    save_bvh(b, tmp_path / "e.bvh")
    assert load_bvh(tmp_path / "e.bvh", first_frame_as_bind_pose=True).skeleton == b.skeleton
