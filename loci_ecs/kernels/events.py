"""Thread-parallel anim-event detection: :func:`loci_ecs.events.find_crossings_grouped` over row chunks.

The rows are split into ``EVENT_CHUNKS`` chunks over numba's threads; chunk ``c`` writes its
crossings into its own equal share of the caller's output buffers, and one serial pass then
packs the shares together in row order, so the result (order included) is the serial one. A
chunk that finds more crossings than its share holds (a huge ``dt``, a marker-dense library)
makes the whole call run again serially into the full buffers, which also reports the true
count for the caller to grow them. Scratch: two (EVENT_CHUNKS,) arrays per call, never per actor.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from loci_ecs.events import MAX_DROPPED, _crossings

__all__ = ["EVENT_CHUNKS", "find_crossings_parallel"]

EVENT_CHUNKS = 16  # few chunks: each keeps a large share of the output buffers (a constant keeps it cacheable)


@njit(cache=True, error_model="numpy")
def _add_dropped(total, extra):
    """``total + extra`` saturating at MAX_DROPPED (as the serial kernel counts)."""
    return MAX_DROPPED if total >= MAX_DROPPED - extra else total + extra


@njit(cache=True, error_model="numpy")
def _chunk(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync, prev_time, time, weight,
           prev_weight, threshold, lo, hi, out_row, out_leaf, out_marker, out_time):
    """Rows [lo, hi) into the given buffers (``prev_weight`` None: the per-leaf rule's compilation)."""
    if prev_weight is None:
        return _crossings(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync,
                          prev_time[lo:hi], time[lo:hi], weight[lo:hi], None, threshold, hi - lo, out_row, out_leaf,
                          out_marker, out_time)
    return _crossings(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync,
                      prev_time[lo:hi], time[lo:hi], weight[lo:hi], prev_weight[lo:hi], threshold, hi - lo, out_row,
                      out_leaf, out_marker, out_time)


@njit(cache=True, error_model="numpy", parallel=True)
def find_crossings_parallel(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync, prev_time, time,
                            weight, prev_weight, threshold, n, out_row, out_leaf, out_marker, out_time):
    """:func:`loci_ecs.events.find_crossings_grouped` over numba's threads (same arguments, same result;
    with ``leaf_sync`` all -1 and ``prev_weight`` None it is also :func:`loci_ecs.events.find_crossings`)."""
    chunks = min(EVENT_CHUNKS, max(n, 1))
    share = out_row.shape[0] // chunks
    found = np.zeros(chunks, np.int64)
    dropped = np.zeros(chunks, np.int64)
    for c in prange(chunks):
        lo = c * n // chunks
        hi = (c + 1) * n // chunks
        o = c * share
        f, d = _chunk(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync, prev_time,
                      time, weight, prev_weight, threshold, lo, hi, out_row[o:o + share], out_leaf[o:o + share],
                      out_marker[o:o + share], out_time[o:o + share])
        found[c] = f
        dropped[c] = d
    if found.max() > share:  # a share overflowed: the serial kernel, into the full buffers
        return _crossings(m_start, m_time, m_id, m_step, m_shift, duration, leaf_clip, leaf_loop, leaf_sync, prev_time, time,
                          weight, prev_weight, threshold, n, out_row, out_leaf, out_marker, out_time)
    total = 0
    lost = 0
    for c in range(chunks):
        lo = c * n // chunks
        o = c * share
        for k in range(found[c]):  # total <= o: packing moves items down (or leaves them)
            out_row[total] = out_row[o + k] + lo
            out_leaf[total] = out_leaf[o + k]
            out_marker[total] = out_marker[o + k]
            out_time[total] = out_time[o + k]
            total += 1
        lost = _add_dropped(lost, dropped[c])
    return total, lost
