"""Batched exact nearest-frame search with bounding-box pruning (Holden's two block levels, best first).

One kernel call serves every actor of an index list (those whose search timer ran out or whose
desired trajectory changed sharply). The frames are searched in the tables' search order (see
:func:`~loci_ecs.matching.database.search_order`: blocks of 16 and 64 frames that are close in
feature space). Per actor, the best cost starts at the actor's current frame (when that frame is
searchable under the actor's tag mask); then the lower bounds of all 64-blocks (the squared
distance from the query to the block's box) are computed in one vectorised pass, the few blocks
with the lowest bounds are visited first (a low best early), then every other block whose bound
does not exceed the best; inside, 16-blocks whose bound exceeds the best are skipped, and the
costs of a 16-block's frames are computed together (feature-major block storage, so the loop over
the 16 frames is SIMD; no per-frame early exit, which would stop vectorisation).

Exactness: a box bound and a frame's cost are float32 sums over the features in the same order,
each bound term is at most the frame's term (rounding is monotone) and so is each partial sum,
so a skipped block can never hold a cost at or below the best: the result is the exact
minimum of the float32 squared distance over frames with ``frame_tags & mask != 0``. Ties keep the
current frame, else the lowest frame index.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from loci_ecs.matching.database import LARGE_BLOCK, SearchTables

_CHUNK = 6   # feature rows summed between two tests of a block's partial costs

__all__ = ["search_frames", "brute_force_search", "switch_needed"]


@njit(cache=True, inline="always")
def _box_cost(q, lo, hi, d):
    """Squared distance of ``q (D,)`` to the box ``[lo, hi] (D,)`` (the previous layout's bound)."""
    c = np.float32(0.0)
    for k in range(d):
        v = q[k]
        if v < lo[k]:
            e = lo[k] - v
            c += e * e
        elif v > hi[k]:
            e = v - hi[k]
            c += e * e
    return c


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
def _scan_block(tables, q, mask, b, best, best_i, cur, acc):
    """Costs of the frames of block ``b``, ``_CHUNK`` rows at a time; the block is left as soon as no
    partial sum is at or below the best (a partial sum never exceeds the full one). Returns the
    updated (best, best_i)."""
    block = tables.block_features[b]
    d = block.shape[0]
    for j in range(LARGE_BLOCK):
        acc[j] = np.float32(0.0)
    k0 = 0
    while k0 < d:
        k1 = min(k0 + _CHUNK, d)
        _partial_costs(q, block, k0, k1, acc)
        if _n_at_most(acc, best) == 0:
            return best, best_i
        k0 = k1
    base = b * LARGE_BLOCK
    for j in range(LARGE_BLOCK):
        c = acc[j]
        if c <= best and (tables.block_tags[base + j] & mask) != 0:
            fr = tables.block_frame[base + j]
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
    feat = tables.features
    ftags = tables.frame_tags
    order = tables.feature_order
    f, d = feat.shape
    n_blocks = tables.block_min.shape[1]
    # scratch, per call (not per actor)
    qp = np.empty(d, np.float32)
    bound = np.empty(n_blocks, np.float32)
    bits = bound.view(np.uint32)
    keys = np.empty(n_blocks, np.uint64)
    acc = np.empty(LARGE_BLOCK, np.float32)
    for a_i in range(n_actors):
        a = actors[a_i]
        for k in range(d):
            qp[k] = queries[a, order[k]]
        mask = tag_mask[a]
        best = np.float32(np.inf)
        best_i = -1
        cur = current_frame[a]
        if cur >= 0 and cur < f and (ftags[cur] & mask) != 0:
            c = np.float32(0.0)
            for k in range(d):   # the same terms in the same order as the block scan
                e = qp[k] - feat[cur, order[k]]
                c += e * e
            best = c
            best_i = cur
        _box_bounds(qp, tables.block_min, tables.block_max, bound)
        # the blocks that may hold a cost at or below the best, sorted by bound (a nonnegative
        # float32's bits sort as the float does; the block index rides in the low half)
        n_c = 0
        for b in range(n_blocks):
            if bound[b] <= best and (tables.block_union[b] & mask) != 0:
                keys[n_c] = (np.uint64(bits[b]) << np.uint64(32)) | np.uint64(b)
                n_c += 1
        keys[:n_c].sort()
        for i in range(n_c):
            b = np.int64(keys[i] & np.uint64(0xFFFFFFFF))
            if not bound[b] <= best:
                break   # sorted: every later block's bound is larger too
            best, best_i = _scan_block(tables, qp, mask, b, best, best_i, cur, acc)
        out_frame[a] = best_i
        out_cost[a] = best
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
