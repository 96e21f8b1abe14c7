"""Sampling the motion-matching database: one pose per actor, with or without inertialization offsets.

:func:`sample_frames` nlerps each actor's two database frames at its playhead into
:class:`~loci_ecs.matching.inertialize.PoseBuffers`. :func:`sample_inertialized` does the same and
applies the actor's decaying offsets (:mod:`loci_ecs.matching.inertialize`) in the same per-bone
loop, straight into the shown pose: the offset rotation ``(x / 2, 1)`` multiplies the unnormalised
nlerp and one normalisation serves both, so an actor whose offsets decay costs one sampling plus
per bone six loads, six multiply-adds for the offset, twelve for the product and the rates' add; an
actor without offsets runs :func:`sample_frames` itself (the rows are split first).

Why the loops look as they do (each measured, 10,000 actors x 31 bones): the per-bone maths runs in
float32 (the pose's precision) with fast-math flags (``1 / sqrt`` becomes one ``rsqrt`` step);
the arrays are flat views indexed ``4 b + k`` with the constant 4 (a 2-D view's row stride is a
run-time value and keeps LLVM's loop vectoriser off); the offsets are stored components-then-bones
(an index ``3 b`` next to ``4 b`` in one loop also keeps it off); ``error_model="numpy"`` (a Python
division check is an early exit that stops vectorisation). LLVM then runs 8 bones per AVX2
instruction (31 bones: three vector steps and seven scalar ones); the rates are a loop of their
own. Measured with ``benchmarks/bench_inertial.py --only-matching``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from loci_ecs.kernels.spring import spring_coefficients
from loci_ecs.matching.inertialize import step_decay

__all__ = ["sample_frames", "sample_inertialized"]

_FAST = {"contract", "afn", "arcp", "reassoc", "nsz"}  # no nnan / ninf: a NaN pose stays NaN
_ONE = np.float32(1.0)


@njit(cache=True, inline="always")
def _frame_pair(playback, p):
    """The frames ``i``, ``j`` and the fraction ``u`` of packed playhead ``p`` (``j`` clamps to the
    clip's last frame), and the clip ``c``."""
    i = int(np.floor(p))
    u = p - i
    c = playback.frame_clip[i]
    last = playback.clip_offset[c] + playback.clip_n_frames[c] - 1
    j = i + 1
    if j > last:
        j = last
        u = 0.0
    return i, j, u, c


@njit(cache=True, inline="always")
def _root_height(playback, i, j, u, c):
    """Root height at the playhead and its rate (finite difference within the clip)."""
    h = playback.root_height
    rate = 0.0
    if j > i:
        rate = (h[j] - h[i]) / playback.clip_frame_time[c]
    elif i > playback.clip_offset[c]:
        rate = (h[i] - h[i - 1]) / playback.clip_frame_time[c]
    return (1.0 - u) * h[i] + u * h[j], rate


@njit(cache=True, inline="always")
def _sample_root(playback, i, j, u, c, a, out):
    """The root channels (height, vx, vz, yaw rate) and their rates of row ``a``. The four channels
    are written out (a loop over ``root.shape[1]`` was vectorised with run-time checks, ~40 ns a row)."""
    y, rate = _root_height(playback, i, j, u, c)
    out.root[a, 0] = y
    out.root_rate[a, 0] = rate
    for k in range(1, 4):
        out.root[a, k] = playback.root_velocity[i, k - 1]
        out.root_rate[a, k] = 0.0


@njit(cache=True, inline="always")
def _nlerp_bones(ri, rj, u0, u1, orow, nb):
    """``orow[4 b + k]`` = the nlerp of bone ``b`` between flat frames ``ri`` and ``rj`` (float32)."""
    for b in range(nb):
        i0 = 4 * b
        d = ri[i0] * rj[i0] + ri[i0 + 1] * rj[i0 + 1] + ri[i0 + 2] * rj[i0 + 2] + ri[i0 + 3] * rj[i0 + 3]
        us = u1 if d >= 0.0 else -u1
        x = u0 * ri[i0] + us * rj[i0]
        y = u0 * ri[i0 + 1] + us * rj[i0 + 1]
        z = u0 * ri[i0 + 2] + us * rj[i0 + 2]
        w = u0 * ri[i0 + 3] + us * rj[i0 + 3]
        inv = _ONE / np.sqrt(x * x + y * y + z * z + w * w)
        orow[i0] = x * inv
        orow[i0 + 1] = y * inv
        orow[i0 + 2] = z * inv
        orow[i0 + 3] = w * inv


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def sample_frames(playback, playhead, rows, n_rows, out):
    """Database pose at ``playhead[rows[:n_rows]]`` into ``out`` (PoseBuffers, same rows).

    playback : PlaybackTables ; playhead : (N,) float64 packed frame positions (a negative one: no
    destination, the row is left as it is) ; rows : (K,) int ; out : PoseBuffers, C-contiguous
    """
    nb = playback.rotations.shape[1]
    rot = playback.rotations.reshape(-1)
    av = playback.angular_velocity.reshape(-1)
    o_rot = out.rotations.reshape(-1)
    o_w = out.angular_velocity.reshape(-1)
    n4, n3 = 4 * nb, 3 * nb
    for r_i in range(n_rows):
        a = rows[r_i]
        p = playhead[a]
        if p < 0.0:
            continue
        i, j, u, c = _frame_pair(playback, p)
        ai = av[i * n3:(i + 1) * n3]
        wrow = o_w[a * n3:(a + 1) * n3]
        _nlerp_bones(rot[i * n4:(i + 1) * n4], rot[j * n4:(j + 1) * n4], np.float32(1.0 - u), np.float32(u),
                     o_rot[a * n4:(a + 1) * n4], nb)
        for m in range(n3):
            wrow[m] = ai[m]
        _sample_root(playback, i, j, u, c, a, out)
    return out


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _offset_rows(playback, playhead, rows, n_rows, state, out):
    """Sampling with the offsets of spring matrices already stepped, for rows that all have offsets
    and a playhead (no branch on either in this loop: a per-row branch here measured 1.5x slower)."""
    nb = playback.rotations.shape[1]
    rot = playback.rotations.reshape(-1)
    av = playback.angular_velocity.reshape(-1)
    o_rot = out.rotations.reshape(-1)
    o_w = out.angular_velocity.reshape(-1)
    g_all = state.rot_offset.reshape(-1)
    v_all = state.rot_offset_vel.reshape(-1)
    dec = state.decay
    n4, n3 = 4 * nb, 3 * nb
    for r_i in range(n_rows):
        a = rows[r_i]
        m00, m01, m10, m11 = dec[a, 0], dec[a, 1], dec[a, 2], dec[a, 3]
        i, j, u, c = _frame_pair(playback, playhead[a])
        ri = rot[i * n4:(i + 1) * n4]
        rj = rot[j * n4:(j + 1) * n4]
        ai = av[i * n3:(i + 1) * n3]
        orow = o_rot[a * n4:(a + 1) * n4]
        wrow = o_w[a * n3:(a + 1) * n3]
        g = g_all[a * n3:(a + 1) * n3]  # x, y, z runs of nb
        gv = v_all[a * n3:(a + 1) * n3]
        u0 = np.float32(1.0 - u)
        u1 = np.float32(u)
        cx = np.float32(0.5 * m00)  # the offset's half-vector: (x / 2, 1) is the unnormalised rotation
        cv = np.float32(0.5 * m01)
        for b in range(nb):
            i0 = 4 * b
            d = ri[i0] * rj[i0] + ri[i0 + 1] * rj[i0 + 1] + ri[i0 + 2] * rj[i0 + 2] + ri[i0 + 3] * rj[i0 + 3]
            us = u1 if d >= 0.0 else -u1
            x = u0 * ri[i0] + us * rj[i0]
            y = u0 * ri[i0 + 1] + us * rj[i0 + 1]
            z = u0 * ri[i0 + 2] + us * rj[i0 + 2]
            w = u0 * ri[i0 + 3] + us * rj[i0 + 3]
            ox = cx * g[b] + cv * gv[b]
            oy = cx * g[nb + b] + cv * gv[nb + b]
            oz = cx * g[2 * nb + b] + cv * gv[2 * nb + b]
            qx = x + ox * w + oy * z - oz * y  # (ox, oy, oz, 1) * (x, y, z, w)
            qy = y - ox * z + oy * w + oz * x
            qz = z + ox * y - oy * x + oz * w
            qw = w - ox * x - oy * y - oz * z
            inv = _ONE / np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)  # the nlerp's and the offset's norm
            orow[i0] = qx * inv
            orow[i0 + 1] = qy * inv
            orow[i0 + 2] = qz * inv
            orow[i0 + 3] = qw * inv
        rx = np.float32(m10)
        rv = np.float32(m11)
        for b in range(nb):
            k0 = 3 * b
            wrow[k0] = ai[k0] + (rx * g[b] + rv * gv[b])
            wrow[k0 + 1] = ai[k0 + 1] + (rx * g[nb + b] + rv * gv[nb + b])
            wrow[k0 + 2] = ai[k0 + 2] + (rx * g[2 * nb + b] + rv * gv[2 * nb + b])
        _sample_root(playback, i, j, u, c, a, out)
    return out


