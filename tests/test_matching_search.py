"""The batched search kernel against a plain numpy brute force, and the switch rule."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.matching import (ALL_TAGS, brute_force_search, build_database, search_frames, search_tables,
                               switch_needed)
from loci_ecs.matching.database import BLOCK
from loci_ecs.procedural import humanoid, locomotion_clips


@pytest.fixture(scope="module")
def db():
    s = humanoid()
    return build_database(locomotion_clips(s), s, scheduler="serial",
                          tags={"idle": "idle", "walk": "locomotion", "run": "locomotion",
                                "turn_left": [("locomotion", 0, 20), ("turn", 10, 33)], "turn_right": "turn"})


def _tiled(db, copies, rng):
    feat = np.concatenate([db.features + rng.normal(0, 0.05, db.features.shape).astype(np.float32)
                           for _ in range(copies)])
    tags = np.tile(db.frame_tags, copies)
    return search_tables(feat, tags)


def _run(tables, queries, masks, current):
    n = queries.shape[0]
    rows = np.arange(n, dtype=np.int64)
    frame = np.full(n, -7, np.int32)
    cost = np.zeros(n, np.float32)
    search_frames(tables, queries, rows, n, current.astype(np.int32), masks, frame, cost)
    return frame, cost


def _check_same(tables, queries, masks, frame, cost):
    ref_frame, ref_cost = brute_force_search(tables, queries, masks)
    ok = np.isfinite(ref_cost)
    assert np.array_equal(frame[~ok], ref_frame[~ok])
    np.testing.assert_allclose(cost[ok], ref_cost[ok], rtol=2e-5, atol=2e-5)
    # same index unless tied: where they differ, the kernel's frame must cost the same
    feat = tables.features.astype(np.float64)
    diff = ok & (frame != ref_frame)
    for a in np.flatnonzero(diff):
        c = float(((queries[a].astype(np.float64) - feat[frame[a]]) ** 2).sum())
        assert abs(c - ref_cost[a]) <= 2e-5 * max(1.0, ref_cost[a])
    return int(diff.sum())


@pytest.mark.parametrize("copies", [1, 9])
def test_search_matches_brute_force_on_random_queries(db, copies):
    rng = np.random.default_rng(copies)
    tables = _tiled(db, copies, rng) if copies > 1 else db.search
    f, d = tables.features.shape
    n = 300
    near = tables.features[rng.integers(0, f, n)] + rng.normal(0, 0.3, (n, d)).astype(np.float32)
    far = rng.normal(0, 2.0, (n, d)).astype(np.float32)
    queries = np.ascontiguousarray(np.concatenate([near, far]))
    masks = rng.choice(np.array([ALL_TAGS, db.tag_mask("idle"), db.tag_mask("turn"), db.tag_mask("locomotion", "idle")],
                                dtype=np.uint64), 2 * n)
    current = rng.integers(-1, f, 2 * n)
    frame, cost = _run(tables, queries, masks, current)
    _check_same(tables, queries, masks, frame, cost)
    # the tag restriction holds
    assert np.all((tables.frame_tags[frame] & masks) != 0)


def test_search_exact_with_ties_and_current_frame(db):
    tables = db.search
    f = tables.features.shape[0]
    searchable = np.flatnonzero(tables.frame_tags)
    cur = searchable[[3, 50, 100]]
    queries = np.ascontiguousarray(tables.features[cur])   # a query equal to its own frame: cost 0
    masks = np.full(3, ALL_TAGS, np.uint64)
    frame, cost = _run(tables, queries, masks, cur)
    assert np.array_equal(frame, cur) and np.all(cost == 0)
    # not searchable current frame (a loop's seam) is not returned as such
    seam = np.flatnonzero(tables.frame_tags == 0)
    assert seam.size and np.all(seam < f)
    q = np.ascontiguousarray(tables.features[seam])
    frame2, _ = _run(tables, q, np.full(seam.size, ALL_TAGS, np.uint64), seam)
    assert np.all(tables.frame_tags[frame2] != 0)


def test_search_only_listed_actors_and_no_match():
    rng = np.random.default_rng(3)
    feat = rng.normal(size=(3 * BLOCK + 5, 4)).astype(np.float32)
    tags = np.where(rng.random(feat.shape[0]) < 0.5, 1, 2).astype(np.uint64)
    tables = search_tables(feat, tags)
    q = rng.normal(size=(5, 4)).astype(np.float32)
    masks = np.array([1, 2, 4, 1, 3], np.uint64)
    frame = np.full(5, -9, np.int32)
    cost = np.zeros(5, np.float32)
    rows = np.array([2, 0, 4, 1, 3])
    search_frames(tables, q, rows, 3, np.full(5, -1, np.int32), masks, frame, cost)
    assert frame[1] == -9 and frame[3] == -9              # not listed: untouched
    assert frame[2] == -1 and np.isinf(cost[2])           # mask 4 matches no frame
    ref, _ = brute_force_search(tables, q, masks)
    assert frame[0] == ref[0] and frame[4] == ref[4]


def test_pruning_negative_control():
    """A deliberately wrong bound (boxes shrunk to a point) must change results: the check can fail."""
    rng = np.random.default_rng(5)
    feat = rng.normal(size=(2000, 6)).astype(np.float32)
    tables = search_tables(feat, np.ones(2000, np.uint64))
    bad = tables._replace(block_min=tables.block_max.copy())
    q = rng.normal(size=(200, 6)).astype(np.float32)
    masks = np.ones(200, np.uint64)
    frame, cost = _run(bad, q, masks, np.full(200, -1))
    ref_frame, ref_cost = brute_force_search(tables, q, masks)
    assert np.any(cost > ref_cost + 1e-4)


def test_switch_rule(db):
    pb = db.playback
    walk = db.clip_frames("walk")
    run = db.clip_frames("run")
    period = walk.stop - walk.start - 1
    cur = np.array([walk.start + 5, walk.start + 5, walk.start + 5, walk.start + 5, walk.start, walk.start, run.start,
                    walk.start + 2], np.int32)
    best = np.array([walk.start + 5, walk.start + 6, walk.start + 4, walk.start + 8, walk.start + period - 1,
                     run.start, run.start + 10, -1], np.int32)
    out = np.zeros(8, bool)
    rows = np.arange(8)
    switch_needed(pb, cur, best, rows, 8, out)
    assert out.tolist() == [False, False, False, True, False, True, True, False]


def test_search_order_covers_each_searchable_frame_once(db):
    rng = np.random.default_rng(11)
    tables = _tiled(db, 5, rng)
    order = tables.block_frame
    real = order[order >= 0]
    assert order.size % BLOCK == 0
    assert np.array_equal(np.sort(real), np.flatnonzero(tables.frame_tags))   # every searchable frame, once
    # slots carry their frame's features (rows in feature_order, a permutation) and tags; padding carries tag 0
    assert np.array_equal(np.sort(tables.feature_order), np.arange(tables.features.shape[1]))
    slots = tables.block_features.transpose(0, 2, 1).reshape(order.size, -1)
    assert np.array_equal(slots[order >= 0], tables.features[real][:, tables.feature_order])
    assert np.all(tables.block_tags[order < 0] == 0)
    assert np.array_equal(tables.block_tags[order >= 0], tables.frame_tags[real])
    # a block holds one tag mask (groups are padded to whole blocks)
    t = tables.block_tags.reshape(-1, BLOCK)
    assert np.all([np.unique(r[r != 0]).size <= 1 for r in t])


@pytest.mark.parametrize("chunk, batch", [(1, 128), (6, 1), (6, 7), (27, 128)])
def test_partial_sum_exit_and_batches_exact(db, chunk, batch):
    """The block scan leaves a block after any number of rows once no partial sum can reach the
    best; every chunk size (1: after each row, 27: only after the full cost) and every batch size
    (queries sharing one pass over the blocks; 7 leaves a short last batch) gives the brute force."""
    from loci_ecs.matching.search import _search

    rng = np.random.default_rng(20 + chunk + batch)
    tables = _tiled(db, 12, rng)   # ~2,900 frames, 5 tag groups, ~30 blocks
    f, d = tables.features.shape
    n = 400
    queries = np.ascontiguousarray(tables.features[rng.integers(0, f, n)] + rng.normal(0, 0.2, (n, d)).astype(np.float32))
    masks = rng.choice(np.array([ALL_TAGS, db.tag_mask("locomotion"), db.tag_mask("turn", "idle")], np.uint64), n)
    current = rng.integers(-1, f, n).astype(np.int32)
    frame = np.full(n, -7, np.int32)
    cost = np.zeros(n, np.float32)
    rows = rng.permutation(n)   # any order of the listed actors
    _search(tables, queries, rows, n, current, masks, frame, cost, chunk, batch)
    _check_same(tables, queries, masks, frame, cost)


def test_feature_order_negative_control():
    """Bounds and blocks must use the same row order: boxes kept in the features' own order while
    the blocks are permuted give wrong results (the exactness check can fail)."""
    rng = np.random.default_rng(8)
    scale = np.linspace(0.2, 3.0, 6).astype(np.float32)   # distinct variances: a nontrivial feature_order
    feat = (rng.normal(size=(3000, 6)) * scale).astype(np.float32)
    tables = search_tables(feat, np.ones(3000, np.uint64))
    assert not np.array_equal(tables.feature_order, np.arange(6))
    inv = np.argsort(tables.feature_order)
    bad = tables._replace(block_min=np.ascontiguousarray(tables.block_min[inv]),
                          block_max=np.ascontiguousarray(tables.block_max[inv]))
    q = (rng.normal(size=(300, 6)) * scale).astype(np.float32)
    masks = np.ones(300, np.uint64)
    _, cost = _run(bad, q, masks, np.full(300, -1))
    _, ref_cost = brute_force_search(tables, q, masks)
    assert np.any(cost > ref_cost + 1e-4)
    _, good = _run(tables, q, masks, np.full(300, -1))
    np.testing.assert_allclose(good, ref_cost, rtol=2e-5, atol=2e-5)


def test_search_exact_on_real_player_queries(bvh_dir):
    """ACCAD Female1 locomotion (real mocap): the queries MatchingPlayer builds while steered by
    random desired velocities, searched from the frames the actors play, against the brute force."""
    from loci_ecs.matching import MatchingPlayer

    files = [f for f in sorted(bvh_dir.glob("accad_Female1_*.bvh")) if "CartWheel" not in f.name]
    if not files:
        pytest.skip("no accad_Female1_*.bvh")
    real = build_database(files, scheduler="serial")
    rng = np.random.default_rng(4)
    n = 64
    p = MatchingPlayer(real, n, start_frame=rng.choice(np.flatnonzero(real.searchable), n))
    checked = 0
    for step in range(90):
        if step % 30 == 0:
            speed = rng.uniform(0.0, 400.0, n)   # cm/s
            yaw = rng.uniform(-np.pi, np.pi, n)
            p.desired_velocity[:] = np.stack([speed * np.sin(yaw), speed * np.cos(yaw)], 1)
            p.desired_yaw[:] = yaw
        p.step(1 / 60)
        if step % 10 == 9:   # every actor has searched by now: p.queries holds player-made rows
            frame, cost = _run(real.search, p.queries, p.tag_mask, p.frame)
            _check_same(real.search, p.queries, p.tag_mask, frame, cost)
            checked += n
    assert checked == 9 * n
