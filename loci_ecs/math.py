"""Batched quaternion maths.

Owns every rotation formula the project uses outside the numba kernels. All quaternions are
``(..., 4)`` arrays in **(x, y, z, w)** order (scipy's order); every function broadcasts over
the leading axes. Angles in files are degrees; Euler orders are *intrinsic* and written in the
order the channels are listed, as BVH means them: ``"ZXY"`` is ``Rz @ Rx @ Ry``.

Functions take an optional ``out`` where a caller may want to reuse a buffer.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import numpy as np

__all__ = [
    "EULER_ORDERS",
    "UP",
    "quat_identity",
    "quat_multiply",
    "quat_conjugate",
    "quat_inverse",
    "quat_rotate",
    "quat_normalize",
    "quat_dot",
    "quat_angle",
    "quat_nlerp",
    "quat_slerp",
    "quat_from_axis_angle",
    "quat_to_matrix",
    "quat_from_matrix",
    "euler_to_quat",
    "quat_to_euler",
    "swing_twist",
    "heading_angle",
]

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
UP = np.array([0.0, 1.0, 0.0])  # y-up, as BVH and the renderer use

_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}


def _check_last(name: str, a: np.ndarray, n: int) -> None:
    if a.shape[-1:] != (n,):
        raise LociValueError(f"Expected `{name}` to have shape (..., {n}), got {a.shape}.")


def quat_identity(shape: tuple[int, ...] = (), dtype=np.float64) -> np.ndarray:
    """Identity quaternions of shape ``shape + (4,)``."""
    q = np.zeros(tuple(shape) + (4,), dtype=dtype)
    q[..., 3] = 1.0
    return q


def quat_multiply(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``).

    a, b : ndarray, shape (..., 4), broadcastable. Returns shape (..., 4).
    """
    a = np.asarray(a)
    b = np.asarray(b)
    _check_last("a", a, 4)
    _check_last("b", b, 4)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    if out is None:
        return np.stack([x, y, z, w], axis=-1)
    out[..., 0], out[..., 1], out[..., 2], out[..., 3] = x, y, z, w
    return out


def quat_conjugate(q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Conjugate ``(-x, -y, -z, w)``; the inverse of a unit quaternion."""
    q = np.asarray(q)
    _check_last("q", q, 4)
    if out is None:
        out = np.empty(q.shape, dtype=np.result_type(q.dtype, np.float32))
    out[..., :3] = -q[..., :3]
    out[..., 3] = q[..., 3]
    return out


def quat_inverse(q: np.ndarray) -> np.ndarray:
    """Inverse of any non-zero quaternion: conjugate divided by the squared norm."""
    q = np.asarray(q)
    return quat_conjugate(q) / np.sum(q * q, axis=-1, keepdims=True)


def quat_rotate(q: np.ndarray, v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q)
    v = np.asarray(v)
    _check_last("q", q, 4)
    _check_last("v", v, 3)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    res = v + w * t + np.cross(u, t)
    if out is None:
        return res
    out[...] = res
    return out


def quat_normalize(q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Scale to unit length; zero quaternions become the identity instead of NaN."""
    q = np.asarray(q)
    _check_last("q", q, 4)
    n = np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    safe = n > 1e-12
    res = np.where(safe, q / np.where(safe, n, 1.0), quat_identity((), q.dtype if q.dtype.kind == "f" else np.float64))
    if out is None:
        return res
    out[...] = res
    return out


def quat_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Four-component dot product, shape (...)."""
    a = np.asarray(a)
    b = np.asarray(b)
    _check_last("a", a, 4)
    _check_last("b", b, 4)
    return np.sum(a * b, axis=-1)


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle in radians between unit quaternions, in [0, pi], sign-independent."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    b = np.where(quat_dot(a, b)[..., None] < 0.0, -b, b)
    # 4*atan2(|a-b|, |a+b|) rather than 2*acos(|a.b|): acos loses ~1e-8 rad near zero.
    return 4.0 * np.arctan2(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))


def quat_nlerp(a: np.ndarray, b: np.ndarray, t, shortest: bool = True) -> np.ndarray:
    """Normalised linear interpolation; ``t`` broadcasts against the leading axes."""
    a = np.asarray(a)
    b = np.asarray(b)
    _check_last("a", a, 4)
    _check_last("b", b, 4)
    t = np.asarray(t)[..., None]
    if shortest:
        b = np.where(quat_dot(a, b)[..., None] < 0.0, -b, b)
    return quat_normalize(a * (1.0 - t) + b * t)


def quat_slerp(a: np.ndarray, b: np.ndarray, t, shortest: bool = True) -> np.ndarray:
    """Spherical linear interpolation (constant angular speed in ``t``)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    _check_last("a", a, 4)
    _check_last("b", b, 4)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = quat_dot(a, b)[..., None]
    if shortest:
        b = np.where(d < 0.0, -b, b)
        d = np.abs(d)
    d = np.clip(d, -1.0, 1.0)
    theta = np.arccos(d)
    s = np.sin(theta)
    near = s < 1e-6
    s_safe = np.where(near, 1.0, s)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / s_safe)
    wb = np.where(near, t, np.sin(t * theta) / s_safe)
    return quat_normalize(wa * a + wb * b)


