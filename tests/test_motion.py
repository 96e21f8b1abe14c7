"""Motions: the protocol, SampledClip and KeyedMotion sampling (nlerp, slerp, C1 cubic), look-ahead."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from loci_ecs.math import quat_from_axis_angle
from loci_ecs.motion import KeyedMotion, LookAhead, Marker, Motion, SampledClip, look_ahead
from loci_ecs.pose import Pose
from loci_ecs.skeleton import Skeleton


def unit(rng, shape):
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def smooth_keys(rng, k=7, b=3):
    """Keys whose neighbours are < 90 degrees apart, at irregular times."""
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 0.6, k - 1))])
    rv = np.cumsum(rng.normal(scale=0.5, size=(k, b, 3)), axis=0)
    rot = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(k, b, 4)
    return times, rot, rng.normal(size=(k, 3))


def ang(a, b):
    """Rotation angle between unit quaternions, accurate near 0 (arctan form, sign-independent)."""
    s = np.where(np.sum(a * b, -1, keepdims=True) < 0, -1.0, 1.0)
    return 4 * np.arctan2(np.linalg.norm(a - s * b, axis=-1), np.linalg.norm(a + s * b, axis=-1))


# -- validation first -------------------------------------------------------------------------
def test_keyed_motion_validates_inputs():
    q = np.zeros((2, 1, 4))
    q[..., 3] = 1
    with pytest.raises(ValueError, match="strictly increasing"):
        KeyedMotion([0.0, 0.0], q, np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"shape \(2, n_bones, 4\)"):
        KeyedMotion([0.0, 1.0], q[:1], np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        KeyedMotion([0.0, 1.0], q, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="interpolation"):
        KeyedMotion([0.0, 1.0], q, np.zeros((2, 3)), interpolation="bezier")
    km = KeyedMotion([0.0, 1.0], q, np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"out_rotations"):
        km.sample(0.5, np.zeros((2, 4)), np.zeros(3))
    with pytest.raises(ValueError, match="k >= 1"):
        km.look_ahead(0.0, 0, 0.1)


def test_builtin_and_user_motions_satisfy_the_protocol():
    q = np.zeros((2, 1, 4))
    q[..., 3] = 1

    class Spin:
        duration = 2.0
        n_bones = 1
        markers = [Marker("tick", 1.0)]

        def sample(self, time, out_rotations, out_root):
            out_rotations[0] = quat_from_axis_angle([0, 1, 0], time)
            out_root[:] = (time, 0, 0)

    for m in (SampledClip(0.5, q, np.zeros((2, 3))), KeyedMotion([0, 1], q, np.zeros((2, 3))), Spin()):
        assert isinstance(m, Motion)
    assert not isinstance(object(), Motion)


# -- SampledClip ------------------------------------------------------------------------------
def test_sampled_clip_nlerp_and_slerp_match_scipy():
    rng = np.random.default_rng(0)
    q = unit(rng, (6, 4))
    root = rng.normal(size=(6, 3))
    clip = SampledClip(0.2, q, root)
    out = np.zeros((4, 4))
    r = np.zeros(3)
    for t in rng.uniform(-0.2, 1.2, 25):
        tc = min(max(t, 0), clip.duration)
        i = min(int(tc / 0.2), 4)
        u = tc / 0.2 - i
        clip.sample(t, out, r, "slerp")
        for b in range(4):
            s = Slerp([0, 1], Rotation.from_quat([q[i, b], q[i + 1, b]]))([u]).as_quat()[0]
            assert ang(out[b], s) < 1e-9
        np.testing.assert_allclose(r, (1 - u) * root[i] + u * root[i + 1])
        clip.sample(t, out, r)  # nlerp: same endpoints, shortest arc, between the two frames
        b1 = np.where(np.sum(q[i] * q[i + 1], -1, keepdims=True) < 0, -q[i + 1], q[i + 1])
        want = (1 - u) * q[i] + u * b1
        np.testing.assert_allclose(out, want / np.linalg.norm(want, axis=-1, keepdims=True), atol=1e-12)


def test_sampled_clip_cubic_passes_through_frames():
    rng = np.random.default_rng(1)
    times, rot, root = smooth_keys(rng, 8, 2)
    clip = SampledClip(0.1, rot, root)
    out = np.zeros((2, 4))
    r = np.zeros(3)
    for k in range(8):
        clip.sample(k * 0.1, out, r, "cubic")
        assert ang(out, rot[k]).max() < 1e-9
        np.testing.assert_allclose(r, root[k], atol=1e-12)


# -- KeyedMotion ------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["nlerp", "slerp", "cubic"])
def test_keyed_motion_passes_through_its_keys(kind):
    rng = np.random.default_rng(2)
    times, rot, root = smooth_keys(rng)
    km = KeyedMotion(times + 0.25, rot, root, interpolation=kind)
    out = np.zeros((3, 4))
    r = np.zeros(3)
    for k, t in enumerate(times + 0.25):
        km.sample(t, out, r)
        assert ang(out, rot[k]).max() < 1e-9
        np.testing.assert_allclose(r, root[k], atol=1e-12)
    km.sample(0.0, out, r)  # before the first key: holds it
    assert ang(out, rot[0]).max() < 1e-9
    assert km.duration == pytest.approx(times[-1] + 0.25)


def _angular_velocity(km, t, h, kind):
    a = np.zeros((km.n_bones, 4))
    b = np.zeros((km.n_bones, 4))
    r = np.zeros(3)
    km.sample(t - h / 2, a, r, kind)
    km.sample(t + h / 2, b, r, kind)
    rel = Rotation.from_quat(a).inv() * Rotation.from_quat(b)
    return Rotation.from_quat(a).apply(rel.as_rotvec()) / h  # world-frame angular velocity


def test_cubic_angular_velocity_is_continuous_across_keys_and_nlerp_is_not():
    rng = np.random.default_rng(3)
    times, rot, root = smooth_keys(rng, 9, 3)
    km = KeyedMotion(times, rot, root, interpolation="cubic")
    h = 1e-4
    cubic_jumps, nlerp_jumps, scale = [], [], []
    for t in times[1:-1]:
        left = _angular_velocity(km, t - 2 * h, h, "cubic")
        right = _angular_velocity(km, t + 2 * h, h, "cubic")
        cubic_jumps.append(np.linalg.norm(left - right, axis=-1).max())
        scale.append(np.linalg.norm(left, axis=-1).max())
        ln = _angular_velocity(km, t - 2 * h, h, "nlerp")
        rn = _angular_velocity(km, t + 2 * h, h, "nlerp")
        nlerp_jumps.append(np.linalg.norm(ln - rn, axis=-1).max())
    assert max(cubic_jumps) < 1e-2 * max(scale)  # O(h) differences only
    assert max(nlerp_jumps) > 0.1 * max(scale)  # piecewise-linear paths kink at keys
    # root Hermite: one-sided velocities at each key agree (and a polyline's would not)
    p = np.zeros(3)
    q = np.zeros((3, 4))
    hr = 1e-6
    for t in times[1:-1]:
        ps = []
        for c in (t - hr, t, t + hr):
            km.sample(c, q, p)
            ps.append(p.copy())
        v_left, v_right = (ps[1] - ps[0]) / hr, (ps[2] - ps[1]) / hr
        assert np.abs(v_left - v_right).max() < 1e-2 * max(1.0, np.abs(v_left).max())


def test_keyed_motion_from_poses():
    skel = Skeleton(["r", "a"], [-1, 0], np.ones((2, 3)))
    p0 = Pose(skel, root_position=[0, 1, 0])
    p1 = Pose(skel, root_position=[2, 1, 0], rotations=[[0, 0, 0, 1], [0, np.sin(0.5), 0, np.cos(0.5)]])
    km = KeyedMotion.from_poses([(0.0, p0), (2.0, p1)], interpolation="slerp", markers=[Marker("m", 1.0)])
    out = np.zeros((2, 4))
    r = np.zeros(3)
    km.sample(1.0, out, r)
    np.testing.assert_allclose(r, [1, 1, 0])
    assert ang(out[1], quat_from_axis_angle([0, 1, 0], 0.5)) < 1e-12
    assert km.markers[0].name == "m"
    with pytest.raises(ValueError, match="at least one"):
        KeyedMotion.from_poses([])


# -- look-ahead -------------------------------------------------------------------------------
def test_look_ahead_samples_and_velocity():
    f = 31
    t = np.arange(f) / 30.0
    q = quat_from_axis_angle(np.broadcast_to([0.0, 1.0, 0.0], (f, 2, 3)), np.stack([t, 2 * t], -1))
    root = np.stack([1.5 * t, np.zeros(f), -0.5 * t], -1)  # constant velocity (1.5, 0, -0.5)
    clip = SampledClip(1 / 30, q, root)
    la = clip.look_ahead(0.2, 5, 0.1)
    assert isinstance(la, LookAhead)
    assert la.rotations.shape == (5, 2, 4) and la.root_positions.shape == (5, 3)
    np.testing.assert_allclose(la.times, 0.2 + 0.1 * np.arange(1, 6))
    np.testing.assert_allclose(la.root_velocity, [1.5, 0, -0.5], atol=1e-9)
    out = np.zeros((2, 4))
    r = np.zeros(3)
    clip.sample(0.5, out, r)
    np.testing.assert_allclose(la.rotations[2], out)
    # across the loop seam the root track is unrolled: the velocity stays the same
    seam = look_ahead(clip, 0.9, 4, 0.05, loop=True)
    np.testing.assert_allclose(seam.root_velocity, [1.5, 0, -0.5], atol=1e-9)
    np.testing.assert_allclose(seam.root_positions[-1], [1.5 * 1.1, 0, -0.5 * 1.1], atol=1e-9)
    # clamped: no motion past the end
    end = look_ahead(clip, 0.95, 4, 0.05)
    assert np.allclose(end.root_positions[-1], root[-1])
