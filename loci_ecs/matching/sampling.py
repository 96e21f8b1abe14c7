"""Sampling the motion-matching database: one pose per actor, with or without inertialization offsets.

:func:`sample_frames` nlerps each actor's two database frames at its playhead into
:class:`~loci_ecs.matching.inertialize.PoseBuffers`. :func:`sample_inertialized` does the same and
applies the actor's decaying offsets (:mod:`loci_ecs.matching.inertialize`) in the same per-bone
loop, straight into the shown pose: the offset rotation ``(x / 2, 1)`` multiplies the unnormalised
nlerp and one normalisation serves both. An actor whose offsets decay costs one sampling plus, per
bone, six loads and six multiply-adds for the offset and twelve for the product; an actor without
offsets runs the plain sampling itself (the rows are split first).

Rates on demand. The shown pose's angular velocity is only read at a switch (the new offsets' rates,
:func:`~loci_ecs.matching.inertialize.inertialize_transition`), so the per-frame kernels do not
write it: :func:`shown_rates` fills it for the rows about to switch, from the same playheads and
spring state the last :func:`sample_inertialized` used (the values it used to write every frame,
bit for bit). Writing it every frame was 3 of every 10 loads and stores of the frame: 1.58 -> 1.43
ms for a clip's sampling and 2.59 -> 2.00 ms while offsets decay (10,000 actors x 31 bones).

Why the loops look as they do (each measured, 10,000 actors x 31 bones): the per-bone maths runs in
float32 (the pose's precision) with fast-math flags (``1 / sqrt`` becomes one ``rsqrt`` step);
the pose arrays are viewed as (rows, 4 B) and indexed ``[row, 4 b + k]`` (in a (rows, B, 4) view
the bone stride is a run-time value, which keeps LLVM's loop vectoriser off); the offsets are stored
components-then-bones (an index ``3 b`` next to ``4 b`` in one loop also keeps it off);
``error_model="numpy"`` (a Python division check is an early exit that stops vectorisation); every
array is taken out of its named tuple before the row loop, and the root channels are written in the
loop, not by a helper taking arrays (an attribute read, a slice or a helper's array argument in the
loop costs reference-count calls: 40% and 20% of the sampling). LLVM then runs 8 bones per AVX2
instruction (31 bones: three vector steps and seven scalar ones).
Measured with ``benchmarks/bench_inertial.py --only-matching``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from loci_ecs.kernels.spring import spring_coefficients
from loci_ecs.matching.inertialize import step_decay

__all__ = ["sample_frames", "sample_inertialized", "shown_rates"]

_FAST = {"contract", "afn", "arcp", "reassoc", "nsz"}  # no nnan / ninf: a NaN pose stays NaN
_ONE = np.float32(1.0)


@njit(cache=True, inline="always")
def _frame_pair(frame_clip, clip_offset, clip_n_frames, p):
    """The frames ``i``, ``j`` and the fraction ``u`` of packed playhead ``p`` (``j`` clamps to the
    clip's last frame), and the clip ``c``."""
    i = int(np.floor(p))
    u = p - i
    c = frame_clip[i]
    last = clip_offset[c] + clip_n_frames[c] - 1
    j = i + 1
    if j > last:
        j = last
        u = 0.0
    return i, j, u, c


@njit(cache=True, inline="always")
def _nlerp_bones(rot, i, j, u0, u1, o_rot, a, nb):
    """``o_rot[a, 4 b + k]`` = the nlerp of bone ``b`` between frames ``i`` and ``j`` of ``rot``
    ((F, 4 B) and (N, 4 B) views, float32)."""
    for b in range(nb):
        i0 = 4 * b
        ax, ay, az, aw = rot[i, i0], rot[i, i0 + 1], rot[i, i0 + 2], rot[i, i0 + 3]
        bx, by, bz, bw = rot[j, i0], rot[j, i0 + 1], rot[j, i0 + 2], rot[j, i0 + 3]
        us = u1 if ax * bx + ay * by + az * bz + aw * bw >= 0.0 else -u1
        x = u0 * ax + us * bx
        y = u0 * ay + us * by
        z = u0 * az + us * bz
        w = u0 * aw + us * bw
        inv = _ONE / np.sqrt(x * x + y * y + z * z + w * w)
        o_rot[a, i0] = x * inv
        o_rot[a, i0 + 1] = y * inv
        o_rot[a, i0 + 2] = z * inv
        o_rot[a, i0 + 3] = w * inv


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def sample_frames(playback, playhead, rows, n_rows, out, rates=True):
    """Database pose at ``playhead[rows[:n_rows]]`` into ``out`` (PoseBuffers, same rows).

    playback : PlaybackTables ; playhead : (N,) float64 packed frame positions (a negative one: no
    destination, the row is left as it is) ; rows : (K,) int ; out : PoseBuffers, C-contiguous
    rates : also write ``out.angular_velocity`` (the frame's; False: left as it is, see
    :func:`shown_rates`). The root channels and their rates are always written.
    """
    nf, nb = playback.rotations.shape[0], playback.rotations.shape[1]
    na = out.rotations.shape[0]
    rot = playback.rotations.reshape(nf, 4 * nb)
    av = playback.angular_velocity.reshape(nf, 3 * nb)
    o_rot = out.rotations.reshape(na, 4 * nb)
    o_w = out.angular_velocity.reshape(na, 3 * nb)
    frame_clip, clip_offset, clip_n = playback.frame_clip, playback.clip_offset, playback.clip_n_frames
    clip_ft, height, root_vel = playback.clip_frame_time, playback.root_height, playback.root_velocity
    root, root_rate = out.root, out.root_rate
    for r_i in range(n_rows):
        a = rows[r_i]
        p = playhead[a]
        if p < 0.0:
            continue
        i, j, u, c = _frame_pair(frame_clip, clip_offset, clip_n, p)
        _nlerp_bones(rot, i, j, np.float32(1.0 - u), np.float32(u), o_rot, a, nb)
        if rates:
            for m in range(3 * nb):
                o_w[a, m] = av[i, m]
        # the root channels written out here: the same lines as an inline helper taking the arrays
        # measured 20% of the sampling (reference counts on its array arguments)
        rate = 0.0
        if j > i:
            rate = (height[j] - height[i]) / clip_ft[c]
        elif i > clip_offset[c]:
            rate = (height[i] - height[i - 1]) / clip_ft[c]
        root[a, 0] = (1.0 - u) * height[i] + u * height[j]
        root[a, 1] = root_vel[i, 0]
        root[a, 2] = root_vel[i, 1]
        root[a, 3] = root_vel[i, 2]
        root_rate[a, 0] = rate
        root_rate[a, 1] = 0.0
        root_rate[a, 2] = 0.0
        root_rate[a, 3] = 0.0
    return out


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _offset_rows(playback, playhead, rows, n_rows, state, out):
    """Sampling with the offsets of spring matrices already stepped, for rows that all have offsets
    and a playhead (no branch on either in this loop: a per-row branch here measured 1.5x slower).
    The rotations and root channels; the bones' rates are :func:`shown_rates`'."""
    nf, nb = playback.rotations.shape[0], playback.rotations.shape[1]
    na, ns = out.rotations.shape[0], state.rot_offset.shape[0]
    rot = playback.rotations.reshape(nf, 4 * nb)
    o_rot = out.rotations.reshape(na, 4 * nb)
    g = state.rot_offset.reshape(ns, 3 * nb)     # per row: x, y, z runs of nb
    gv = state.rot_offset_vel.reshape(ns, 3 * nb)
    frame_clip, clip_offset, clip_n = playback.frame_clip, playback.clip_offset, playback.clip_n_frames
    clip_ft, height, root_vel = playback.clip_frame_time, playback.root_height, playback.root_velocity
    root, root_rate, dec = out.root, out.root_rate, state.decay
    off, off_v = state.root_offset, state.root_offset_vel
    for r_i in range(n_rows):
        a = rows[r_i]
        i, j, u, c = _frame_pair(frame_clip, clip_offset, clip_n, playhead[a])
        u0 = np.float32(1.0 - u)
        u1 = np.float32(u)
        cx = np.float32(0.5 * dec[a, 0])  # the offset's half-vector: (x / 2, 1) is the unnormalised rotation
        cv = np.float32(0.5 * dec[a, 1])
        for b in range(nb):
            i0 = 4 * b
            ax, ay, az, aw = rot[i, i0], rot[i, i0 + 1], rot[i, i0 + 2], rot[i, i0 + 3]
            bx, by, bz, bw = rot[j, i0], rot[j, i0 + 1], rot[j, i0 + 2], rot[j, i0 + 3]
            us = u1 if ax * bx + ay * by + az * bz + aw * bw >= 0.0 else -u1
            x = u0 * ax + us * bx
            y = u0 * ay + us * by
            z = u0 * az + us * bz
            w = u0 * aw + us * bw
            ox = cx * g[a, b] + cv * gv[a, b]
            oy = cx * g[a, nb + b] + cv * gv[a, nb + b]
            oz = cx * g[a, 2 * nb + b] + cv * gv[a, 2 * nb + b]
            qx = x + ox * w + oy * z - oz * y  # (ox, oy, oz, 1) * (x, y, z, w)
            qy = y - ox * z + oy * w + oz * x
            qz = z + ox * y - oy * x + oz * w
            qw = w - ox * x - oy * y - oz * z
            inv = _ONE / np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)  # the nlerp's and the offset's norm
            o_rot[a, i0] = qx * inv
            o_rot[a, i0 + 1] = qy * inv
            o_rot[a, i0 + 2] = qz * inv
            o_rot[a, i0 + 3] = qw * inv
        # the root channels with their offsets, written once each (a loop over the four channels
        # adding to what a root helper wrote measured 0.5 ms of 3.4)
        m00, m01, m10, m11 = dec[a, 0], dec[a, 1], dec[a, 2], dec[a, 3]
        o0, o1, o2, o3 = off[a, 0], off[a, 1], off[a, 2], off[a, 3]
        p0, p1, p2, p3 = off_v[a, 0], off_v[a, 1], off_v[a, 2], off_v[a, 3]
        rate = 0.0
        if j > i:
            rate = (height[j] - height[i]) / clip_ft[c]
        elif i > clip_offset[c]:
            rate = (height[i] - height[i - 1]) / clip_ft[c]
        root[a, 0] = (1.0 - u) * height[i] + u * height[j] + (m00 * o0 + m01 * p0)
        root[a, 1] = root_vel[i, 0] + (m00 * o1 + m01 * p1)
        root[a, 2] = root_vel[i, 1] + (m00 * o2 + m01 * p2)
        root[a, 3] = root_vel[i, 2] + (m00 * o3 + m01 * p3)
        root_rate[a, 0] = rate + (m10 * o0 + m11 * p0)
        root_rate[a, 1] = m10 * o1 + m11 * p1
        root_rate[a, 2] = m10 * o2 + m11 * p2
        root_rate[a, 3] = m10 * o3 + m11 * p3
    return out


