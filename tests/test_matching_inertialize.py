"""Inertialized switches keep joint positions and velocities continuous; a hard cut and a short
crossfade (the negative controls) do not pass the same check."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.fk import local_to_model
from loci_ecs.matching import (build_database, inertial_state, inertialize_transition, inertialize_update,
                               pose_buffers, sample_frames)
from loci_ecs.matching.inertialize import decay_spring
from loci_ecs.procedural import humanoid, locomotion_clips

DT = 1.0 / 60.0
BEFORE, AFTER = 20, 40


@pytest.fixture(scope="module")
def setup():
    s = humanoid()
    db = build_database(locomotion_clips(s), s, scheduler="serial")
    return s, db


def _sample(db, head):
    buf = pose_buffers(1, db.n_bones)
    sample_frames(db.playback, np.array([head], float), np.zeros(1, np.int64), 1, buf)
    return buf


def _positions(s, rotations, heights):
    rot = np.asarray(rotations, np.float64)
    root = np.zeros((rot.shape[0], 3))
    root[:, 1] = heights
    _, pos = local_to_model(s, rot, None, root)
    return pos


def _advance(db, head, dt):
    c = db.frame_clip[int(head)]
    off, n = db.clip_offset[c], db.clip_n_frames[c]
    head += dt / db.clip_frame_time[c]
    if db.clip_loop[c]:
        while head >= off + n - 1:
            head -= n - 1
    return head


def _play(db, start, frames):
    head, rots, hs = float(start), [], []
    for _ in range(frames):
        b = _sample(db, head)
        rots.append(b.rotations[0].copy())
        hs.append(b.root[0, 0])
        head = _advance(db, head, DT)
    return np.array(rots), np.array(hs), head


def _switch_sequence(db, a0, b0, mode, fade=6):
    """Joint rotations/heights at 60 Hz: BEFORE frames of clip A from a0, then AFTER frames of B from b0."""
    rots, hs, head_a = _play(db, a0, BEFORE)
    off = inertial_state(1, db.n_bones)
    shown = pose_buffers(1, db.n_bones)
    last = _sample(db, _advance(db, head_a, -DT))  # what was shown at the last frame before the switch
    for f in last._fields:
        getattr(shown, f)[...] = getattr(last, f)
    head_b = float(b0)
    if mode == "inertialize":
        dest = _sample(db, head_b)
        inertialize_transition(off, shown, dest, np.zeros(1, np.int64), 1, np.ones(1, bool))
    out_r, out_h = [], []
    half = np.full(1, 0.1)
    for k in range(AFTER):
        head_b = _advance(db, head_b, DT)
        play = _sample(db, head_b)
        if mode == "inertialize":
            inertialize_update(off, half, DT, play, shown)
            out_r.append(shown.rotations[0].copy())
            out_h.append(shown.root[0, 0])
        elif mode == "cut":
            out_r.append(play.rotations[0].copy())
            out_h.append(play.root[0, 0])
        else:  # crossfade: A keeps playing under a linear fade to B
            a = _sample(db, head_a)
            head_a = _advance(db, head_a, DT)
            w = min(1.0, (k + 1) / fade)
            qa, qb = a.rotations[0].astype(np.float64), play.rotations[0].astype(np.float64)
            qb = np.where(np.sum(qa * qb, -1, keepdims=True) < 0, -qb, qb)
            q = (1 - w) * qa + w * qb
            out_r.append(q / np.linalg.norm(q, axis=-1, keepdims=True))
            out_h.append((1 - w) * a.root[0, 0] + w * play.root[0, 0])
    return np.concatenate([rots, np.array(out_r)]), np.concatenate([hs, np.array(out_h)])


def _continuity(s, db, a_clip, b_clip, rots, hs):
    """(position jump ratio, velocity jump ratio) at the switch, against the clips' own per-frame changes."""
    pos = _positions(s, rots, hs)
    ref_d1, ref_d2 = 0.0, 0.0
    for name in (a_clip, b_clip):
        sl = db.clip_frames(name)
        r, h, _ = _play(db, sl.start, 2 * (sl.stop - sl.start))
        p = _positions(s, r, h)
        ref_d1 = max(ref_d1, np.linalg.norm(np.diff(p, axis=0), axis=-1).max())
        ref_d2 = max(ref_d2, np.linalg.norm(np.diff(p, 2, axis=0), axis=-1).max())
    sw = BEFORE - 1  # last frame of A; sw + 1 is the first shown after the switch
    d1 = np.linalg.norm(pos[sw + 1] - pos[sw], axis=-1).max()
    # velocity continuity: second differences over the frames around the switch
    d2 = max(np.linalg.norm(pos[k + 1] - 2 * pos[k] + pos[k - 1], axis=-1).max() for k in range(sw, sw + 3))
    return d1 / ref_d1, d2 / ref_d2


def _worst_destination(s, db, a0, b_clip):
    """The destination frame of B whose pose differs most from A's pose at the switch."""
    rots, hs, head = _play(db, a0, BEFORE)
    pa = _positions(s, rots[-1:], hs[-1:])[0]
    sl = db.clip_frames(b_clip)
    best, dist = sl.start, -1.0
    for f in range(sl.start, sl.stop - 1):
        b = _sample(db, f)
        d = np.linalg.norm(_positions(s, b.rotations, b.root[:, 0])[0] - pa, axis=-1).max()
        if d > dist:
            best, dist = f, d
    return best


