"""Fuzzing the BVH loader: truncated, spliced and mutated corpus files end in a clean Mocap or a
BvhError that carries a line number; nothing else escapes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import SHARED_DATA
from loci_ecs.fk import local_to_model
from loci_ecs.io import BvhDocument, BvhError, Mocap, save_bvh
from loci_ecs.io.bvh import MAX_DEPTH

SMALL = sorted(p for p in (SHARED_DATA / "bvh").glob("*.bvh") if p.stat().st_size < 40_000) if SHARED_DATA else []
BLOBS = [p.read_bytes() for p in SMALL]
INTERESTING = [b"{", b"}", b" ", b"\n", b"\r", b"\t", b"-", b".", b"e", b"1e999", b"nan", b"End Site", b"JOINT x",
               b"OFFSET", b"CHANNELS 3", b"CHANNELS 9", b"MOTION", b"Frames: 99999999", b"Frame Time: -1", b"ROOT",
               b"\xff\xfe", b"\x00", b"Xrotation", b"Yposition", b"abc", b"0", b"9" * 400, b"9" * 5000,
               b"CHANNELS 0", b"CHANNELS " + b"9" * 5000, b"Frames: " + b"9" * 5000, b"1e308", b"1e39", b"-3.5e38",
               b"Frame Time: 1e300"]

needs_corpus = pytest.mark.skipif(not BLOBS, reason="shared BVH corpus not found")


def check(data: bytes, tmp_path=None) -> None:
    try:
        mocap = BvhDocument.parse(data).compile()
    except BvhError as exc:
        assert isinstance(exc.line, int) and exc.line >= 1, repr(exc)
        assert exc.column is None or exc.column >= 1
        assert str(exc).startswith(f"<input>:{exc.line}:")
        return
    assert isinstance(mocap, Mocap)
    clip = mocap.clip
    assert clip.n_frames >= 1 and clip.rotations.shape == (clip.n_frames, mocap.skeleton.n_bones, 4)
    assert np.isfinite(clip.rotations).all() and np.isfinite(clip.root_positions).all()
    assert np.isfinite(mocap.skeleton.rest_offsets).all()


@st.composite
def corrupted(draw):
    data = bytearray(draw(st.sampled_from(BLOBS)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "splice", "mutate", "insert", "delete"]))
        n = len(data)
        pos = draw(st.integers(0, max(n - 1, 0)))
        if op == "truncate":
            del data[pos:]
        elif op == "splice":
            other = draw(st.sampled_from(BLOBS))
            a = draw(st.integers(0, len(other) - 1))
            b = draw(st.integers(a, min(len(other), a + 3000)))
            data[pos:pos + draw(st.integers(0, 3000))] = other[a:b]
        elif op == "mutate":
            for _ in range(draw(st.integers(1, 8))):
                if data:
                    data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        elif op == "insert":
            data[pos:pos] = draw(st.sampled_from(INTERESTING))
        else:
            del data[pos:pos + draw(st.integers(1, 50))]
    return bytes(data)


@needs_corpus
@settings(max_examples=150, deadline=1000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(corrupted())
def test_corrupted_corpus_files_end_cleanly(data):
    check(data)


@settings(max_examples=60, deadline=1000)
@given(st.binary(max_size=300))
def test_random_bytes_end_cleanly(data):
    check(b"HIERARCHY\nROOT a\n{\n" + data)
    check(data)


@needs_corpus
@pytest.mark.parametrize("cut", [0.1, 0.3, 0.5, 0.7, 0.9, 0.999])
def test_truncation_points(cut):
    for blob in BLOBS[:10]:
        check(blob[: int(len(blob) * cut)])


def test_deep_nesting_does_not_recurse(tmp_path):
    depth = 5000
    text = "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    text += "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(1, depth))
    text += "}\n" * depth + "MOTION\nFrames: 1\nFrame Time: 0.1\n" + " ".join(["1"] * (3 * depth)) + "\n"
    mocap = BvhDocument.parse(text).compile()
    assert mocap.skeleton.n_bones == depth
    save_bvh(mocap, tmp_path / "deep.bvh")  # the writer is iterative too
    check(text[:-5000].encode())


# ---------------------------------------------------------------- hardening classes (generated files)
# Sizes, zero channels, values beyond float32 and depth: each generated file must load to a clip that
# stays finite in float32 (what the runtime stores) and whose size is bounded by the file's, or end
# in a located BvhError. Independent of the shared corpus.

HUGE_NUMBERS = ["1e308", "-1e308", "3.5e38", "-3.4028236e38", "3.4e38", "1e39", "1e-320", "1e38", "0", "7", "-2.5"]
COUNTS = ["0", "1", "3", "6", "7", "99999999999", "9" * 19, "9" * 5000, "000000000000000000003", "+2"]


def check_bounded(data: bytes) -> None:
    check(data)
    try:
        mocap = BvhDocument.parse(data).compile()
    except BvhError:
        return
    clip = mocap.clip
    assert clip.n_frames <= max(1, len(data))  # no frame count beyond what the file can hold
    assert np.isfinite(mocap.skeleton.rest_offsets.astype(np.float32)).all()
    assert np.isfinite(clip.root_positions.astype(np.float32)).all()
    assert np.isfinite(clip.rotations.astype(np.float32)).all()
    if clip.translations is not None:
        assert np.isfinite(clip.translations.astype(np.float32)).all()
    pos = local_to_model(mocap.skeleton, clip.rotations.astype(np.float32), None if clip.translations is None
                         else clip.translations.astype(np.float32), clip.root_positions.astype(np.float32))[1]
    assert np.isfinite(pos).all()  # float32 forward kinematics does not overflow


@st.composite
def generated(draw):
    rare = st.integers(0, 39).map(lambda k: k == 0)  # most values are ordinary, a few hostile
    number = rare.flatmap(lambda r: st.sampled_from(HUGE_NUMBERS) if r else st.floats(-1e3, 1e3).map(repr))
    n_joints = draw(st.integers(1, 6))
    chan_names = ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
    lines = ["HIERARCHY"]
    n_channels = 0
    depth = 0
    for j in range(n_joints):
        lines.append(("ROOT" if j == 0 else "JOINT") + f" j{j}")
        lines.append("{")
        lines.append("OFFSET " + " ".join(draw(number) for _ in range(3)))
        k = draw(st.integers(0, 6))
        count = draw(st.sampled_from(COUNTS)) if draw(st.integers(0, 14)) == 0 else str(k)
        lines.append(f"CHANNELS {count} " + " ".join(draw(st.permutations(chan_names))[:k]))
        n_channels += k
        depth += 1
        if draw(st.booleans()) and j < n_joints - 1:  # close some joints: siblings, not only chains
            if draw(st.booleans()):
                lines += ["End Site", "{", "OFFSET " + " ".join(draw(number) for _ in range(3)), "}"]
            if depth > 1:
                lines.append("}")
                depth -= 1
    lines += ["}"] * depth
    frames = draw(rare.flatmap(lambda r: st.sampled_from(COUNTS) if r else st.integers(0, 4).map(str)))
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {draw(st.sampled_from(['0.1'] * 6 + ['1e300', '1e-320', '0.0083']))}"]
    for _ in range(draw(st.integers(0, 4))):
        lines.append(" ".join(draw(number) for _ in range(n_channels)))
    text = "\n".join(lines) + "\n" * draw(st.integers(0, 5))
    return text.encode()


@settings(max_examples=250, deadline=2000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(generated())
def test_generated_files_with_hostile_sizes_and_values_end_cleanly(data):
    check_bounded(data)


@pytest.mark.parametrize("count", ["9" * 5000, "9" * 19, "0" * 30 + "3"])
def test_integer_sizes(count):
    base = ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n}\nMOTION\n"
            "Frames: 1\nFrame Time: 0.1\n1 2 3\n")
    check_bounded(base.replace("Frames: 1", f"Frames: {count}").encode())
    check_bounded(base.replace("CHANNELS 3", f"CHANNELS {count}").encode())


@pytest.mark.parametrize("frames", ["1000000000000", "99999999999999999", "0"])
def test_zero_channels_everywhere(frames):
    text = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\nJOINT b\n{\nOFFSET 0 1 0\nCHANNELS 0\n}\n}\n"
    data = (text + f"MOTION\nFrames: {frames}\nFrame Time: 0.1\n").encode()
    check_bounded(data)
    assert BvhDocument.parse(data).compile().clip.n_frames == 1


@pytest.mark.parametrize("depth", [MAX_DEPTH, MAX_DEPTH + 1])
def test_depth_at_the_limit(depth):
    text = "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 0\n"
    text += "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n" for i in range(1, depth))
    text += "}\n" * depth
    check(text.encode())
    if depth > MAX_DEPTH:
        with pytest.raises(BvhError, match="MAX_DEPTH"):
            BvhDocument.parse(text)
