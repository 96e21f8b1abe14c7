"""The blocked IK frame kernel: :data:`LANES` actors side by side for the leg and aim solves.

:func:`ik_kernel` gives the same results as :func:`loci_ecs.ik.solver.ik_kernel_reference`
(the per-actor kernel, kept as the reference) to float64 rounding and the polynomial
approximations of :mod:`loci_ecs.ik._lane` (below 1e-7 rad). Per block of ``LANES`` rows:

1. **Local-to-world, lanes**: each actor's root world transform (one sin/cos of its yaw) and its
   base joints' local rotations are gathered into the block scratch, one column (lane) per
   actor; then every base joint for all lanes at once (:func:`_fk_lanes`).
2. **Per actor, scalar** (state machines and terrain lookups, as the reference): foot planting
   of every leg and the pelvis drop (lowering the lanes' FK positions); the solves' other inputs
   (targets, foot rotations, weights, look targets) are written into the scratch.
3. **Lanes**: the two-bone solve of every leg (no pole: the animated bend plane) and the
   look-at over the aim chain, each a loop over the lanes with a branch-free body, which LLVM
   turns into packed AVX maths (4 doubles a register; a constant trip count of 16 is also what
   lets it vectorise at all: below 16 it will not add the run-time alias checks).
4. **Scatter** of the solved local rotations into ``local_rotations``, for the lanes whose
   plant / look weight is on.
5. **Rare paths, per actor**: reach chains (arms) for the actors with a reach weight on, as the
   reference (after the scatter: their FK sees the solved spine).

The lane functions are separate (not inlined) kernels that first check their scratch's inner
shapes against the constants: past that test LLVM knows the row strides and proves the rows
apart. Scratch (``(..., LANES)`` f64, a few tens of KB) is allocated once per call, sized by the
rig, not by the actor count.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from loci_ecs.ik import _lane as V
from loci_ecs.ik._vec import _J, _JI, add, cross, dot, qconj, qmul, qrot, scale, sub
from loci_ecs.ik.footplant import foot_tangents, let_go, plant_foot, settle_drop
from loci_ecs.ik.solver import _fk, kernel_settings, reach_on, solve_reach

__all__ = ["LANES", "ik_kernel"]

LANES = 16
# leg scratch rows (the joints come straight from the FK scratch): target (3), foot rotation (4),
# weight
_T, _FROT, _W = 0, 3, 7
_LEG_IN = 8
_LEG_OUT = 12  # new l_upper, l_mid, l_end
# aim output rows, per chain joint k: its new local rotation (4)
_AIM_J = 4
# aim per-lane state: head rotation (4), head position (3), target (3), weight, axis (3), theta,
# active, f (3), sin / cos of the half turn so far, previous / new joint position (3 each),
# the last joint's new parent rotation (4)
_HR, _HP, _TG, _AW, _AX, _TH, _ON, _F, _CS, _CC, _PP, _NP, _WPN = 0, 4, 7, 10, 11, 14, 15, 16, 19, 20, 21, 24, 27
_AIM_S = 31


@njit(**_J)
def _two_bone_lanes(li, lo, f, fr, fp, lq, s0, s1, s2, sp, hinge, soft):
    """Leg f of every lane: the no-pole branch of :func:`loci_ecs.ik.twobone.solve_two_bone`,
    branch-free, then the foot's local rotation as the reference's ``_chain`` (set_foot).

    li (F, _LEG_IN, LANES) targets, foot rotations, weights; lo (_LEG_OUT, LANES) out; fr, fp, lq
    the FK scratch (:func:`_fk_lanes`, pelvis drop applied); s0, s1, s2, sp the slots of the
    upper, middle and end joint and of the upper joint's parent."""
    if li.shape[1] != _LEG_IN or li.shape[2] != LANES or lo.shape[0] != _LEG_OUT or lo.shape[1] != LANES or \
            fr.shape[1] != 4 or fr.shape[2] != LANES or fp.shape[1] != 3 or fp.shape[2] != LANES or \
            lq.shape[1] != 4 or lq.shape[2] != LANES:
        return  # (the test tells LLVM the row strides: the lanes then vectorise)
    for l in range(LANES):
        a = (fp[s0, 0, l], fp[s0, 1, l], fp[s0, 2, l])
        b = (fp[s1, 0, l], fp[s1, 1, l], fp[s1, 2, l])
        c = (fp[s2, 0, l], fp[s2, 1, l], fp[s2, 2, l])
        target = (li[f, _T, l], li[f, _T + 1, l], li[f, _T + 2, l])
        w_parent = (fr[sp, 0, l], fr[sp, 1, l], fr[sp, 2, l], fr[sp, 3, l])
        w_upper = (fr[s0, 0, l], fr[s0, 1, l], fr[s0, 2, l], fr[s0, 3, l])
        w_mid = (fr[s1, 0, l], fr[s1, 1, l], fr[s1, 2, l], fr[s1, 3, l])
        w_end = (fr[s2, 0, l], fr[s2, 1, l], fr[s2, 2, l], fr[s2, 3, l])
        l_upper = (lq[s0, 0, l], lq[s0, 1, l], lq[s0, 2, l], lq[s0, 3, l])
        l_mid = (lq[s1, 0, l], lq[s1, 1, l], lq[s1, 2, l], lq[s1, 3, l])
        frot = (li[f, _FROT, l], li[f, _FROT + 1, l], li[f, _FROT + 2, l], li[f, _FROT + 3, l])
        weight = li[f, _W, l]
        ab = sub(b, a)
        bc = sub(c, b)
        l1 = V.norm(ab)
        l2 = V.norm(bc)
        full = l1 + l2
        down = V.unit(sub(c, a), (0.0, -1.0, 0.0))
        dv = sub(target, a)
        d = V.norm(dv)
        dhat = V.unit(dv, down)
        s = soft * full
        gap = full - s
        eased = s + gap * (1.0 - V.exp_neg(-(d - s) / max(gap, 1e-300)))
        d = eased if (d > s and gap > 1e-12) else d
        d = min(max(d, abs(l1 - l2) + 1e-9 * full), full * (1.0 - 1e-12))
        tp = add(a, scale(dhat, d))
        hw = qrot(w_upper, hinge)
        cr = cross(ab, bc)
        lim = 0.05 * l1 * l2
        ncr = V.norm(cr)
        cr = add(cr, scale(hw, max(lim - ncr, 0.0)))
        n0 = V.unit(cr, hw)
        n1 = V.unit(sub(n0, scale(dhat, dot(n0, dhat))), V.any_orthogonal(dhat))
        bdir = cross(dhat, n1)
        cos_a = (l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d)
        cos_a = min(max(cos_a, -1.0), 1.0)
        sin_a = math.sqrt(max(0.0, 1.0 - cos_a * cos_a))
        bp = add(a, scale(add(scale(dhat, cos_a), scale(bdir, sin_a)), l1))
        u0 = V.unit(ab, down)
        u1 = V.unit(sub(bp, a), dhat)
        q1 = V.qarc(u0, u1, V.any_orthogonal(u0))
        m = qrot(q1, n0)
        m = V.unit(sub(m, scale(u1, dot(m, u1))), n1)
        n1p = V.unit(sub(n1, scale(u1, dot(n1, u1))), m)
        qu = qmul(V.qarc(m, n1p, u1), q1)
        e0 = V.unit(qrot(qu, bc), dhat)
        e1 = V.unit(sub(tp, bp), dhat)
        ql = V.qarc(e0, e1, n1)
        wu = qmul(qu, w_upper)
        wm = qmul(qmul(ql, qu), w_mid)
        lu = V.qnlerp(l_upper, qmul(qconj(w_parent), wu), weight)
        lm = V.qnlerp(l_mid, qmul(qconj(wu), wm), weight)
        wm = qmul(qmul(w_parent, lu), lm)
        le = qmul(qconj(wm), V.qnlerp(w_end, frot, weight))
        lo[0, l] = lu[0]
        lo[1, l] = lu[1]
        lo[2, l] = lu[2]
        lo[3, l] = lu[3]
        lo[4, l] = lm[0]
        lo[5, l] = lm[1]
        lo[6, l] = lm[2]
        lo[7, l] = lm[3]
        lo[8, l] = le[0]
        lo[9, l] = le[1]
        lo[10, l] = le[2]
        lo[11, l] = le[3]


