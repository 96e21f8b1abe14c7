"""Branch-free scalar helpers for the lane kernels of :mod:`loci_ecs.ik.fast` (numba, float64).

The block kernels run each step as one loop over a block's lanes (actors side by side). LLVM
vectorises such a loop only when its body has no calls it cannot widen (``math.exp``,
``math.atan2``, ``math.sin``: numba ships no vector maths library here) and no branch it cannot
turn into a select. So every helper here computes all its candidates and picks with a
conditional expression between values already computed (a select), and the transcendental
functions are polynomials:

* :func:`exp_neg` — ``exp(x)`` for ``x <= 0`` (clamped at -20) by a degree-6 Taylor step on
  ``x / 128`` squared 7 times: relative error below 1e-7;
* :func:`atan2_pos` — ``atan2(y, x)`` for ``y >= 0`` (angles between vectors): the Cephes
  ``atanf`` reduction and polynomial, error below 1e-6 radians;
* :func:`sin_poly`, :func:`cos_poly` — sine and cosine for ``|x| <= pi / 2`` (half angles of turns up to pi) by
  Taylor series to x^13 / x^14: error below 1e-9.

Same conventions as :mod:`loci_ecs.ik._vec` (tuples, quaternions (x, y, z, w)); the guards use
the same thresholds, so away from the approximations the results match the scalar helpers.
"""

from __future__ import annotations

import math

from numba import njit

from loci_ecs.ik._vec import _JI, cross, dot

__all__ = []


@njit(**_JI)
def sel3(c, a, b):
    return (a[0] if c else b[0], a[1] if c else b[1], a[2] if c else b[2])


@njit(**_JI)
def sel4(c, a, b):
    return (a[0] if c else b[0], a[1] if c else b[1], a[2] if c else b[2], a[3] if c else b[3])


@njit(**_JI)
def unit(a, fallback):
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    inv = 1.0 / max(n, 1e-300)
    return sel3(n >= 1e-12, (a[0] * inv, a[1] * inv, a[2] * inv), fallback)


@njit(**_JI)
def norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(**_JI)
def qnormalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    inv = 1.0 / max(n, 1e-300)
    return sel4(n >= 1e-12, (q[0] * inv, q[1] * inv, q[2] * inv, q[3] * inv), (0.0, 0.0, 0.0, 1.0))


@njit(**_JI)
def qarc(u, v, fallback_axis):
    """:func:`loci_ecs.ik._vec.qarc` without branches."""
    d = dot(u, v)
    c = cross(u, v)
    q = qnormalize((c[0], c[1], c[2], 1.0 + d))
    return sel4(d < -1.0 + 1e-10, (fallback_axis[0], fallback_axis[1], fallback_axis[2], 0.0), q)


@njit(**_JI)
def qnlerp(a, b, t):
    sg = -1.0 if a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] < 0.0 else 1.0
    s = 1.0 - t
    u = t * sg
    return qnormalize((a[0] * s + b[0] * u, a[1] * s + b[1] * u, a[2] * s + b[2] * u, a[3] * s + b[3] * u))


@njit(**_JI)
def any_orthogonal(u):
    """:func:`loci_ecs.ik._vec.any_orthogonal` without branches."""
    a = unit(cross(u, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0))
    b = unit(cross(u, (0.0, 1.0, 0.0)), (0.0, 0.0, 1.0))
    return sel3(abs(u[0]) < 0.9, a, b)


@njit(**_JI)
def exp_neg(x):
    """exp(x) for x <= 0 (x < -20 is taken as -20: exp(-20) = 2e-9)."""
    y = min(max(x, -20.0), 0.0) * (1.0 / 128.0)
    p = 1.0 + y * (1.0 + y * (0.5 + y * (1.0 / 6.0 + y * (1.0 / 24.0 + y * (1.0 / 120.0 + y * (1.0 / 720.0))))))
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@njit(**_JI)
def atan2_pos(y, x):
    """atan2(y, x) for y >= 0, in [0, pi]."""
    ax = abs(x)
    hi = max(ax, y)
    lo = min(ax, y)
    t = lo / max(hi, 1e-300)  # in [0, 1]
    big = t > 0.4142135623730950  # tan(pi / 8): reduce about pi / 4
    z = (t - 1.0) / (t + 1.0) if big else t
    z2 = z * z
    r = (((8.05374449538e-2 * z2 - 1.38776856032e-1) * z2 + 1.99777106478e-1) * z2 - 3.33329491539e-1) * z2 * z + z
    r = r + (0.7853981633974483 if big else 0.0)
    r = (1.5707963267948966 - r) if y > ax else r
    return (math.pi - r) if x < 0.0 else r


@njit(**_JI)
def sin_poly(x):
    """sin x for |x| <= pi / 2."""
    x2 = x * x
    return x * (1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362880.0 + x2 * (
        -1.0 / 39916800.0 + x2 * (1.0 / 6227020800.0)))))))


@njit(**_JI)
def cos_poly(x):
    """cos x for |x| <= pi / 2."""
    x2 = x * x
    return 1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40320.0 + x2 * (
        -1.0 / 3628800.0 + x2 * (1.0 / 479001600.0 + x2 * (-1.0 / 87178291200.0)))))))
