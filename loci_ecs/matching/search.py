"""Batched exact nearest-frame search: box-bounded blocks, shared block passes, SIMD scans with partial sums.

One kernel call serves every actor of an index list (those whose search timer ran out or whose
desired trajectory changed sharply). The frames are searched in the tables' search order (see
:func:`~loci_ecs.matching.database.search_order`: blocks of 128 frames that are close in feature
space). The listed actors are taken 32 at a time. Per actor, the best cost starts at the actor's
current frame (when that frame is searchable under the actor's tag mask); the lower bounds of all
blocks (the squared distance from the query to the block's box) are computed in one vectorised
pass and the block with the lowest bound is scanned first (a low best early). Then one pass over
the blocks scans each block for every actor of the batch whose bound does not exceed its best, so
a block comes from memory once for all the queries that need it (1.1-1.3x over visiting blocks
best first per query, measured). A block is scanned six feature rows at a time for all its 128
frames together (feature-major storage: the loop over frames is long and numba's loop vectoriser
makes it SIMD; a loop over 16 frames was unrolled and left scalar, as numba runs no SLP
vectoriser), and left as soon as no partial sum is at or below the best. The rows are the features
by decreasing variance (``tables.feature_order``), so partial sums grow fast.

Exactness: a frame's cost, its partial sums and a box bound are float32 sums over the features in
the same order (``feature_order``), each bound term is at most the frame's term (rounding is
monotone) and so is each partial sum, and a partial sum never exceeds the full sum (the terms are
nonnegative), so a skipped block or an abandoned scan can never hold a cost at or below the best:
the result is the exact minimum of that float32 squared distance over frames with ``frame_tags &
mask != 0`` (it differs from a sum in the features' own order by float32 rounding only). Ties keep
the current frame, else the lowest frame index; every frame at the best cost is reached (bounds
and partial sums are compared with ``<=``), so the result does not depend on the visiting order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from loci_ecs.matching.database import SearchTables

_CHUNK = 6     # feature rows summed between two tests of a block's partial costs
_BATCH = 32    # queries whose block pass is shared (1.1-1.3x over one query at a time at 166 per call;
              # 128 measured the same, and its scratch (128 x 27 query rows) was more than a frame may allocate)

__all__ = ["search_frames", "brute_force_search", "switch_needed"]


@njit(cache=True)
def _box_bounds(q, lo, hi, out):
    """``out[j]`` = squared distance of ``q (D,)`` to box ``j`` of ``lo, hi (D, M)`` (feature-major, so
    the inner loop runs over boxes and vectorises); same term order as a frame's cost."""
    d, m = lo.shape
    for j in range(m):
        out[j] = np.float32(0.0)
    for k in range(d):
        v = q[k]
        for j in range(m):
            e = max(lo[k, j] - v, v - hi[k, j], np.float32(0.0))
            out[j] += e * e
    return out


@njit(cache=True)
def _partial_costs(q, block, k0, k1, acc):
    """``acc[j] += sum over rows k0 <= k < k1 of (q[k] - block[k, j])^2`` (a long inner loop over the
    block's frames, which numba's loop vectoriser turns into SIMD)."""
    m = block.shape[1]
    for k in range(k0, k1):
        v = q[k]
        for j in range(m):
            e = v - block[k, j]
            acc[j] += e * e


@njit(cache=True)
def _n_at_most(acc, best):
    """How many ``acc[j] <= best`` (an integer reduction, vectorised)."""
    n = 0
    for j in range(acc.shape[0]):
        n += acc[j] <= best
    return n


@njit(cache=True)
def _scan_block(block, slot_tags, slot_frame, q, mask, best, best_i, cur, acc, chunk):
    """Costs of the frames of one block ``block (D, W)`` (slots' tags and frames ``(W,)``), ``chunk``
    rows at a time; the block is left as soon as no partial sum is at or below the best (a partial
    sum never exceeds the full one). Returns the updated (best, best_i)."""
    d, w = block.shape
    for j in range(w):
        acc[j] = np.float32(0.0)
    k0 = 0
    while k0 < d:
        k1 = min(k0 + chunk, d)
        _partial_costs(q, block, k0, k1, acc)
        if _n_at_most(acc, best) == 0:
            return best, best_i
        k0 = k1
    for j in range(w):
        c = acc[j]
        if c <= best and (slot_tags[j] & mask) != 0:
            fr = slot_frame[j]
            if c < best or (best_i != cur and fr < best_i):
                best = c
                best_i = fr
    return best, best_i


@njit(cache=True)
def search_frames(tables, queries, actors, n_actors, current_frame, tag_mask, out_frame, out_cost):
    """Best frame for each of ``actors[:n_actors]``.

    tables : SearchTables
    queries : (N, D) float32 — normalised query rows, one per actor (rows not listed are ignored)
    actors : (K,) int32/int64 — actor rows to search; only the first ``n_actors`` are used
    current_frame : (N,) int32 — each actor's current frame (-1: none)
    tag_mask : (N,) uint64 — frames searched are those with ``frame_tags & tag_mask != 0``
    out_frame : (N,) int32 ; out_cost : (N,) float32 — written for the listed actors only
        (frame -1 and cost inf when no frame matches the mask)
    """
    return _search(tables, queries, actors, n_actors, current_frame, tag_mask, out_frame, out_cost, _CHUNK, _BATCH)