@njit(**_JI)
def _angle(u, v):
    c = cross(u, v)
    return V.atan2_pos(math.sqrt(max(dot(c, c), 0.0)), dot(u, v))


@njit(**_J)
def _aim_setup(st, axis_local, eye, limit):
    """The clamped turn of every lane (:func:`loci_ecs.ik.aim.solve_aim` before its first pass):
    axis, angle and whether the lane turns at all."""
    if st.shape[0] != _AIM_S or st.shape[1] != LANES:
        return
    for l in range(LANES):
        wh = (st[_HR, l], st[_HR + 1, l], st[_HR + 2, l], st[_HR + 3, l])
        ph = (st[_HP, l], st[_HP + 1, l], st[_HP + 2, l])
        target = (st[_TG, l], st[_TG + 1, l], st[_TG + 2, l])
        weight = st[_AW, l]
        f = V.unit(qrot(wh, axis_local), (0.0, 0.0, 1.0))
        origin = add(ph, qrot(wh, eye))
        v = V.unit(sub(target, origin), f)
        ang = _angle(f, v)
        cr = cross(f, v)
        ncr = V.norm(cr)
        degenerate = ncr < 1e-12
        axis = V.unit(cr, (0.0, 0.0, 0.0))
        up = (0.0, 1.0, 0.0)
        behind = V.unit(sub(up, scale(f, dot(up, f))), V.any_orthogonal(f))
        axis = V.sel3(degenerate, behind, axis)
        theta = weight * min(ang, limit)
        on = weight > 0.0 and theta >= 1e-9 and not (degenerate and dot(f, v) > 0.0)
        st[_AX, l] = axis[0]
        st[_AX + 1, l] = axis[1]
        st[_AX + 2, l] = axis[2]
        st[_TH, l] = theta
        st[_ON, l] = 1.0 if on else 0.0
        st[_F, l] = f[0]
        st[_F + 1, l] = f[1]
        st[_F + 2, l] = f[2]
        st[_CS, l] = 0.0
        st[_CC, l] = 1.0


