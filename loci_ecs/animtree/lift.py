"""Floor lift of a synced blend: the compile-time table behind ``floor_lift=True``.

A synced blend's pose is a function of the group phase and the members' weights only (their
playheads follow the phase), so how far its feet go under the floor can be tabulated once. For
each neighbouring pair of members (i, i + 1) (a BlendSpace1D blends neighbours; a 2-way Blend
has one pair), ``U`` blend weights ``u`` in [0, 1] and ``S`` phases per segment over the pose's
period (the least common multiple of the members' segment counts), the table holds
``max(0, max_j(floor_j - y_j))``: ``y_j`` the height of foot joint j in the blended pose (numpy
nlerp of the two members' packed frames, FK), ``floor_j`` that joint's lowest height in the
member clips. The blend stage adds the bilinear lookup to the root height
(:func:`loci_ecs.kernels.animtree.floor_lift_rows`). See ``spec.SYNC_DOC``.

**Planting** (the same flag, the same grid): a blend of a walk and a run slides its feet even
when each member's feet are planted (their stances do not line up: 3 mm per frame on ACCAD
takes). Per pair and weight, the blended feet's ground velocity is measured as the step table
does (:mod:`loci_ecs.animtree.steps`: in-place velocity along the phase at the blended step
rate, plus the blended root velocity and yaw rate). Where foot joints touch (within
``PLANT_HEIGHT`` of the standing height above their floor and slower than ``PLANT_SPEED``), the
model-space root is moved against their mean velocity; the offset is integrated over the
period, its drift over the period spread evenly (the blend still travels at its blended root
speed) and its mean removed: ``plant[pair, u, phase] = (dx, dz)``, added to the root's x, z by
the blend stage. A weight's row is kept only where it lowers the tabulated slide. So that a
member alone (``u`` = 0 or 1) keeps its own motion (zeros) and a small weight change near it
moves the body little, a row is scaled down to the larger of two allowances: a ramp over the
first and last ``PLANT_TAPER`` of the weight, or growth of its largest offset by at most
``PLANT_SLOPE`` standing heights per unit of weight from either end (:func:`_taper`; 0.5, about
twice the ramp's steepest on the ACCAD takes). The second keeps the rows next to a member whole
where the ramp alone cut them to a fraction: the few-millimetre rows near a run, and the 6-8 cm
rows a walk needs from its first percent of run (its long stance collapses there).

**Frames.** The rows above hold a touching joint still from the sample where it touches; played
at 60 Hz, a foot that lands during a frame has travelled in the air for part of it, and the
frame's travel is what the eye and the issue's contact rule see. A second row per weight
(:func:`_plant_frames`) is solved against that: least squares over the period, each touching
joint's travel over the ``PLANT_FRAME`` that ends at a sample cancelled by the offsets' change
over it, with a small smoothness term (``PLANT_SMOOTH``) that spreads the rest evenly where no
foot touches. Its rows near a walk are larger (11 cm at 7.5% run) and the allowance above cuts
them, and a cut frame row slides more than a cut velocity row, so a weight takes its frame row
only where the allowance keeps that row whole (from about 10% run on ACCAD, and up to 97.5%),
and never a zero frame row (the frame solve found nothing to lower) over a velocity row.

Measured (10 s, 60 Hz, the issue's contact rule), ACCAD walk/run blends at 25/50/75% run:
3.39/3.21/2.85 -> 1.11/1.21/1.24 mm per contact frame; at 99 weights from 1% to 99% run,
0.65-1.43 mm, the worst frames (p95) at most 6.3 mm, footstep agreement at least 0.905 (the
velocity rows alone: 0.56-1.54, four weights over 1.5 at 69-79%; the allowance at 0.26: also
1.61 at 6-7%). The procedural pair from 1.41 to 3.5 m/s: 0.44-1.49 mm except up to 1.56 from
about 1.57 to 1.59 m/s (its rows up to 8.75% are zeros, no offset lowering their slide, and a weight
between two of them gets none; with 41 weights it got part of the 10% row there and slid 1.42,
but 1.52 at 1.64 m/s, and a 99% ACCAD run slid 1.60). Above 99% run the ACCAD blend slides up to
1.70 mm (1.68 before the frame rows): its cycle is no longer a whole number of frames, and the
run alone, whose 120 Hz take 60 Hz samples at the same frames every cycle, slides 1.29 at that
phase and 1.31 / 1.42 / 1.49 / 1.64 when sampled 1/480 ... 1/120 s later (its own foot roll: the
ankle is held and the toe swings through the heel rise). Rows reach 68 mm at 1.7 m (62 from 20%
to 80%) and neighbouring rows (1.25% of weight) differ by up to 32 mm at one phase, so a weight
that changes moves the body with them: ACCAD weights swinging at 0.2 Hz over 0-20 / 0-10 / 30-70 /
45-55 / 80-100% slid 1.44 / 1.09 / 1.82 / 1.21 / 1.46 mm per contact frame (the velocity rows
alone: 1.44 / 0.99 / 1.77 / 1.33 / 1.48). The table costs about 0.9 s to build for the ACCAD pair
(0.2 s with velocity rows only), once per template.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from loci_ecs.fk import local_to_model
from loci_ecs.kernels.animtree import KIND_SCALE
from loci_ecs.kernels.tables import LiftTables

__all__ = ["LIFT_WEIGHTS", "LIFT_SAMPLES", "PLANT_HEIGHT", "PLANT_SPEED", "PLANT_TAPER", "PLANT_SLOPE", "PLANT_FRAME",
           "build_lift"]

LIFT_WEIGHTS = 81  # blend weights per pair (u = 0, 0.0125, ..., 1; see the module docstring, Measured)
LIFT_SAMPLES = 96  # phases per segment (48 left 0.2 mm more slide on the ACCAD blends)
PLANT_HEIGHT = 0.012  # of the standing height: a foot joint this close to its floor may touch
PLANT_SPEED = 0.5 / 1.7  # standing heights per second (0.5 m/s at 1.7 m): faster is a step, not a slide
PLANT_TAPER = 0.2  # the offsets fade in over this much of the weight from each member alone ...
PLANT_SLOPE = 0.5  # ... or grow at most this fast (standing heights per unit of weight), whichever is more
PLANT_FRAME = 1.0 / 60.0  # seconds: the frame whose travel the frame rows hold still (the default step)
PLANT_SMOOTH = 0.01  # weight of the frame rows' smoothness term (their offsets' change per sample)
PLANT_PASSES = 3  # solves, each with the feet that touch once the last one is applied


def _sample(lib: Any, c: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = float(lib.duration[c])
    lt = np.mod(t, d)
    f = lt / float(lib.frame_time[c])
    nf = int(lib.n_frames[c])
    i0 = np.clip(np.floor(f).astype(np.int64), 0, nf - 1)
    i1 = np.minimum(i0 + 1, nf - 1)
    u = np.clip(f - i0, 0.0, 1.0)
    o = int(lib.offset[c])
    a = lib.rotations[o + i0].astype(np.float64)
    b = lib.rotations[o + i1].astype(np.float64)
    q = (1.0 - u)[:, None, None] * a + u[:, None, None] * b
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    p = (1.0 - u)[:, None] * lib.root_positions[o + i0] + u[:, None] * lib.root_positions[o + i1]
    return q, p


def _synced(phase: np.ndarray, knots: np.ndarray) -> np.ndarray:
    k = len(knots) - 1
    cyc = np.floor(phase / k)
    u = phase - cyc * k
    i = np.clip(np.floor(u).astype(np.int64), 0, k - 1)
    return cyc * (knots[-1] - knots[0]) + knots[i] + (u - i) * (knots[i + 1] - knots[i])


def _heading_velocity(lib: Any, c: int) -> np.ndarray:
    """(F, 3) root ground velocity (x, z; clip units / s) in the heading frame and yaw rate (rad / s)
    per frame of clip ``c``."""
    o, n = int(lib.offset[c]), int(lib.n_frames[c])
    xz = np.asarray(lib.root_xz[o:o + n], dtype=np.float64)
    yaw = np.asarray(lib.root_yaw[o:o + n], dtype=np.float64)
    ft = float(lib.frame_time[c])
    v = np.gradient(xz, ft, axis=0) if n > 1 else np.zeros((n, 2))
    w = np.gradient(yaw, ft) if n > 1 else np.zeros(n)
    # heading frame: undo the yaw about +Y (x' = cos x - sin z, z' = sin x + cos z for -yaw)
    cs, sn = np.cos(yaw), np.sin(yaw)
    return np.stack([cs * v[:, 0] - sn * v[:, 1], sn * v[:, 0] + cs * v[:, 1], w], axis=1)


def _at(track: np.ndarray, lib: Any, c: int, t: np.ndarray) -> np.ndarray:
    f = np.mod(t, float(lib.duration[c])) / float(lib.frame_time[c])
    i0 = np.clip(np.floor(f).astype(np.int64), 0, track.shape[0] - 1)
    i1 = np.minimum(i0 + 1, track.shape[0] - 1)
    u = np.clip(f - i0, 0.0, 1.0)[:, None]
    return (1.0 - u) * track[i0] + u * track[i1]


def _member_velocity(lib: Any, c: int, t: np.ndarray, step: float) -> np.ndarray:
    """(S, 3) root ground velocity (heading frame) and yaw rate of clip ``c`` played at its synced
    times ``t`` (S,), per segment of the group phase (``step`` segments between samples): per
    second of the clip times its seconds per segment (the phase warp's slope)."""
    return _at(_heading_velocity(lib, c), lib, c, t) * np.gradient(t, step)[:, None]


def _ground_velocity(p: np.ndarray, root_vel: np.ndarray, rate: float, step: float) -> np.ndarray:
    """(S, J, 2) ground velocity of in-place joints ``p`` (S, J, 3) sampled every ``step``
    segments over a period, played at ``rate`` segments / s under the blended root velocity and
    yaw rate ``root_vel`` (S, 3; per second): their velocity along the phase, the root's and the
    turn about the root (the step table and the planting table both measure feet this way)."""
    dp = (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)) * (rate / (2.0 * step))
    spin = root_vel[:, 2, None, None] * np.stack([p[..., 2], -p[..., 0]], axis=-1)  # yaw x offset
    return dp[..., [0, 2]] + root_vel[:, None, :2] + spin


