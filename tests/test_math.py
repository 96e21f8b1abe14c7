"""loci_ecs.math against scipy.spatial.transform.Rotation (an independent implementation).

Quaternions are compared up to sign (q and -q are the same rotation) with a norm-based
distance, never through ``quat_angle`` (which is itself under test here).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation, Slerp

from loci_ecs.math import (
    EULER_ORDERS,
    UP,
    euler_to_quat,
    heading_angle,
    quat_angle,
    quat_conjugate,
    quat_dot,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_identity,
    quat_inverse,
    quat_multiply,
    quat_nlerp,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_to_euler,
    quat_to_matrix,
    swing_twist,
)

SETTINGS = settings(max_examples=50, deadline=None)
ATOL = 1e-12


def qdist(a, b):
    """Sign-independent distance between quaternions, shape (...)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))


def assert_same_rotation(a, b, atol=1e-10):
    d = qdist(a, b)
    assert np.all(d <= atol), f"max quaternion distance {d.max()} > {atol}"


_raw = arrays(np.float64, st.tuples(st.integers(1, 8), st.just(4)),
              elements=st.floats(-1.0, 1.0, allow_nan=False, width=64))
# Unit quaternions, batched (n, 4): rows too close to zero are replaced by the identity.
unit_quats = _raw.map(lambda a: np.where(np.linalg.norm(a, axis=-1, keepdims=True) > 1e-3, a, [0.0, 0.0, 0.0, 1.0]))
unit_quats = unit_quats.map(lambda a: a / np.linalg.norm(a, axis=-1, keepdims=True))
seeds = st.integers(0, 2**32 - 1)


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


# ---------------------------------------------------------------- invalid inputs first

@pytest.mark.parametrize(
    "call",
    [
        lambda bad: quat_multiply(bad, np.zeros((5, 4))),
        lambda bad: quat_multiply(np.zeros((5, 4)), bad),
        lambda bad: quat_conjugate(bad),
        lambda bad: quat_inverse(bad),
        lambda bad: quat_rotate(bad, np.zeros((5, 3))),
        lambda bad: quat_normalize(bad),
        lambda bad: quat_dot(bad, np.zeros((5, 4))),
        lambda bad: quat_angle(bad, np.zeros((5, 4))),
        lambda bad: quat_nlerp(bad, np.zeros((5, 4)), 0.5),
        lambda bad: quat_slerp(np.zeros((5, 4)), bad, 0.5),
        lambda bad: quat_to_matrix(bad),
        lambda bad: quat_to_euler(bad, "XYZ"),
        lambda bad: swing_twist(bad),
        lambda bad: heading_angle(bad),
    ],
)
def test_bad_quaternion_shape_raises_naming_the_shape(call):
    with pytest.raises(ValueError, match=r"\(5, 3\)"):
        call(np.zeros((5, 3)))


