"""Inertialized switches of a blended pose (Bollo's inertialization, batched over actors).

A switch that jumps the animation (an activity change with no crossfade) is hidden by offsets:
at the switch, each bone stores the rotation offset from the new pose to the pose the actor was
showing, ``off = log(shown_prev * conj(new))`` (a rotation vector), with the shown pose's own
angular velocity as the offset's rate (the new animation's velocity is taken as 0 at that
instant, as Bollo does), and the root height likewise. Every frame the offsets decay as a
critically damped spring (half-life ``h`` s, :func:`loci_ecs.kernels.spring.decay_spring`)
and are applied on top of the pose the blend made: ``shown = exp(off) * blended``. Nothing
allocates; rows without a pending switch only decay and apply their (soon zero) offsets. The
spring and offset maths is :mod:`loci_ecs.kernels.spring`'s, shared with motion matching's
:mod:`loci_ecs.matching.inertialize`.

Sequence stages with ``transition="inertial"`` (:class:`loci_ecs.animtree.spec.Stage`) use the
second kernel here, :func:`inertialize_stages` (called by ``Template.blend``): the change is known
from the sequence clock, so each actor records its pose only just before its own changes and
pays per bone only while its offsets decay (Gibbs-vector offsets in closed form, float32), and
the new stage's own velocity is taken into account one frame after the change (see the comment
above :data:`STAGE_GATE_WEIGHT`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from loci_ecs.events import _last_le
from loci_ecs.kernels.spring import (LN2, MIN_HALFLIFE, apply_rotation_offset, decay_rotation_offset, decay_spring,
                                     qmul, quat_exp_vec_fast, quat_log_vec, store_rotation_offset)

__all__ = ["SwitchState", "inertialize_blended", "StageInertiaTables", "StageInertiaState", "inertialize_stages",
           "inertialize_stages_parallel", "STAGE_GATE_WEIGHT", "STAGE_ARM_STEPS", "STAGE_DECAY_HALFLIVES"]


class SwitchState(NamedTuple):
    """Per-actor inertialization state (N actors, B bones).

    shown : (N, B, 4) float32 -- the pose shown last frame ; shown_w : (N, B, 3) float32 -- its
    angular velocity (rad/s) ; offset, offset_v : (N, B, 3) float32 -- rotation offsets and rates ;
    height : (N, 4) float32 -- shown root height, its rate, height offset, its rate ;
    pending : (N,) bool -- a switch happened: store offsets this frame ; halflife : (N,) float32 s ;
    ready : (N,) bool -- False until the row's first frame (which only records what it shows)
    """

    shown: np.ndarray
    shown_w: np.ndarray
    offset: np.ndarray
    offset_v: np.ndarray
    height: np.ndarray
    pending: np.ndarray
    halflife: np.ndarray
    ready: np.ndarray


@njit(cache=True)
def inertialize_blended(state, local_rotations, root_positions, n, dt):
    """Apply switch offsets to the blended pose of rows ``[0, n)`` in place.

    local_rotations : (cap, B, 4) float32 -- the blend's output, overwritten with the shown pose
    root_positions : (cap, 3) float32 -- in-place root (height in [:, 1]), likewise
    state : SwitchState (updated) ; dt : s
    """
    nb = local_rotations.shape[1]
    for a in range(n):
        h = state.halflife[a]
        if not state.ready[a]:  # a new row: nothing shown before, so nothing to hide
            for b in range(nb):
                for k in range(4):
                    state.shown[a, b, k] = local_rotations[a, b, k]
                for k in range(3):
                    state.shown_w[a, b, k] = 0.0
                    state.offset[a, b, k] = 0.0
                    state.offset_v[a, b, k] = 0.0
            state.height[a, 0] = root_positions[a, 1]
            state.height[a, 1] = 0.0
            state.height[a, 2] = 0.0
            state.height[a, 3] = 0.0
            state.pending[a] = False
            state.ready[a] = True
            continue
        if state.pending[a]:
            for b in range(nb):
                store_rotation_offset(state.shown[a, b], local_rotations[a, b], state.offset[a, b])
                for k in range(3):
                    state.offset_v[a, b, k] = state.shown_w[a, b, k]
            state.height[a, 2] = state.height[a, 0] - root_positions[a, 1]
            state.height[a, 3] = state.height[a, 1]
            state.pending[a] = False
        for b in range(nb):
            decay_rotation_offset(state.offset[a, b], state.offset_v[a, b], h, dt)
            x, y, z, w = apply_rotation_offset(state.offset[a, b], local_rotations[a, b])
            inv = 1.0 / np.sqrt(x * x + y * y + z * z + w * w)
            x *= inv
            y *= inv
            z *= inv
            w *= inv
            s = state.shown[a, b]
            if dt > 0.0:  # the shown pose's angular velocity, for a later switch
                dx, dy, dz, dw = qmul(x, y, z, w, -s[0], -s[1], -s[2], s[3])
                wx, wy, wz = quat_log_vec(dx, dy, dz, dw)
                state.shown_w[a, b, 0] = wx / dt
                state.shown_w[a, b, 1] = wy / dt
                state.shown_w[a, b, 2] = wz / dt
            s[0] = x
            s[1] = y
            s[2] = z
            s[3] = w
            local_rotations[a, b, 0] = x
            local_rotations[a, b, 1] = y
            local_rotations[a, b, 2] = z
            local_rotations[a, b, 3] = w
        x_, v_ = decay_spring(state.height[a, 2], state.height[a, 3], h, dt)
        state.height[a, 2] = x_
        state.height[a, 3] = v_
        y_new = root_positions[a, 1] + x_
        if dt > 0.0:
            state.height[a, 1] = (y_new - state.height[a, 0]) / dt
        state.height[a, 0] = y_new
        root_positions[a, 1] = y_new
    return state


# -- inertial sequence-stage changes ---------------------------------------------------------------
#
# A stage with ``transition="inertial"`` (loci_ecs.animtree.spec.Stage) is entered at once: the
# sequence's stage weights cut from the old stage to the new one (no overlap), and the kernel below,
# called by Template.blend after the blend, hides the cut. It is cheaper than the activity switch
# above because every actor pays for it only around its own stage changes:
#
# * Detection: a row switches when a sequence clock crossed an inertial stage's start this frame
#   (``seq_prev`` -> ``seq_time``, either direction; loops at every period, the first stage from
#   the second cycle on) while the sequence's leaves weigh at least STAGE_GATE_WEIGHT together.
# * History: a row records the pose it shows only while a clock is within STAGE_ARM_STEPS of its
#   current step of an inertial start ("armed"), two frames deep, so at the change it knows the
#   shown pose s(k-1) and its angular velocity w = log(s(k-1) s(k-2)^-1) / dt_(k-1). A change
#   with no recorded frame (the clock jumped more than STAGE_ARM_STEPS steps at once) is a cut.
# * The change (frame k): the shown pose continues the old motion, p = exp(w dt) s(k-1); the
#   offset is the Gibbs vector (axis * tan(angle / 2)) of ``p * conj(n_k)``, n_k the new pose.
# * One frame later the new pose's own velocity v = log(n_(k+1) n_k^-1) / dt is known, and the
#   offset's rate is set to ``w - q v q^-1`` (q the offset rotation), so the shown angular velocity
#   carries on across the change (Holden's inertialization; the new pose's velocity is not taken
#   as 0). The root height gets the same treatment.
# * Each frame of the decay costs per bone one Gibbs-vector spring in closed form
#   ``g(t) = A(t) g0 + B(t) g'0`` with ``A = e^(-yt) (1 + yt)``, ``B = t e^(-yt)``, ``y = 2 ln 2 / h``
#   (two scalars per row, as decay_spring), one reciprocal square root and one quaternion product:
#   ``shown = (g, 1) / |(g, 1)| * blended``. After STAGE_DECAY_HALFLIVES half-lives the offset
#   (below 2e-5 of its start) is dropped.

STAGE_GATE_WEIGHT = 1e-3
STAGE_ARM_STEPS = 2.5
STAGE_DECAY_HALFLIVES = 10.0
_GIBBS_EPS = 1e-3  # s: the finite step that turns the offset's angular rate into its Gibbs-vector rate
_FAST = {"contract", "afn", "arcp", "reassoc", "nsz"}  # the blend's flags: no nnan/ninf, isfinite stays exact
_ONE32 = np.float32(1.0)


class StageInertiaTables(NamedTuple):
    """Where a template's inertial stage changes are (K sequences with one or more, M changes).

    seq : (K,) int32 sequence index ; loop : (K,) bool ; period : (K,) float64 s
    bound_start : (K + 1,) int32 -- the changes of sequence k are ``bound_start[k]:bound_start[k + 1]``
    bound_time : (M,) float64 -- the stage's start on the sequence clock (s) ; bound_halflife : (M,) float64 s
    bound_first : (M,) bool -- the first stage of a loop: no change at clock 0 (nothing played before)
    leaf_start : (K + 1,) int32 ; leaves : (sum,) int32 -- the leaves under each sequence (for the gate)
    """

    seq: np.ndarray
    loop: np.ndarray
    period: np.ndarray
    bound_start: np.ndarray
    bound_time: np.ndarray
    bound_halflife: np.ndarray
    bound_first: np.ndarray
    leaf_start: np.ndarray
    leaves: np.ndarray


class StageInertiaState(NamedTuple):
    """Per-row state of the inertial stage changes (cap rows, K sequences, B bones).

    seq_prev : (cap, K) float64 -- each sequence clock at the last call (detection consumes it)
    hist : (cap, 2, B, 4) float32 -- the shown pose one and two frames back (while armed)
    hist_y : (cap, 2) float32 -- the shown root height likewise ; hist_n : (cap,) int32 frames recorded (0-2)
    hist_dt : (cap,) float64 -- the step between the two recorded frames (s)
    raw : (cap, B, 4) float32 ; raw_y : (cap,) float32 -- the new pose and height at the change
    g0, gv : (cap, 3, B) float32 -- offsets (Gibbs vectors) and their rates, components then bones
    y_off : (cap, 2) float32 -- root-height offset and its rate
    clock : (cap,) float64 s since the change ; halflife : (cap,) float64 s
    phase : (cap,) uint8 -- 0 nothing to apply, 1 decaying, 2 changed last frame (rates not known yet)
    """

    seq_prev: np.ndarray
    hist: np.ndarray
    hist_y: np.ndarray
    hist_n: np.ndarray
    hist_dt: np.ndarray
    raw: np.ndarray
    raw_y: np.ndarray
    g0: np.ndarray
    gv: np.ndarray
    y_off: np.ndarray
    clock: np.ndarray
    halflife: np.ndarray
    phase: np.ndarray


@njit(cache=True, inline="always")
def _occurrence_after(b, first, period, x):
    """The first occurrence ``b + c * period > x`` of a looping change (``c >= 1`` when ``first``)."""
    c = _last_le(b, period, x) + 1.0
    if first and c < 1.0:
        c = 1.0
    return b + c * period


@njit(cache=True, inline="always")
def _occurrence_at_or_before(b, first, period, x):
    """The last occurrence ``<= x`` of a looping change; -inf when there is none (``first``, before 1 period)."""
    c = _last_le(b, period, x)
    if first and c < 1.0:
        return -np.inf
    return b + c * period


@njit(cache=True, error_model="numpy")
def _stage_switch(a, dt, h, st, out_rot, out_root):
    """Store the offsets of a change on row ``a`` (phase 2): the shown pose continues the old motion."""
    if st.hist_n[a] == 0:
        return  # nothing recorded (the clock jumped too far at once): a plain cut
    nb = out_rot.shape[1]
    moving = st.hist_n[a] >= 2 and st.hist_dt[a] > 0.0
    for b in range(nb):
        s1 = st.hist[a, 0, b]
        wx = 0.0
        wy = 0.0
        wz = 0.0
        if moving:
            s2 = st.hist[a, 1, b]
            dx, dy, dz, dw = qmul(s1[0], s1[1], s1[2], s1[3], -s2[0], -s2[1], -s2[2], s2[3])
            wx, wy, wz = quat_log_vec(dx, dy, dz, dw)
            wx /= st.hist_dt[a]
            wy /= st.hist_dt[a]
            wz /= st.hist_dt[a]
        ex, ey, ez, ew = quat_exp_vec_fast(wx * dt, wy * dt, wz * dt)
        px, py, pz, pw = qmul(ex, ey, ez, ew, s1[0], s1[1], s1[2], s1[3])
        q = out_rot[a, b]
        ox, oy, oz, ow = qmul(px, py, pz, pw, -q[0], -q[1], -q[2], q[3])
        if ow < 0.0:
            ox, oy, oz, ow = -ox, -oy, -oz, -ow
        ow = max(ow, 1e-6)  # a half-turn offset has no finite Gibbs vector: bounded, not inf
        st.g0[a, 0, b] = ox / ow
        st.g0[a, 1, b] = oy / ow
        st.g0[a, 2, b] = oz / ow
        st.gv[a, 0, b] = wx  # the old motion's angular velocity, until the new one's is known
        st.gv[a, 1, b] = wy
        st.gv[a, 2, b] = wz
        for k in range(4):
            st.raw[a, b, k] = q[k]
    vy = 0.0
    if moving:
        vy = (st.hist_y[a, 0] - st.hist_y[a, 1]) / st.hist_dt[a]
    st.y_off[a, 0] = st.hist_y[a, 0] + vy * dt - out_root[a, 1]
    st.y_off[a, 1] = vy
    st.raw_y[a] = out_root[a, 1]
    st.clock[a] = 0.0
    st.halflife[a] = h
    st.phase[a] = 2


@njit(cache=True, error_model="numpy")
def _stage_rates(a, dt, st, out_rot, out_root):
    """The frame after a change: offset rates = old motion - new motion (phase 2 -> 1)."""
    nb = out_rot.shape[1]
    for b in range(nb):
        q = out_rot[a, b]
        r = st.raw[a, b]
        dx, dy, dz, dw = qmul(q[0], q[1], q[2], q[3], -r[0], -r[1], -r[2], r[3])
        vx, vy, vz = quat_log_vec(dx, dy, dz, dw)
        gx = st.g0[a, 0, b]
        gy = st.g0[a, 1, b]
        gz = st.g0[a, 2, b]
        inv = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy + gz * gz)
        ox, oy, oz, ow = gx * inv, gy * inv, gz * inv, inv
        # the new motion's velocity as the shown pose sees it: rotated by the offset
        tx, ty, tz, tw = qmul(ox, oy, oz, ow, vx / dt, vy / dt, vz / dt, 0.0)
        rx, ry, rz, _ = qmul(tx, ty, tz, tw, -ox, -oy, -oz, ow)
        ax = st.gv[a, 0, b] - rx
        ay = st.gv[a, 1, b] - ry
        az = st.gv[a, 2, b] - rz
        ex, ey, ez, ew = quat_exp_vec_fast(ax * _GIBBS_EPS, ay * _GIBBS_EPS, az * _GIBBS_EPS)
        mx, my, mz, mw = qmul(ex, ey, ez, ew, ox, oy, oz, ow)
        if mw < 0.0:
            mx, my, mz, mw = -mx, -my, -mz, -mw
        mw = max(mw, 1e-6)
        st.gv[a, 0, b] = (mx / mw - gx) / _GIBBS_EPS
        st.gv[a, 1, b] = (my / mw - gy) / _GIBBS_EPS
        st.gv[a, 2, b] = (mz / mw - gz) / _GIBBS_EPS
    st.y_off[a, 1] -= (out_root[a, 1] - st.raw_y[a]) / dt
    st.phase[a] = 1


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _stage_rows(lo, hi, dt, tables, st, seq_time, weight, out_rot, out_root):
    """Rows ``[lo, hi)``. One function body on purpose: a helper that takes the state tuple, called
    per row, measured ~0.4 us a call (its arrays are passed and reference-counted each time), 30x
    the row's own work; the two helpers above run only on the frames of a change."""
    seqs, loops, periods = tables.seq, tables.loop, tables.period
    b_start, b_time, b_half, b_first = tables.bound_start, tables.bound_time, tables.bound_halflife, tables.bound_first
    l_start, leaves = tables.leaf_start, tables.leaves
    seq_prev, phase, clock, halflife = st.seq_prev, st.phase, st.clock, st.halflife
    g0, gv, y_off = st.g0, st.gv, st.y_off
    hist, hist_y, hist_n, hist_dt = st.hist, st.hist_y, st.hist_n, st.hist_dt
    nb = out_rot.shape[1]
    # (rows, 4 B) and (rows, 3 B) views: the decay loop's strides are then constants and LLVM runs
    # it 8 bones at a time (offsets stored components-then-bones for the same reason)
    rot2 = out_rot.reshape(out_rot.shape[0], 4 * nb)
    g02 = g0.reshape(g0.shape[0], 3 * nb)
    gv2 = gv.reshape(gv.shape[0], 3 * nb)
    for a in range(lo, hi):
        # 1. did a clock cross an inertial stage start (or is one near: record the shown pose)?
        h_switch = -1.0
        armed = False
        for k in range(seqs.shape[0]):
            t0 = seq_prev[a, k]
            t1 = seq_time[a, seqs[k]]
            seq_prev[a, k] = t1
            d = t1 - t0
            if d == 0.0 or not np.isfinite(d):
                continue
            per = periods[k]
            found = -1.0
            near = False
            reach = STAGE_ARM_STEPS * abs(d)
            for m in range(b_start[k], b_start[k + 1]):
                bt = b_time[m]
                first = b_first[m]
                if d > 0.0:  # crossed: an occurrence in (t0, t1]; the next one lies ahead of t1
                    if loops[k]:
                        crossed = _occurrence_after(bt, first, per, t0) <= t1
                        ahead = _occurrence_after(bt, first, per, t1) - t1
                    else:
                        crossed = t0 < bt <= t1
                        ahead = bt - t1 if bt > t1 else np.inf
                else:  # reverse: an occurrence in (t1, t0]; the next one at or below t1
                    if loops[k]:
                        crossed = _occurrence_at_or_before(bt, first, per, t0) > t1
                        ahead = t1 - _occurrence_at_or_before(bt, first, per, t1)
                    else:
                        crossed = t1 < bt <= t0
                        ahead = t1 - bt if bt <= t1 else np.inf
                if crossed:
                    found = b_half[m]
                if ahead <= reach:
                    near = True
            if found < 0.0 and not near:
                continue
            loud = 0.0
            for j in range(l_start[k], l_start[k + 1]):
                loud += weight[a, leaves[j]]
            if loud < STAGE_GATE_WEIGHT:
                continue  # a sequence the actor does not show changes nothing it shows
            if found >= 0.0:
                h_switch = found
            if near:
                armed = True
        # 2. a change stores offsets; the frame after it, their rates; then the decay
        if h_switch > 0.0:
            _stage_switch(a, dt, h_switch, st, out_rot, out_root)
        elif phase[a] == 2 and dt > 0.0:
            _stage_rates(a, dt, st, out_rot, out_root)
            clock[a] += dt
        elif phase[a] == 1:
            clock[a] += dt
        if phase[a] > 0:
            t = clock[a]
            y = 2.0 * LN2 / max(halflife[a], MIN_HALFLIFE)
            e = np.exp(-y * t)
            # float32 per bone, as the pose it writes: 1.5x faster than float64, within 2e-7
            ca = np.float32(e * (1.0 + y * t))
            cb = np.float32(e * t)
            for b in range(nb):
                i0 = 4 * b
                gx = ca * g02[a, b] + cb * gv2[a, b]
                gy = ca * g02[a, nb + b] + cb * gv2[a, nb + b]
                gz = ca * g02[a, 2 * nb + b] + cb * gv2[a, 2 * nb + b]
                ow = _ONE32 / np.sqrt(_ONE32 + gx * gx + gy * gy + gz * gz)
                ox, oy, oz = gx * ow, gy * ow, gz * ow
                qx, qy, qz, qw = rot2[a, i0], rot2[a, i0 + 1], rot2[a, i0 + 2], rot2[a, i0 + 3]
                rot2[a, i0] = ow * qx + ox * qw + oy * qz - oz * qy   # (offset) * (blended)
                rot2[a, i0 + 1] = ow * qy - ox * qz + oy * qw + oz * qx
                rot2[a, i0 + 2] = ow * qz + ox * qy - oy * qx + oz * qw
                rot2[a, i0 + 3] = ow * qw - ox * qx - oy * qy - oz * qz
            out_root[a, 1] += ca * y_off[a, 0] + cb * y_off[a, 1]
            if phase[a] == 1 and t > STAGE_DECAY_HALFLIVES * halflife[a]:
                phase[a] = 0
        # 3. the history that a change this near will need
        if armed:
            for b in range(nb):
                for k in range(4):
                    hist[a, 1, b, k] = hist[a, 0, b, k]
                    hist[a, 0, b, k] = out_rot[a, b, k]
            hist_y[a, 1] = hist_y[a, 0]
            hist_y[a, 0] = out_root[a, 1]
            hist_n[a] = min(hist_n[a] + 1, 2)
            hist_dt[a] = dt
        else:
            hist_n[a] = 0