def build_lift(template: Any) -> LiftTables | None:
    """The lift table of ``template``'s root sync group, or None when it has none (module docstring)."""
    from loci_ecs.contacts import find_feet

    node = template.n_nodes - 1
    while template.node_kind[node] == KIND_SCALE:
        node = int(template.children[template.child_start[node]])
    g = int(template.node_sync[node])
    if g < 0 or not template._sync_lift[g]:
        return None
    lib = template.library
    skel = template.skeleton
    leaves = template.sync_leaves[g]
    joints = np.array([j for f in find_feet(skel) for j in f.joints], dtype=np.int64)
    if joints.size == 0:
        return None
    knots = [template.knots[template.knot_start[lf]:template.knot_start[lf] + template.knot_count[lf]]
             for lf in leaves]
    ks = [len(k) - 1 for k in knots]
    period = 1
    for k in ks:
        period = period * k // math.gcd(period, k)
    floor = np.full(joints.size, np.inf)
    for lf in leaves:
        c = int(template.leaf_clip[lf])
        sl = slice(int(lib.offset[c]), int(lib.offset[c] + lib.n_frames[c]))
        _, pos = local_to_model(skel, lib.rotations[sl].astype(np.float64), None,
                                lib.root_positions[sl].astype(np.float64))
        floor = np.minimum(floor, pos[:, joints, 1].min(axis=0))
    from loci_ecs.contacts import skeleton_size

    size = skeleton_size(skel)
    n_s = LIFT_SAMPLES * period
    phase = np.arange(n_s) * (period / n_s)
    us = np.linspace(0.0, 1.0, LIFT_WEIGHTS)
    table = np.zeros((len(leaves) - 1, LIFT_WEIGHTS, n_s + 1))
    plant = np.zeros((len(leaves) - 1, LIFT_WEIGHTS, n_s + 1, 2))
    for i in range(len(leaves) - 1):
        ca, cb = int(template.leaf_clip[leaves[i]]), int(template.leaf_clip[leaves[i + 1]])
        ta, tb = _synced(phase, knots[i]), _synced(phase, knots[i + 1])
        qa, pa = _sample(lib, ca, ta)
        qb, pb = _sample(lib, cb, tb)
        qb = np.where(np.sum(qa * qb, axis=-1, keepdims=True) < 0.0, -qb, qb)
        va = _member_velocity(lib, ca, ta, period / n_s)  # per segment: times the rate below, per second
        vb = _member_velocity(lib, cb, tb, period / n_s)
        framed = np.zeros((LIFT_WEIGHTS, n_s, 2))  # the rows solved against each frame's travel
        for k, u in enumerate(us):
            q = (1.0 - u) * qa + u * qb
            q /= np.linalg.norm(q, axis=-1, keepdims=True)
            _, pos = local_to_model(skel, q, None, (1.0 - u) * pa + u * pb)
            p = pos[:, joints]
            table[i, k, :n_s] = np.maximum(0.0, (floor[None] - p[..., 1]).max(axis=1))
            if 0 < k < LIFT_WEIGHTS - 1:
                rate = (1.0 - u) * ks[i] / float(lib.duration[ca]) + u * ks[i + 1] / float(lib.duration[cb])
                p[..., 1] += table[i, k, :n_s, None]
                vel = ((1.0 - u) * va + u * vb) * rate
                plant[i, k, :n_s] = _plant(p, vel, floor, size, rate, period / n_s)
                framed[k] = _plant_frames(p, vel, floor, size, rate, period / n_s)
        ramp = np.minimum(1.0, np.minimum(us, 1.0 - us) / PLANT_TAPER)  # in over the first and last 20%
        plant[i, :, :n_s] *= np.maximum(ramp, _taper(plant[i, :, :n_s], us, PLANT_SLOPE * size))[:, None, None]
        # a frame row where the solve found one (a zero row: the velocity row stays) and the
        # allowance keeps it whole
        whole = (np.maximum(ramp, _taper(framed, us, PLANT_SLOPE * size)) >= 1.0) & framed.any(axis=(1, 2))
        plant[i, whole, :n_s] = framed[whole]
        table[i, :, n_s] = table[i, :, 0]  # wraps
        plant[i, :, n_s] = plant[i, :, 0]
    return LiftTables(np.int32(g), np.ascontiguousarray(leaves, dtype=np.int32), float(period), table, plant)