@njit(**_J)
def _aim_joint(st, aj, k, fraction, last, fr, fp, lq, s, ps):
    """Pass 1 of the aim for chain joint k of every lane: its turn share, its new position on the
    turned chain (tracked in the state rows) and, for the last joint, its parent's new rotation.
    fr, fp, lq : the FK scratch; s, ps : the joint's slot and its parent's; writes aj[k] (its
    new local rotation)."""
    if st.shape[0] != _AIM_S or st.shape[1] != LANES or aj.shape[1] != _AIM_J or aj.shape[2] != LANES or \
            fr.shape[1] != 4 or fr.shape[2] != LANES or fp.shape[1] != 3 or fp.shape[2] != LANES or \
            lq.shape[1] != 4 or lq.shape[2] != LANES:
        return
    for l in range(LANES):
        axis = (st[_AX, l], st[_AX + 1, l], st[_AX + 2, l])
        cs = st[_CS, l]
        cc = st[_CC, l]
        wpar = (fr[ps, 0, l], fr[ps, 1, l], fr[ps, 2, l], fr[ps, 3, l])
        pk = (fp[s, 0, l], fp[s, 1, l], fp[s, 2, l])
        lk = (lq[s, 0, l], lq[s, 1, l], lq[s, 2, l], lq[s, 3, l])
        cum_q = (axis[0] * cs, axis[1] * cs, axis[2] * cs, cc)
        prev_p = (st[_PP, l], st[_PP + 1, l], st[_PP + 2, l])
        new_p = (st[_NP, l], st[_NP + 1, l], st[_NP + 2, l])
        moved = add(new_p, qrot(cum_q, sub(pk, prev_p)))
        new_p = V.sel3(k > 0, moved, pk)
        half = 0.5 * st[_TH, l] * fraction
        sk = V.sin_poly(half)
        ck = V.cos_poly(half)
        la = qrot(qconj(wpar), axis)
        lk = qmul((la[0] * sk, la[1] * sk, la[2] * sk, ck), lk)
        if last:
            wpn = qmul(cum_q, wpar)
            st[_WPN, l] = wpn[0]
            st[_WPN + 1, l] = wpn[1]
            st[_WPN + 2, l] = wpn[2]
            st[_WPN + 3, l] = wpn[3]
        st[_CS, l] = cs * ck + cc * sk
        st[_CC, l] = cc * ck - cs * sk
        st[_PP, l] = pk[0]
        st[_PP + 1, l] = pk[1]
        st[_PP + 2, l] = pk[2]
        st[_NP, l] = new_p[0]
        st[_NP + 1, l] = new_p[1]
        st[_NP + 2, l] = new_p[2]
        aj[k, 0, l] = lk[0]
        aj[k, 1, l] = lk[1]
        aj[k, 2, l] = lk[2]
        aj[k, 3, l] = lk[3]