@njit(cache=True)
def _root_offsets(rows, n_rows, state, out):
    """Add the root offsets of rows that have them (a pass of its own: inside the bone kernel's row
    loop the same eight multiply-adds measured ~7% of the row, the spring matrix kept alive across
    the SIMD loops)."""
    for r_i in range(n_rows):
        a = rows[r_i]
        m00, m01, m10, m11 = state.decay[a, 0], state.decay[a, 1], state.decay[a, 2], state.decay[a, 3]
        for k in range(4):
            x0 = state.root_offset[a, k]
            v0 = state.root_offset_vel[a, k]
            out.root[a, k] += m00 * x0 + m01 * v0
            out.root_rate[a, k] += m10 * x0 + m11 * v0
    return out


@njit(cache=True)
def sample_inertialized(playback, playhead, rows, n_rows, state, halflife, dt, out, work):
    """:func:`sample_frames` with each actor's offsets decayed by ``dt`` and applied (one pass).

    playback : PlaybackTables ; playhead : (N,) float64 ; rows : (K,) int
    state : InertialState (spring matrices advance, see :func:`~loci_ecs.matching.inertialize.step_decay`)
    halflife : (N,) float -- s, per actor ; out : PoseBuffers -- what each actor shows (written)
    work : (>= K,) int64 -- scratch (the rows with offsets, then those without); returns ``out``

    Same maths as ``sample_frames`` then ``inertialize_update`` (within float32 rounding). The rows
    are split first, so the rows without offsets run :func:`sample_frames` itself and the others one
    branch-free loop. A row with a negative playhead is left as it is (its spring still advances).
    """
    n_on = 0
    n_off = n_rows
    h_last = np.nan
    cxx, cxv, cvx, cvv = 1.0, 0.0, 0.0, 1.0
    for r_i in range(n_rows):
        a = rows[r_i]
        if not halflife[a] == h_last:  # actors mostly share a half-life: one exp for a run of them
            cxx, cxv, cvx, cvv = spring_coefficients(halflife[a], dt)
            h_last = halflife[a]
        m00, m01, m10, m11 = step_decay(state, a, cxx, cxv, cvx, cvv)
        if playhead[a] < 0.0:
            continue
        if m00 == 0.0 and m01 == 0.0 and m10 == 0.0 and m11 == 0.0:
            n_off -= 1
            work[n_off] = a
        else:
            work[n_on] = a
            n_on += 1
    lo, hi = n_off, n_rows - 1
    while lo < hi:  # back to the rows' order (a row order walked backwards measured 1.5x slower)
        work[lo], work[hi] = work[hi], work[lo]
        lo += 1
        hi -= 1
    _offset_rows(playback, playhead, work, n_on, state, out)
    _root_offsets(work, n_on, state, out)
    sample_frames(playback, playhead, work[n_off:n_rows], n_rows - n_off, out)
    return out
