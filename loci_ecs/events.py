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
* At most :data:`MAX_CROSSINGS_PER_LEAF` occurrences per leaf per step are reported (a guard
  against absurd ``dt``); the count of dropped ones is returned.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["DEFAULT_WEIGHT_THRESHOLD", "MAX_CROSSINGS_PER_LEAF", "MarkerTable", "find_crossings"]

DEFAULT_WEIGHT_THRESHOLD = 0.25
MAX_CROSSINGS_PER_LEAF = 10_000


class MarkerTable:
    """Markers of a clip library grouped by clip (CSR layout), for the kernel.

    start : ndarray, shape (n_clips + 1,), int64 — markers of clip c are rows start[c]:start[c+1]
    time : ndarray, shape (n_markers,), float64 — clip-local times (mod duration for loops)
    marker_id : ndarray, shape (n_markers,), int64 — index into the library's marker arrays
    """

    def __init__(self, n_clips: int, marker_clip, marker_time, duration):
        marker_clip = np.asarray(marker_clip, dtype=np.int64)
        marker_time = np.asarray(marker_time, dtype=np.float64)
        order = np.lexsort((marker_time, marker_clip))
        self.marker_id = np.ascontiguousarray(order, dtype=np.int64)
        self.time = np.ascontiguousarray(marker_time[order])
        self.clip = marker_clip[order]
        counts = np.bincount(self.clip, minlength=n_clips) if self.clip.size else np.zeros(n_clips, np.int64)
        self.start = np.zeros(n_clips + 1, dtype=np.int64)
        np.cumsum(counts, out=self.start[1:])
        self.duration = np.ascontiguousarray(duration, dtype=np.float64)

    @classmethod
    def from_library(cls, library) -> "MarkerTable":
        return cls(len(library.duration), library.marker_clip, library.marker_time, library.duration)


@njit(cache=True)
def _count_forward(t, d, a, b):
    """Number of k with a < t + k*d <= b, and the first such k (d > 0, a <= b)."""
    k0 = np.floor((a - t) / d)
    # fix rounding so the comparisons below are the source of truth
    while t + k0 * d > a:
        k0 -= 1.0
    while t + (k0 + 1.0) * d <= a:
        k0 += 1.0
    k_first = k0 + 1.0
    k1 = np.floor((b - t) / d)
    while t + k1 * d > b:
        k1 -= 1.0
    while t + (k1 + 1.0) * d <= b:
        k1 += 1.0
    return k1 - k_first + 1.0, k_first


@njit(cache=True)
def _count_reverse(t, d, b, a):
    """Number of k with b <= t + k*d < a, and the largest such k (d > 0, b < a)."""
    k1 = np.ceil((a - t) / d) - 1.0
    while t + k1 * d >= a:
        k1 -= 1.0
    while t + (k1 + 1.0) * d < a:
        k1 += 1.0
    k0 = np.ceil((b - t) / d)
    while t + k0 * d < b:
        k0 += 1.0
    while t + (k0 - 1.0) * d >= b:
        k0 -= 1.0
    return k1 - k0 + 1.0, k1


@njit(cache=True)
def find_crossings(m_start, m_time, m_id, duration, leaf_clip, leaf_loop, prev_time, time, weight,
                   threshold, n, out_row, out_leaf, out_marker, out_time):
    """Crossed markers for rows [0, n), written into caller-owned buffers.

    prev_time, time : (cap, n_leaves) float64 unwrapped playheads; weight : (cap, n_leaves) float32
    out_row, out_leaf, out_marker : (capacity_out,) int64; out_time : (capacity_out,) float64
        Actor row, leaf, library marker index, and the unwrapped playhead time of the crossing.
    Returns (n_found, n_dropped). When ``n_found > capacity_out`` only the first capacity_out are
    written: grow the buffers to ``n_found`` and call again.
    """
    cap = out_row.shape[0]
    found = 0
    dropped = 0
    n_leaves = leaf_clip.shape[0]
    for r in range(n):
        for l in range(n_leaves):
            if weight[r, l] < threshold:
                continue
            a = prev_time[r, l]
            b = time[r, l]
            if a == b:
                continue
            c = leaf_clip[l]
            d = duration[c]
            for j in range(m_start[c], m_start[c + 1]):
                t = m_time[j]
                if leaf_loop[l] and d > 0.0:
                    t = t - np.floor(t / d) * d
                    if t >= d:
                        t = 0.0
                    if b > a:
                        cnt, k = _count_forward(t, d, a, b)
                        step = 1.0
                    else:
                        cnt, k = _count_reverse(t, d, b, a)
                        step = -1.0
                    if cnt <= 0:
                        continue
                    if cnt > MAX_CROSSINGS_PER_LEAF:
                        dropped += int(cnt) - MAX_CROSSINGS_PER_LEAF
                        cnt = MAX_CROSSINGS_PER_LEAF
                    for q in range(int(cnt)):
                        if found < cap:
                            out_row[found] = r
                            out_leaf[found] = l
                            out_marker[found] = m_id[j]
                            out_time[found] = t + (k + step * q) * d
                        found += 1
                else:
                    ca = min(max(a, 0.0), d)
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
