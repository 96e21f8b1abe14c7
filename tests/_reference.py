"""Plain-Python references shared by several test files (not collected: no test_ prefix)."""

from __future__ import annotations

import math

import numpy as np


def _loudest_group(r, weight, leaf_clip, leaf_sync, marker_clip, marker_step):
    """The sync group with footstep markers of largest summed weight in row r (lowest on ties)."""
    best, best_w = -1, -1.0
    for g in sorted({int(x) for x in leaf_sync if x >= 0}):
        mates = [o for o in range(len(leaf_clip)) if leaf_sync[o] == g]
        if marker_step is None or not any(marker_step[m] for o in mates for m in np.nonzero(marker_clip == leaf_clip[o])[0]):
            continue
        w = 0.0
        for o in mates:
            w += float(weight[r, o])
        if best < 0 or w > best_w:
            best, best_w = g, w
    return best


def _shift(marker_shift, weight, leaf_sync, r, l, m):
    """Leader ``l``'s step-table shift of marker ``m`` at the weights of row ``r`` (brute's rule)."""
    mates = [o for o in range(len(leaf_sync)) if o != l and leaf_sync[o] == leaf_sync[l] and weight[r, o] > 0]
    if not mates:
        return 0.0
    w_o = sum(float(weight[r, o]) for o in mates)
    u = w_o / (w_o + float(weight[r, l]))
    out = 0.0
    for o in mates:
        table = marker_shift[l, m, o]
        out += float(weight[r, o]) / w_o * float(np.interp(u, np.linspace(0.0, 1.0, table.size), table))
    return out


def brute(marker_clip, marker_time, duration, leaf_clip, leaf_loop, prev, cur, weight, thr, leaf_sync=None,
          marker_step=None, marker_shift=None, prev_weight=None):
    """Every marker occurrence in each leaf's window. With ``leaf_sync``/``marker_step``: footstep
    markers of a synced leaf fire only from its group's heaviest leaf with footstep markers (lowest
    index on ties) while the group's summed weight reaches ``thr`` and it is the row's loudest group
    with footstep markers (loci_ecs.events docstring). ``marker_shift``
    (n_leaves, n_markers, n_leaves, U), library marker order: the leader's footstep moves by its
    weighed partners' tables at their summed fraction ``W / (w_l + W)``, linear in between, each
    partner's weighed by its share ``w_o / W`` of the partners' weight ``W``; with ``prev_weight``
    (the weights at the last call, a NaN row: as now) the window starts where the moved marker was
    against the playhead then: ``(prev + s_now - s_then, cur]``."""
    out = []
    for r in range(prev.shape[0]):
        for l in range(len(leaf_clip)):
            own = weight[r, l] >= thr
            steps = own
            if leaf_sync is not None and leaf_sync[l] >= 0:
                mates = [o for o in range(len(leaf_clip)) if leaf_sync[o] == leaf_sync[l]]
                marked = [o for o in mates if marker_step is not None
                          and any(marker_step[m] for m in np.nonzero(marker_clip == leaf_clip[o])[0])]
                best = max(marked, key=lambda o: (float(weight[r, o]), -o)) if marked else -1
                steps = best == l and sum(float(weight[r, o]) for o in mates) >= thr
                steps = steps and _loudest_group(r, weight, leaf_clip, leaf_sync, marker_clip, marker_step) == leaf_sync[l]
            b = cur[r, l]
            if prev[r, l] == b:
                continue
            c = leaf_clip[l]
            d = duration[c]
            for m in np.nonzero(marker_clip == c)[0]:
                is_step = marker_step is not None and bool(marker_step[m])
                if not (steps if is_step else own):
                    continue
                t = marker_time[m]
                a = prev[r, l]
                if is_step and marker_shift is not None and leaf_sync[l] >= 0:
                    then = weight if prev_weight is None or np.isnan(prev_weight[r, l]) else prev_weight
                    s_now = _shift(marker_shift, weight, leaf_sync, r, l, m)
                    t += s_now
                    a = a + s_now - _shift(marker_shift, then, leaf_sync, r, l, m)
                fwd = b > prev[r, l]  # the playback's direction (a marker moving faster is not passed)
                if leaf_loop[l]:
                    t = t - math.floor(t / d) * d
                    if t >= d:
                        t = 0.0
                    lo = math.floor(min(a, b) / d) - 2
                    hi = math.floor(max(a, b) / d) + 2
                    for k in range(lo, hi + 1):
                        x = t + k * d
                        if (fwd and a < x <= b) or (not fwd and b <= x < a):
                            out.append((r, l, m, x))
                else:
                    ca, cb = min(max(a, 0), d), min(max(b, 0), d)
                    if (fwd and ca < t <= cb) or (not fwd and cb <= t < ca):
                        out.append((r, l, m, t))
    return sorted(out)
