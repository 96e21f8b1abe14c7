"""Hostile inputs to the mocap readers and the script watcher end in a located LociError, quickly.

Each class here used to hang, escape as a built-in error without a place, allocate without
bound, or load silently into values the float32 runtime turns into inf/NaN. Calls that used to
block run in a forked child with a deadline (``call_bounded``) so a regression fails instead of
freezing the run.
"""

from __future__ import annotations

import io
import os

import numpy as np
import pytest

from _bounded import call_bounded
from loci_ecs.errors import LociError
from loci_ecs.io import AsfAmcError, BvhDocument, BvhError, load_asf_amc, load_bvh
from loci_ecs.io import asfamc as asfamc_module
from loci_ecs.io import bvh as bvh_module
from loci_ecs.script.errors import ScriptError
from loci_ecs.script.watch import ScriptWatcher
from loci_ecs.skeleton import Hierarchy

GOOD = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 1 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 1 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.1
0 1 0 0 0 0 10 20 30
0 1 0 0 0 0 15 25 35
"""


def bvh_error(text, **kw) -> BvhError:
    with pytest.raises(BvhError) as info:
        BvhDocument.parse(text).compile(**kw)
    err = info.value
    assert isinstance(err, LociError) and isinstance(err.line, int) and err.line >= 1, repr(err)
    return err


def where(text: str, needle: str, nth: int = 0) -> tuple[int, int]:
    """1-based (line, column) of the nth occurrence of needle."""
    pos = -1
    for _ in range(nth + 1):
        pos = text.index(needle, pos + 1)
    line = text.count("\n", 0, pos) + 1
    return line, pos - (text.rfind("\n", 0, pos) + 1) + 1


def test_good_file_loads():  # negative control for every case below
    m = BvhDocument.parse(GOOD).compile()
    assert m.clip.n_frames == 2 and not m.warnings


# ------------------------------------------------------------------ non-regular files


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe.bvh"
    os.mkfifo(path)
    return path


def test_bvh_fifo_is_refused_not_blocked_on(fifo):
    with pytest.raises(BvhError, match="not a regular file") as info:
        call_bounded(load_bvh, fifo, timeout=20)
    assert info.value.path == str(fifo)
    with pytest.raises(BvhError, match="not a regular file"):
        call_bounded(load_bvh, str(fifo), timeout=20)


def test_bvh_directory_is_refused(tmp_path):
    with pytest.raises(BvhError, match="not a regular file") as info:
        load_bvh(tmp_path)
    assert info.value.path == str(tmp_path)


def test_asf_and_amc_fifos_are_refused(tmp_path, fifo):
    asf, amc = write_asf(tmp_path)
    with pytest.raises(AsfAmcError, match="not a regular file") as info:
        call_bounded(load_asf_amc, fifo, amc, timeout=20)
    assert info.value.path == str(fifo)
    with pytest.raises(AsfAmcError, match="not a regular file") as info:
        call_bounded(load_asf_amc, asf, fifo, timeout=20)
    assert info.value.path == str(fifo)


def test_script_watcher_does_not_block_on_a_fifo(fifo):
    def poll_twice():
        w = ScriptWatcher(fifo, clip_loader=lambda name, dirs: None, stream=None)
        return w.poll(), w.poll(), w.last_error

    first, second, err = call_bounded(poll_twice, timeout=20)
    assert first is None and second is None
    assert isinstance(err, ScriptError) and err.path == str(fifo) and "not a regular file" in err.message


# ------------------------------------------------------------------ sizes and limits


def test_file_over_the_size_limit_is_refused_before_reading(tmp_path, monkeypatch):
    path = tmp_path / "big.bvh"
    path.write_text(GOOD)
    load_bvh(path)
    monkeypatch.setattr(bvh_module, "MAX_FILE_BYTES", 100, raising=False)
    with pytest.raises(BvhError, match="limit of 100 bytes") as info:
        load_bvh(path)
    assert info.value.path == str(path)
    with pytest.raises(BvhError, match="limit of 100"):
        BvhDocument.parse(GOOD)  # text
    with pytest.raises(BvhError, match="limit of 100"):
        BvhDocument.parse(io.BytesIO(GOOD.encode() + b"\n" * 10**6))  # a stream is read at most limit + 1


def test_depth_limit_is_a_located_error(monkeypatch):
    def chain(depth):
        text = "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 0\n"
        text += "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n" for i in range(1, depth))
        return text + "}\n" * depth

    assert BvhDocument.parse(chain(bvh_module.MAX_DEPTH)).compile().skeleton.n_bones == bvh_module.MAX_DEPTH
    err = bvh_error(chain(bvh_module.MAX_DEPTH + 1))
    assert (err.line, err.column) == (2 + 4 * bvh_module.MAX_DEPTH, 1) and "MAX_DEPTH" in err.message
    monkeypatch.setattr(bvh_module, "MAX_DEPTH", 5)
    assert bvh_error(chain(6)).line == 2 + 4 * 5


def test_hierarchy_of_a_long_chain_is_built_and_levelled():
    # 300k levels: the depth-first check and levels() were one pass per level (quadratic: about a
    # minute here); linear they take well under a second, so the deadline is a hang guard with a
    # wide margin, not a timing measurement (benchmarks/fuzz_long.py --scaling prints the figures)
    n = 300_000
    h = call_bounded(Hierarchy, np.arange(-1, n - 1), timeout=20)
    levels = call_bounded(h.levels, timeout=20)
    assert len(levels) == n and all(int(lv[0]) == i and lv.size == 1 for i, lv in enumerate(levels))
    with pytest.raises(ValueError, match="depth-first"):
        Hierarchy([-1, 0, 0, 1])  # bone 3 comes back under bone 1 after bone 2: not depth first


def test_level_grouping_matches_a_scan_per_level():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(1, 60))
        parents = [-1]
        path = [0]
        for i in range(1, n):  # random depth-first tree: the parent is somewhere on the open path
            path = path[: int(rng.integers(1, len(path) + 1))]
            parents.append(path[-1])
            path.append(i)
        h = Hierarchy(parents)
        depth = h.depth
        want = [np.nonzero(depth == d)[0] for d in range(int(depth.max()) + 1)]
        assert [lv.tolist() for lv in h.levels()] == [w.tolist() for w in want]


@pytest.mark.parametrize("what", ["Frames:", "CHANNELS"])
def test_counts_with_thousands_of_digits_are_located(what):
    big = "9" * 5000
    if what == "Frames:":
        text = GOOD.replace("Frames: 2", f"Frames: {big}")
        line, col = where(text, big)
    else:
        text = GOOD.replace("CHANNELS 3", f"CHANNELS {big}")
        line, col = where(text, big)
    err = bvh_error(text)
    assert (err.line, err.column) == (line, col)


def test_zero_channels_with_a_huge_frame_count_allocates_nothing_big():
    text = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nMOTION\nFrames: 1000000000000\nFrame Time: 0.1\n"
    assert len(text) < 100
    m = BvhDocument.parse(text).compile()
    assert m.clip.n_frames == 1 and any("room for only 1" in w for w in m.warnings)
    three = text + "\n\n\n"
    assert BvhDocument.parse(three).compile().clip.n_frames == 3  # one (empty) line per frame
    # the writer's own channel-less output reads back with its frame count
    doc = BvhDocument.parse(text.replace("1000000000000", "4") + "\n" * 4)
    assert doc.n_frames == 4 and BvhDocument.parse(doc.to_text()).n_frames == 4


def test_frames_times_width_limit(monkeypatch):
    monkeypatch.setattr(bvh_module, "MAX_FRAME_VALUES", 17, raising=False)
    # 2 frames x 9 channels = 18 values > 17: refused at the Frames: value, before parsing rows
    err = bvh_error(GOOD)
    assert (err.line, err.column) == where(GOOD, "2\nFrame Time") and "MAX_FRAME_VALUES" in err.message
    # a huge declared count in a small file is bounded by what the file can hold, so it is not refused
    monkeypatch.setattr(bvh_module, "MAX_FRAME_VALUES", 18)
    m = BvhDocument.parse(GOOD.replace("Frames: 2", "Frames: 999999999999")).compile()
    assert m.clip.n_frames == 2
    # width is max(channels, joints): many channel-less joints count too
    joints = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n}}\n" for i in range(30))
    wide = ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\n" + joints + "}\nMOTION\nFrames: 1\nFrame Time: 0.1\n")
    assert "31" in bvh_error(wide).message


# ------------------------------------------------------------------ float32 range


@pytest.mark.parametrize("old,new,needle", [
    ("OFFSET 0 1 0", "OFFSET 0 1e308 0", "1e308"),  # passes float64, inf in float32
    ("\t\t\tOFFSET 0 1 0", "\t\t\tOFFSET 0 -4e38 0", "-4e38"),  # End Site
    ("0 1 0 0 0 0 15 25 35", "0 1 0 0 0 0 15 1e39 35", "1e39"),  # rotation in the motion block
    ("0 1 0 0 0 0 10 20 30", "0 1e39 0 0 0 0 10 20 30", "1e39"),  # root position
    ("Frame Time: 0.1", "Frame Time: 1e300", "1e300"),
    ("Frame Time: 0.1", "Frame Time: 1e-320", "1e-320"),
])
def test_values_beyond_float32_are_located_errors(old, new, needle):
    text = GOOD.replace(old, new, 1)
    assert text != GOOD
    err = bvh_error(text)
    assert (err.line, err.column) == where(text, needle), err


def test_motion_value_error_names_frame_and_channel():
    text = GOOD.replace("0 1 0 0 0 0 15 25 35", "0 1 0 0 0 0 15 1e39 35")
    err = bvh_error(text)
    assert "frame 2" in err.message and "channel 8 of 9" in err.message and "Spine Xrotation" in err.message


def test_offsets_adding_up_beyond_float32_are_refused_at_the_joint():
    text = GOOD.replace("OFFSET 0 1 0", "OFFSET 0 3e38 0", 1).replace("0 1 0 0 0 0", "0 3e38 0 0 0 0")
    err = bvh_error(text)
    assert (err.line, err.column) == where(text, "ROOT")  # the root's positions are the largest term


def test_largest_float32_values_still_load_finite():
    text = GOOD.replace("OFFSET 0 1 0", "OFFSET 0 1e38 0", 1).replace("15 25 35", "15 3e38 35")
    m = BvhDocument.parse(text).compile()
    assert np.isfinite(m.skeleton.rest_offsets.astype(np.float32)).all()
    assert np.isfinite(m.clip.rotations.astype(np.float32)).all()


# ------------------------------------------------------------------ ASF/AMC

ASF = """:version 1.10
:units
  length 1
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     name up
     direction 0 1 0
     length 2
     axis 0 0 30 XYZ
     dof rx ry rz
  end
  begin
     name tip
     direction 1 0 0
     length 1
     axis 10 0 0 XYZ
     dof rx
  end