def test_other_bad_shapes_raise_naming_the_shape():
    with pytest.raises(ValueError, match=r"\(2, 4\)"):
        quat_rotate(quat_identity((2,)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"\(7, 3, 4\)"):
        quat_from_matrix(np.zeros((7, 3, 4)))
    with pytest.raises(ValueError, match=r"\(6, 2\)"):
        euler_to_quat(np.zeros((6, 2)), "ZXY")
    with pytest.raises(ValueError, match=r"\(4,\)"):
        quat_from_axis_angle(np.zeros(4), 1.0)
    with pytest.raises(ValueError, match=r"\(2,\)"):
        swing_twist(quat_identity((3,)), np.array([0.0, 1.0]))


@pytest.mark.parametrize("order", ["XYX", "ABC", "XY", ""])
def test_bad_euler_order_raises(order):
    with pytest.raises(ValueError, match="Euler order"):
        euler_to_quat(np.zeros(3), order)
    with pytest.raises(ValueError, match="Euler order"):
        quat_to_euler(quat_identity(), order)


# ---------------------------------------------------------------- products, inverses, rotation

@SETTINGS
@given(unit_quats, seeds)
def test_multiply_matches_scipy(a, seed):
    b = random_quats(np.random.default_rng(seed), len(a))
    expected = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    assert_same_rotation(quat_multiply(a, b), expected)
    # and the product applies b first: (a*b) v == a (b v)
    v = np.random.default_rng(seed).normal(size=(len(a), 3))
    np.testing.assert_allclose(quat_rotate(quat_multiply(a, b), v), quat_rotate(a, quat_rotate(b, v)), atol=1e-12)


def test_multiply_writes_out_in_place():
    rng = np.random.default_rng(1)
    a, b = random_quats(rng, 6), random_quats(rng, 6)
    out = np.full((6, 4), np.nan)
    res = quat_multiply(a, b, out=out)
    assert res is out
    np.testing.assert_allclose(out, quat_multiply(a, b), atol=0)


@SETTINGS
@given(unit_quats)
def test_conjugate_and_inverse_match_scipy(q):
    inv = Rotation.from_quat(q).inv().as_quat()
    assert_same_rotation(quat_conjugate(q), inv)
    assert_same_rotation(quat_inverse(q), inv)
    assert_same_rotation(quat_multiply(q, quat_conjugate(q)), quat_identity(q.shape[:-1]))


@SETTINGS
@given(unit_quats, st.floats(0.1, 10.0))
def test_inverse_of_non_unit_quaternion(q, scale):
    s = q * scale
    np.testing.assert_allclose(quat_multiply(s, quat_inverse(s)), quat_identity(q.shape[:-1]), atol=1e-12)
    np.testing.assert_allclose(quat_multiply(quat_inverse(s), s), quat_identity(q.shape[:-1]), atol=1e-12)


@SETTINGS
@given(unit_quats, seeds)
def test_rotate_matches_scipy(q, seed):
    v = np.random.default_rng(seed).normal(size=(len(q), 3)) * 10
    np.testing.assert_allclose(quat_rotate(q, v), Rotation.from_quat(q).apply(v), atol=1e-11)
    out = np.empty_like(v)
    assert quat_rotate(q, v, out=out) is out
    np.testing.assert_allclose(out, Rotation.from_quat(q).apply(v), atol=1e-11)


@SETTINGS
@given(_raw)
def test_normalize(q):
    n = np.linalg.norm(q, axis=-1)
    res = quat_normalize(q)
    ok = n > 1e-12
    np.testing.assert_allclose(np.linalg.norm(res, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(res[ok], q[ok] / n[ok, None], atol=1e-12)
    np.testing.assert_array_equal(res[~ok], np.broadcast_to([0.0, 0.0, 0.0, 1.0], res[~ok].shape))


def test_normalize_zero_gives_identity_and_keeps_float32():
    q = np.zeros((3, 4), dtype=np.float32)
    q[1] = [0, 0, 3, 4]
    res = quat_normalize(q)
    assert res.dtype == np.float32
    np.testing.assert_allclose(res, [[0, 0, 0, 1], [0, 0, 0.6, 0.8], [0, 0, 0, 1]], atol=1e-7)
    assert not np.any(np.isnan(res))


@SETTINGS
@given(unit_quats, unit_quats)
def test_dot_and_angle(a, b):
    n = min(len(a), len(b))
    a, b = a[:n], b[:n]
    np.testing.assert_allclose(quat_dot(a, b), np.einsum("ij,ij->i", a, b), atol=1e-15)
    expected = (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()
    np.testing.assert_allclose(quat_angle(a, b), expected, atol=1e-9)
    np.testing.assert_allclose(quat_angle(a, -b), expected, atol=1e-9)


def test_angle_is_accurate_for_tiny_angles():
    q = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 1e-9)
    assert quat_angle(quat_identity(), q) == pytest.approx(1e-9, rel=1e-6)
    assert quat_angle(q, q) == 0.0


@SETTINGS
@given(seeds)
def test_from_axis_angle_matches_scipy_rotvec(seed):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(10, 3))
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, 10)
    unit = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    expected = Rotation.from_rotvec(unit * angle[:, None]).as_quat()
    assert_same_rotation(quat_from_axis_angle(axis, angle), expected)  # axis normalised for us


# ---------------------------------------------------------------- matrices

@SETTINGS
@given(unit_quats)
def test_to_matrix_matches_scipy(q):
    np.testing.assert_allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)


