"""The database sampling kernels (loci_ecs/matching/sampling.py) against a per-actor numpy / scipy
reference of the same maths: nlerp between a playhead's two frames, offsets stored at a switch as
doubled Gibbs vectors, a critically damped spring on them, ``normalise((x / 2, 1) * pose)``."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.matching import build_database, inertial_state, inertialize_transition, inertialize_update, pose_buffers
from loci_ecs.matching.inertialize import SETTLED
from loci_ecs.matching.sampling import sample_frames, sample_inertialized, shown_rates
from loci_ecs.procedural import humanoid, locomotion_clips

DT = 1.0 / 60.0


@pytest.fixture(scope="module")
def db():
    s = humanoid()
    return build_database(locomotion_clips(s), s, scheduler="serial")


def _tables(db, kind):
    """The database's playback tables, or the same with random unit rotations (so consecutive frames
    often lie on opposite hemispheres and the nlerp's sign flip is exercised)."""
    pb = db.playback
    if kind == "clips":
        return pb
    q = Rotation.random(pb.rotations.shape[0] * pb.rotations.shape[1], random_state=9).as_quat()
    return pb._replace(rotations=np.ascontiguousarray(q.reshape(pb.rotations.shape), np.float32))


def _ref_sample(pb, p):
    """(B, 4) rotations, (B, 3) rates, (4,) root, (4,) root rate at packed playhead p, float64."""
    i = int(np.floor(p))
    u = p - i
    c = pb.frame_clip[i]
    last = pb.clip_offset[c] + pb.clip_n_frames[c] - 1
    j = i + 1
    if j > last:
        j, u = last, 0.0
    qa = pb.rotations[i].astype(np.float64)
    qb = pb.rotations[j].astype(np.float64)
    qb = np.where(np.sum(qa * qb, -1, keepdims=True) < 0.0, -qb, qb)
    q = (1 - u) * qa + u * qb
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    h = pb.root_height.astype(np.float64)
    root = np.r_[(1 - u) * h[i] + u * h[j], pb.root_velocity[i]]
    ft = pb.clip_frame_time[c]
    rate = np.zeros(4)
    if j > i:
        rate[0] = (h[j] - h[i]) / ft
    elif i > pb.clip_offset[c]:
        rate[0] = (h[i] - h[i - 1]) / ft
    return q, pb.angular_velocity[i].astype(np.float64), root, rate


def _spring(x, v, h, dt):
    """Holden's decay_spring_damper_exact, numpy float64 (independent of the kernels' matrix form)."""
    y = 2.0 * np.log(2.0) / h
    j = v + y * x
    e = np.exp(-y * dt)
    return e * (x + j * dt), e * (v - j * y * dt)


def _gibbs2(src_q, dst_q):
    """Doubled Gibbs vector 2 tan(angle / 2) axis of src * conj(dst), per bone, via scipy."""
    q = (Rotation.from_quat(src_q) * Rotation.from_quat(dst_q).inv()).as_quat()
    q *= np.sign(q[:, 3:4] + (q[:, 3:4] == 0))
    return 2.0 * q[:, :3] / q[:, 3:4]


def _apply(x, q):
    """normalise((x / 2, 1) * q) as scipy rotations, (B, 4)."""
    off = Rotation.from_quat(np.c_[0.5 * x, np.ones(len(x))])
    return (off * Rotation.from_quat(q)).as_quat()


def _angle_deg(a, b):
    return np.degrees((Rotation.from_quat(np.asarray(a, np.float64)).inv()
                       * Rotation.from_quat(np.asarray(b, np.float64))).magnitude())


@pytest.mark.parametrize("kind", ["clips", "random"])
def test_sample_frames_matches_the_nlerp_reference(db, kind):
    pb = _tables(db, kind)
    rng = np.random.default_rng(1)
    n, b = 40, db.n_bones
    heads = rng.uniform(0, pb.rotations.shape[0] - 1, n)
    heads[:3] = [pb.clip_offset[1] + pb.clip_n_frames[1] - 1, pb.clip_offset[0], pb.clip_offset[2] + 0.5]
    heads[5] = -1.0   # no destination: the row is left as it is
    out = pose_buffers(n, b)
    out.rotations[5] = 7.0
    rows = np.arange(n, dtype=np.int64)
    sample_frames(pb, heads, rows, n, out)
    assert np.all(out.rotations[5] == 7.0)
    for a in range(n):
        if a == 5:
            continue
        q, w, root, rate = _ref_sample(pb, heads[a])
        got = out.rotations[a].astype(np.float64)
        got *= np.sign(np.sum(got * q, -1, keepdims=True))
        assert np.abs(got - q).max() < 1e-6, a
        assert np.abs(np.linalg.norm(got, axis=-1) - 1).max() < 1e-6
        np.testing.assert_array_equal(out.angular_velocity[a], pb.angular_velocity[int(np.floor(heads[a]))])
        np.testing.assert_allclose(out.root[a], root, atol=1e-5)
        np.testing.assert_allclose(out.root_rate[a], rate, atol=1e-4)


