"""Batched exact nearest-frame search with bounding-box pruning (Holden's two block levels).

One kernel call serves every actor of an index list (those whose search timer ran out or whose
desired trajectory changed sharply). Per actor, the best cost starts at the actor's current
frame (when that frame is searchable under the actor's tag mask), then blocks of 64 and of 16
frames whose box (the per-dimension range of their searchable frames) cannot beat the best so far
are skipped, and a frame's distance stops accumulating once it exceeds the best. Skipping only
ever drops frames that cannot win, so the result is the exact minimum of the squared distance
over frames with ``frame_tags & mask != 0``; ties keep the current frame, else the lowest index.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from loci_ecs.matching.database import LARGE_BLOCK, SMALL_BLOCK, SearchTables

__all__ = ["search_frames", "brute_force_search", "switch_needed"]


@njit(cache=True, inline="always")
def _box_cost(q, lo, hi, d):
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
    f, d = feat.shape
    n_large = tables.large_min.shape[0]
    for a_i in range(n_actors):
        a = actors[a_i]
        q = queries[a]
        mask = tag_mask[a]
        best = np.float32(np.inf)
        best_i = -1
        cur = current_frame[a]
        if cur >= 0 and cur < f and (ftags[cur] & mask) != 0:
            c = np.float32(0.0)
            for k in range(d):
                e = q[k] - feat[cur, k]
                c += e * e
            best = c
            best_i = cur
        for lb in range(n_large):
            if (tables.large_tags[lb] & mask) == 0:
                continue
            if _box_cost(q, tables.large_min[lb], tables.large_max[lb], d) >= best:
                continue
            s0 = lb * (LARGE_BLOCK // SMALL_BLOCK)
            s1 = min(s0 + LARGE_BLOCK // SMALL_BLOCK, tables.small_min.shape[0])
            for sb in range(s0, s1):
                if (tables.small_tags[sb] & mask) == 0:
                    continue
                if _box_cost(q, tables.small_min[sb], tables.small_max[sb], d) >= best:
                    continue
                i0 = sb * SMALL_BLOCK
                i1 = min(i0 + SMALL_BLOCK, f)
                for i in range(i0, i1):
                    if (ftags[i] & mask) == 0:
                        continue
                    c = np.float32(0.0)
                    for k in range(d):
                        e = q[k] - feat[i, k]
                        c += e * e
                        if c >= best:
                            break
                    if c < best:
                        best = c
                        best_i = i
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