@njit(cache=True)
def inertialize_stages(n, dt, tables, state, seq_time, weight, out_rotations, out_root_positions):
    """Hide the inertial stage changes of rows ``[0, n)`` in the blended pose, in place (see above).

    tables : StageInertiaTables ; state : StageInertiaState ; seq_time : (cap, S) float64 and
    weight : (cap, L) float32 -- the anim state's clocks and leaf weights after this frame's advance
    out_rotations : (cap, B, 4) float32 ; out_root_positions : (cap, 3) float32 -- the blend's output
    dt : s, this frame's step
    """
    _stage_rows(0, n, dt, tables, state, seq_time, weight, out_rotations, out_root_positions)


_STAGE_CHUNK = 64  # rows per task of the threaded variant


@njit(cache=True, parallel=True)
def inertialize_stages_parallel(n, dt, tables, state, seq_time, weight, out_rotations, out_root_positions):
    """:func:`inertialize_stages` over threads, in chunks of rows (bit-identical to the serial one).

    Each task runs the serial row loop on its chunk (an earlier row body inlined straight into the
    ``prange`` loop gave other results than the serial loop; a call per row costs ~0.4 us)."""
    for c in prange((n + _STAGE_CHUNK - 1) // _STAGE_CHUNK):
        _stage_rows(c * _STAGE_CHUNK, min(n, (c + 1) * _STAGE_CHUNK), dt, tables, state, seq_time, weight,
                    out_rotations, out_root_positions)