@njit(cache=True)
def _search(tables, queries, actors, n_actors, current_frame, tag_mask, out_frame, out_cost, chunk, batch):
    feat = tables.features
    ftags = tables.frame_tags
    order = tables.feature_order
    f, d = feat.shape
    n_blocks = tables.block_min.shape[1]
    w = tables.block_features.shape[2]
    nb_ = min(batch, max(n_actors, 1))
    # scratch, per call: at most ``batch`` queries at a time, whatever the actor count
    qp = np.empty((nb_, d), np.float32)
    bound = np.empty(n_blocks, np.float32)
    bound_t = np.empty((n_blocks, nb_), np.float32)   # block-major: the pass over blocks reads a row
    best = np.empty(nb_, np.float32)
    best_i = np.empty(nb_, np.int64)
    cur_b = np.empty(nb_, np.int64)
    mask_b = np.empty(nb_, np.uint64)
    acc = np.empty(w, np.float32)
    for start in range(0, n_actors, nb_):
        m = min(nb_, n_actors - start)
        for i in range(m):
            a = actors[start + i]
            q = qp[i]
            for k in range(d):
                q[k] = queries[a, order[k]]
            mask = tag_mask[a]
            bb = np.float32(np.inf)
            bi = -1
            cur = current_frame[a]
            if cur >= 0 and cur < f and (ftags[cur] & mask) != 0:
                c = np.float32(0.0)
                for k in range(d):   # the same terms in the same order as the block scan
                    e = q[k] - feat[cur, order[k]]
                    c += e * e
                bb = c
                bi = cur
            _box_bounds(q, tables.block_min, tables.block_max, bound)
            # NaN marks a block not to visit (no frame under the mask, or already scanned): it
            # compares false with any best, an infinite best included
            lowest = -1
            for b in range(n_blocks):
                if (tables.block_union[b] & mask) == 0:
                    bound[b] = np.nan
                elif lowest < 0 or bound[b] < bound[lowest]:
                    lowest = b
            # the most promising block first: a low best before the pass over all blocks
            if lowest >= 0 and bound[lowest] <= bb:
                s0 = lowest * w
                bb, bi = _scan_block(tables.block_features[lowest], tables.block_tags[s0:s0 + w],
                                     tables.block_frame[s0:s0 + w], q, mask, bb, bi, cur, acc, chunk)
                bound[lowest] = np.nan
            for b in range(n_blocks):
                bound_t[b, i] = bound[b]
            best[i] = bb
            best_i[i] = bi
            cur_b[i] = cur
            mask_b[i] = mask
        # block by block, every query of the batch whose bound does not exceed its best: a block
        # is read from memory once for all the queries that need it
        for b in range(n_blocks):
            s0 = b * w
            row = bound_t[b]
            for i in range(m):
                if row[i] <= best[i]:
                    best[i], best_i[i] = _scan_block(tables.block_features[b], tables.block_tags[s0:s0 + w],
                                                     tables.block_frame[s0:s0 + w], qp[i], mask_b[i], best[i],
                                                     best_i[i], cur_b[i], acc, chunk)
        for i in range(m):
            a = actors[start + i]
            out_frame[a] = best_i[i]
            out_cost[a] = best[i]
    return out_frame


def brute_force_search(tables: SearchTables, queries: np.ndarray, tag_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plain numpy reference: (best frame (N,), best cost (N,)) over every frame matching each mask."""
    feat = tables.features.astype(np.float64)
    q = np.asarray(queries, dtype=np.float64)
    cost = ((q[:, None, :] - feat[None]) ** 2).sum(-1)
    ok = (tables.frame_tags[None, :] & np.asarray(tag_mask, dtype=np.uint64)[:, None]) != 0
    cost = np.where(ok, cost, np.inf)
    best = np.argmin(cost, axis=1)
    bc = cost[np.arange(q.shape[0]), best]
    return np.where(np.isfinite(bc), best, -1), bc


@njit(cache=True)
def switch_needed(playback, current_frame, best_frame, actors, n_actors, out):
    """Whether each listed actor should jump to its best frame; ``out (N,) bool`` for ``actors[:n_actors]``.

    playback : PlaybackTables (``frame_clip``, ``clip_n_frames``, ``clip_loop`` are read)
    current_frame, best_frame : (N,) int32

    No switch when the best frame is -1 (nothing matched), the current frame, or the frame just
    before or after it in the same clip (a loop's neighbours wrap over its seam): playing on reaches
    it anyway, and a jump of one frame would only stutter.
    """
    frame_clip = playback.frame_clip
    for a_i in range(n_actors):
        a = actors[a_i]
        cur = current_frame[a]
        best = best_frame[a]
        sw = best >= 0 and cur != best
        if sw and cur >= 0 and frame_clip[cur] == frame_clip[best]:
            c = frame_clip[cur]
            if playback.clip_loop[c]:
                period = playback.clip_n_frames[c] - 1
                delta = (best - cur) % period
                sw = not (delta == 1 or delta == period - 1)
            else:
                sw = abs(best - cur) > 1
        out[a] = sw
    return out