@SETTINGS
@given(unit_quats)
def test_from_matrix_matches_scipy_and_has_w_nonnegative(q):
    m = Rotation.from_quat(q).as_matrix()
    res = quat_from_matrix(m)
    assert_same_rotation(res, q)
    assert np.all(res[..., 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(res, axis=-1), 1.0, atol=1e-12)


@pytest.mark.parametrize("delta", [0.0, 1e-12, 1e-8, 1e-5, 1e-3])
def test_matrix_round_trip_near_180_degrees(delta):
    rng = np.random.default_rng(7)
    axis = rng.normal(size=(500, 3))
    axis = np.concatenate([axis, np.eye(3), -np.eye(3), [[1, 1, 0], [0, 1, -1], [1, 1, 1]]])
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    rv = axis * (np.pi - delta)
    m = Rotation.from_rotvec(rv).as_matrix()
    res = quat_from_matrix(m)
    assert_same_rotation(res, Rotation.from_rotvec(rv).as_quat(), atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(res), m, atol=1e-12)


def test_from_matrix_exact_half_turns():
    for diag in ([1, -1, -1], [-1, 1, -1], [-1, -1, 1]):
        res = quat_from_matrix(np.diag(np.array(diag, dtype=float)))
        expected = np.zeros(4)
        expected[int(np.argmax(diag))] = 1.0
        assert_same_rotation(res, expected, atol=1e-15)


# ---------------------------------------------------------------- interpolation

@SETTINGS
@given(unit_quats, seeds)
def test_nlerp_reference(a, seed):
    rng = np.random.default_rng(seed)
    b = random_quats(rng, len(a))
    t = rng.uniform(0, 1, len(a))
    bb = np.where((np.sum(a * b, -1) < 0)[:, None], -b, b)
    ref = a * (1 - t[:, None]) + bb * t[:, None]
    ref /= np.linalg.norm(ref, axis=-1, keepdims=True)
    np.testing.assert_allclose(quat_nlerp(a, b, t), ref, atol=1e-12)
    assert_same_rotation(quat_nlerp(a, b, 0.0), a, atol=1e-12)
    assert_same_rotation(quat_nlerp(a, b, 1.0), b, atol=1e-12)
    # the short way: sign of b never matters
    np.testing.assert_allclose(quat_nlerp(a, -b, t), quat_nlerp(a, b, t), atol=1e-12)


def test_nlerp_long_way_when_asked():
    a = quat_identity()
    b = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), np.deg2rad(90.0))
    mid = quat_nlerp(a, -b, 0.5, shortest=False)
    # the long way round goes through a 225-degree turn (reported as 135 the other way)
    assert np.rad2deg(quat_angle(a, mid)) == pytest.approx(135.0)


@SETTINGS
@given(unit_quats, seeds)
def test_slerp_matches_scipy_slerp(a, seed):
    rng = np.random.default_rng(seed)
    b = random_quats(rng, len(a))
    t = rng.uniform(0, 1, len(a))
    res = quat_slerp(a, b, t)
    for k in range(len(a)):  # independent per-pair reference
        s = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([a[k], b[k]])))
        assert_same_rotation(res[k], s([t[k]]).as_quat()[0], atol=1e-9)
    # constant angular speed: the angle from a grows linearly in t
    np.testing.assert_allclose(quat_angle(a, res), t * quat_angle(a, b), atol=1e-9)


def test_slerp_nearly_equal_inputs_is_finite():
    a = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.3)
    b = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.3 + 1e-9)
    res = quat_slerp(a, b, np.linspace(0, 1, 5))
    assert np.all(np.isfinite(res))
    assert_same_rotation(res, np.broadcast_to(a, res.shape), atol=1e-8)


# ---------------------------------------------------------------- Euler angles, all six orders

@pytest.mark.parametrize("order", EULER_ORDERS)
@SETTINGS
@given(seeds)
def test_euler_to_quat_matches_scipy_intrinsic(order, seed):
    rng = np.random.default_rng(seed)
    ang = rng.uniform(-360, 360, (20, 3))
    expected = Rotation.from_euler(order, ang, degrees=True).as_quat()
    assert_same_rotation(euler_to_quat(ang, order), expected)
    # BVH meaning spelt out: "ZXY" = Rz @ Rx @ Ry, angles in channel order
    mats = [Rotation.from_euler(ax.lower(), ang[:, k : k + 1], degrees=True).as_matrix() for k, ax in enumerate(order)]
    np.testing.assert_allclose(quat_to_matrix(euler_to_quat(ang, order)), mats[0] @ mats[1] @ mats[2], atol=1e-12)