def quat_from_axis_angle(axis: np.ndarray, angle) -> np.ndarray:
    """Quaternions from axes (..., 3) (normalised here) and angles in radians (...)."""
    axis = np.asarray(axis, dtype=np.float64)
    _check_last("axis", axis, 3)
    angle = np.asarray(angle, dtype=np.float64)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = axis / np.where(n > 0, n, 1.0)
    half = 0.5 * angle[..., None]
    return np.concatenate([axis * np.sin(half), np.cos(half)], axis=-1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4)."""
    q = np.asarray(q)
    _check_last("q", q, 4)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3), dtype=np.result_type(q.dtype, np.float32))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) from rotation matrices (..., 3, 3), w >= 0.

    Uses the largest-diagonal branch (Shepperd) so it stays accurate near 180 degrees.
    """
    m = np.asarray(m, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise LociValueError(f"Expected `m` to have shape (..., 3, 3), got {m.shape}.")
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([m00, m11, m22, tr], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    # branch w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    qw = np.stack([(m[..., 2, 1] - m[..., 1, 2]) / s, (m[..., 0, 2] - m[..., 2, 0]) / s,
                   (m[..., 1, 0] - m[..., 0, 1]) / s, 0.25 * s], axis=-1)
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
    qx = np.stack([0.25 * s, (m[..., 0, 1] + m[..., 1, 0]) / s, (m[..., 0, 2] + m[..., 2, 0]) / s,
                   (m[..., 2, 1] - m[..., 1, 2]) / s], axis=-1)
    s = np.sqrt(np.maximum(1.0 + m11 - m00 - m22, 1e-300)) * 2.0
    qy = np.stack([(m[..., 0, 1] + m[..., 1, 0]) / s, 0.25 * s, (m[..., 1, 2] + m[..., 2, 1]) / s,
                   (m[..., 0, 2] - m[..., 2, 0]) / s], axis=-1)
    s = np.sqrt(np.maximum(1.0 + m22 - m00 - m11, 1e-300)) * 2.0
    qz = np.stack([(m[..., 0, 2] + m[..., 2, 0]) / s, (m[..., 1, 2] + m[..., 2, 1]) / s, 0.25 * s,
                   (m[..., 1, 0] - m[..., 0, 1]) / s], axis=-1)
    kk = k[..., None]
    q = np.where(kk == 3, qw, np.where(kk == 0, qx, np.where(kk == 1, qy, qz)))
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    return quat_normalize(q)


def _check_order(order: str) -> str:
    o = order.upper()
    if o not in EULER_ORDERS:
        raise LociValueError(f"Expected an Euler order in {EULER_ORDERS}, got {order!r}.")
    return o


