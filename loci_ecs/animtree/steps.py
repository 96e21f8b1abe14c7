"""Footsteps of a synced blend: where its blended feet land and lift, tabulated at compile time.

A walk lifts a foot after the other foot lands (double support), a run before (flight); a blend
of the two lifts it somewhere in between, and not at the weight-mean of the two (the blended
foot's height and speed are non-linear in the weights). A synced blend's pose is a function of
the group phase and the members' weights only, so, as for ``floor_lift``
(:mod:`loci_ecs.animtree.lift`), the step times can be measured once.

For each sync group, each ordered pair of members (leader ``l``, partner ``o``) and ``U``
(:data:`STEP_WEIGHTS`) partner fractions ``u = w_o / (w_l + w_o)`` in [0, 1], over the period
of the pair (the least common multiple of their segment counts, :data:`STEP_SAMPLES` phases per
segment):

1. the blended pose (numpy nlerp of the members' packed frames at their synced times, FK, in
   place, raised by the floor lift when the group has one) gives each foot joint's height; its
   ground speed is the blended root velocity and yaw rate (each member's root track in its
   heading frame, weight-averaged, as root motion blends them) applied to the in-place foot,
   plus its in-place velocity along the phase at the pair's blended step rate;
2. a foot (:func:`loci_ecs.contacts.find_feet`) touches when one of its joints is within the
   detector's height threshold of that joint's floor (its lowest blended height within
   ``FLOOR_WINDOW`` seconds) and slower than its speed threshold, the rule and defaults of
   :func:`loci_ecs.contacts.foot_contacts`, which detected the clips' own markers, debounced as
   there (gaps and contacts under ``MIN_CONTACT`` seconds);
3. for every footstep marker of the leader's clip: a ``foot_down`` (a sync point) moves to the
   nearest blended touch-down of its foot; a ``foot_up`` to the last blended lift-off of its foot
   between that foot's ``foot_down`` markers before and after it in the clip (a run's stance can
   be a fifth of a walk's, so the nearest lift-off may belong to the step before; a toe that
   brushes the floor mid-swing is not the lift-off). The new phase is turned into seconds of
   the leader's clip through its own phase warp, and the difference averaged over the marker's
   repeats in the period. The kernel reads the table only while a partner weighs something: a
   member alone fires its markers where they are.

The table is ``shift[l, j, o, k]`` (seconds), ``j`` the row of the bank's
:class:`~loci_ecs.events.MarkerTable`. The event kernel moves a leader's footstep marker by the
values at its weighed partners' summed fraction, linearly interpolated in ``u`` and averaged over
the partners by weight (``loci_ecs.events``): the pairs stand in for a blend of three or more.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from loci_ecs.animtree.lift import _ground_velocity, _member_velocity, _sample, _synced
from scipy.ndimage import minimum_filter1d

from loci_ecs.fk import local_to_model

__all__ = ["STEP_WEIGHTS", "STEP_SAMPLES", "build_step_shifts"]

STEP_WEIGHTS = 11  # partner fractions u = 0, 0.1, ..., 1
STEP_SAMPLES = 48  # phases per segment
FLOOR_WINDOW = 2.0  # seconds, as loci_ecs.contacts.foot_contacts
MIN_CONTACT = 0.05  # seconds: shorter gaps and contacts are debounced away, as there


def _phase(knots: np.ndarray, d: float, t: float) -> tuple[float, float]:
    """(phase in segments of [0, K), seconds per segment there) of clip time ``t``."""
    x = knots[0] + (t - knots[0]) % d
    i = int(np.clip(np.searchsorted(knots, x, side="right") - 1, 0, len(knots) - 2))
    seg = float(knots[i + 1] - knots[i])
    return i + (x - knots[i]) / seg, seg


def _landings(marks: list, names: np.ndarray, bone: np.ndarray, down_id: int, table: Any, knots: np.ndarray,
              d: float) -> dict:
    """For each ``foot_up`` row in ``marks``: the phases of the same foot's ``foot_down`` before it
    and after it in the clip (cyclically, unwrapped around the lift-off's phase)."""
    k = len(knots) - 1
    downs = [(_phase(knots, d, float(table.time[j]))[0], int(bone[j])) for j in marks if names[j] == down_id]
    out = {}
    for j in marks:
        if names[j] == down_id:
            continue
        x = _phase(knots, d, float(table.time[j]))[0]
        before = [(x - p) % k for p, b in downs if b == int(bone[j])]
        after = [(p - x) % k for p, b in downs if b == int(bone[j])]
        if before:
            out[j] = (x - min(before), x + (min(after) or k))
    return out


def _lift_pair(template: Any, lf: int, o: int) -> tuple[int, bool] | None:
    """(pair index, leader first) when leaves ``lf`` and ``o`` are neighbours in the floor lift's
    member order (its planting table has their pair), else None."""
    members = [int(x) for x in template.lift.leaves]
    if lf not in members or o not in members:
        return None
    i, j = members.index(lf), members.index(o)
    return (min(i, j), i < j) if abs(i - j) == 1 else None


def _plant_velocity(lift: Any, pair: tuple[int, bool], u: float, ph: np.ndarray, rate: float) -> np.ndarray:
    """(S, 2) ground velocity of the planting offsets (:mod:`loci_ecs.animtree.lift`) at partner
    fraction ``u`` and phases ``ph``, at ``rate`` segments / s."""
    i, first = pair
    share = u if first else 1.0 - u  # the second member's share, as the lift table is indexed
    table = lift.plant[i]  # (U, S + 1, 2)
    x = share * (table.shape[0] - 1)
    k = min(int(x), table.shape[0] - 2)
    rows = table[k] + (x - k) * (table[k + 1] - table[k])
    ns = rows.shape[0] - 1
    d = 0.5 * (np.roll(rows[:ns], -1, axis=0) - np.roll(rows[:ns], 1, axis=0))  # per sample, wrapping
    at = np.mod(ph, lift.period) / lift.period * ns
    i0 = np.minimum(np.floor(at).astype(np.int64), ns - 1)
    f = (at - i0)[:, None]
    v = (1.0 - f) * d[i0] + f * d[(i0 + 1) % ns]
    return v * (ns / lift.period) * rate  # per sample -> per segment -> per second


def build_step_shifts(template: Any, table: Any, bones: np.ndarray) -> np.ndarray:
    """(n_leaves, n_rows, n_leaves, STEP_WEIGHTS) float64 step shifts (module docstring); zeros
    where a template has no sync group. ``table`` : the bank's MarkerTable; ``bones`` : (n_markers,)
    bone of each library marker (``library.marker_bone``)."""
    from loci_ecs.contacts import _debounce, find_feet, skeleton_size

    n_leaves = max(int(template.n_leaves), 1)
    rows = int(table.time.shape[0])
    out = np.zeros((n_leaves, max(rows, 1), n_leaves, STEP_WEIGHTS))
    lib = template.library
    skel = template.skeleton
    feet = find_feet(skel)
    if not template.n_sync or rows == 0 or not feet:
        return out
    size = skeleton_size(skel)
    h_thr, v_thr = 0.025 * size, 0.3 * size
    joints = np.array([j for f in feet for j in f.joints], dtype=np.int64)
    foot_of = {}
    k = 0
    for f in feet:
        foot_of[int(f.joints[0])] = np.arange(k, k + len(f.joints))  # markers name the chain's first joint
        k += len(f.joints)
    names = np.asarray(table.name_id)
    down_id = up_id = -2
    if "foot_down" in lib.marker_names:
        down_id = lib.marker_names.index("foot_down")
    if "foot_up" in lib.marker_names:
        up_id = lib.marker_names.index("foot_up")
    bone = np.asarray(bones)[table.marker_id]
    us = np.linspace(0.0, 1.0, STEP_WEIGHTS)
    for g, leaves in enumerate(template.sync_leaves):
        leaves = [int(x) for x in leaves]
        lifted = template.lift is not None and int(template.lift.group) == g
        floor = np.full(joints.size, np.inf)  # each joint's lowest height in the members alone (floor_lift's)
        for lf in leaves if lifted else ():
            c = int(template.leaf_clip[lf])
            sl = slice(int(lib.offset[c]), int(lib.offset[c] + lib.n_frames[c]))
            _, pos = local_to_model(skel, lib.rotations[sl].astype(np.float64), None,
                                    lib.root_positions[sl].astype(np.float64))
            floor = np.minimum(floor, pos[:, joints, 1].min(axis=0))
        knots = {lf: np.asarray(template.knots[template.knot_start[lf]:template.knot_start[lf]
                                               + template.knot_count[lf]], dtype=np.float64) for lf in leaves}
        for lf in leaves:
            kl = len(knots[lf]) - 1
            cl = int(template.leaf_clip[lf])
            dl = float(template.leaf_duration[lf])
            marks = [j for j in range(int(table.start[cl]), int(table.start[cl + 1]))
                     if table.step[j] and names[j] in (down_id, up_id) and int(bone[j]) in foot_of]
            if kl < 1 or not marks:
                continue
            landing = _landings(marks, names, bone, down_id, table, knots[lf], dl)
            for o in leaves:
                if o == lf:
                    continue
                ko = len(knots[o]) - 1
                co = int(template.leaf_clip[o])
                if ko < 1:
                    continue
                period = kl * ko // math.gcd(kl, ko)
                n_s = STEP_SAMPLES * period
                ph = np.arange(n_s) * (period / n_s)
                ta, tb = _synced(ph, knots[lf]), _synced(ph, knots[o])
                qa, pa = _sample(lib, cl, ta)
                qb, pb = _sample(lib, co, tb)
                qb = np.where(np.sum(qa * qb, axis=-1, keepdims=True) < 0.0, -qb, qb)
                va = _member_velocity(lib, cl, ta, period / n_s)
                vb = _member_velocity(lib, co, tb, period / n_s)
                pair = _lift_pair(template, lf, o) if lifted else None
                for ku, u in enumerate(us):
                    q = (1.0 - u) * qa + u * qb
                    q /= np.linalg.norm(q, axis=-1, keepdims=True)
                    _, pos = local_to_model(skel, q, None, (1.0 - u) * pa + u * pb)
                    p = pos[:, joints]
                    if lifted:  # the blend stage's floor lift raises the whole pose (animtree.lift)
                        p[..., 1] += np.maximum(0.0, (floor[None] - p[..., 1]).max(axis=1))[:, None]
                    rate = (1.0 - u) * kl / dl + u * ko / float(template.leaf_duration[o])  # segments / s
                    vel = _ground_velocity(p, ((1.0 - u) * va + u * vb) * rate, rate, period / n_s)
                    if pair is not None:  # the blend stage's planting offsets move the whole pose
                        vel += _plant_velocity(template.lift, pair, u, ph, rate)[:, None, :]
                    # each joint's floor: its lowest height within FLOOR_WINDOW s, as the detector's
                    half = max(1, int(round(0.5 * FLOOR_WINDOW * rate * n_s / period)))
                    low = minimum_filter1d(p[..., 1], size=min(2 * half + 1, n_s), axis=0, mode="wrap")
                    min_samples = max(1, int(round(MIN_CONTACT * rate * n_s / period)))
                    touch = (p[..., 1] - low <= h_thr) & (np.linalg.norm(vel, axis=-1) <= v_thr)
                    for j in marks:
                        on = _debounce(touch[:, foot_of[int(bone[j])]].any(axis=1), min_samples)
                        is_down = names[j] == down_id
                        edge = np.flatnonzero(np.diff(np.concatenate([on[-1:], on]).astype(np.int8))
                                              == (1 if is_down else -1))
                        if edge.size == 0:
                            continue
                        lam = ph[edge]  # phases of that foot's blended touch-downs or lift-offs
                        phj, _ = _phase(knots[lf], dl, float(table.time[j]))
                        if not is_down and j not in landing:
                            continue
                        ds = []
                        for m in range(period // kl):
                            if is_down:  # a sync point: the nearest blended touch-down
                                x0 = phj + m * kl
                                dd = (lam - x0 + 0.5 * period) % period - 0.5 * period
                                x1 = x0 + dd[np.argmin(np.abs(dd))]
                            else:  # the last blended lift-off between the foot's landing and its next
                                x0, x2 = landing[j][0] + m * kl, landing[j][1] + m * kl
                                rel = (lam - x0) % period
                                rel = rel[rel < x2 - x0]
                                if rel.size == 0:
                                    continue
                                x1 = x0 + rel.max()
                            # in seconds of the leader's clip, through its own phase warp
                            ds.append(float(_synced(np.array([x1]), knots[lf])[0]
                                            - _synced(np.array([phj + m * kl]), knots[lf])[0]))
                        if ds:
                            out[lf, j, o, ku] = float(np.mean(ds))
    return out