@njit(**_J)
def _aim_correct(st, aj, k, axis_local, eye, limit):
    """Pass 2 of the aim: re-aim from the head's new position, the correction on joint k (the
    last one)."""
    if st.shape[0] != _AIM_S or st.shape[1] != LANES or aj.shape[1] != _AIM_J or aj.shape[2] != LANES:
        return
    for l in range(LANES):
        axis = (st[_AX, l], st[_AX + 1, l], st[_AX + 2, l])
        cs = st[_CS, l]
        cc = st[_CC, l]
        wh = (st[_HR, l], st[_HR + 1, l], st[_HR + 2, l], st[_HR + 3, l])
        target = (st[_TG, l], st[_TG + 1, l], st[_TG + 2, l])
        weight = st[_AW, l]
        f = (st[_F, l], st[_F + 1, l], st[_F + 2, l])
        new_p = (st[_NP, l], st[_NP + 1, l], st[_NP + 2, l])
        wpn = (st[_WPN, l], st[_WPN + 1, l], st[_WPN + 2, l], st[_WPN + 3, l])
        lq = (aj[k, 0, l], aj[k, 1, l], aj[k, 2, l], aj[k, 3, l])
        wh_new = qmul((axis[0] * cs, axis[1] * cs, axis[2] * cs, cc), wh)
        f_new = V.unit(qrot(wh_new, axis_local), f)
        origin_new = add(new_p, qrot(wh_new, eye))
        v2 = V.unit(sub(target, origin_new), f)
        # clamp_to_cone(f, v2, limit, weight)
        ang2 = _angle(f, v2)
        cr2 = cross(f, v2)
        deg2 = V.norm(cr2) < 1e-12
        ax2 = V.unit(cr2, (0.0, 0.0, 0.0))
        up = (0.0, 1.0, 0.0)
        ax2 = V.sel3(deg2, V.unit(sub(up, scale(f, dot(up, f))), V.any_orthogonal(f)), ax2)
        h2 = 0.5 * weight * min(ang2, limit)
        s2 = V.sin_poly(h2)
        c2 = V.cos_poly(h2)
        turned = qrot((ax2[0] * s2, ax2[1] * s2, ax2[2] * s2, c2), f)
        want2 = V.sel3(deg2 and dot(f, v2) > 0.0, f, turned)
        r_ang = _angle(f_new, want2)
        r_axis = V.unit(cross(f_new, want2), axis)
        sr = V.sin_poly(0.5 * r_ang)
        cr = V.cos_poly(0.5 * r_ang)
        ra = qrot(qconj(wpn), r_axis)
        nq = qmul((ra[0] * sr, ra[1] * sr, ra[2] * sr, cr), lq)
        lq = V.sel4(r_ang >= 1e-12, nq, lq)
        aj[k, 0, l] = lq[0]
        aj[k, 1, l] = lq[1]
        aj[k, 2, l] = lq[2]
        aj[k, 3, l] = lq[3]


