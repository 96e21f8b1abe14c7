"""Fuzzing the BVH loader: truncated, spliced and mutated corpus files end in a clean Mocap or a
BvhError that carries a line number; nothing else escapes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import SHARED_DATA
from loci_ecs.io import BvhDocument, BvhError, Mocap, save_bvh

SMALL = sorted(p for p in (SHARED_DATA / "bvh").glob("*.bvh") if p.stat().st_size < 40_000) if SHARED_DATA else []
BLOBS = [p.read_bytes() for p in SMALL]
INTERESTING = [b"{", b"}", b" ", b"\n", b"\r", b"\t", b"-", b".", b"e", b"1e999", b"nan", b"End Site", b"JOINT x",
               b"OFFSET", b"CHANNELS 3", b"CHANNELS 9", b"MOTION", b"Frames: 99999999", b"Frame Time: -1", b"ROOT",
               b"\xff\xfe", b"\x00", b"Xrotation", b"Yposition", b"abc", b"0", b"9" * 400]

pytestmark = pytest.mark.skipif(not BLOBS, reason="shared BVH corpus not found")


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


@settings(max_examples=150, deadline=1000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(corrupted())
def test_corrupted_corpus_files_end_cleanly(data):
    check(data)


@settings(max_examples=60, deadline=1000)
@given(st.binary(max_size=300))
def test_random_bytes_end_cleanly(data):
    check(b"HIERARCHY\nROOT a\n{\n" + data)
    check(data)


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