@njit(cache=True)
def sample_inertialized(playback, playhead, rows, n_rows, state, halflife, dt, out, work):
    """:func:`sample_frames` (no rates) with each actor's offsets decayed by ``dt`` and applied (one pass).

    playback : PlaybackTables ; playhead : (N,) float64 ; rows : (K,) int
    state : InertialState (spring matrices advance: :func:`~loci_ecs.matching.inertialize.step_decay`)
    halflife : (N,) float -- s, per actor ; out : PoseBuffers -- what each actor shows (its rotations
    and root channels written; its ``angular_velocity`` is filled at a switch by :func:`shown_rates`)
    work : (>= K,) int64 -- scratch (the rows with offsets, then those without); returns ``out``

    Same maths as ``sample_frames`` then ``inertialize_update`` (within float32 rounding). The rows
    are split first, so the rows without offsets run :func:`sample_frames` itself and the others one
    branch-free loop. A row with a negative playhead is left as it is (its spring still advances).
    """
    n_on = 0
    n_off = n_rows
    h_last = np.nan
    cxx, cxv, cvx, cvv = 1.0, 0.0, 0.0, 1.0
    decay, extent = state.decay, state.extent
    for r_i in range(n_rows):
        a = rows[r_i]
        if not halflife[a] == h_last:  # actors mostly share a half-life: one exp for a run of them
            cxx, cxv, cvx, cvv = spring_coefficients(halflife[a], dt)
            h_last = halflife[a]
        m00, m01, m10, m11 = step_decay(decay[a, 0], decay[a, 1], decay[a, 2], decay[a, 3], extent[a, 0],
                                        extent[a, 1], cxx, cxv, cvx, cvv)
        decay[a, 0], decay[a, 1], decay[a, 2], decay[a, 3] = m00, m01, m10, m11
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
    sample_frames(playback, playhead, work[n_off:n_rows], n_rows - n_off, out, False)
    return out


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def shown_rates(playback, playhead, state, rows, n_rows, switch, out):
    """The angular velocity of the pose each actor in ``rows[:n_rows]`` whose ``switch`` is set shows
    into ``out.angular_velocity``: its frame's rates plus its offsets' rates, at the playheads and
    spring state of the last :func:`sample_inertialized` (call it before the switch changes either).

    playback : PlaybackTables ; playhead : (N,) float64 ; state : InertialState ; rows : (K,) int ;
    switch : (N,) bool ; out : PoseBuffers (only ``angular_velocity`` is written). A row with a
    negative playhead is left as it is. Returns ``out``.
    """
    nf, nb = playback.rotations.shape[0], playback.rotations.shape[1]
    na, ns = out.rotations.shape[0], state.rot_offset.shape[0]
    av = playback.angular_velocity.reshape(nf, 3 * nb)
    o_w = out.angular_velocity.reshape(na, 3 * nb)
    g = state.rot_offset.reshape(ns, 3 * nb)
    gv = state.rot_offset_vel.reshape(ns, 3 * nb)
    dec = state.decay
    for r_i in range(n_rows):
        a = rows[r_i]
        if not switch[a] or playhead[a] < 0.0:
            continue
        i = int(np.floor(playhead[a]))
        rx = np.float32(dec[a, 2])
        rv = np.float32(dec[a, 3])
        for b in range(nb):
            k0 = 3 * b
            o_w[a, k0] = av[i, k0] + (rx * g[a, b] + rv * gv[a, b])
            o_w[a, k0 + 1] = av[i, k0 + 1] + (rx * g[a, nb + b] + rv * gv[a, nb + b])
            o_w[a, k0 + 2] = av[i, k0 + 2] + (rx * g[a, 2 * nb + b] + rv * gv[a, 2 * nb + b])
    return out
