"""BVH parser, compiler and writer on hand-written files: invalid inputs first, then semantics."""

from __future__ import annotations

import io

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.io import BvhDocument, BvhError, Mocap, load_bvh, save_bvh
from loci_ecs.fk import forward_kinematics

TWO_JOINT = """HIERARCHY
ROOT Hips
{
  OFFSET 1.0 2.0 3.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0.0 5.0 0.0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0.0 2.5 0.0
    }
  }
}
MOTION
Frames:\t3
Frame Time:\t.0083333
0 10 0 30 -20 10 5 6 7
1 11 1e1 -45 1.5E+1 0 90 0 -45
2 12 2 0 0 0 0 0 0
"""


def parse_error(text: str) -> BvhError:
    with pytest.raises(BvhError) as info:
        BvhDocument.parse(text).compile()
    return info.value


# --------------------------------------------------------------------------- bad files

BAD = {
    "missing open brace": ("HIERARCHY\nROOT Hips\n  OFFSET 0 0 0\n", 3, 3, "expected '{' after ROOT name, found 'OFFSET'"),
    "missing close brace": ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 0\n", 6, 1, "expected '}' to close joint 'Hips'"),
    "bad offset number": ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 x 0\n}\n", 4, 11, "expected a number for OFFSET Y of joint 'Hips', found 'x'"),
    "unknown keyword": ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n BONE a\n}\n", 5, 2, "expected OFFSET, CHANNELS, JOINT, End Site or '}'"),
    "channel count mismatch": ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation\n}\n", 6, 1,
                               "expected 3 channel names after 'CHANNELS 3'"),
    "unknown channel": ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 1 Wrotation\n}\n", 5, 13, "expected a channel name"),
    "duplicate channel": ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 2 Xrotation xrotation\n}\n", 5, 23, "found Xrotation twice"),
    "no hierarchy": ("ROOT Hips\n", 1, 1, "expected 'HIERARCHY'"),
    "empty": ("", 1, 1, "expected 'HIERARCHY' at the start of the file, found end of file"),
    "no root name": ("HIERARCHY\nROOT {\n", 2, 6, "expected a joint name after ROOT"),
    "missing offset": ("HIERARCHY\nROOT Hips\n{\n CHANNELS 0\n}\n", 5, 1, "expected OFFSET in joint 'Hips'"),
    "two roots": ("HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n}\nROOT B\n{\n OFFSET 0 0 0\n}\n", 6, 1, "multiple roots"),
    "bad end site": ("HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n End Sight\n", 5, 6, "expected 'Site' after 'End'"),
    "frames not integer": ("HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 1 Xrotation\n}\nMOTION\nFrames: 2.5\n", 8, 9,
                           "expected a whole number after 'Frames:'"),
    "no frame time": ("HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\n0\n", 9, 1,
                      "expected 'Frame Time:'"),
    "zero frame time": ("HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0\n5\n",
                        9, 13, "expected a Frame Time > 0"),
    "too many channels": ("HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 7\n", 5, 11, "at most 6 channels"),
    "nan offset": ("HIERARCHY\nROOT A\n{\n OFFSET 0 nan 0\n}\n", 4, 11, "expected a number"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_files_raise_bvh_error_with_place(name):
    text, line, col, message = BAD[name]
    err = parse_error(text)
    assert isinstance(err, ValueError)
    assert (err.line, err.column) == (line, col), str(err)
    assert message in str(err)
    assert str(err).startswith(f"<input>:{line}:{col}: ")


def test_error_names_the_path(tmp_path):
    p = tmp_path / "broken.bvh"
    p.write_text("HIERARCHY\nROOT Hips\n  OFFSET 0 0 0\n")
    with pytest.raises(BvhError) as info:
        load_bvh(p)
    assert info.value.path == str(p)
    assert str(info.value) == f"{p}:3:3: expected '{{' after ROOT name, found 'OFFSET'"
    with pytest.raises(BvhError) as info:
        load_bvh(tmp_path / "missing.bvh")
    assert "cannot read file" in str(info.value) and info.value.line is None


def test_non_numeric_inside_a_frame_is_an_error_with_frame_number():
    text = TWO_JOINT.replace("1 11 1e1 -45", "1 11 abc -45")
    err = parse_error(text)
    assert (err.line, err.column) == (20, 6)
    assert "frame 2 of 3" in str(err) and "channel 3 of 9" in str(err) and "Hips Zposition" in str(err)
    err = parse_error(TWO_JOINT.replace("2 12 2 0", "2 12 inf 0"))
    assert (err.line, err.column) == (21, 6) and "frame 3 of 3" in str(err)


# --------------------------------------------------------------------------- motion policy

def test_more_rows_than_declared_keeps_declared_and_warns():
    doc = BvhDocument.parse(TWO_JOINT.replace("Frames:\t3", "Frames:\t2"))
    assert doc.motion.shape == (2, 9)
    assert len(doc.warnings) == 1 and "line 21" in doc.warnings[0] and "ignored" in doc.warnings[0]


def test_fewer_rows_than_declared_keeps_complete_rows_and_warns():
    doc = BvhDocument.parse(TWO_JOINT.replace("Frames:\t3", "Frames:\t5"))
    assert doc.motion.shape == (3, 9)
    assert any("'Frames: 5' but only 3" in w for w in doc.warnings)


def test_trailing_partial_row_is_dropped_with_warning():
    doc = BvhDocument.parse(TWO_JOINT.replace("Frames:\t3", "Frames:\t4") + "3 13 3 0\n")
    assert doc.motion.shape == (3, 9)
    assert any("partial frame 4" in w for w in doc.warnings)


def test_free_text_after_motion_is_dropped_with_warning():
    doc = BvhDocument.parse(TWO_JOINT.replace("Frames:\t3", "Frames:\t9") + "\n-- readme --\nLEAVE ME\n")
    assert doc.motion.shape == (3, 9)
    assert any("line 23" in w and "'--'" in w for w in doc.warnings)
    # a partial row before the text is dropped too, not an error (different line)
    doc = BvhDocument.parse(TWO_JOINT.replace("Frames:\t3", "Frames:\t9") + "1 2 3\nreadme\n")
    assert doc.motion.shape == (3, 9) and any("partial frame 4" in w for w in doc.warnings)


def test_blank_lines_and_no_frames():
    doc = BvhDocument.parse(TWO_JOINT.replace("0 10 0 30", "\n\n0 10 0 30").replace("\n2 12", "\n   \n2 12"))
    assert doc.motion.shape == (3, 9) and doc.warnings == []
    err = parse_error(TWO_JOINT.split("0 10 0")[0] + "junk\n")
    assert "found no complete frame" in str(err) and err.line == 19
    m = load_bvh(TWO_JOINT.split("0 10 0")[0].replace("Frames:\t3", "Frames:\t0"))
    assert m.clip.n_frames == 1 and any("Frames: 0" in w for w in m.warnings)
    np.testing.assert_allclose(m.clip.root_positions[0], [1, 2, 3])  # rest pose: OFFSET
    m = load_bvh(TWO_JOINT.split("MOTION")[0])
    assert m.clip.n_frames == 1 and any("no MOTION" in w for w in m.warnings)


# --------------------------------------------------------------------------- text forms

def test_line_endings_tabs_and_sources_give_identical_documents(tmp_path):
    ref = BvhDocument.parse(TWO_JOINT)
    variants = [TWO_JOINT.replace("\n", "\r\n"), TWO_JOINT.replace("\n", "\r"),
                TWO_JOINT.replace("\n", "\r\n", 7).replace("  ", "\t"),
                TWO_JOINT.replace("\n{", " {").replace("Frames:\t3", "Frames:3")]
    for text in variants:
        doc = BvhDocument.parse(text)
        assert [j.name for j in doc.joints] == ["Hips", "Chest"]
        np.testing.assert_array_equal(doc.motion, ref.motion)
    p = tmp_path / "a.bvh"
    p.write_bytes(TWO_JOINT.replace("\n", "\r").encode())
    for src in (p, str(p), p.read_bytes(), io.BytesIO(p.read_bytes()), io.StringIO(TWO_JOINT)):
        np.testing.assert_array_equal(BvhDocument.parse(src).motion, ref.motion)
    assert ref.frame_time_text == ".0083333" and ref.frame_time == pytest.approx(0.0083333)
    assert ref.motion[1, 2] == 10.0 and ref.motion[1, 4] == 15.0  # scientific notation


def test_latin1_names_and_names_with_spaces():
    text = TWO_JOINT.replace("JOINT Chest", "JOINT Ch\xe9st upper").encode("latin-1")
    doc = BvhDocument.parse(text)
    assert doc.joints[1].name == "Ch\xe9st upper"
    assert BvhDocument.parse(doc.to_text()).joints[1].name == "Ch\xe9st upper"


def test_document_round_trip_is_exact():
    doc = BvhDocument.parse(TWO_JOINT)
    again = BvhDocument.parse(doc.to_text())
    assert [(j.name, j.channels, j.parent) for j in again.joints] == [(j.name, j.channels, j.parent) for j in doc.joints]
    np.testing.assert_array_equal(again.motion, doc.motion)
    np.testing.assert_array_equal(again.joints[1].end_sites[0].offset, [0, 2.5, 0])
    assert again.frame_time_text == ".0083333"


# --------------------------------------------------------------------------- semantics

def test_compile_matches_scipy_and_replaces_offsets():
    text = TWO_JOINT.replace("CHANNELS 3 Xrotation Yrotation Zrotation",
                             "CHANNELS 6 Xrotation Yrotation Zrotation Zposition Xposition Yposition")
    rows = ["0 10 0 30 -20 10 5 6 7 0.5 0.25 4", "1 11 1e1 -45 1.5E+1 0 90 0 -45 0 0 0"]
    text = text.split("MOTION")[0] + "MOTION\nFrames: 2\nFrame Time: 0.5\n" + "\n".join(rows) + "\n"
    m = load_bvh(text)
    assert isinstance(m, Mocap) and m.skeleton.names == ("Hips", "Chest")
    vals = np.array([[float(v) for v in r.split()] for r in rows])
    ref_root = Rotation.from_euler("ZXY", vals[:, 3:6], degrees=True).as_quat()
    ref_chest = Rotation.from_euler("XYZ", vals[:, 6:9], degrees=True).as_quat()
    assert np.allclose(np.abs(np.sum(m.clip.rotations[:, 0] * ref_root, -1)), 1, atol=1e-12)
    assert np.allclose(np.abs(np.sum(m.clip.rotations[:, 1] * ref_chest, -1)), 1, atol=1e-12)
    np.testing.assert_allclose(m.clip.root_positions, vals[:, 0:3])
    np.testing.assert_allclose(m.clip.translations[:, 1], vals[:, [10, 11, 9]])  # replaces OFFSET (0 5 0)
    np.testing.assert_allclose(m.skeleton.rest_offsets, [[1, 2, 3], [0, 5, 0]])
    pos = forward_kinematics(m)
    expect = vals[:, 0:3] + Rotation.from_quat(ref_root).apply(vals[:, [10, 11, 9]])
    np.testing.assert_allclose(pos[:, 1], expect, atol=1e-12)
    assert m.end_sites.keys() == {1} and np.allclose(m.end_sites[1], [0, 2.5, 0])
    assert m.channels[1] == ("Xrotation", "Yrotation", "Zrotation", "Zposition", "Xposition", "Yposition")


def test_first_frame_as_bind_pose():
    text = TWO_JOINT.replace("CHANNELS 3 Xrotation", "CHANNELS 6 Xposition Yposition Zposition Xrotation")
    text = text.split("MOTION")[0] + "MOTION\nFrames: 2\nFrame Time: 0.5\n0 10 0 30 -20 10 7 8 9 5 6 7\n1 1 1 0 0 0 0 0 0 0 0 0\n"
    a = load_bvh(text)
    b = load_bvh(text, first_frame_as_bind_pose=True)
    np.testing.assert_allclose(b.skeleton.bind_rotations, a.clip.rotations[0])
    np.testing.assert_allclose(b.skeleton.rest_offsets, [[0, 10, 0], [7, 8, 9]])
    np.testing.assert_allclose(a.skeleton.bind_rotations[:, 3], 1.0)
    assert b.clip.n_frames == 2  # the clip keeps frame 0
    np.testing.assert_allclose(forward_kinematics(a), forward_kinematics(b))
    np.testing.assert_allclose(b.offsets, a.skeleton.rest_offsets)  # file OFFSETs kept for saving


def test_partial_rotation_channels_and_mixed_orders():
    text = """HIERARCHY
ROOT r
{
 OFFSET 0 0 0
 CHANNELS 3 Yposition Zrotation Xrotation
 JOINT a
 {
  OFFSET 1 0 0
  CHANNELS 1 Yrotation
 }
 JOINT b
 {
  OFFSET 0 1 0
  CHANNELS 3 Yrotation Xrotation Zrotation
 }
}
MOTION
Frames: 1
Frame Time: 0.1
2 30 40 50 10 20 30
"""
    m = load_bvh(text)
    np.testing.assert_allclose(m.clip.root_positions[0], [0, 2, 0])
    for bone, order, ang in [(0, "ZX", [30, 40]), (1, "Y", [50]), (2, "YXZ", [10, 20, 30])]:
        ref = Rotation.from_euler(order, ang, degrees=True).as_quat()
        assert abs(abs(np.dot(m.clip.rotations[0, bone], ref)) - 1) < 1e-12
    assert m.clip.translations is None
    assert m.rotation_orders() == ["ZX", "Y", "YXZ"]


def test_save_load_round_trip(tmp_path):
    m = load_bvh(TWO_JOINT)
    p = tmp_path / "out.bvh"
    save_bvh(m, p)
    again = load_bvh(p)
    assert again.skeleton == m.skeleton and again.channels == m.channels
    q1, q2 = m.clip.rotations, again.clip.rotations
    assert (2 * np.arccos(np.clip(np.abs(np.sum(q1 * q2, -1)), 0, 1))).max() < 1e-5
    np.testing.assert_allclose(again.clip.root_positions, m.clip.root_positions, atol=1e-6)
    assert again.clip.frame_time == m.clip.frame_time
    text = p.read_text()
    assert "CHANNELS 3 Xrotation Yrotation Zrotation" in text and "End Site" in text
    save_bvh(BvhDocument.parse(TWO_JOINT), p)
    np.testing.assert_allclose(BvhDocument.parse(p).motion, BvhDocument.parse(TWO_JOINT).motion)


def test_duplicate_names_are_renamed():
    text = TWO_JOINT.replace("JOINT Chest", "JOINT Hips")
    m = load_bvh(text)
    assert m.skeleton.names == ("Hips", "Hips.1") and any("duplicate" in w for w in m.warnings)


def test_info_command(capsys, tmp_path):
    from loci_ecs.demos import info
    p = tmp_path / "a.bvh"
    p.write_text(TWO_JOINT.replace("Frames:\t3", "Frames:\t2"))
    parser = __import__("argparse").ArgumentParser()
    info.add_arguments(parser)
    assert info.run(parser.parse_args([str(p)])) == 0
    out = capsys.readouterr().out
    assert "frames: 2" in out and "ZXY x1" in out and "XYZ x1" in out and "  Chest" in out and "warnings: 1" in out
    p.write_text("HIERARCHY\nROOT Hips\n  OFFSET 0 0 0\n")
    assert info.run(parser.parse_args([str(p)])) == 1
    assert "a.bvh:3:3: expected '{'" in capsys.readouterr().err
