"""Features (against an unrolled-loop reference built with scipy), exclusion of frames without a
future, tags, normalisation, and the .npz round trip with its stale-file refusal."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.errors import LociValueError
from loci_ecs.matching import (GROUPS, MatchingDatabase, build_database, clip_features, clip_loops, expected_hash,
                               group_slices, horizon_frames)
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.procedural import humanoid, locomotion_clips


@pytest.fixture(scope="module")
def skel_clips():
    s = humanoid()
    return s, locomotion_clips(s)


def _unrolled(clip: SampledClip, cycles: int) -> SampledClip:
    """The loop played ``cycles`` times as one plain clip: each cycle moved by the seam's rigid motion."""
    q, p = clip.rotations, clip.root_positions
    period = clip.n_frames - 1
    r0, rp = Rotation.from_quat(q[0, 0]), Rotation.from_quat(q[period, 0])
    # world motion M with M(frame 0) = frame P, rotation about +Y only (the root's twist)
    def yaw(r):
        v = r.apply([0.0, 0.0, 1.0])
        return np.arctan2(v[0], v[2])
    m = Rotation.from_euler("y", yaw(rp) - yaw(r0))
    t = p[period] - m.apply(p[0])
    t[1] = 0.0
    rots, roots = [q[:period]], [p[:period]]
    mk, tk = Rotation.identity(), np.zeros(3)
    for _ in range(cycles - 1):
        mk, tk = m * mk, m.apply(tk) + t
        rr = q[:period].copy()
        rr[:, 0] = (mk * Rotation.from_quat(q[:period, 0])).as_quat()
        rots.append(rr)
        roots.append(mk.apply(p[:period]) + tk)
    return SampledClip(clip.frame_time, np.concatenate(rots), np.concatenate(roots), name=clip.name)


@pytest.mark.parametrize("name", ["walk", "turn_left", "run"])
def test_loop_features_equal_an_unrolled_reference(skel_clips, name):
    s, clips = skel_clips
    clip = clips[name]
    assert clip_loops(clip)
    looped = clip_features(s, clip, loop=True)
    long = _unrolled(clip, 5)
    plain = clip_features(s, long, loop=False)
    period = clip.n_frames - 1
    mid = plain.features[2 * period:3 * period]   # the third cycle: every horizon has a future
    np.testing.assert_allclose(looped.features[:period], mid, atol=2e-6)
    assert looped.searchable[:period].all() and not looped.searchable[period]


def test_non_looping_clip_excludes_frames_without_future(skel_clips):
    s, clips = skel_clips
    clip = clips["walk"]
    long = _unrolled(clip, 3)
    f = clip_features(s, long, loop=False)
    h = horizon_frames(long.frame_time)
    assert h.tolist() == [10, 20, 30]  # 20/40/60 frames at 60 Hz, at 30 Hz
    n = long.n_frames
    assert f.searchable.sum() == n - 30 and not f.searchable[n - 30:].any() and f.searchable[: n - 30].all()
    assert not clip_loops(long)
    # at 60 Hz the horizons are the nominal ones
    assert horizon_frames(1 / 60).tolist() == [20, 40, 60]


def test_walk_features_are_in_the_heading_frame(skel_clips):
    s, clips = skel_clips
    db = build_database(clips, s, scheduler="serial")
    walk = db.raw_features[db.clip_frames("walk")][:-1]
    g = group_slices()
    # a straight walk at 1.4 m/s: the 1 s future is ~1.4 m straight ahead (+Z of the heading frame)
    fut = walk[:, g["trajectory_position"]][:, 4:6]
    # (the gait sways its heading by about 5 degrees, so the lateral offset reaches 0.11 m)
    assert np.all(np.abs(fut[:, 1] - 1.4) < 0.05) and np.all(np.abs(fut[:, 0]) < 0.15)
    hip = walk[:, g["hip_velocity"]]
    assert abs(hip[:, 2].mean() - 1.4) < 0.05
    # rotate a clip's world by 90 degrees: features in the heading frame do not change
    c = clips["walk"]
    rot = Rotation.from_euler("y", 90, degrees=True)
    q = c.rotations.copy()
    q[:, 0] = (rot * Rotation.from_quat(q[:, 0])).as_quat()
    turned = dataclasses.replace(c, rotations=q, root_positions=rot.apply(c.root_positions))
    a = clip_features(s, c, loop=True).features
    b = clip_features(s, turned, loop=True).features
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_normalisation_and_weights(skel_clips):
    s, clips = skel_clips
    db = build_database(clips, s, scheduler="serial", weights={"foot_velocity": 2.0, "hip_velocity": 0.0})
    x = db.raw_features[db.searchable]
    for (grp, sl), w in zip(group_slices().items(), db.weights):
        z = (x[:, sl] - x[:, sl].mean(0)) / (np.sqrt(np.mean(x[:, sl].var(0))))
        if w == 0:
            assert np.all(db.features[db.searchable][:, sl] == 0)
        else:
            np.testing.assert_allclose(db.features[db.searchable][:, sl], z * w, atol=1e-4)
    with pytest.raises(LociValueError, match="Unknown feature group"):
        build_database(clips, s, scheduler="serial", weights={"feet": 1.0})
    assert len(GROUPS) == 5