def _taper(rows: np.ndarray, us: np.ndarray, slope: float) -> np.ndarray:
    """(U,) factors for the planting rows ``rows (U, S, 2)`` at weights ``us``: a row's largest offset
    may exceed its neighbour's towards either member alone by at most ``slope`` times the weight
    step, from 0 at ``u`` = 0 and 1 (module docstring, Planting)."""
    size = np.linalg.norm(rows, axis=-1).max(axis=1)
    up = np.zeros_like(size)  # from u = 0 upwards
    down = np.zeros_like(size)  # from u = 1 downwards
    for k in range(1, len(us) - 1):
        up[k] = min(size[k], up[k - 1] + slope * (us[k] - us[k - 1]))
    for k in range(len(us) - 2, 0, -1):
        down[k] = min(size[k], down[k + 1] + slope * (us[k + 1] - us[k]))
    return np.where(size > 0.0, np.minimum(up, down) / np.maximum(size, 1e-300), 0.0)


def _plant(p: np.ndarray, root_vel: np.ndarray, floor: np.ndarray, size: float, rate: float,
           step: float) -> np.ndarray:
    """(S, 2) model-space root offsets that keep the touching feet of one blended cycle planted.

    p : (S, J, 3) lifted in-place foot joint positions over the period (phase step ``step``
    segments, ``rate`` segments / s); root_vel : (S, 3) blended root velocity (x, z, heading
    frame) and yaw rate; floor : (J,) each joint's floor. Zeros when it would not lower the
    touching feet's mean slide (module docstring, Planting).
    """
    dt = step / rate  # seconds per sample
    vel = _ground_velocity(p, root_vel, rate, step)  # (S, J, 2)
    low = p[..., 1] - floor[None] <= PLANT_HEIGHT * size
    fix = np.zeros((p.shape[0], 2))
    for _ in range(PLANT_PASSES):  # a planted foot is slower: it touches on more samples; solve again
        touch = low & (np.linalg.norm(vel + fix[:, None, :], axis=-1) < PLANT_SPEED * size)
        n = touch.sum(axis=1)
        fix = -np.where(n[:, None] > 0, (vel * touch[..., None]).sum(axis=1) / np.maximum(n, 1)[:, None], 0.0)
        # no drift over the period (the blend travels at its root speed): the difference goes
        # where no foot touches (swing, flight), evenly where feet always touch
        free = (n == 0).astype(np.float64)
        spread = free / free.mean() if free.any() else np.ones_like(free)
        fix -= spread[:, None] * fix.mean(axis=0)[None]
    touch = low & (np.linalg.norm(vel, axis=-1) < PLANT_SPEED * size)
    off = np.concatenate([np.zeros((1, 2)), np.cumsum(fix[:-1], axis=0) * dt])
    off -= off.mean(axis=0)
    before = np.linalg.norm(vel[touch], axis=-1).mean() if touch.any() else 0.0
    after = np.linalg.norm((vel + fix[:, None, :])[touch], axis=-1).mean() if touch.any() else 0.0
    return off if after < before else np.zeros_like(off)


