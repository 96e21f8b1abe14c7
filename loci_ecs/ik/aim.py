"""Aim / look-at over a chain of joints (spine, neck, head) with a limit cone.

For a chain ``j_0 .. j_m`` (each an ancestor of the next; the last one carries the eyes):

1. The aim origin is the last joint plus ``eye`` (its local frame) and the aim direction is the
   last joint's local ``axis`` in world space (the animated forward ``f``).
2. The wanted direction ``v`` points from the origin to the target. It is clamped to the **limit
   cone**: at most ``limit`` radians from ``f``, turning in the plane of ``f`` and ``v`` (for a
   target straight behind, about world up), and scaled by ``weight``.
3. The turn is spread over the chain: joint ``k`` turns by ``fraction_k`` of the angle about the
   same world axis (fractions sum to 1), so the head's total turn is the whole angle. Because a
   turn of the neck also moves the head, a second pass measures the head's new forward from its
   new position and puts the small remaining correction on the last joint, still inside the cone.

Turning joint ``k`` by a world rotation ``R`` about axis ``u`` is, in local terms,
``L_k <- R(conj(W_parent) u, angle) * L_k`` with ``W_parent`` the parent's world rotation before
the turn (the chain's earlier turns share the axis and commute with it).
"""

from __future__ import annotations

import math

from numba import njit

from loci_ecs.ik._vec import (
    _JI,
    add, any_orthogonal, cross, dot, qaxis_angle, qconj, qmul, qrot, scale, sub, unit,
)

__all__ = ["clamp_to_cone", "solve_aim"]


@njit(**_JI)
def _angle(u, v):
    # atan2 of |u x v| and u.v: accurate at small angles, unlike acos
    return math.atan2(math.sqrt(max(dot(cross(u, v), cross(u, v)), 0.0)), dot(u, v))


@njit(**_JI)
def clamp_to_cone(f, v, limit, weight):
    """Unit direction turned from unit f towards unit v by ``weight * min(angle, limit)``."""
    ang = _angle(f, v)
    axis = unit(cross(f, v), (0.0, 0.0, 0.0))
    if axis[0] == 0.0 and axis[1] == 0.0 and axis[2] == 0.0:
        if dot(f, v) > 0.0:
            return f
        # straight behind: turn about world up (made orthogonal to f), a head's natural turn
        up = (0.0, 1.0, 0.0)
        axis = unit(sub(up, scale(f, dot(up, f))), any_orthogonal(f))
    return qrot(qaxis_angle(axis, weight * min(ang, limit)), f)


@njit(**_JI)
def solve_aim(wr, wp, slots, parent_slots, fractions, axis_local, eye, limit, target, weight,
              local_rot, a, joints):
    """Aim one actor's chain at ``target``; writes ``local_rot[a, joints[k]]``.

    wr (K, 4), wp (K, 3) : world rotations / positions of the FK scratch; slots (M,),
    parent_slots (M,) : each chain joint's slot and its parent's slot in that scratch;
    fractions (M,) : shares of the turn; axis_local, eye : in the last joint's frame.
    """
    m = slots.shape[0]
    if m == 0 or weight <= 0.0:
        return
    h = slots[m - 1]
    wh = (wr[h, 0], wr[h, 1], wr[h, 2], wr[h, 3])
    ph = (wp[h, 0], wp[h, 1], wp[h, 2])
    f = unit(qrot(wh, axis_local), (0.0, 0.0, 1.0))
    origin = add(ph, qrot(wh, eye))
    v = unit(sub(target, origin), f)
    # the clamped turn of clamp_to_cone as an angle and axis (the pass below needs only those)
    ang = _angle(f, v)
    axis = unit(cross(f, v), (0.0, 0.0, 0.0))
    if axis[0] == 0.0 and axis[1] == 0.0 and axis[2] == 0.0:
        if dot(f, v) > 0.0:
            return
        up = (0.0, 1.0, 0.0)
        axis = unit(sub(up, scale(f, dot(up, f))), any_orthogonal(f))
    theta = weight * min(ang, limit)
    if theta < 1e-9:
        return
    # pass 1: spread the turn; track the chain's new positions and rotations. Every turn is about
    # the same world axis, so the running turn's half-angle sine/cosine is summed by the angle
    # addition formulas (one sin/cos per joint)
    cs = 0.0  # sin, cos of half the turn so far (theta * sum of the earlier fractions)
    cc = 1.0
    prev_p = (wp[slots[0], 0], wp[slots[0], 1], wp[slots[0], 2])
    new_p = prev_p
    w_par_new = (0.0, 0.0, 0.0, 1.0)
    for k in range(m):
        s = slots[k]
        ps = parent_slots[k]
        wpar = (wr[ps, 0], wr[ps, 1], wr[ps, 2], wr[ps, 3])
        pk = (wp[s, 0], wp[s, 1], wp[s, 2])
        cum_q = (axis[0] * cs, axis[1] * cs, axis[2] * cs, cc)
        if k > 0:
            new_p = add(new_p, qrot(cum_q, sub(pk, prev_p)))
        prev_p = pk
        j = joints[k]
        lq = (float(local_rot[a, j, 0]), float(local_rot[a, j, 1]), float(local_rot[a, j, 2]),
              float(local_rot[a, j, 3]))
        half = 0.5 * theta * fractions[k]
        sk = math.sin(half)
        ck = math.cos(half)
        la = qrot(qconj(wpar), axis)
        lq = qmul((la[0] * sk, la[1] * sk, la[2] * sk, ck), lq)
        if k == m - 1:
            w_par_new = qmul(cum_q, wpar)
        cs, cc = cs * ck + cc * sk, cc * ck - cs * sk
        local_rot[a, j, 0] = lq[0]
        local_rot[a, j, 1] = lq[1]
        local_rot[a, j, 2] = lq[2]
        local_rot[a, j, 3] = lq[3]
    # pass 2: re-aim from the head's new position, correction on the last joint only
    wh_new = qmul((axis[0] * cs, axis[1] * cs, axis[2] * cs, cc), wh)  # the whole turn
    f_new = unit(qrot(wh_new, axis_local), f)
    origin_new = add(new_p, qrot(wh_new, eye))
    v2 = unit(sub(target, origin_new), f)
    want2 = clamp_to_cone(f, v2, limit, weight)
    r_ang = _angle(f_new, want2)
    if r_ang < 1e-12:
        return
    r_axis = unit(cross(f_new, want2), axis)
    j = joints[m - 1]
    lq = (float(local_rot[a, j, 0]), float(local_rot[a, j, 1]), float(local_rot[a, j, 2]),
          float(local_rot[a, j, 3]))
    lq = qmul(qaxis_angle(qrot(qconj(w_par_new), r_axis), r_ang), lq)
    local_rot[a, j, 0] = lq[0]
    local_rot[a, j, 1] = lq[1]
    local_rot[a, j, 2] = lq[2]
    local_rot[a, j, 3] = lq[3]