@pytest.mark.parametrize("kind", ["clips", "random"])
def test_sample_inertialized_matches_the_reference_through_a_decay(db, kind):
    """A real switch (shown pose -> another frame), then frames of decay with half-lives that change
    on the way: the one-pass kernel against scipy / numpy per actor, and against the two-pass form."""
    pb = _tables(db, kind)
    rng = np.random.default_rng(2)
    n, b = 24, db.n_bones
    nf = pb.rotations.shape[0]
    rows = np.arange(n, dtype=np.int64)
    src, dst = pose_buffers(n, b), pose_buffers(n, b)
    src_heads = rng.uniform(0, nf - 1, n)
    heads = rng.uniform(0, nf - 1, n)
    sample_frames(pb, src_heads, rows, n, src)
    sample_frames(pb, heads, rows, n, dst)
    src.root[:] += rng.normal(0, 0.2, (n, 4)).astype(np.float32)  # root offsets too
    src.root_rate[:] += rng.normal(0, 0.5, (n, 4)).astype(np.float32)
    switch = np.ones(n, bool)
    switch[3] = False   # never switches: no offsets, plain sampling
    st = inertial_state(n, b)
    inertialize_transition(st, src, dst, rows, n, switch)
    # the reference offsets, float64
    x = np.zeros((n, b, 3))
    v = np.zeros((n, b, 3))
    rx = np.zeros((n, 4))
    rv = np.zeros((n, 4))
    for a in range(n):
        if switch[a]:
            x[a] = _gibbs2(src.rotations[a].astype(np.float64), dst.rotations[a].astype(np.float64))
            v[a] = src.angular_velocity[a].astype(np.float64) - dst.angular_velocity[a]
            rx[a] = src.root[a].astype(np.float64) - dst.root[a]
            rv[a] = src.root_rate[a].astype(np.float64) - dst.root_rate[a]
    got = st.rot_offset.transpose(0, 2, 1).reshape(-1, 3).astype(np.float64)
    # the stored offset is that rotation (compared as rotations: near a half-turn the vector is ill-conditioned)
    ones = np.ones((len(got), 1))
    assert _angle_deg(np.c_[0.5 * got, ones], np.c_[0.5 * x.reshape(-1, 3), ones]).max() < 1e-3
    shown, two, play = pose_buffers(n, b), pose_buffers(n, b), pose_buffers(n, b)
    st2 = type(st)(*(f.copy() for f in st))
    work = np.zeros(n, np.int64)
    halflife = rng.uniform(0.05, 0.3, n)
    for f in range(12):
        if f == 6:
            halflife = rng.uniform(0.05, 0.3, n)  # a half-life that changes mid-decay is followed
        step = 0.0 if f == 0 else DT
        heads = heads + step / pb.clip_frame_time[pb.frame_clip[np.floor(heads).astype(int)]]
        heads = np.minimum(heads, nf - 1)
        x, v = _spring(x, v, halflife[:, None, None], step)
        rx, rv = _spring(rx, rv, halflife[:, None], step)
        shown.angular_velocity[:] = np.nan
        sample_inertialized(pb, heads, rows, n, st, halflife, step, shown, work)
        assert np.isnan(shown.angular_velocity).all()   # the per-frame pass leaves the rates alone
        shown_rates(pb, heads, st, rows, n, np.ones(n, bool), shown)   # what a switch reads
        sample_frames(pb, heads, rows, n, play)
        inertialize_update(st2, halflife, step, play, two)
        for a in range(n):
            q, w, root, rate = _ref_sample(pb, heads[a])
            want = _apply(x[a], q)
            if f == 0 and switch[a]:   # the offset starts at exactly the pose shown before the switch
                assert _angle_deg(shown.rotations[a], src.rotations[a]).max() < 2e-3, a
                np.testing.assert_allclose(shown.angular_velocity[a], src.angular_velocity[a], atol=1e-4)
            assert _angle_deg(shown.rotations[a], want).max() < 2e-4, (f, a)
            assert _angle_deg(two.rotations[a], want).max() < 2e-4, (f, a)
            np.testing.assert_allclose(shown.angular_velocity[a], w + v[a], atol=2e-4 * (1 + np.abs(v[a]).max()))
            np.testing.assert_allclose(shown.root[a], root + rx[a], atol=1e-4)
            np.testing.assert_allclose(shown.root_rate[a], rate + rv[a], atol=1e-3)
        np.testing.assert_array_equal(shown.rotations[3], play.rotations[3])   # no switch: exactly the sampling
        np.testing.assert_allclose(shown.rotations, two.rotations, atol=2e-6)
        np.testing.assert_allclose(shown.angular_velocity, two.angular_velocity, atol=1e-4)