@pytest.mark.parametrize("a_clip,b_clip", [("walk", "run"), ("idle", "walk"), ("run", "turn_left")])
def test_inertialized_switch_is_continuous_and_controls_fail(setup, a_clip, b_clip):
    s, db = setup
    a0 = db.clip_frames(a_clip).start + 3
    b0 = _worst_destination(s, db, a0, b_clip)
    jump, accel = _continuity(s, db, a_clip, b_clip, *_switch_sequence(db, a0, b0, "inertialize"))
    assert jump <= 1.5 and accel <= 1.5, (jump, accel)
    cut = _continuity(s, db, a_clip, b_clip, *_switch_sequence(db, a0, b0, "cut"))
    fade = _continuity(s, db, a_clip, b_clip, *_switch_sequence(db, a0, b0, "crossfade", fade=6))
    assert cut[0] > 1.5 or cut[1] > 1.5, cut
    assert fade[0] > 1.5 or fade[1] > 1.5, fade


def test_offsets_decay_to_the_destination(setup):
    s, db = setup
    src = _sample(db, db.clip_frames("walk").start + 4)
    dst = _sample(db, db.clip_frames("run").start + 9)
    off = inertial_state(1, db.n_bones)
    inertialize_transition(off, src, dst, np.zeros(1, np.int64), 1, np.ones(1, bool))
    # the stored offset reproduces the source exactly: exp(off) * dst == src
    shown = pose_buffers(1, db.n_bones)
    inertialize_update(off, np.full(1, 0.1), 0.0, dst, shown)
    a = Rotation.from_quat(shown.rotations[0].astype(np.float64))
    b = Rotation.from_quat(src.rotations[0].astype(np.float64))
    assert np.degrees((a.inv() * b).magnitude()).max() < 0.05
    np.testing.assert_allclose(shown.angular_velocity, src.angular_velocity, atol=1e-4)
    # after 10 half-lives the offset is gone
    for _ in range(60):
        inertialize_update(off, np.full(1, 0.1), DT, dst, shown)
    a = Rotation.from_quat(shown.rotations[0].astype(np.float64))
    c = Rotation.from_quat(dst.rotations[0].astype(np.float64))
    assert np.degrees((a.inv() * c).magnitude()).max() < 0.1


def test_decay_spring_halflife():
    """With zero rate the offset has the critically damped shape x0 e^(-yt) (1 + yt), y = 2 ln2 / h."""
    h, x0 = 0.1, 1.0
    x, v = x0, 0.0
    t = 0.0
    for _ in range(30):
        x, v = decay_spring(x, v, h, DT)
        t += DT
    y = 2 * np.log(2) / h
    assert x == pytest.approx(x0 * np.exp(-y * t) * (1 + y * t), rel=1e-9)


def test_update_equals_the_per_bone_reference_and_settles_to_a_copy():
    """inertialize_update against decay_spring per channel and scipy's rotation product per bone
    (float64 loop): the doubled Gibbs offset x applied as normalise((x / 2, 1) * dst); offsets that
    fall under SETTLED are dropped, and from then on the shown pose is the playing one, exactly."""
    from scipy.spatial.transform import Rotation

    from loci_ecs.kernels.spring import decay_spring
    from loci_ecs.matching.inertialize import SETTLED, inertial_state, inertialize_update, pose_buffers

    rng = np.random.default_rng(3)
    n, b, dt = 5, 7, 1.0 / 60.0
    dst = pose_buffers(n, b)
    dst.rotations[:] = Rotation.random(n * b, random_state=4).as_quat().reshape(n, b, 4)
    dst.angular_velocity[:] = rng.normal(size=(n, b, 3))
    dst.root[:] = rng.normal(size=(n, 4))
    st = inertial_state(n, b)
    st.rot_offset[1:] = rng.normal(0, 0.6, (n - 1, 3, b))
    st.rot_offset_vel[1:] = rng.normal(0, 3, (n - 1, 3, b))
    st.root_offset[1:] = rng.normal(size=(n - 1, 4))
    st.decay[1:] = (1.0, 0.0, 0.0, 1.0)   # as a switch leaves it
    st.extent[1:, 0] = np.maximum(np.abs(st.rot_offset[1:]).max(axis=(1, 2)), np.abs(st.root_offset[1:]).max(axis=1))
    st.extent[1:, 1] = np.abs(st.rot_offset_vel[1:]).max(axis=(1, 2))
    h = np.array([0.1, 0.1, 0.05, 0.2, 0.3])
    x = st.rot_offset.transpose(0, 2, 1).astype(np.float64)
    v = st.rot_offset_vel.transpose(0, 2, 1).astype(np.float64)
    out = pose_buffers(n, b)
    for _ in range(3):
        inertialize_update(st, h, dt, dst, out)
        for a in range(n):
            x[a], v[a] = decay_spring(x[a], v[a], h[a], dt)
            off = Rotation.from_quat(np.c_[0.5 * x[a], np.ones(b)])
            want = (off * Rotation.from_quat(dst.rotations[a])).as_quat()
            got = out.rotations[a].astype(np.float64)
            got *= np.sign(np.sum(got * want, axis=-1, keepdims=True))
            assert np.abs(got - want).max() < 2e-6, a
            assert np.abs(out.angular_velocity[a] - (dst.angular_velocity[a] + v[a])).max() < 1e-4
    assert np.array_equal(out.rotations[0], dst.rotations[0])   # no offset: a plain copy
    for _ in range(600):                                        # 10 s: every offset settles
        inertialize_update(st, h, dt, dst, out)
    assert not st.decay.any()
    assert np.array_equal(out.rotations, dst.rotations) and np.array_equal(out.root, dst.root)
    assert SETTLED < 1e-6
