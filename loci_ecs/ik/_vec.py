"""Scalar 3-vector and quaternion helpers for the IK kernels (numba, tuples of float64).

Vectors are (x, y, z) tuples and quaternions (x, y, z, w) tuples; every helper is small enough
for LLVM to inline, so the kernels read as vector maths without allocating arrays.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = []

# fast-math without nnan/ninf: the zero-length guards must stay real
_FAST = {"contract", "afn", "arcp", "reassoc", "nsz"}
_J = dict(cache=True, error_model="numpy", fastmath=_FAST)
# numba-level inlining for the per-actor helpers: no call overhead or array refcounting per call
_JI = dict(cache=True, error_model="numpy", fastmath=_FAST, inline="always")


@njit(**_J)
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(**_J)
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(**_J)
def scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


@njit(**_J)
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(**_J)
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(**_J)
def norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(**_J)
def unit(a, fallback):
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if n < 1e-12:
        return fallback
    return (a[0] / n, a[1] / n, a[2] / n)


@njit(**_J)
def lerp3(a, b, t):
    return (a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t)


@njit(**_J)
def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


@njit(**_J)
def qconj(q):
    return (-q[0], -q[1], -q[2], q[3])


@njit(**_J)
def qrot(q, v):
    """Rotate v by unit q: v + 2w (u x v) + 2 u x (u x v)."""
    u = (q[0], q[1], q[2])
    t = scale(cross(u, v), 2.0)
    c = cross(u, t)
    return (v[0] + q[3] * t[0] + c[0], v[1] + q[3] * t[1] + c[1], v[2] + q[3] * t[2] + c[2])


@njit(**_J)
def qnormalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n < 1e-12:
        return (0.0, 0.0, 0.0, 1.0)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@njit(**_J)
def qaxis_angle(axis, angle):
    """axis : unit 3-vector; angle : radians."""
    s = math.sin(0.5 * angle)
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * angle))


@njit(**_J)
def qarc(u, v, fallback_axis):
    """Shortest rotation taking unit u onto unit v; 180 degrees about ``fallback_axis`` (a unit
    vector orthogonal to u) when they are opposite."""
    d = dot(u, v)
    if d < -1.0 + 1e-10:
        return (fallback_axis[0], fallback_axis[1], fallback_axis[2], 0.0)
    c = cross(u, v)
    return qnormalize((c[0], c[1], c[2], 1.0 + d))


@njit(**_J)
def qnlerp(a, b, t):
    """Normalised lerp from a (t = 0) to b (t = 1) on the shorter arc."""
    if a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] < 0.0:
        b = (-b[0], -b[1], -b[2], -b[3])
    s = 1.0 - t
    return qnormalize((a[0] * s + b[0] * t, a[1] * s + b[1] * t, a[2] * s + b[2] * t, a[3] * s + b[3] * t))


@njit(**_J)
def any_orthogonal(u):
    """A unit vector orthogonal to unit u."""
    if abs(u[0]) < 0.9:
        return unit(cross(u, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0))
    return unit(cross(u, (0.0, 1.0, 0.0)), (0.0, 0.0, 1.0))


@njit(**_J)
def load3(a, i, j):
    return (float(a[i, j, 0]), float(a[i, j, 1]), float(a[i, j, 2]))


@njit(**_J)
def load4(a, i, j):
    return (float(a[i, j, 0]), float(a[i, j, 1]), float(a[i, j, 2]), float(a[i, j, 3]))


@njit(**_J)
def store4(a, i, j, q):
    a[i, j, 0] = q[0]
    a[i, j, 1] = q[1]
    a[i, j, 2] = q[2]
    a[i, j, 3] = q[3]


@njit(**_J)
def smoothstep(x):
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)