@njit(**_JI)
def _gather_fk(rig, pose, a, l, k_base, fr, fp, lq):
    """Actor a into lane l: its root's world rotation / position (slot 0, as the reference's
    ``_fk``) and the local rotations of the other base slots."""
    lr = pose.local_rot
    h = 0.5 * float(pose.world_yaw[a])
    sy = math.sin(h)
    cy = math.cos(h)
    yaw = (0.0, sy, 0.0, cy)
    q = (float(lr[a, 0, 0]), float(lr[a, 0, 1]), float(lr[a, 0, 2]), float(lr[a, 0, 3]))
    w = qmul(yaw, q)
    p = qrot(yaw, (float(pose.root_pos[a, 0]), float(pose.root_pos[a, 1]), float(pose.root_pos[a, 2])))
    for c in range(4):
        fr[0, c, l] = w[c]
    fp[0, 0, l] = p[0] + pose.world_pos[a, 0]
    fp[0, 1, l] = p[1] + pose.world_pos[a, 1]
    fp[0, 2, l] = p[2] + pose.world_pos[a, 2]
    for k in range(1, k_base):
        j = rig.fk_joints[k]
        for c in range(4):
            lq[k, c, l] = lr[a, j, c]


@njit(**_J)
def _fk_lanes(fr, fp, lq, parent_slot, offsets, k_hi, pr, pp):
    """World rotations / positions of slots 1 .. k_hi - 1 of every lane from their parents' (as
    the reference's ``_fk``); fr (K, 4, LANES), fp (K, 3, LANES), lq (K, 4, LANES) locals;
    parent_slot (K,), offsets (K, 3) rest offsets; pr (4, LANES), pp (3, LANES) scratch (the
    parent's row is copied there first: reading and writing rows of one array at distances only
    known at run time keeps LLVM from vectorising)."""
    if fr.shape[1] != 4 or fr.shape[2] != LANES or fp.shape[1] != 3 or fp.shape[2] != LANES or \
            lq.shape[1] != 4 or lq.shape[2] != LANES or pr.shape[0] != 4 or pr.shape[1] != LANES or \
            pp.shape[0] != 3 or pp.shape[1] != LANES:
        return
    for k in range(1, k_hi):
        ps = parent_slot[k]
        off = (offsets[k, 0], offsets[k, 1], offsets[k, 2])
        for c in range(4):
            for l in range(LANES):
                pr[c, l] = fr[ps, c, l]
        for c in range(3):
            for l in range(LANES):
                pp[c, l] = fp[ps, c, l]
        for l in range(LANES):
            pw = (pr[0, l], pr[1, l], pr[2, l], pr[3, l])
            w = qmul(pw, (lq[k, 0, l], lq[k, 1, l], lq[k, 2, l], lq[k, 3, l]))
            o = qrot(pw, off)
            fr[k, 0, l] = w[0]
            fr[k, 1, l] = w[1]
            fr[k, 2, l] = w[2]
            fr[k, 3, l] = w[3]
            fp[k, 0, l] = pp[0, l] + o[0]
            fp[k, 1, l] = pp[1, l] + o[1]
            fp[k, 2, l] = pp[2, l] + o[2]


@njit(**_JI)
def _put3(s, i, r, l, v):
    s[i, r, l] = v[0]
    s[i, r + 1, l] = v[1]
    s[i, r + 2, l] = v[2]


@njit(**_JI)
def _put4(s, i, r, l, q):
    s[i, r, l] = q[0]
    s[i, r + 1, l] = q[1]
    s[i, r + 2, l] = q[2]
    s[i, r + 3, l] = q[3]