def test_tags_restrict_frames(skel_clips):
    s, clips = skel_clips
    db = build_database(clips, s, scheduler="serial",
                        tags={"idle": "idle", "walk": [("locomotion", 0, 10), ("slow", 5, 20)]})
    idle, walk = db.clip_frames("idle"), db.clip_frames("walk")
    m_idle = db.tag_mask("idle")
    assert np.all((db.frame_tags[idle][:-1] & m_idle) != 0)
    assert np.all((db.frame_tags[walk][20:]) == 0)          # outside its ranges: not searchable
    assert np.all(db.frame_tags[walk][5:10] == (db.tag_mask("locomotion") | db.tag_mask("slow")))
    assert np.all(db.frame_tags[db.clip_frames("run")][:-1] == db.tag_mask("default"))
    with pytest.raises(LociValueError, match="not among the clips"):
        build_database(clips, s, scheduler="serial", tags={"jog": "x"})
    with pytest.raises(LociValueError, match="outside"):
        build_database(clips, s, scheduler="serial", tags={"walk": [("a", 0, 99)]})
    with pytest.raises(LociValueError, match="Unknown tag"):
        db.tag_mask("dance")


def test_npz_round_trip_and_stale_refused(skel_clips, tmp_path):
    s, clips = skel_clips
    tags = {"idle": "idle"}
    db = build_database(clips, s, scheduler="serial", tags=tags)
    path = db.save(tmp_path / "db.npz")
    back = MatchingDatabase.load(path, clips=clips, skeleton=s, tags=tags)
    for k in ("features", "raw_features", "frame_tags", "rotations", "root_velocity", "mean", "scale", "contacts"):
        assert np.array_equal(getattr(db, k), getattr(back, k)), k
    for k in db.search._fields:
        assert np.array_equal(getattr(db.search, k), getattr(back.search, k)), k
    assert back.clip_names == db.clip_names and back.tag_names == db.tag_names
    assert back.content_hash == db.content_hash == expected_hash(clips, s, tags=tags)
    # a changed clip (one frame nudged) makes the file stale
    changed = dict(clips)
    rot = clips["run"].rotations.copy()
    rot[3, 5] = Rotation.from_euler("x", 2, degrees=True).as_quat()
    changed["run"] = dataclasses.replace(clips["run"], rotations=rot)
    with pytest.raises(LociValueError, match="stale"):
        MatchingDatabase.load(path, clips=changed, skeleton=s, tags=tags)
    with pytest.raises(LociValueError, match="stale"):
        MatchingDatabase.load(path, clips=clips, skeleton=s, tags={"idle": "rest"})
    with pytest.raises(LociValueError, match="stale"):
        MatchingDatabase.load(path, expect_hash="0" * 64)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(LociValueError, match="not a matching database"):
        MatchingDatabase.load(tmp_path / "junk.npz")


def test_bvh_folder_database(bvh_dir):
    files = sorted(bvh_dir.glob("accad_Female1_*.bvh"))
    if not files:
        pytest.skip("no ACCAD Female1 files")
    db = build_database(files[:4], scheduler="serial")
    assert db.n_frames == sum(int(f.read_text().split("Frames:")[1].split()[0]) for f in files[:4])
    assert db.clip_names == tuple(f.stem for f in files[:4])
    assert not db.clip_loop.any()
    # each clip keeps frames with a 1 s future only (30 frames at 30 Hz)
    for c, name in enumerate(db.clip_names):
        sl = db.clip_frames(name)
        assert db.searchable[sl].sum() == max(0, sl.stop - sl.start - 30)