def _plant_frames(p: np.ndarray, root_vel: np.ndarray, floor: np.ndarray, size: float, rate: float,
                  step: float) -> np.ndarray:
    """(S, 2) model-space root offsets that hold the touching feet still over each frame (module
    docstring, Frames): the :func:`_plant` inputs; zeros when they would not lower the mean
    travel per frame of the joints that touch.

    Least squares, periodic: for every sample ``s`` and joint that touches at the end of the frame
    that ends there (low, and slower over that frame than ``PLANT_SPEED``), ``off[s] - off[s - n]``
    cancels the joint's travel over the frame (``n`` samples); plus ``PLANT_SMOOTH`` times the
    squared change of ``off`` per sample, which spreads the rest evenly where no foot touches.
    """
    from scipy.sparse import csc_matrix, diags, identity
    from scipy.sparse.linalg import splu

    dt = step / rate  # seconds per sample
    m = p.shape[0]
    n = max(1, int(round(PLANT_FRAME / dt)))
    d = _ground_velocity(p, root_vel, rate, step) * dt  # (S, J, 2) travel per sample
    travel = sum(np.roll(d, k, axis=0) for k in range(n))  # over the frame that ends at each sample
    low = p[..., 1] - floor[None] <= PLANT_HEIGHT * size
    idx = np.arange(m)

    def back(k):  # off[s] - off[s - k] as an (S, S) matrix
        return csc_matrix((np.r_[np.ones(m), -np.ones(m)], (np.r_[idx, idx], np.r_[idx, (idx - k) % m])), shape=(m, m))

    d1, dn = back(1), back(n)
    smooth = PLANT_SMOOTH * (d1.T @ d1) + 1e-9 * identity(m)  # (the tiny ridge fixes the free constant)

    def touching(off):
        dist = np.linalg.norm(travel + (off - np.roll(off, n, axis=0))[:, None, :], axis=-1)
        on = low & (dist < PLANT_SPEED * size * n * dt)
        return on, (float(dist[on].mean()) if on.any() else 0.0)

    off = np.zeros((m, 2))
    touch, before = touching(off)
    after = before
    for _ in range(PLANT_PASSES):  # a held foot is slower: it touches on more frames; solve again
        lu = splu((dn.T @ diags(touch.sum(axis=1).astype(np.float64)) @ dn + smooth).tocsc())
        rhs = dn.T @ -(travel * touch[..., None]).sum(axis=1)
        off = np.column_stack([lu.solve(rhs[:, 0]), lu.solve(rhs[:, 1])])
        touch, after = touching(off)
    off -= off.mean(axis=0)
    return off if after < before else np.zeros_like(off)
