"""Analytic two-bone IK (hip-knee-ankle, shoulder-elbow-wrist) on world-space joints.

The solve, for one chain with joints a (upper), b (middle), c (end) and a target t:

1. **Soft reach.** With full length ``L = |b - a| + |c - b|`` and ``d = |t - a|``, distances past
   ``soft * L`` are eased: ``d' = s + (L - s) (1 - exp(-(d - s) / (L - s)))`` with ``s = soft * L``
   (Harris' soft IK), so a limb never snaps straight; ``d'`` also stays above ``|l1 - l2|``.
   The end goes to ``t' = a + d' * unit(t - a)``: an unreachable target gives the (nearly, as
   ``exp`` decays) straight limb pointing at it. Targets closer than ``soft * L`` are met exactly.
2. **Bend plane.** With a pole vector ``p`` (world direction; zero = none) the middle joint bends
   towards the part of ``p`` orthogonal to ``t - a``. Without one the animated bend plane is kept:
   its normal is ``cross(b - a, c - b)``, blended near straight limbs with the chain's hinge axis
   (given in the upper joint's local frame) so a straight animated limb still has a plane.
3. **Rotations.** The upper joint turns so that its bone lies on the new upper segment *and* the
   old hinge axis maps onto the new one (a frame alignment, not a bare shortest arc), so the
   middle joint then only turns about its hinge: a shortest arc that, by construction, is a
   rotation about that axis. World rotations are turned back into local ones for the bank.
4. **Weight.** The local results are nlerped from the input pose by ``weight`` (0: untouched).

Everything is scalar float64 maths on tuples (see :mod:`loci_ecs.ik._vec`), called per chain by
the frame kernel in :mod:`loci_ecs.ik.solver`.
"""

from __future__ import annotations

import math

from numba import njit

from loci_ecs.ik._vec import (
    _JI,
    add, any_orthogonal, cross, dot, norm, qarc, qconj, qmul, qnlerp, qrot, scale, sub, unit,
)

__all__ = ["solve_two_bone"]


@njit(**_JI)
def solve_two_bone(a, b, c, w_parent, w_upper, w_mid, l_upper, l_mid, off_mid, off_end,
                   target, pole, hinge_local, soft, weight):
    """One two-bone chain; all vectors world space, quaternions (x, y, z, w) tuples.

    a, b, c : joint positions (upper, middle, end); w_parent, w_upper, w_mid : world rotations of
    the upper joint's parent, the upper and the middle joint; l_upper, l_mid : their local
    rotations; off_mid, off_end : rest offsets of the middle and end joints; target; pole (zero:
    keep the animated plane); hinge_local : fallback hinge in the upper frame; soft in (0, 1];
    weight in [0, 1].

    Returns (new l_upper, new l_mid, new w_mid, new b, new c).
    """
    ab = sub(b, a)
    bc = sub(c, b)
    l1 = norm(ab)
    l2 = norm(bc)
    full = l1 + l2
    ac = sub(c, a)
    down = unit(ac, (0.0, -1.0, 0.0))
    dv = sub(target, a)
    d = norm(dv)
    dhat = unit(dv, down)
    s = soft * full
    if d > s and full - s > 1e-12:
        d = s + (full - s) * (1.0 - math.exp(-(d - s) / (full - s)))
    d = min(max(d, abs(l1 - l2) + 1e-9 * full), full * (1.0 - 1e-12))
    tp = add(a, scale(dhat, d))
    # animated hinge, made safe near a straight limb by the rig's hinge axis
    hw = qrot(w_upper, hinge_local)
    cr = cross(ab, bc)
    lim = 0.05 * l1 * l2
    ncr = norm(cr)
    if ncr < lim:
        cr = add(cr, scale(hw, lim - ncr))
    n0 = unit(cr, hw)
    # new bend plane
    have_pole = False
    n1 = n0
    bdir = n0
    if dot(pole, pole) > 1e-18:
        pp = sub(pole, scale(dhat, dot(pole, dhat)))
        if norm(pp) > 1e-6 * norm(pole):
            bdir = unit(pp, n0)
            n1 = cross(bdir, dhat)
            have_pole = True
    if not have_pole:
        n1 = unit(sub(n0, scale(dhat, dot(n0, dhat))), any_orthogonal(dhat))
        bdir = cross(dhat, n1)
    cos_a = (l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d)
    cos_a = min(max(cos_a, -1.0), 1.0)
    sin_a = math.sqrt(max(0.0, 1.0 - cos_a * cos_a))
    bp = add(a, scale(add(scale(dhat, cos_a), scale(bdir, sin_a)), l1))
    # upper: bone onto the new segment, then the hinge onto the new hinge (a twist about it)
    u0 = unit(ab, down)
    u1 = unit(sub(bp, a), dhat)
    q1 = qarc(u0, u1, any_orthogonal(u0))
    m = qrot(q1, n0)
    m = unit(sub(m, scale(u1, dot(m, u1))), n1)
    n1p = unit(sub(n1, scale(u1, dot(n1, u1))), m)
    qu = qmul(qarc(m, n1p, u1), q1)
    # middle: hinge rotation taking the turned lower bone onto t' - b'
    e0 = unit(qrot(qu, bc), dhat)
    e1 = unit(sub(tp, bp), dhat)
    ql = qarc(e0, e1, n1)
    wu = qmul(qu, w_upper)
    wm = qmul(qmul(ql, qu), w_mid)
    lu = qnlerp(l_upper, qmul(qconj(w_parent), wu), weight)
    lm = qnlerp(l_mid, qmul(qconj(wu), wm), weight)
    wu = qmul(w_parent, lu)
    wm = qmul(wu, lm)
    nb = add(a, qrot(wu, off_mid))
    nc = add(nb, qrot(wm, off_end))
    return lu, lm, wm, nb, nc
