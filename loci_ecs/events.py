"""Anim-event detection: which clip markers did each playhead cross this step.

Rules (frame-rate independent, exactly once per crossing):

* Forward playback (``time >= prev``): a marker at clip time ``t`` fires once for every
  occurrence ``t + k * duration`` (looping leaves) in the half-open window ``(prev, time]``. Several
  loops in one step fire the marker several times, in time order.
* Reverse playback (``time < prev``): the window is ``[time, prev)``, so a marker crossed going
  forward and then backward fires once each way, and a playhead resting on a marker never refires.
* Clamped (non-looping) leaves clamp both ends to ``[0, duration]`` first; a marker at exactly 0
  therefore never fires going forward from the start (put it at a small positive time).
* Loop markers are taken modulo the duration, so a marker at ``duration`` is the one at 0.
* A leaf fires only while its blend weight is at least ``threshold``
  (:data:`DEFAULT_WEIGHT_THRESHOLD`), so a faded-out branch stays quiet.
* Spawning and seeking move ``prev`` together with ``time``: no marker fires for the jump.
* Sync groups (:func:`find_crossings_grouped`; ``loci_ecs.animtree.spec.SYNC_DOC``): footstep
  markers (:data:`STEP_MARKERS`, ``foot_down`` and ``foot_up``) on a leaf of a sync group fire only
  from the group's *leading* leaf (the largest weight among the members whose clips have footstep
  markers, so an unmarked idle does not silence a walk; the lowest leaf index on ties) and only
  while the group's summed leaf weight is at least ``threshold``, so a blend of synced cycles
  reports one footstep per step, not one per leaf. Of an actor's groups with footstep markers
  only the loudest (largest summed weight, the lowest group on ties) fires footsteps: two groups
  blended side by side (say a locomotion group and turn clips under a ``sync=False`` blend) run
  on their own clocks, and both stepping would report two footsteps per step. The leader's crossings are reported (its leaf
  and unwrapped time). A leader's footstep marker is moved to where the *blended* foot lands or
  lifts (:mod:`loci_ecs.animtree.steps`): a walk lifts its foot after the other foot lands, a run
  before, so their blend lifts it in between. The shift is ``shift[l, j, o, u]`` seconds of the
  leader's clip at the fraction ``u = W / (w_l + W)`` of its weighed partners' summed weight ``W``
  (linear between the table's fractions), averaged over those partners ``o`` by their shares
  ``w_o / W`` (one partner: its pair's table; a walk, a run and a turn clip in play: both pairs'
  tables, so the run's earlier lift-off counts too); 0 for a member alone. At ``u = 1/2`` either
  leader's table points at the same blended step, so a change of leader there neither repeats
  nor skips it. A marker the table moves is passed when the playhead passes it *as it moves*:
  the window runs from where the marker was against the playhead at the last call (its shift at
  the weights then, ``AnimState.prev_weight``) to the playhead now, against where the marker is
  now. A weight change that moves a footstep back over the playhead therefore does not skip it
  (a walk slowing into an idle skipped foot-downs so), and one that moves it ahead faster than
  the playhead plays does not pass it. Other markers keep the per-leaf rule.

Footsteps alternate: a foot's ``foot_down`` and ``foot_up`` take turns. The rules above can pass
a foot's footstep twice in a row when the clock does not run straight: a motion-matching jump back
to just before a ``foot_down`` the foot made replays it, and in a sync group a change of leader or
a step-table shift that runs ahead of the playhead and back can pass one again. So the footsteps
of the members of sync groups (and all a motion-matching actor's) go through
:func:`alternate_footsteps`, which drops one that repeats its foot's last (a per-actor state of
one byte per foot, ``AnimState.step_state`` / the ``mm_step_state`` field). Other markers, and
footsteps of leaves outside groups (the per-leaf rule), are not touched.

Bounded work for any input: occurrences are counted in closed form (a floor/ceil of the window over
the duration plus at most ``_FIX_STEPS`` rounding corrections), never by stepping k, so the cost per
marker does not depend on ``dt`` or speed. Counts are exact while the playhead is within 2**52
durations of 0; beyond that consecutive occurrences are no longer distinct floats and counts and
times are approximate (still finite, still at most the cap). Non-finite playheads (``inf``/NaN;
the caller, e.g. ``Simulation.step``, should refuse them at its boundary) fire nothing and count nothing. An occurrence
count that itself overflows (a window of more than 1.8e308 durations) is all dropped.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["DEFAULT_WEIGHT_THRESHOLD", "MAX_CROSSINGS_PER_LEAF", "MAX_DROPPED", "STEP_MARKERS", "MarkerTable",
           "find_crossings", "find_crossings_grouped", "no_shifts", "footstep_slots", "alternate_footsteps"]

STEP_MARKERS = ("foot_down", "foot_up")

DEFAULT_WEIGHT_THRESHOLD = 0.25
MAX_CROSSINGS_PER_LEAF = 10_000
MAX_DROPPED = 2**62  # the dropped count saturates here (it is an int64)
_FIX_STEPS = 4  # rounding corrections of a closed-form loop count (see _last_le)


class MarkerTable:
    """Markers of a clip library grouped by clip (CSR layout), for the kernel.

    start : ndarray, shape (n_clips + 1,), int64 — markers of clip c are rows start[c]:start[c+1]
    time : ndarray, shape (n_markers,), float64 — clip-local times (mod duration for loops)
    marker_id : ndarray, shape (n_markers,), int64 — index into the library's marker arrays
    step : ndarray, shape (n_markers,), bool — footstep markers (:data:`STEP_MARKERS`), fired once per
        sync group (``marker_step`` is given in library order; None: no footsteps)
    name_id : ndarray, shape (n_markers,), int64 — marker name ids (``marker_name``, library order;
        None: all 0), to match one step across the members of a sync group
    """

    def __init__(self, n_clips: int, marker_clip, marker_time, duration, marker_step=None, marker_name=None):
        marker_clip = np.asarray(marker_clip, dtype=np.int64)
        marker_time = np.asarray(marker_time, dtype=np.float64)
        order = np.lexsort((marker_time, marker_clip))
        self.marker_id = np.ascontiguousarray(order, dtype=np.int64)
        self.time = np.ascontiguousarray(marker_time[order])
        self.clip = marker_clip[order]
        step = np.zeros(marker_clip.shape[0], bool) if marker_step is None else np.asarray(marker_step, dtype=bool)
        self.step = np.ascontiguousarray(step[order])
        self.name_id = np.zeros(marker_clip.shape[0], np.int64) if marker_name is None else \
            np.ascontiguousarray(np.asarray(marker_name, dtype=np.int64)[order])
        counts = np.bincount(self.clip, minlength=n_clips) if self.clip.size else np.zeros(n_clips, np.int64)
        self.start = np.zeros(n_clips + 1, dtype=np.int64)
        np.cumsum(counts, out=self.start[1:])
        self.duration = np.ascontiguousarray(duration, dtype=np.float64)

    @classmethod
    def from_library(cls, library) -> "MarkerTable":
        names = np.array([n in STEP_MARKERS for n in library.marker_names] + [False], dtype=bool)
        ids = np.asarray(library.marker_name_id, dtype=np.int64)
        return cls(len(library.duration), library.marker_clip, library.marker_time, library.duration, names[ids], ids)


def footstep_slots(library) -> tuple[np.ndarray, np.ndarray, int]:
    """Per library marker: its footstep kind (1 ``foot_down``, 2 ``foot_up``, 0 another marker) and
    the slot of its bone among the bones that carry footsteps (-1: none); and the number of slots
    (the width of a per-actor footstep state, :func:`alternate_footsteps`)."""
    names = np.asarray(list(library.marker_names) + [""], dtype=object)[np.asarray(library.marker_name_id, np.int64)]
    down, up = STEP_MARKERS
    kind = np.where(names == down, 1, np.where(names == up, 2, 0)).astype(np.int8)
    bones = np.asarray(library.marker_bone, np.int64)
    feet = np.unique(bones[(kind > 0) & (bones >= 0)])
    slot = np.where((kind > 0) & (bones >= 0), np.searchsorted(feet, bones), -1).astype(np.int64)
    return kind, slot, int(feet.size)


@njit(cache=True)
def alternate_footsteps(out_row, out_leaf, out_marker, out_time, found, synced, kind, slot, state):
    """Drop, in place, the footsteps among ``found`` crossings that repeat their foot's last one;
    returns the count left (module docstring, "Footsteps alternate").

    out_row, out_leaf, out_marker, out_time : the crossings (row, leaf or None, library marker,
    time), each row's together ; synced : (n_leaves,) bool, the leaves whose footsteps alternate
    (the members of sync groups; None: every crossing's) ; kind, slot : (M,) per library marker,
    :func:`footstep_slots` ; state : (n, S) int8, each foot's last footstep (updated). A row's
    footsteps are taken in the order of their times (a step over several cycles passes a foot's
    down, up, down, ...; the kernels list them marker by marker). Other markers, and footsteps of
    other leaves, are kept as they are.
    """
    lo = 0
    while lo < found:
        r = out_row[lo]
        hi = lo
        while hi < found and out_row[hi] == r:
            hi += 1
        last_t = -np.inf
        last_i = -1
        while True:  # the row's next footstep in time (ties: in list order); a repeat is marked -1 - m
            nxt = -1
            for i in range(lo, hi):
                m = out_marker[i]
                if m < 0 or slot[m] < 0:
                    continue
                if synced is not None:
                    if not synced[out_leaf[i]]:
                        continue
                t = out_time[i]
                later = t > last_t or (t == last_t and i > last_i)
                if later and (nxt < 0 or t < out_time[nxt] or (t == out_time[nxt] and i < nxt)):
                    nxt = i
            if nxt < 0:
                break
            m = out_marker[nxt]
            if state[r, slot[m]] == kind[m]:
                out_marker[nxt] = -1 - m
            else:
                state[r, slot[m]] = kind[m]
            last_t = out_time[nxt]
            last_i = nxt
        lo = hi
    k = 0
    for i in range(found):
        if out_marker[i] < 0:
            continue
        out_row[k] = out_row[i]
        if out_leaf is not None:
            out_leaf[k] = out_leaf[i]
        out_marker[k] = out_marker[i]
        out_time[k] = out_time[i]
        k += 1
    return k


def no_shifts() -> np.ndarray:
    """The step-shift table of a template without sync groups (never read)."""
    return np.zeros((1, 1, 1, 2))


@njit(cache=True, error_model="numpy", inline="always")
def _last_le(t, d, x):
    """The largest k with ``t + k*d <= x`` (d > 0), those float comparisons being the source of truth.

    The estimate is closed form; rounding leaves it at most one off while ``|k| < 2**52``, and
    :data:`_FIX_STEPS` bounded corrections settle that. Beyond 2**52 consecutive k are no longer
    distinct floats, the corrections cannot converge (a loop "until exact" never ended there), so
    they stop after :data:`_FIX_STEPS` and k is approximate. Non-finite estimates come back as is.
    """
    k = np.floor((x - t) / d)
    for _ in range(_FIX_STEPS):
        if t + k * d > x:
            k -= 1.0
        elif t + (k + 1.0) * d <= x:
            k += 1.0
        else:
            break
    return k


@njit(cache=True, error_model="numpy", inline="always")
def _last_lt(t, d, x):
    """The largest k with ``t + k*d < x`` (d > 0); see :func:`_last_le`."""
    k = np.ceil((x - t) / d) - 1.0
    for _ in range(_FIX_STEPS):
        if t + k * d >= x:
            k -= 1.0
        elif t + (k + 1.0) * d < x:
            k += 1.0
        else:
            break
    return k


@njit(cache=True, error_model="numpy", inline="always")
def _count_forward(t, d, a, b):
    """Number of k with a < t + k*d <= b, and the first such k (d > 0; a > b counts <= 0)."""
    k0 = _last_le(t, d, a)
    k1 = _last_le(t, d, b)
    return k1 - k0, k0 + 1.0


@njit(cache=True, error_model="numpy", inline="always")
def _count_reverse(t, d, b, a):
    """Number of k with b <= t + k*d < a, and the largest such k (d > 0; a <= b counts <= 0)."""
    k1 = _last_lt(t, d, a)
    k0 = _last_lt(t, d, b) + 1.0
    return k1 - k0 + 1.0, k1


@njit(cache=True, error_model="numpy")
def find_crossings(m_start, m_time, m_id, duration, leaf_clip, leaf_loop, prev_time, time, weight,
                   threshold, n, out_row, out_leaf, out_marker, out_time):
    """Crossed markers for rows [0, n), written into caller-owned buffers (per-leaf rule only).

    prev_time, time : (cap, n_leaves) float64 unwrapped playheads; weight : (cap, n_leaves) float32
    out_row, out_leaf, out_marker : (capacity_out,) int64; out_time : (capacity_out,) float64
        Actor row, leaf, library marker index, and the unwrapped playhead time of the crossing.
    Returns (n_found, n_dropped). When ``n_found > capacity_out`` only the first capacity_out are
    written: grow the buffers to ``n_found`` and call again.
    """
    return _crossings(m_start, m_time, m_id, np.zeros(m_time.shape[0], np.bool_), np.zeros((1, 1, 1, 2)), duration,
                      leaf_clip, leaf_loop, np.full(leaf_clip.shape[0], -1, np.int32), prev_time, time, weight,
                      None, threshold, n, out_row, out_leaf, out_marker, out_time)


@njit(cache=True, error_model="numpy")
def find_crossings_grouped(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync,
                           prev_time, time, weight, prev_weight, threshold, n, out_row, out_leaf, out_marker, out_time):
    """:func:`find_crossings` with the sync-group rule for footstep markers (module docstring).

    m_step : (n_markers,) bool, ``MarkerTable.step``; m_shift : (n_leaves, n_markers, n_leaves, U) float64,
    :func:`loci_ecs.animtree.steps.build_step_shifts` (:func:`no_shifts`, or any other shape: no step
    moves); leaf_sync : (n_leaves,) int32 sync group of each leaf, -1 for none
    (``Template.leaf_sync``); prev_weight : (cap, n_leaves) float32, the weights at the last call
    (``AnimState.prev_weight``; a row of NaN: none, as ``weight``), so a footstep the table moves
    while the weights change is passed once (module docstring); None only for leaves without sync
    groups (the per-leaf rule's compilation: no step table is read). Other arguments and the result
    as :func:`find_crossings`.
    """
    return _crossings(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync, prev_time,
                      time, weight, prev_weight, threshold, n, out_row, out_leaf, out_marker, out_time)


@njit(cache=True, error_model="numpy", inline="always")
def _partners(weight, leaf_sync, r, l, g, n_u, out_leaf, out_share):
    """Leader ``l``'s weighed partners in group ``g`` at ``weight[r]``: returns (their count, the
    last of them, the index and remainder of their summed weight's fraction ``W / (w_l + W)`` over
    the table's ``n_u`` fractions); with two or more, they and their shares of ``W`` go into
    ``out_leaf`` / ``out_share``."""
    n_p = 0
    wo = 0.0
    o = -1
    for q in range(leaf_sync.shape[0]):
        if q != l and leaf_sync[q] == g and weight[r, q] > 0.0:
            o = q
            wo += np.float64(weight[r, q])
            n_p += 1
    k0 = 0
    f = 0.0
    if n_p:
        x = min(max(wo / (wo + np.float64(weight[r, l])), 0.0), 1.0) * (n_u - 1)
        k0 = min(int(x), n_u - 2)
        f = x - k0
    if n_p > 1:  # (one partner: its table alone, see _shift; no shares to store)
        i = 0
        for q in range(leaf_sync.shape[0]):
            if q != l and leaf_sync[q] == g and weight[r, q] > 0.0:
                out_leaf[i] = q
                out_share[i] = np.float64(weight[r, q]) / wo
                i += 1
    return n_p, o, k0, f


@njit(cache=True, error_model="numpy", inline="always")
def _shift(m_shift, l, j, n_p, o, leaf, share, k0, f):
    """Leader ``l``'s shift of marker ``j``: its ``n_p`` partners' pair tables at fraction ``k0 + f``,
    by their shares (one partner ``o``: its table)."""
    if n_p == 1:
        return (1.0 - f) * m_shift[l, j, o, k0] + f * m_shift[l, j, o, k0 + 1]
    t = 0.0
    for i in range(n_p):
        q = leaf[i]
        t += share[i] * ((1.0 - f) * m_shift[l, j, q, k0] + f * m_shift[l, j, q, k0 + 1])
    return t


@njit(cache=True, error_model="numpy")
def _crossings(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync, prev_time, time,
               weight, prev_weight, threshold, n, out_row, out_leaf, out_marker, out_time):
    cap = out_row.shape[0]
    found = 0
    dropped = 0
    n_leaves = leaf_clip.shape[0]
    tabled = m_shift.shape[0] == n_leaves and m_shift.shape[1] == m_time.shape[0] and m_shift.shape[2] == n_leaves \
        and m_shift.shape[3] >= 2  # a step table for these leaves and markers (no_shifts(): none)
    # which leaves play a clip with footstep markers (only they lead a group's footsteps)
    stepper = np.zeros(n_leaves, np.bool_)
    for l in range(n_leaves):
        for j in range(m_start[leaf_clip[l]], m_start[leaf_clip[l] + 1]):
            if m_step[j]:
                stepper[l] = True
    n_groups = 0
    for l in range(n_leaves):
        n_groups = max(n_groups, leaf_sync[l] + 1)
    g_total = np.zeros(max(n_groups, 1))
    p_leaf = np.zeros(max(n_leaves, 1), np.int64)  # a leader's partners and shares, now and last call
    p_share = np.zeros(max(n_leaves, 1))
    q_leaf = np.zeros(max(n_leaves, 1), np.int64)
    q_share = np.zeros(max(n_leaves, 1))
    g_steps = np.zeros(max(n_groups, 1), np.bool_)
    for r in range(n):
        # the loudest group with footstep markers is the actor's one source of group footsteps
        # (a second group blended beside it, on its own clock, must not step too)
        g_total[:] = 0.0
        g_steps[:] = False
        for l in range(n_leaves):
            if leaf_sync[l] >= 0:
                g_total[leaf_sync[l]] += weight[r, l]
                g_steps[leaf_sync[l]] |= stepper[l]
        loud = -1
        for g in range(n_groups):
            if g_steps[g] and (loud < 0 or g_total[g] > g_total[loud]):
                loud = g
        for l in range(n_leaves):
            own = weight[r, l] >= threshold  # the per-leaf rule
            steps = own  # footstep markers: the group's leader, while the group is loud enough
            g = leaf_sync[l]
            if g >= 0:
                lead = stepper[l] and g == loud
                for o in range(n_leaves):
                    if leaf_sync[o] == g and stepper[o] and \
                            (weight[r, o] > weight[r, l] or (weight[r, o] == weight[r, l] and o < l)):
                        lead = False
                steps = lead and g_total[g] >= threshold
            if not (own or steps):
                continue
            a = prev_time[r, l]
            b = time[r, l]
            if a == b or not (np.isfinite(a) and np.isfinite(b)):
                continue  # non-finite playheads are rejected at the boundary; here they fire nothing
            c = leaf_clip[l]
            d = duration[c]
            # the leader's weighed partners and their shares, now (p_) and at the last call (q_),
            # and the table fraction of their summed weight: where the blended foot steps, and
            # stepped. All under `prev_weight is not None`: the per-leaf kernel (None) has no
            # groups, and compiled without this code its loop is 8% faster.
            n_p = 0
            o = -1
            n_q = -1  # -1: the weights did not change (or no earlier call), the shift did not move
            o_q = -1
            k0 = 0
            f = 0.0
            k0_q = 0
            f_q = 0.0
            if prev_weight is not None:
                if steps and g >= 0 and tabled:
                    n_p, o, k0, f = _partners(weight, leaf_sync, r, l, g, m_shift.shape[3], p_leaf, p_share)
                    same = prev_weight[r, l] == weight[r, l]
                    if same:
                        for q in range(n_leaves):
                            if q != l and leaf_sync[q] == g and prev_weight[r, q] != weight[r, q]:
                                same = False
                    if not (same or np.isnan(prev_weight[r, l])):  # NaN: a row the last call did not see
                        n_q, o_q, k0_q, f_q = _partners(prev_weight, leaf_sync, r, l, g, m_shift.shape[3],
                                                        q_leaf, q_share)
            for j in range(m_start[c], m_start[c + 1]):
                if not (steps if m_step[j] else own):
                    continue
                t = m_time[j]
                a_j = a  # the window's start, where the marker was against the playhead last call
                if prev_weight is not None:
                    if m_step[j] and (n_p > 0 or n_q > 0):  # moved by the step table (module docstring)
                        s_now = _shift(m_shift, l, j, n_p, o, p_leaf, p_share, k0, f)
                        t += s_now
                        if n_q >= 0:  # the weights changed since the last call: the marker moved
                            a_j = a + (s_now - _shift(m_shift, l, j, n_q, o_q, q_leaf, q_share, k0_q, f_q))
                if leaf_loop[l] and d > 0.0:
                    t = t - np.floor(t / d) * d
                    if t >= d:
                        t = 0.0
                    if b > a:  # (a_j >= b, a marker moving ahead of the playhead: counts <= 0, nothing)
                        cnt, k = _count_forward(t, d, a_j, b)
                        step = 1.0
                    else:
                        cnt, k = _count_reverse(t, d, b, a_j)
                        step = -1.0
                    if not cnt > 0.0:  # also NaN (an overflowed estimate): nothing to report
                        continue
                    keep = MAX_CROSSINGS_PER_LEAF if np.isfinite(k) else 0
                    if cnt > keep:
                        # float first: int() of a count past 2**63 is undefined
                        extra = min(cnt - keep, float(MAX_DROPPED))
                        dropped = MAX_DROPPED if dropped >= MAX_DROPPED - int(extra) else dropped + int(extra)
                        cnt = keep
                    for q in range(int(cnt)):
                        if found < cap:
                            out_row[found] = r
                            out_leaf[found] = l
                            out_marker[found] = m_id[j]
                            out_time[found] = t + (k + step * q) * d
                        found += 1
                else:
                    ca = min(max(a_j, 0.0), d)
                    cb = min(max(b, 0.0), d)
                    hit = (ca < t <= cb) if b > a else (cb <= t < ca)
                    if hit:
                        if found < cap:
                            out_row[found] = r
                            out_leaf[found] = l
                            out_marker[found] = m_id[j]
                            out_time[found] = t
                        found += 1
    return found, dropped
