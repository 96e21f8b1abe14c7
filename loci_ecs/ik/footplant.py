"""Foot planting: per-foot lock state, terrain-following targets and the pelvis drop.

Each foot has a few **sole points** (heel and ball) fixed in the ankle's frame, and per actor a
small state: ``locked``, the lock position (the world point the foot is held at), ``alpha`` (how
much of the lock is shown, 1 while locked) and ``pivot`` (which sole point the lock holds).

Per frame and foot, from the animated ankle ``c`` and foot rotation ``R``:

* **Clearances.** Each sole point's animated height above the actor's base plane
  (``world_pos.y``), ``clear_k >= 0``: the animation's own heel-off and swing lift.
* **Surface alignment.** Pitch follows the chord of the ground between heel and ball (so a rigid
  sole rests on both, also on curved ground) where it agrees with the normal midway between them
  within 3 degrees, and that normal where they disagree by more than 6 (a step edge under the
  foot); roll follows the normal. Split into pitch (about the foot's lateral axis) and roll (about its forward axis) in
  the foot's heading frame, each clamped to the rig's limits: ``R' = tilt(align * clamped) * R``.
  (Stairs have a +Y normal everywhere, so a foot over a step edge stays level on the higher tread.)
* **Lock.** When the caller's contact flag turns on, the foot locks *where it is shown*, holding
  the world position of its lowest sole point (the pivot: the heel at heel strike, the ball once
  the heel rises; a switch re-anchors at the current pose, so it cannot pop; a 0.1 mm hysteresis; a flicker would only re-anchor a still foot
  keeps a flat foot from flickering). While locked the ankle is ``pivot_world - R' p_pivot``
  horizontally: the foot rolls about the pivot and the pivot does not slide. When the flag turns
  off, ``alpha`` falls to 0 over ``unlock_time`` (smoothstep), blending the ankle from the lock to
  the animation. A lock that falls more than ``max_stretch`` behind the animation, or whose hold
  would need the pelvis more than ``lock_drop`` lower than the animated foot would
  (:func:`let_go`), is *let go* (``locked == 2``): it blends to the animation as after a contact
  and does not lock again until the contact flag has turned off and on. (Relocking at once would
  only re-anchor it a little nearer and let it trail again: a turning or speed-scaled actor whose
  animated foot slides would walk crouched, its pelvis held down by the trailing lock.)
* **Height.** The ankle is raised so every sole point keeps at least its animated clearance above
  the terrain under it: ``y = max_k(h(s_k) + clear_k - (R' p_k).y)`` — the foot rests on its
  highest support and never sinks into the ground (with flat terrain at the base height this
  reproduces the animated height exactly).
* **Edges.** Heights for sole points come from :func:`loci_ecs.terrain.terrain_support`: within
  ``EDGE_RAMP`` of a higher stair edge the support already rises towards the upper tread (the
  toes reach past the ball), so the need is continuous as a point creeps over an edge.
* **Swing.** A foot out of contact does not wait for the ground to push it: its ankle height
  over the animation (``lift``) follows the higher of this frame's need and the need where its
  path takes it ``ahead`` seconds on (its horizontal velocity from last frame's animated ankle),
  changing at most ``swing_rate`` m/s, and never below this frame's need. A toe swinging up a
  step rises before the edge instead of being lifted by the riser in one frame; in contact the
  need is met at once (a locked foot must stand on the ground).
* **Pelvis.** The root is lowered by the least amount that brings every foot target within
  ``soft * L`` of its hip (``max_drop`` at most): at once for the feet in contact (or they
  would slide), at most ``drop_rate`` m/s for feet in swing (a swing foot reaching over a dip
  would jerk the whole upper body in one frame: a pop), easing back up with time constant
  ``rise_time``. Targets still out of reach give a straight leg.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from loci_ecs.ik._vec import _JI, dot, qarc, qmul, qnlerp, qrot, smoothstep, unit
from loci_ecs.terrain import terrain_height_normal, terrain_support

__all__ = ["SOLE_POINTS", "plant_foot", "pelvis_drop", "let_go", "settle_drop", "foot_tangents"]

LET_GO = 2  # ``locked`` value of a foot let go during its contact (0 free, 1 locked)

SOLE_POINTS = 2  # heel, ball
_AHEAD_SAMPLES = 1  # look-ahead points along the swing foot's path, evenly spaced up to `ahead` s on
# (one is enough on these terrains: stairs pops and hills results were the same with two)
EDGE_RAMP = 0.05  # metres before a higher stair edge where a sole point's support starts rising
_TAN_AGREE = math.tan(0.05)  # chord and normal pitch within 3 degrees: the chord's
_TAN_DISAGREE = math.tan(0.10)  # more than 6 apart: the normal's
_TELEPORT = 0.5  # metres per frame: an ankle moving further has no path to look along (spawn, jump)


@njit(**_JI)
def plant_foot(terrain, c, w_foot, base, sole, f, limits, tan_limits, align, contact, dt, unlock_time, stretch,
               hysteresis, ahead, swing_rate, locked, lock, alpha, pivot, lift, prev, a):
    """Target ankle position and foot world rotation of foot ``f`` of actor ``a``; updates the
    state arrays ``locked (n, F)``, ``lock (n, F, 3)``, ``alpha (n, F)``, ``pivot (n, F)``,
    ``lift (n, F)`` (the ankle's height over the animation last frame) and ``prev (n, F, 3)``
    (last frame's animated ankle) in place.

    sole : (F, P, 3) sole points in the ankle frame; limits : (F, 2) max pitch, roll (radians);
    tan_limits : (F, 2) their tangents (:func:`foot_tangents`, once per frame, not per foot).
    Returns (target (3,), foot rotation (4,)).
    """
    npts = sole.shape[1]
    # animated sole clearances and the foot's heading frame
    ws = _rotated(w_foot, sole, f, npts)  # the sole points under the animated rotation, once
    # (written out per point: a loop with a run-time index into the tuples costs more than the maths)
    clear = (max(c[1] + ws[0][1] - base, 0.0),
             max(c[1] + ws[1][1] - base, 0.0) if npts > 1 else 0.0,
             max(c[1] + ws[2][1] - base, 0.0) if npts > 2 else 0.0,
             max(c[1] + ws[3][1] - base, 0.0) if npts > 3 else 0.0)
    heel = ws[0]
    ball = ws[npts - 1]
    fwd = unit((ball[0] - heel[0], 0.0, ball[2] - heel[2]), qrot(w_foot, (0.0, 0.0, 1.0)))
    fwd = unit((fwd[0], 0.0, fwd[2]), (0.0, 0.0, 1.0))
    lat = (fwd[2], 0.0, -fwd[0])  # cross(up, fwd)
    was_locked = locked[a, f] == 1
    let_go_now = locked[a, f] == LET_GO
    al = float(alpha[a, f])
    pv = min(max(int(pivot[a, f]), 0), npts - 1)
    # surface alignment, clamped in pitch and roll; the normal is read where the foot is shown
    qx = c[0]
    qz = c[2]
    if al > 0.0:
        s = smoothstep(al)
        r0 = ws[pv]
        qx = c[0] + (lock[a, f, 0] - r0[0] - c[0]) * s
        qz = c[2] + (lock[a, f, 2] - r0[2] - c[2]) * s
    # the normal midway between heel and ball (on smooth ground its slope is the chord's between
    # them, exactly so for quadratic ground), in the foot's heading frame
    _h, nx, ny, nz = terrain_height_normal(terrain, qx + 0.5 * (heel[0] + ball[0]), qz + 0.5 * (heel[2] + ball[2]))
    hh, _a, _b, _c = terrain_height_normal(terrain, qx + heel[0], qz + heel[2])
    hb, _a, _b, _c = terrain_height_normal(terrain, qx + ball[0], qz + ball[2])
    if nx == 0.0 and nz == 0.0 and hb == hh:
        r = w_foot  # level support (flat ground, one stair tread): no tilt, exactly
        rs = ws
    else:
        span = max(math.sqrt((ball[0] - heel[0]) ** 2 + (ball[2] - heel[2]) ** 2), 1e-6)
        nrm = (nx, ny, nz)
        nu = max(ny, 1e-6)
        # the chord where it agrees with the normal (curved ground), the normal where it does not
        # (a step edge between heel and ball): blended over 3 to 6 degrees of disagreement.
        # Both pitches lie in (-pi/2, pi/2), so the tangents decide without trig: the
        # disagreement is below an angle x exactly when |tc - tn| < tan(x) (1 + tc tn), and
        # tan(clamp(p, lim)) is the clamped tangent; only a blend in between needs the angles
        tn = dot(nrm, fwd) / nu
        tc = (hh - hb) / span
        lim_p = tan_limits[f, 0]
        den = 1.0 + tc * tn
        gap = abs(tc - tn)
        if den > 0.0 and gap <= _TAN_AGREE * den:
            tp = min(max(tc, -lim_p), lim_p)
        elif den <= 0.0 or gap >= _TAN_DISAGREE * den:
            tp = min(max(tn, -lim_p), lim_p)
        else:
            p_normal = math.atan2(dot(nrm, fwd), nu)
            p_chord = -math.atan2(hb - hh, span)
            t = min(max((abs(p_chord - p_normal) - 0.05) / 0.05, 0.0), 1.0)
            pitch = min(max(p_chord + (p_normal - p_chord) * t, -limits[f, 0]), limits[f, 0])
            tp = math.tan(pitch)
        # tan(clamp(atan2(y, x))) is the clamped slope y / x itself
        lim_r = tan_limits[f, 1]
        tr = min(max(dot(nrm, lat) / nu, -lim_r), lim_r)
        nc = unit((fwd[0] * tp + lat[0] * tr, 1.0, fwd[2] * tp + lat[2] * tr), (0.0, 1.0, 0.0))
        tilt = qnlerp((0.0, 0.0, 0.0, 1.0), qarc((0.0, 1.0, 0.0), nc, (1.0, 0.0, 0.0)), align)
        r = qmul(tilt, w_foot)
        rs = _rotated(r, sole, f, npts)
    # where the foot is shown now, before this frame's state change
    rpv = rs[pv]
    x = c[0]
    z = c[2]
    if al > 0.0:
        s = smoothstep(al)
        x = c[0] + (lock[a, f, 0] - rpv[0] - c[0]) * s
        z = c[2] + (lock[a, f, 2] - rpv[2] - c[2]) * s
    if contact and let_go_now:
        al = al - dt / unlock_time  # let go in this contact: follows the animation until it ends
    elif contact:
        y, gap_best, k_best, gap_pv = _height(terrain, rs, npts, clear, x, z, pv)
        if not was_locked:
            pv = k_best  # lock where the foot is shown, holding the sole point that touches
            rpv = rs[pv]
            lock[a, f, 0] = x + rpv[0]
            lock[a, f, 2] = z + rpv[2]
            locked[a, f] = 1
        elif k_best != pv and gap_best < gap_pv - hysteresis:
            rnew = rs[k_best]
            lock[a, f, 0] = x + rnew[0]  # re-anchor at the shown pose: no jump
            lock[a, f, 2] = z + rnew[2]
            pv = k_best
            rpv = rnew
        al = 1.0
        x = lock[a, f, 0] - rpv[0]
        z = lock[a, f, 2] - rpv[2]
        ex = x - c[0]
        ez = z - c[2]
        if ex * ex + ez * ez > stretch * stretch:
            locked[a, f] = LET_GO
            al = 1.0 - dt / unlock_time
    elif was_locked:
        locked[a, f] = 0
        al = 1.0 - dt / unlock_time
    else:
        locked[a, f] = 0  # a let-go foot may lock again at its next contact
        al = al - dt / unlock_time
    al = min(max(al, 0.0), 1.0)
    alpha[a, f] = al
    pivot[a, f] = pv
    if al < 1.0:
        x = c[0]
        z = c[2]
        if al > 0.0:
            s = smoothstep(al)
            x = c[0] + (lock[a, f, 0] - rpv[0] - c[0]) * s
            z = c[2] + (lock[a, f, 2] - rpv[2] - c[2]) * s
    y, _g, _k, _gp = _height(terrain, rs, npts, clear, x, z, pv)
    o = y - c[1]
    if not contact and dt > 0.0:
        # swing: rise early for the ground the foot is heading for, at most swing_rate m/s
        need = o
        px = c[0] - prev[a, f, 0]
        pz = c[2] - prev[a, f, 2]
        if ahead > 0.0 and px * px + pz * pz < _TELEPORT * _TELEPORT:
            k = ahead / dt
            for i in range(1, _AHEAD_SAMPLES + 1):
                si = k * i / _AHEAD_SAMPLES
                yi, _g, _k, _gp = _height(terrain, rs, npts, clear, x + px * si, z + pz * si, pv)
                o = max(o, yi - c[1])
        last = float(lift[a, f])
        step = swing_rate * dt
        o = max(need, min(max(o, last - step), last + step))
        y = c[1] + o
    lift[a, f] = o
    prev[a, f, 0] = c[0]
    prev[a, f, 1] = c[1]
    prev[a, f, 2] = c[2]
    if locked[a, f] == 1:
        lock[a, f, 1] = y + rpv[1]
    return (x, y, z), r


@njit(**_JI)
def foot_tangents(limits):
    """(F, 2) tangents of the pitch (below pi / 2: clamping to more is no clamp) and roll limits."""
    out = np.empty((limits.shape[0], 2))
    for f in range(limits.shape[0]):
        out[f, 0] = math.tan(min(limits[f, 0], 0.5 * math.pi - 1e-9))
        out[f, 1] = math.tan(limits[f, 1])
    return out


@njit(**_JI)
def _rotated(q, sole, f, npts):
    """Foot f's sole points (up to 4) turned by q, ankle-relative: ((3,) x 4), zeros past npts."""
    z = (0.0, 0.0, 0.0)
    p0 = qrot(q, (sole[f, 0, 0], sole[f, 0, 1], sole[f, 0, 2]))
    p1 = qrot(q, (sole[f, 1, 0], sole[f, 1, 1], sole[f, 1, 2])) if npts > 1 else z
    p2 = qrot(q, (sole[f, 2, 0], sole[f, 2, 1], sole[f, 2, 2])) if npts > 2 else z
    p3 = qrot(q, (sole[f, 3, 0], sole[f, 3, 1], sole[f, 3, 2])) if npts > 3 else z
    return (p0, p1, p2, p3)


@njit(**_JI)
def _height(terrain, rs, npts, clear, x, z, pv):
    """Ankle height that keeps every sole point at least its clearance above the terrain under it,
    and the resulting gaps: returns (y, smallest gap, its point, gap of point pv). rs : the sole
    points under the foot's rotation (:func:`_rotated`)."""
    # written out per point (npts is 1 to 4), in the order of the loop it stands for
    h0 = terrain_support(terrain, x + rs[0][0], z + rs[0][2], EDGE_RAMP)
    y = max(-1e300, h0 + clear[0] - rs[0][1])
    h1 = 0.0
    h2 = 0.0
    h3 = 0.0
    if npts > 1:
        h1 = terrain_support(terrain, x + rs[1][0], z + rs[1][2], EDGE_RAMP)
        y = max(y, h1 + clear[1] - rs[1][1])
    if npts > 2:
        h2 = terrain_support(terrain, x + rs[2][0], z + rs[2][2], EDGE_RAMP)
        y = max(y, h2 + clear[2] - rs[2][1])
    if npts > 3:
        h3 = terrain_support(terrain, x + rs[3][0], z + rs[3][2], EDGE_RAMP)
        y = max(y, h3 + clear[3] - rs[3][1])
    best = y + rs[0][1] - h0  # point 0 always beats the 1e300 start
    kb = 0
    gpv = best if pv == 0 else 0.0
    if npts > 1:
        g = y + rs[1][1] - h1
        if g < best - 1e-9:
            best = g
            kb = 1
        if pv == 1:
            gpv = g
    if npts > 2:
        g = y + rs[2][1] - h2
        if g < best - 1e-9:
            best = g
            kb = 2
        if pv == 2:
            gpv = g
    if npts > 3:
        g = y + rs[3][1] - h3
        if g < best - 1e-9:
            best = g
            kb = 3
        if pv == 3:
            gpv = g
    return y, best, kb, gpv


@njit(**_JI)
def pelvis_drop(hip, target, reach, max_drop):
    """How far the hip must come down (>= 0) for ``target`` to lie within ``reach`` of it; 0 when
    it lies further than ``reach`` horizontally (no drop brings it closer: the leg goes straight)."""
    dx = target[0] - hip[0]
    dz = target[2] - hip[2]
    horiz2 = dx * dx + dz * dz
    if horiz2 >= reach * reach:
        return 0.0
    return max(hip[1] - target[1] - math.sqrt(reach * reach - horiz2), 0.0)


@njit(**_JI)
def let_go(hip, target, ankle, reach, max_drop, lock_drop, locked, a, f):
    """Pelvis drop foot ``f`` of actor ``a`` needs for ``target`` (:func:`pelvis_drop`); a locked
    foot (``locked[a, f] == 1``) whose hold needs more than ``lock_drop`` beyond what its animated
    ankle would need at the same height is let go (``locked[a, f] = LET_GO``)."""
    nd = pelvis_drop(hip, target, reach, max_drop)
    if locked[a, f] == 1 and nd > lock_drop:
        own = pelvis_drop(hip, (ankle[0], target[1], ankle[2]), reach, max_drop)
        if nd - own > lock_drop:
            locked[a, f] = LET_GO
    return nd


@njit(**_JI)
def settle_drop(need, need_lock, prev, weight, max_drop, drop_rate, rise, dt):
    """This frame's pelvis drop from the feet's largest ``need`` and that of the feet in contact
    (``need_lock``), last frame's drop ``prev`` and the plant weight (module docstring, Pelvis).

    Down at once for the feet in contact, else at most ``drop_rate`` m/s (a swing foot reaching
    over a dip would jerk the whole upper body in one frame); back up easing with ``rise``, also
    at most ``drop_rate`` m/s (a big drop let go at once, as when a foot steps up onto a stair,
    would lift the hips in a pop)."""
    wc = min(max(weight, 0.0), 1.0)
    need = min(need, max_drop) * wc
    need_lock = min(need_lock, max_drop) * wc
    if need >= prev:
        return max(min(need, prev + drop_rate * dt), need_lock)
    return max(prev + (need - prev) * (1.0 - math.exp(-dt / rise)), prev - drop_rate * dt, need_lock)