@pytest.mark.parametrize("order", EULER_ORDERS)
@SETTINGS
@given(seeds)
def test_quat_to_euler_round_trip_and_matches_scipy(order, seed):
    rng = np.random.default_rng(seed)
    q = random_quats(rng, 30)
    ang = quat_to_euler(q, order)
    assert np.all(np.abs(ang[:, 1]) <= 90.0) and np.all((ang > -180.0) & (ang <= 180.0))
    assert_same_rotation(euler_to_quat(ang, order), q, atol=1e-12)
    # away from gimbal lock the angles are unique, so they must equal scipy's
    ok = np.abs(np.abs(ang[:, 1]) - 90.0) > 1e-3
    expected = Rotation.from_quat(q[ok]).as_euler(order, degrees=True)
    diff = (ang[ok] - expected + 180.0) % 360.0 - 180.0
    np.testing.assert_allclose(diff, 0.0, atol=1e-9)


@pytest.mark.parametrize("order", EULER_ORDERS)
@pytest.mark.parametrize("middle", [90.0, -90.0, 90.0 - 1e-3, -90.0 + 1e-6, 90.0 - 1e-9, 89.9999])
def test_euler_at_and_near_gimbal_lock_compares_rotations(order, middle):
    rng = np.random.default_rng(3)
    ang = rng.uniform(-180, 180, (200, 3))
    ang[:, 1] = middle
    q = euler_to_quat(ang, order)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns at gimbal lock
        expected = Rotation.from_euler(order, ang, degrees=True).as_quat()
    assert_same_rotation(q, expected)
    back = quat_to_euler(q, order)
    assert_same_rotation(euler_to_quat(back, order), q, atol=1e-9)
    np.testing.assert_allclose(back[:, 1], middle, atol=1e-6)
    if abs(middle) == 90.0:
        np.testing.assert_array_equal(back[:, 2], 0.0)  # documented: third angle 0 at lock


def test_euler_half_turns_come_back_as_plus_180():
    ang = np.array([[180.0, 0.0, 0.0], [0.0, 0.0, 180.0], [-180.0, 30.0, -180.0]])
    back = quat_to_euler(euler_to_quat(ang, "ZXY"), "ZXY")
    assert np.all(back > -180.0)
    assert_same_rotation(euler_to_quat(back, "ZXY"), euler_to_quat(ang, "ZXY"), atol=1e-12)


def test_euler_batched_shape():
    rng = np.random.default_rng(4)
    ang = rng.uniform(-180, 180, (2, 3, 3))
    q = euler_to_quat(ang, "ZXY")
    assert q.shape == (2, 3, 4)
    assert_same_rotation(q.reshape(6, 4), Rotation.from_euler("ZXY", ang.reshape(6, 3), degrees=True).as_quat())
    assert quat_to_euler(q, "ZXY").shape == (2, 3, 3)


# ---------------------------------------------------------------- swing-twist and heading