def _switched(db, n, seed):
    """``n`` actors that switched from the pose at one random frame to another: (playback, rows,
    destination playheads, the source and destination PoseBuffers, the InertialState)."""
    pb = db.playback
    rng = np.random.default_rng(seed)
    nf = pb.rotations.shape[0]
    rows = np.arange(n, dtype=np.int64)
    src, dst = pose_buffers(n, db.n_bones), pose_buffers(n, db.n_bones)
    heads = rng.uniform(0, nf - 1, n)
    sample_frames(pb, rng.uniform(0, nf - 1, n), rows, n, src)
    sample_frames(pb, heads, rows, n, dst)
    st = inertial_state(n, db.n_bones)
    inertialize_transition(st, src, dst, rows, n, np.ones(n, bool))
    return pb, rows, heads, src, dst, st


def test_offsets_settle_to_exactly_the_sampling_and_a_subset_of_rows(db):
    n, b = 10, db.n_bones
    pb, rows, heads, src, dst, st = _switched(db, n, 3)
    shown, play = pose_buffers(n, b), pose_buffers(n, b)
    work = np.zeros(n, np.int64)
    halflife = np.full(n, 0.1)
    sub = np.array([7, 2, 4], np.int64)   # only these rows: the others keep what they show
    shown.rotations[:] = 3.0
    sample_inertialized(pb, heads, sub, 3, st, halflife, DT, shown, work)
    assert np.all(shown.rotations[[0, 1, 3, 5, 6, 8, 9]] == 3.0)
    assert st.decay[0, 0] == 1.0 and st.decay[7, 0] != 1.0   # untouched rows' springs do not advance
    for _ in range(600):   # 10 s: every offset settles and is dropped
        sample_inertialized(pb, heads, rows, n, st, halflife, DT, shown, work)
    assert not st.decay.any()
    sample_frames(pb, heads, rows, n, play)
    shown_rates(pb, heads, st, rows, n, np.ones(n, bool), shown)
    for f in play._fields:
        np.testing.assert_array_equal(getattr(shown, f), getattr(play, f))
    assert SETTLED < 1e-6


def test_a_half_turn_offset_stays_finite_and_starts_at_the_source(db):
    """A switch to the opposite of a bone's rotation (no finite Gibbs vector): the clamp keeps it
    finite, the first frame still shows the source, and it decays to the destination."""
    pb = db.playback
    n, b = 1, db.n_bones
    rows = np.zeros(1, np.int64)
    heads = np.array([5.0])
    dst = pose_buffers(n, b)
    sample_frames(pb, heads, rows, n, dst)
    src = pose_buffers(n, b)
    flip = Rotation.from_rotvec(np.tile([0.0, np.pi, 0.0], (b, 1)))
    src.rotations[0] = (flip * Rotation.from_quat(dst.rotations[0].astype(np.float64))).as_quat()
    st = inertial_state(n, b)
    inertialize_transition(st, src, dst, rows, n, np.ones(1, bool))
    assert np.all(np.isfinite(st.rot_offset))
    shown = pose_buffers(n, b)
    work = np.zeros(1, np.int64)
    sample_inertialized(pb, heads, rows, n, st, np.full(1, 0.1), 0.0, shown, work)
    assert _angle_deg(shown.rotations[0], src.rotations[0]).max() < 1e-2
    for _ in range(240):
        sample_inertialized(pb, heads, rows, n, st, np.full(1, 0.1), DT, shown, work)
        assert np.all(np.isfinite(shown.rotations))
    assert _angle_deg(shown.rotations[0], dst.rotations[0]).max() < 1e-3


def test_shown_rates_fills_only_the_switching_rows_with_the_frames_and_offsets_rates(db):
    """The rates a switch reads: the frame's plus the offsets' (float32, as the decay kernel computes
    them), for the switching rows with a playhead only; every other row keeps what it held."""
    n, b = 12, db.n_bones
    pb, rows, heads, src, dst, st = _switched(db, n, 4)
    rng = np.random.default_rng(4)
    shown, work = pose_buffers(n, b), np.zeros(n, np.int64)
    for _ in range(3):
        sample_inertialized(pb, heads, rows, n, st, np.full(n, 0.1), DT, shown, work)
    switch = rng.random(n) < 0.5
    switch[[0, 1]] = True, False
    heads[0] = -1.0   # no destination: left as it is
    shown.angular_velocity[:] = 7.0
    shown_rates(pb, heads, st, rows, n, switch, shown)
    for a in range(n):
        if not switch[a] or heads[a] < 0:
            assert np.all(shown.angular_velocity[a] == 7.0), a
            continue
        i = int(np.floor(heads[a]))
        m10, m11 = np.float32(st.decay[a, 2]), np.float32(st.decay[a, 3])
        want = pb.angular_velocity[i] + (m10 * st.rot_offset[a].T + m11 * st.rot_offset_vel[a].T)
        np.testing.assert_allclose(shown.angular_velocity[a], want, rtol=1e-6, atol=1e-6)
        assert np.abs(shown.angular_velocity[a] - pb.angular_velocity[i]).max() > 1e-3   # the offsets' share is there
