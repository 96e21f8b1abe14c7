"""The search kernel as it was before the one-level SIMD rewrite, kept for before/after rows of
``bench_matching.py`` (same queries, same run): k-d ordered blocks of 16 and 64 frames with box
bounds, 16-frame loops (fully unrolled by LLVM and left scalar), four best-first 64-blocks then
index order. Verbatim copy of ``loci_ecs/matching/{database,search}.py`` at that commit, tables
renamed ``PrevTables``; not part of the package.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

SMALL_BLOCK = 16
LARGE_BLOCK = 64
_FIRST_VISITS = 4


class PrevTables(NamedTuple):
    """What the search kernel reads (F database frames, D features, S slots of the search order, a
    multiple of 64; NS = S / 16 blocks of 16 and NL = S / 64 blocks of 64).

    features : (F, D) float32 normalised ; frame_tags : (F,) uint64 (0 = not searchable) -- database order
    block_features : (NS, D, 16) float32 -- slot ``16 b + j`` is ``block_features[b, :, j]`` (each
        block stored feature-major, so one feature of 16 frames is one vector load)
    block_tags : (S,) uint64 ; block_frame : (S,) int32 -- each slot's tags and database frame
        (padding slots: tag 0, frame -1, features 0)
    small_min, small_max : (NL, D, 4) float32 -- boxes of the 4 blocks of 16 in each block of 64
    small_tags : (NS,) uint64
    large_min, large_max : (D, NL) float32 -- boxes of the blocks of 64, feature-major
    large_tags : (NL,) uint64
    Empty blocks have boxes (inf, -inf) and tag 0.
    """

    features: np.ndarray
    frame_tags: np.ndarray
    block_features: np.ndarray
    block_tags: np.ndarray
    block_frame: np.ndarray
    small_min: np.ndarray
    small_max: np.ndarray
    small_tags: np.ndarray
    large_min: np.ndarray
    large_max: np.ndarray
    large_tags: np.ndarray


def _block_bounds(features: np.ndarray, tags: np.ndarray, size: int):
    f, d = features.shape
    nb = (f + size - 1) // size
    pad = nb * size - f
    feat = np.concatenate([features, np.zeros((pad, d), features.dtype)])
    t = np.concatenate([tags, np.zeros(pad, tags.dtype)]).reshape(nb, size)
    ok = (t != 0)[..., None]
    blocks = feat.reshape(nb, size, d)
    lo = np.where(ok, blocks, np.inf).min(axis=1).astype(np.float32)
    hi = np.where(ok, blocks, -np.inf).max(axis=1).astype(np.float32)
    union = np.bitwise_or.reduce(t, axis=1).astype(np.uint64)
    return np.ascontiguousarray(lo), np.ascontiguousarray(hi), np.ascontiguousarray(union)


def _kd_order(features: np.ndarray, rows: np.ndarray) -> list[np.ndarray]:
    """``rows`` split recursively at the median of their widest feature, cut at a multiple of 64
    slots (16 below 64), so every aligned run of 16 and of 64 slots is one subtree."""
    out: list[np.ndarray] = []
    stack = [rows]
    while stack:
        r = stack.pop()
        if r.size <= SMALL_BLOCK:
            out.append(r)
            continue
        x = features[r]
        k = int(np.argmax(x.max(axis=0) - x.min(axis=0)))
        r = r[np.argsort(x[:, k], kind="stable")]
        unit = LARGE_BLOCK if r.size > LARGE_BLOCK else SMALL_BLOCK
        cut = max(unit, (r.size // unit + 1) // 2 * unit)
        if cut >= r.size:
            cut = (r.size - 1) // SMALL_BLOCK * SMALL_BLOCK
        stack.append(r[cut:])   # popped after the first half: the halves stay in order
        stack.append(r[:cut])
    return out


def search_order(features: np.ndarray, frame_tags: np.ndarray) -> np.ndarray:
    """Search-order slots -> database frame (-1 for padding), shape (S,) int32, S a multiple of 64.

    Searchable frames only, grouped by tag mask (each group padded to whole blocks of 64, so a
    block's tag union is one mask and tag tests skip whole groups), each group in k-d order.
    """
    parts = []
    for t in np.unique(frame_tags[frame_tags != 0]):
        rows = np.flatnonzero(frame_tags == t)
        leaves = _kd_order(features, rows)
        # pad each 16-leaf to 16 and each run to whole 64s (a leaf is short only at a subtree's end)
        slots = np.concatenate([np.concatenate([lf, np.full(SMALL_BLOCK - lf.size, -1)]) for lf in leaves])
        pad = (-slots.size) % LARGE_BLOCK
        parts.append(np.concatenate([slots, np.full(pad, -1)]))
    if not parts:
        return np.full(LARGE_BLOCK, -1, np.int32)
    return np.concatenate(parts).astype(np.int32)


def prev_tables(features: np.ndarray, frame_tags: np.ndarray) -> PrevTables:
    """Search tables over normalised ``features (F, D)`` and ``frame_tags (F,) uint64``."""
    feat = np.ascontiguousarray(features, dtype=np.float32)
    tags = np.ascontiguousarray(frame_tags, dtype=np.uint64)
    if feat.ndim != 2 or tags.shape != (feat.shape[0],):
        raise ValueError(f"Expected features (F, D) and frame_tags (F,), got {feat.shape} and {tags.shape}.")
    order = search_order(feat, tags)
    real = order >= 0
    bfeat = np.zeros((order.size, feat.shape[1]), np.float32)
    bfeat[real] = feat[order[real]]
    btags = np.zeros(order.size, np.uint64)
    btags[real] = tags[order[real]]
    d = feat.shape[1]
    per = LARGE_BLOCK // SMALL_BLOCK
    smin, smax, stags = _block_bounds(bfeat, btags, SMALL_BLOCK)
    lmin, lmax, ltags = _block_bounds(bfeat, btags, LARGE_BLOCK)
    c = np.ascontiguousarray
    return PrevTables(feat, tags, c(bfeat.reshape(-1, SMALL_BLOCK, d).transpose(0, 2, 1)), btags, order,
                        c(smin.reshape(-1, per, d).transpose(0, 2, 1)), c(smax.reshape(-1, per, d).transpose(0, 2, 1)),
                        stags, c(lmin.T), c(lmax.T), ltags)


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
def _block_costs(q, block, out):
    """``out[j]`` = squared distance of ``q (D,)`` to frame ``j`` of ``block (D, 16)``, summed in feature order."""
    d, m = block.shape
    for j in range(m):
        out[j] = np.float32(0.0)
    for k in range(d):
        v = q[k]
        for j in range(m):
            e = v - block[k, j]
            out[j] += e * e
    return out


@njit(cache=True)
def _scan_large(tables, q, mask, lb, best, best_i, cur, small_bound, frame_cost):
    """Visit the 16-blocks of 64-block ``lb``; returns the updated (best, best_i)."""
    per = LARGE_BLOCK // SMALL_BLOCK
    _box_bounds(q, tables.small_min[lb], tables.small_max[lb], small_bound)
    for s_j in range(per):
        sb = lb * per + s_j
        if (tables.small_tags[sb] & mask) == 0 or not small_bound[s_j] <= best:
            continue
        _block_costs(q, tables.block_features[sb], frame_cost)
        for j in range(SMALL_BLOCK):
            i = sb * SMALL_BLOCK + j
            if (tables.block_tags[i] & mask) == 0:
                continue
            c = frame_cost[j]
            fr = tables.block_frame[i]
            if c < best or (c == best and best_i != cur and fr < best_i):
                best = c
                best_i = fr
    return best, best_i


@njit(cache=True)
def prev_search_frames(tables, queries, actors, n_actors, current_frame, tag_mask, out_frame, out_cost):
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
    n_large = tables.large_min.shape[1]
    # scratch, per call (not per actor)
    bound = np.empty(n_large, np.float32)
    small_bound = np.empty(LARGE_BLOCK // SMALL_BLOCK, np.float32)
    frame_cost = np.empty(SMALL_BLOCK, np.float32)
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
        _box_bounds(q, tables.large_min, tables.large_max, bound)
        for lb in range(n_large):
            if (tables.large_tags[lb] & mask) == 0:
                bound[lb] = np.inf
        # the most promising blocks first (a low best early prunes the rest), then the others in order
        for _ in range(_FIRST_VISITS):
            lb = np.argmin(bound)
            if not bound[lb] <= best:
                break
            best, best_i = _scan_large(tables, q, mask, lb, best, best_i, cur, small_bound, frame_cost)
            bound[lb] = np.inf
        for lb in range(n_large):
            if bound[lb] <= best:
                best, best_i = _scan_large(tables, q, mask, lb, best, best_i, cur, small_bound, frame_cost)
        out_frame[a] = best_i
        out_cost[a] = best
    return out_frame
