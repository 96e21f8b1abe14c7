"""Critically damped spring offsets (inertialization maths), shared by every inertializer.

This module owns the per-element maths that hides a switch of animation; the batched kernels
that run it over actors live with their callers (:mod:`loci_ecs.kernels.inertial` for activity
switches, :mod:`loci_ecs.matching.inertialize` for motion matching). All functions are numba
``inline="always"`` helpers meant to be called from other ``@njit`` kernels; they allocate nothing.

* Half-life ``h`` (s): damping ``y = 2 ln 2 / h`` (``h`` clamped to :data:`MIN_HALFLIFE`); with
  ``j = v + y x`` an offset decays as ``x(t) = e^(-y t) (x + j t)``, ``v(t) = e^(-y t) (v - y j t)``
  (Holden's ``decay_spring_damper_exact``): :func:`decay_spring`, :func:`decay_rotation_offset`.
* A rotation offset is the rotation vector ``log(src * conj(dst))`` from the destination pose to the
  source pose (:func:`store_rotation_offset`) and is applied as ``exp(off) * q``
  (:func:`apply_rotation_offset`).
* Batched decays over many channels of one actor take the spring as a 2x2 matrix per actor
  (:func:`spring_coefficients`: one ``exp`` per actor, four multiply-adds per channel), and apply
  offsets with :func:`quat_exp_vec_fast` (polynomials instead of ``sin``/``cos`` for offsets up to
  a half-turn, within 1e-9 of :func:`quat_exp_vec`).
* Quaternions are (x, y, z, w); rotation vectors are axis * angle (rad).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "LN2", "MIN_HALFLIFE", "decay_spring", "decay_rotation_offset", "quat_log_vec", "quat_exp_vec", "qmul",
    "store_rotation_offset", "apply_rotation_offset", "spring_coefficients", "quat_exp_vec_fast",
]

LN2 = 0.69314718056
MIN_HALFLIFE = 1e-5  # s; a shorter half-life is clamped (0 would divide by zero)


@njit(cache=True, inline="always")
def quat_log_vec(x, y, z, w):
    """Rotation vector (axis * angle) of a unit quaternion, shortest arc."""
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    s = np.sqrt(x * x + y * y + z * z)
    if s < 1e-8:
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * np.arctan2(s, w) / s
    return k * x, k * y, k * z


@njit(cache=True, inline="always")
def quat_exp_vec(x, y, z):
    """Unit quaternion of a rotation vector (axis * angle)."""
    a = np.sqrt(x * x + y * y + z * z)
    if a < 1e-8:
        n = np.sqrt(1.0 + 0.25 * a * a)
        return 0.5 * x / n, 0.5 * y / n, 0.5 * z / n, 1.0 / n
    s = np.sin(0.5 * a) / a
    return s * x, s * y, s * z, np.cos(0.5 * a)


@njit(cache=True, inline="always")
def qmul(ax, ay, az, aw, bx, by, bz, bw):
    """Hamilton product ``a * b`` of two (x, y, z, w) quaternions given as scalars; returns (x, y, z, w)."""
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


@njit(cache=True, inline="always")
def decay_spring(x, v, halflife, dt):
    """Critically damped decay of offset ``x`` with rate ``v`` over ``dt`` s; returns (x, v)."""
    y = 2.0 * LN2 / max(halflife, MIN_HALFLIFE)
    j = v + x * y
    e = np.exp(-y * dt)
    return e * (x + j * dt), e * (v - j * y * dt)


@njit(cache=True, inline="always")
def decay_rotation_offset(offset, offset_v, halflife, dt):
    """Decay a bone's rotation-vector offset and its rate ((3,) arrays, updated in place) by ``dt`` s.

    The channel count is fixed at 3 on purpose: numba unrolls it (a loop over ``offset.shape[0]``
    measured ~30% slower in the batched kernels).
    """
    for k in range(3):
        x, v = decay_spring(offset[k], offset_v[k], halflife, dt)
        offset[k] = x
        offset_v[k] = v


@njit(cache=True, inline="always")
def store_rotation_offset(src, dst, offset):
    """Write the rotation vector of ``src * conj(dst)`` into ``offset``.

    src, dst : (4,) unit quaternions (x, y, z, w) -- the pose shown and the pose switched to
    offset : (3,) -- written; ``apply_rotation_offset(offset, dst) == src``
    """
    x, y, z, w = qmul(src[0], src[1], src[2], src[3], -dst[0], -dst[1], -dst[2], dst[3])
    ox, oy, oz = quat_log_vec(x, y, z, w)
    offset[0] = ox
    offset[1] = oy
    offset[2] = oz


@njit(cache=True, inline="always")
def apply_rotation_offset(offset, q):
    """``exp(offset) * q`` as (x, y, z, w) scalars (not renormalised).

    offset : (3,) rotation vector ; q : (4,) quaternion (x, y, z, w)
    """
    ex, ey, ez, ew = quat_exp_vec(offset[0], offset[1], offset[2])
    return qmul(ex, ey, ez, ew, q[0], q[1], q[2], q[3])


@njit(cache=True, inline="always")
def spring_coefficients(halflife, dt):
    """:func:`decay_spring` as a matrix: ``x' = cxx x + cxv v``, ``v' = cvx x + cvv v``; returns
    (cxx, cxv, cvx, cvv) for one half-life and step (the same maths, one ``exp`` for every channel)."""
    y = 2.0 * LN2 / max(halflife, MIN_HALFLIFE)
    e = np.exp(-y * dt)
    return e * (1.0 + y * dt), e * dt, -e * y * y * dt, e * (1.0 - y * dt)


_EXP_POLY_MAX = 2.4674011002723395  # (pi / 2) ** 2: half-angles up to a quarter turn (offsets up to a half-turn)


@njit(cache=True, inline="always")
def quat_exp_vec_fast(x, y, z):
    """:func:`quat_exp_vec` by Taylor polynomials in the squared half-angle ``t`` (to ``t**7``: the
    truncation is under 1e-9 for offsets up to a half-turn); longer vectors use ``sin``/``cos``."""
    t = 0.25 * (x * x + y * y + z * z)
    if t > _EXP_POLY_MAX:
        return quat_exp_vec(x, y, z)
    # sin(h) / (2 h) and cos(h), h = sqrt(t)
    s = 0.5 * (1.0 + t * (-1.0 / 6.0 + t * (1.0 / 120.0 + t * (-1.0 / 5040.0 + t * (1.0 / 362880.0 + t * (
        -1.0 / 39916800.0 + t * (1.0 / 6227020800.0 + t * (-1.0 / 1307674368000.0))))))))
    c = 1.0 + t * (-0.5 + t * (1.0 / 24.0 + t * (-1.0 / 720.0 + t * (1.0 / 40320.0 + t * (
        -1.0 / 3628800.0 + t * (1.0 / 479001600.0 + t * (-1.0 / 87178291200.0)))))))
    return s * x, s * y, s * z, c