def euler_to_quat(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles in degrees (..., 3) -> unit quaternions (..., 4), float64.

    ``angles_deg[..., k]`` is the angle about axis ``order[k]``; the rotation is
    ``R(order[0]) @ R(order[1]) @ R(order[2])``, i.e. BVH channel order.
    """
    o = _check_order(order)
    a = np.asarray(angles_deg, dtype=np.float64)
    _check_last("angles_deg", a, 3)
    half = np.deg2rad(a) * 0.5
    c = np.cos(half)
    s = np.sin(half)
    c0, c1, c2 = c[..., 0], c[..., 1], c[..., 2]
    s0, s1, s2 = s[..., 0], s[..., 1], s[..., 2]
    i, j, k = (_AXIS_INDEX[ch] for ch in o)
    sigma = 1.0 if (j - i) % 3 == 1 else -1.0  # e_i x e_j = sigma * e_k
    # Closed form of q = q_i(a0) * q_j(a1) * q_k(a2) for elementary quaternions (BVH loading is
    # dominated by this, so no general products and no temporaries beyond these few).
    w01 = c0 * c1
    vi = s0 * c1
    vj = c0 * s1
    vk = sigma * s0 * s1
    q = np.empty(a.shape[:-1] + (4,))
    q[..., 3] = w01 * c2 - vk * s2
    q[..., i] = c2 * vi + sigma * s2 * vj
    q[..., j] = c2 * vj - sigma * s2 * vi
    q[..., k] = w01 * s2 + c2 * vk
    return q


def quat_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Unit quaternions (..., 4) -> intrinsic Euler angles in degrees (..., 3), as ``euler_to_quat``.

    The middle angle is in [-90, 90], the others in (-180, 180]. Within about 1e-9 rad of gimbal
    lock (middle angle +-90) the third angle is set to 0 and the first carries the whole turn.

    Works on the quaternion directly (Bernardes & Viollet 2022, the method scipy uses) rather
    than on a matrix: the matrix route needs a lock threshold near ``sin(b) = 1`` that loses up
    to ~2*cos(b) rad (3.5e-5 rad at 1e-9) just outside it, whereas here the half-sum and
    half-difference angles stay accurate right up to the lock.
    """
    o = _check_order(order)
    q = np.asarray(q, dtype=np.float64)
    _check_last("q", q, 4)
    q = quat_normalize(q)
    i, j, k = (_AXIS_INDEX[c] for c in o)
    # Intrinsic (i, j, k) is extrinsic (k, j, i); `sign` is the Levi-Civita symbol of that sequence.
    sign = float((k - j) * (j - i) * (i - k) // 2)
    w = q[..., 3]
    qa = w - q[..., j]
    qb = q[..., k] + q[..., i] * sign
    qc = q[..., j] + w
    qd = q[..., i] * sign - q[..., k]
    b = 2.0 * np.arctan2(np.hypot(qc, qd), np.hypot(qa, qb)) - 0.5 * np.pi
    half_sum = np.arctan2(qb, qa)
    half_diff = np.arctan2(qd, qc)
    c = half_sum - half_diff
    a = (half_sum + half_diff) * sign
    lock = np.abs(b) > 0.5 * np.pi - 1e-9
    if np.any(lock):
        # third angle := 0; the first is then the twist about axis i of q * Rj(b)^-1
        hb = 0.5 * b
        qj = np.zeros(q.shape)
        qj[..., j] = -np.sin(hb)
        qj[..., 3] = np.cos(hb)
        r = quat_multiply(q, qj)
        a = np.where(lock, 2.0 * np.arctan2(r[..., i], r[..., 3]), a)
        c = np.where(lock, 0.0, c)
    ang = np.stack([a, b, c], axis=-1)
    ang[..., 0::2] = np.pi - (np.pi - ang[..., 0::2]) % (2.0 * np.pi)  # into (-pi, pi], as atan2 gives
    return np.rad2deg(ang)


def swing_twist(q: np.ndarray, axis: np.ndarray = UP) -> tuple[np.ndarray, np.ndarray]:
    """Split ``q = swing * twist`` where ``twist`` rotates about ``axis`` only.

    q : (..., 4) unit quaternions. axis : (3,) or (..., 3) unit vector.
    Returns (swing, twist), both (..., 4). When ``q`` is a pure 180-degree swing the twist is
    undefined; the identity is returned there.
    """
    q = np.asarray(q, dtype=np.float64)
    _check_last("q", q, 4)
    axis = np.asarray(axis, dtype=np.float64)
    _check_last("axis", axis, 3)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    proj = np.sum(q[..., :3] * axis, axis=-1, keepdims=True) * axis
    twist = np.concatenate([np.broadcast_to(proj, q.shape[:-1] + (3,)), q[..., 3:4]], axis=-1)
    twist = quat_normalize(twist)
    twist = np.where(twist[..., 3:4] < 0.0, -twist, twist)
    swing = quat_multiply(q, quat_conjugate(twist))
    return swing, twist


def heading_angle(q: np.ndarray, up: np.ndarray = UP) -> np.ndarray:
    """Signed angle (radians, (-pi, pi]) of the twist of ``q`` about ``up``."""
    _, twist = swing_twist(q, up)
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up, axis=-1, keepdims=True)
    s = np.sum(twist[..., :3] * up, axis=-1)
    ang = 2.0 * np.arctan2(s, twist[..., 3])
    # a half-turn twist has w == 0 and either sign of s; keep the documented (-pi, pi]
    return np.where(ang <= -np.pi, ang + 2.0 * np.pi, ang)