def _perpendicular_unit(rng, axis, n):
    v = rng.normal(size=(n, 3))
    v -= (v @ axis)[:, None] * axis
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@SETTINGS
@given(unit_quats, st.sampled_from(["up", "random"]), seeds)
def test_swing_twist_properties(q, which, seed):
    rng = np.random.default_rng(seed)
    axis = UP if which == "up" else rng.normal(size=3)
    unit = axis / np.linalg.norm(axis)
    swing, twist = swing_twist(q, axis)
    np.testing.assert_allclose(quat_multiply(swing, twist), q, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(twist, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(swing, axis=-1), 1.0, atol=1e-12)
    # twist's axis is parallel to `axis`, swing's is perpendicular to it
    np.testing.assert_allclose(np.cross(twist[:, :3], unit), 0.0, atol=1e-12)
    np.testing.assert_allclose(swing[:, :3] @ unit, 0.0, atol=1e-12)
    # heading is the twist's signed angle about the axis
    twist_rotvec = Rotation.from_quat(twist).as_rotvec()
    h = heading_angle(q, axis)
    assert np.all((h > -np.pi) & (h <= np.pi))
    np.testing.assert_allclose((h - twist_rotvec @ unit + np.pi) % (2 * np.pi) - np.pi, 0.0, atol=1e-9)


@SETTINGS
@given(seeds, st.sampled_from(["up", "random"]))
def test_swing_twist_recovers_constructed_parts(seed, which):
    rng = np.random.default_rng(seed)
    n = 20
    axis = UP if which == "up" else rng.normal(size=3)
    unit = axis / np.linalg.norm(axis)
    theta = rng.uniform(-np.pi + 1e-3, np.pi - 1e-3, n)
    swing_angle = rng.uniform(-np.pi + 1e-3, np.pi - 1e-3, n)
    s = Rotation.from_rotvec(_perpendicular_unit(rng, unit, n) * swing_angle[:, None])
    t = Rotation.from_rotvec(unit * theta[:, None])
    q = (s * t).as_quat()
    swing, twist = swing_twist(q, axis)
    assert_same_rotation(swing, s.as_quat(), atol=1e-9)
    assert_same_rotation(twist, t.as_quat(), atol=1e-9)
    np.testing.assert_allclose(heading_angle(q, axis), theta, atol=1e-9)


def test_heading_of_yaw_then_pitch_and_non_unit_up():
    yaw, pitch = np.deg2rad(70.0), np.deg2rad(-35.0)
    # pitch (about x) applied after the yaw in the parent frame is a swing: the heading stays yaw
    q = (Rotation.from_euler("x", pitch) * Rotation.from_euler("y", yaw)).as_quat()
    assert heading_angle(q) == pytest.approx(yaw)
    assert heading_angle(q, np.array([0.0, 5.0, 0.0])) == pytest.approx(yaw)
    assert heading_angle(q, np.array([0.0, -1.0, 0.0])) == pytest.approx(-yaw)


def test_heading_of_half_turn_is_plus_pi():
    for axis in (UP, -UP):
        q = quat_from_axis_angle(axis, np.pi)
        assert heading_angle(q) == pytest.approx(np.pi)


def test_swing_twist_pure_half_swing_gives_identity_twist():
    q = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi)
    swing, twist = swing_twist(q)
    np.testing.assert_allclose(twist, [0, 0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(quat_multiply(swing, twist), q, atol=1e-15)


def test_swing_twist_batched_axes():
    rng = np.random.default_rng(5)
    q = random_quats(rng, 12).reshape(3, 4, 4)
    axes = rng.normal(size=(3, 4, 3))
    swing, twist = swing_twist(q, axes)
    assert swing.shape == twist.shape == (3, 4, 4)
    for idx in np.ndindex(3, 4):
        s1, t1 = swing_twist(q[idx], axes[idx])
        np.testing.assert_allclose(swing[idx], s1, atol=1e-15)
        np.testing.assert_allclose(twist[idx], t1, atol=1e-15)


# ---------------------------------------------------------------- broadcasting over leading axes

def test_leading_axes_broadcast_against_per_element_loop():
    rng = np.random.default_rng(6)
    a = random_quats(rng, 6).reshape(2, 3, 1, 4)
    b = random_quats(rng, 5)
    v = rng.normal(size=(5, 3))
    t = rng.uniform(0, 1, (2, 3, 5))
    prod = quat_multiply(a, b)
    rot = quat_rotate(a, v)
    sl = quat_slerp(a, b, t)
    nl = quat_nlerp(a, b, t)
    assert prod.shape == sl.shape == nl.shape == (2, 3, 5, 4) and rot.shape == (2, 3, 5, 3)
    assert quat_dot(a, b).shape == quat_angle(a, b).shape == (2, 3, 5)
    for i, j, k in np.ndindex(2, 3, 5):
        ra, rb = Rotation.from_quat(a[i, j, 0]), Rotation.from_quat(b[k])
        assert_same_rotation(prod[i, j, k], (ra * rb).as_quat())
        np.testing.assert_allclose(rot[i, j, k], ra.apply(v[k]), atol=1e-12)
        np.testing.assert_allclose(sl[i, j, k], quat_slerp(a[i, j, 0], b[k], t[i, j, k]), atol=1e-14)
        np.testing.assert_allclose(nl[i, j, k], quat_nlerp(a[i, j, 0], b[k], t[i, j, k]), atol=1e-14)
    m = quat_to_matrix(a)
    assert m.shape == (2, 3, 1, 3, 3)
    assert quat_from_matrix(m).shape == (2, 3, 1, 4)


def test_identity_shape_and_dtype():
    q = quat_identity((2, 3), dtype=np.float32)
    assert q.shape == (2, 3, 4) and q.dtype == np.float32
    np.testing.assert_array_equal(q[..., 3], 1.0)
    np.testing.assert_array_equal(q[..., :3], 0.0)