@njit(**_J)
def ik_kernel(rig, terrain, pose, inputs, state, dt):
    """All rows of ``pose`` (the module docstring of :mod:`loci_ecs.ik.solver` for the frame,
    this module's for the blocks); writes pose.local_rot / pose.root_pos and updates ``state``."""
    n = pose.local_rot.shape[0]
    lr = pose.local_rot
    k_all = rig.fk_joints.shape[0]
    wr = np.empty((max(k_all, 1), 4))
    wp = np.empty((max(k_all, 1), 3))
    nf = rig.n_feet
    n_aim = rig.aim_joints.shape[0]
    legs_in = np.zeros((max(nf, 1), _LEG_IN, LANES))
    legs_out = np.zeros((_LEG_OUT, LANES))
    aim_st = np.zeros((_AIM_S, LANES))
    aim_j = np.zeros((max(n_aim, 1), _AIM_J, LANES))
    k_base = rig.n_fk_base  # slot 0 is the root (fk_joints ascend)
    fr = np.zeros((max(k_base, 1), 4, LANES))
    fp = np.zeros((max(k_base, 1), 3, LANES))
    lq = np.zeros((max(k_base, 1), 4, LANES))
    fk_pr = np.zeros((4, LANES))
    fk_pp = np.zeros((3, LANES))
    fk_parent = np.zeros(max(k_base, 1), np.int64)
    fk_offset = np.zeros((max(k_base, 1), 3))
    for k in range(1, k_base):
        j = rig.fk_joints[k]
        fk_parent[k] = rig.fk_slot[rig.parents[j]]
        for c in range(3):
            fk_offset[k, c] = rig.rest_offsets[j, c]
    plant_on = np.zeros(LANES, np.bool_)
    look_on = np.zeros(LANES, np.bool_)
    tan_limits = foot_tangents(rig.foot_limits)
    unlock_time, stretch, hyst, max_drop, rise, align, drop_rate, ahead, swing_rate, lock_drop = \
        kernel_settings(rig.settings)
    n_reach = rig.chains.shape[0] - nf
    axis_local = (rig.aim_axis[0], rig.aim_axis[1], rig.aim_axis[2])
    eye = (rig.aim_eye[0], rig.aim_eye[1], rig.aim_eye[2])
    for lo in range(0, n, LANES):
        m = min(LANES, n - lo)
        for l in range(LANES):
            _gather_fk(rig, pose, lo + l if l < m else lo, l, k_base, fr, fp, lq)
        _fk_lanes(fr, fp, lq, fk_parent, fk_offset, k_base, fk_pr, fk_pp)
        any_plant = False
        any_look = False
        for l in range(LANES):
            # a short last block repeats its first actor in the spare lanes (solved, not written)
            a = lo + l if l < m else lo
            if l >= m:
                for f in range(nf):
                    for r in range(_LEG_IN):
                        legs_in[f, r, l] = legs_in[f, r, 0]
                for r in range(_AIM_S):
                    aim_st[r, l] = aim_st[r, 0]
                plant_on[l] = False
                look_on[l] = False
                continue
            w = float(inputs.plant_weight[a])
            plant_on[l] = False
            if nf > 0:
                base = float(pose.world_pos[a, 1])
                need = 0.0
                need_lock = 0.0
                for f in range(nf):
                    s2 = rig.fk_slot[rig.chains[f, 2]]
                    c = (fp[s2, 0, l], fp[s2, 1, l], fp[s2, 2, l])
                    wf = (fr[s2, 0, l], fr[s2, 1, l], fr[s2, 2, l], fr[s2, 3, l])
                    t, r_ = plant_foot(terrain, c, wf, base, rig.sole, f, rig.foot_limits, tan_limits, align,
                                       bool(inputs.contact[a, f]), dt, unlock_time, stretch, hyst, ahead,
                                       swing_rate, state.locked, state.lock, state.alpha, state.pivot, state.lift,
                                       state.prev, a)
                    _put3(legs_in, f, _T, l, t)
                    _put4(legs_in, f, _FROT, l, r_)
                    full = rig.chain_length[f]
                    s0 = rig.fk_slot[rig.chains[f, 0]]
                    hip = (fp[s0, 0, l], fp[s0, 1, l], fp[s0, 2, l])
                    nd = let_go(hip, t, c, rig.chain_soft[f] * full * (1.0 - 1e-5), max_drop, lock_drop,
                            state.locked, a, f)
                    need = max(need, nd)
                    if inputs.contact[a, f]:
                        need_lock = max(need_lock, nd)
                d = settle_drop(need, need_lock, float(state.drop[a]), w, max_drop, drop_rate, rise, dt)
                state.drop[a] = d
                if d != 0.0:
                    pose.root_pos[a, 1] -= d
                    for s in range(k_base):
                        fp[s, 1, l] -= d
                if w > 0.0:
                    plant_on[l] = True
                    any_plant = True
                    for f in range(nf):
                        legs_in[f, _W, l] = min(w, 1.0)
            lw = float(inputs.look_weight[a])
            look_on[l] = False
            if lw > 0.0 and n_aim > 0:
                look_on[l] = True
                any_look = True
                h = rig.aim_slots[n_aim - 1]
                for q in range(4):
                    aim_st[_HR + q, l] = fr[h, q, l]
                aim_st[_HP, l] = fp[h, 0, l]
                aim_st[_HP + 1, l] = fp[h, 1, l]
                aim_st[_HP + 2, l] = fp[h, 2, l]
                aim_st[_TG, l] = float(inputs.look_target[a, 0])
                aim_st[_TG + 1, l] = float(inputs.look_target[a, 1])
                aim_st[_TG + 2, l] = float(inputs.look_target[a, 2])
                aim_st[_AW, l] = min(lw, 1.0)
                s_first = rig.aim_slots[0]
                aim_st[_PP, l] = fp[s_first, 0, l]
                aim_st[_PP + 1, l] = fp[s_first, 1, l]
                aim_st[_PP + 2, l] = fp[s_first, 2, l]
                aim_st[_NP, l] = aim_st[_PP, l]
                aim_st[_NP + 1, l] = aim_st[_PP + 1, l]
                aim_st[_NP + 2, l] = aim_st[_PP + 2, l]
            elif l > 0:
                # an idle lane still runs the lane loops: keep its numbers tame
                for r in range(_AIM_S):
                    aim_st[r, l] = aim_st[r, 0]
        if any_plant:
            for f in range(nf):
                j0 = rig.chains[f, 0]
                j1 = rig.chains[f, 1]
                j2 = rig.chains[f, 2]
                _two_bone_lanes(legs_in, legs_out, f, fr, fp, lq, rig.fk_slot[j0], rig.fk_slot[j1], rig.fk_slot[j2],
                                rig.fk_slot[rig.parents[j0]],
                                (rig.chain_hinge[f, 0], rig.chain_hinge[f, 1], rig.chain_hinge[f, 2]),
                                rig.chain_soft[f])
                for l in range(m):
                    if plant_on[l]:
                        a = lo + l
                        for q in range(4):
                            lr[a, j0, q] = legs_out[q, l]
                            lr[a, j1, q] = legs_out[4 + q, l]
                            lr[a, j2, q] = legs_out[8 + q, l]
        if any_look:
            _aim_setup(aim_st, axis_local, eye, rig.aim_limit)
            for kk in range(n_aim):
                _aim_joint(aim_st, aim_j, kk, rig.aim_fractions[kk], kk == n_aim - 1, fr, fp, lq, rig.aim_slots[kk],
                           rig.aim_parent_slots[kk])
            _aim_correct(aim_st, aim_j, n_aim - 1, axis_local, eye, rig.aim_limit)
            for l in range(m):
                if look_on[l] and aim_st[_ON, l] != 0.0:
                    a = lo + l
                    for kk in range(n_aim):
                        j = rig.aim_joints[kk]
                        for q in range(4):
                            lr[a, j, q] = aim_j[kk, q, l]
        if n_reach > 0:
            for l in range(m):
                if reach_on(inputs.reach_weight, lo + l):  # (a call per actor alone cost 0.75 ms at 10,000)
                    solve_reach(rig, pose, inputs, lo + l, wr, wp)