:hierarchy
  begin
    root up
    up tip
  end
"""
AMC = """:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 10 20 30
up 5 -15 25
tip 40
"""


def write_asf(tmp_path, asf=ASF, amc=AMC):
    (tmp_path / "s.asf").write_text(asf)
    (tmp_path / "s.amc").write_text(amc)
    return tmp_path / "s.asf", tmp_path / "s.amc"


def asf_error(tmp_path, asf=ASF, amc=AMC) -> AsfAmcError:
    with pytest.raises(AsfAmcError) as info:
        load_asf_amc(*write_asf(tmp_path, asf, amc))
    err = info.value
    assert isinstance(err.line, int) and err.line >= 1, repr(err)
    return err


def test_asf_good_pair_loads(tmp_path):
    assert load_asf_amc(*write_asf(tmp_path)).skeleton.n_bones == 3


@pytest.mark.parametrize("old,new,needle", [
    ("order TX TY TZ RX RY RZ", "order tx ty tz rx ry qz", "qz"),  # was "'QZ' is not in list"
    ("order TX TY TZ RX RY RZ", "order TX TY TZ RX RX RZ", "RX RZ"),  # repeated root axis
    ("dof rx ry rz", "dof rx rx rx", "rx rx\n"),  # was an Euler-order error without a place
    ("dof rx ry rz", "dof ry rz RY", "RY\n"),
    ("    up tip\n", "    up tip\n    root tip\n", "tip\n  end"),  # two parents
    ("direction 0 1 0", "direction 0 1e39 0", "1e39"),
    ("length 2", "length 1e300", "1e300"),
])
def test_asf_errors_are_located(tmp_path, old, new, needle):
    text = ASF.replace(old, new)
    assert text != ASF
    err = asf_error(tmp_path, text)
    assert (err.line, err.column) == where(text, needle), err


def test_asf_end_of_file_errors_have_a_line(tmp_path):
    text = ASF[: ASF.index("     dof rx\n")]  # the second bone never ends
    err = asf_error(tmp_path, text)
    assert err.line == text.count("\n") and "end of file" in err.message
    err = asf_error(tmp_path, ASF, ":FULLY-SPECIFIED\n:DEGREES\n")
    assert err.line == 2 and "frame" in err.message


def test_amc_values_beyond_float32_are_located(tmp_path):
    amc = AMC.replace("up 5 -15 25", "up 5 -15 3.5e38")
    err = asf_error(tmp_path, ASF, amc)
    assert (err.line, err.column) == where(amc, "3.5e38")


def test_asf_depth_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(asfamc_module, "MAX_DEPTH", 1, raising=False)
    err = asf_error(tmp_path)
    assert (err.line, err.column) == where(ASF, "tip\n  end") and "MAX_DEPTH" in err.message
