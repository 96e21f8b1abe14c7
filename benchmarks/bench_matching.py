"""Motion-matching benchmark (B5) and tracking report.

Speed: search cost per query and per frame for 1,000 / 10,000 actors searching at 10 Hz (a sixth
of them per 60 Hz frame) over databases of 10,000 / 20,000 / 100,000 frames built from the 245
procedural frames two ways: "tiled" (near-identical copies plus noise, the old benchmark) and
"varied" (copies mirrored, time-warped and reordered: see :func:`varied`). Queries are a random
frame's features plus N(0, 0.1) noise in every normalised feature, searched from that frame (as a
playing actor does). The previous kernel (``v1``: blocks of consecutive frames, visited in index
order) runs on the same queries in the same run for the 1,000-actor rows. One numba thread (the
kernel is serial). Medians over repeats.

Tracking (``--tracking``): MatchingPlayer on the procedural and ACCAD Female1 databases following
scripted desired paths (straight, 90-degree turn, stop and go, circle); mean position error at the
1 s horizon (the predicted 1 s point vs where the character is 1 s later), mean heading error and
foot skate (horizontal foot speed while the playing frame marks that foot in contact). The player
runs with its default sync (the character adjusted towards the simulation by velocity, no clamps);
``track(..., sync=sync_params(0, 0, 0, 0))`` gives the unsynchronised figures.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_matching.py [--tracking] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from loci_ecs.fk import local_to_model  # noqa: E402
from loci_ecs.matching import (ALL_TAGS, MatchingPlayer, build_database, predict_trajectory,  # noqa: E402
                               search_frames, search_tables)
from loci_ecs.matching.database import LARGE_BLOCK, SMALL_BLOCK, _block_bounds  # noqa: E402
from loci_ecs.matching.features import foot_bones  # noqa: E402
from loci_ecs.matching.search import _box_cost  # noqa: E402
from loci_ecs.procedural import humanoid, locomotion_clips  # noqa: E402

FPS = 60
SEARCH_HZ = 10


# -- benchmark databases ---------------------------------------------------------------------
# raw feature columns (see loci_ecs.matching.features): x of the trajectory points, sin of the
# facing changes, x of both feet's positions and velocities and of the hip velocity flip sign in
# a mirror, and the feet swap sides
_MIRROR_NEG = [0, 2, 4, 6, 8, 10, 12, 15, 18, 21, 24]


def mirrored(raw):
    out = raw.copy()
    out[:, _MIRROR_NEG] *= -1.0
    out[:, 12:15], out[:, 15:18] = out[:, 15:18].copy(), out[:, 12:15].copy()
    out[:, 18:21], out[:, 21:24] = out[:, 21:24].copy(), out[:, 18:21].copy()
    return out


def time_warped(raw, s):
    """The clip played ``s`` times as fast: trajectory offsets, facing changes and velocities scale by s."""
    out = raw.copy()
    out[:, 0:6] *= s
    out[:, 18:27] *= s
    for h in range(3):
        ang = np.arctan2(raw[:, 6 + 2 * h], raw[:, 7 + 2 * h]) * s
        out[:, 6 + 2 * h], out[:, 7 + 2 * h] = np.sin(ang), np.cos(ang)
    return out


def tiled(db, n_frames, rng):
    """The old benchmark database: near-identical copies of the features plus N(0, 0.1) noise."""
    copies = int(np.ceil(n_frames / db.n_frames))
    feat = np.concatenate([db.features + rng.normal(0, 0.1, db.features.shape).astype(np.float32)
                           for _ in range(copies)])[:n_frames]
    tags = np.tile(db.frame_tags, copies)[:n_frames]
    return feat, tags


def varied(db, n_frames, rng):
    """Copies that differ as a real take library does: the clips in a new random order each copy,
    each clip mirrored (p = 0.5) and time-warped by U(0.8, 1.25), in raw feature space, normalised
    with the database's own mean and scale, plus N(0, 0.02) noise."""
    feats, tags, total = [], [], 0
    while total < n_frames:
        for c in rng.permutation(len(db.clip_names)):
            sl = slice(int(db.clip_offset[c]), int(db.clip_offset[c] + db.clip_n_frames[c]))
            raw = db.raw_features[sl]
            if rng.random() < 0.5:
                raw = mirrored(raw)
            feats.append(time_warped(raw, rng.uniform(0.8, 1.25)))
            tags.append(db.frame_tags[sl])
            total += raw.shape[0]
    raw = np.concatenate(feats)[:n_frames]
    feat = ((raw - db.mean) / db.scale).astype(np.float32) + rng.normal(0, 0.02, raw.shape).astype(np.float32)
    return np.ascontiguousarray(feat), np.ascontiguousarray(np.concatenate(tags)[:n_frames])


# -- the previous kernel (consecutive-frame blocks, index order), kept for before/after rows ----
@njit(cache=True)
def search_frames_v1(feat, ftags, small_min, small_max, small_tags, large_min, large_max, large_tags, queries,
                     actors, n_actors, current_frame, tag_mask, out_frame, out_cost):
    f, d = feat.shape
    for a_i in range(n_actors):
        a = actors[a_i]
        q = queries[a]
        mask = tag_mask[a]
        best = np.float32(np.inf)
        best_i = -1
        cur = current_frame[a]
        if cur >= 0 and (ftags[cur] & mask) != 0:
            c = np.float32(0.0)
            for k in range(d):
                e = q[k] - feat[cur, k]
                c += e * e
            best = c
            best_i = cur
        for lb in range(large_min.shape[0]):
            if (large_tags[lb] & mask) == 0 or _box_cost(q, large_min[lb], large_max[lb], d) >= best:
                continue
            for sb in range(lb * 4, min(lb * 4 + 4, small_min.shape[0])):
                if (small_tags[sb] & mask) == 0 or _box_cost(q, small_min[sb], small_max[sb], d) >= best:
                    continue
                for i in range(sb * 16, min(sb * 16 + 16, f)):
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


def v1_tables(feat, tags):
    return (feat, tags, *_block_bounds(feat, tags, SMALL_BLOCK), *_block_bounds(feat, tags, LARGE_BLOCK))


def _median_ms(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)) * 1e3


def make_queries(feat, cur, model, rng):
    """Query rows for actors playing frames ``cur``.

    "noisy": the frame's features plus N(0, 0.1) in all 27 normalised features (the old benchmark's
    queries; a stress case: no frame lies near such a point). "player": as MatchingPlayer builds
    them, the pose part (feet, hip) is the playing frame's own and only the 12 trajectory features
    differ, by N(0, 0.3) (a desired trajectory that differs from the one the frame plays).
    """
    q = feat[cur].copy()
    if model == "noisy":
        q += rng.normal(0, 0.1, q.shape).astype(np.float32)
    else:
        q[:, :12] += rng.normal(0, 0.3, (q.shape[0], 12)).astype(np.float32)
    return np.ascontiguousarray(q)


def bench_search(db, sizes=(10_000, 20_000, 100_000), actors=(1_000, 10_000), repeats=9, kinds=("tiled", "varied"),
                 old_max_actors=1_000, models=("noisy", "player")):
    """ms per frame of the previous kernel (v1) and the current one on the same queries."""
    rows_out = []
    for kind, model in [(k, m) for k in kinds for m in models]:
        for f in sizes:
            rng = np.random.default_rng(0)
            feat, tags = (tiled if kind == "tiled" else varied)(db, f, rng)
            t0 = time.perf_counter()
            tables = search_tables(feat, tags)
            build_s = time.perf_counter() - t0
            old = v1_tables(feat, tags)
            ok = np.flatnonzero(tags)
            for n in actors:
                k = n * SEARCH_HZ // FPS
                cur = rng.choice(ok, n).astype(np.int32)
                q = make_queries(feat, cur, model, rng)
                masks = np.full(n, ALL_TAGS, np.uint64)
                out_f = np.zeros(n, np.int32)
                out_c = np.zeros(n, np.float32)
                sets = [rng.choice(n, k, replace=False) for _ in range(repeats)]
                it = iter(sets * 2)
                search_frames(tables, q, sets[0], 1, cur, masks, out_f, out_c)  # compile
                new_ms = _median_ms(lambda: search_frames(tables, q, next(it), k, cur, masks, out_f, out_c), repeats)
                row = {"db": kind, "queries": model, "frames": f, "actors": n, "queries_per_frame": k, "ms_per_frame": new_ms,
                       "us_per_query": new_ms * 1e3 / k, "layout_build_s": build_s}
                if n <= old_max_actors:
                    it = iter(sets * 2)
                    search_frames_v1(*old, q, sets[0], 1, cur, masks, out_f, out_c)
                    row["v1_ms_per_frame"] = _median_ms(
                        lambda: search_frames_v1(*old, q, next(it), k, cur, masks, out_f, out_c), repeats)
                rows_out.append(row)
                v1 = f"   v1 {row['v1_ms_per_frame']:8.3f} ms/frame" if "v1_ms_per_frame" in row else ""
                print(f"{kind:6s} db {model:6s} queries {f:>7,} frames  {n:>6,} actors  {k:>5} queries/frame  {new_ms:8.3f} ms/frame  "
                      f"{new_ms * 1e3 / k:8.2f} us/query{v1}", flush=True)
    return rows_out


def paths(seconds=10.0, speed=1.4):
    t = np.arange(int(seconds * FPS)) / FPS
    out = {}
    out["straight"] = (np.stack([np.zeros_like(t), np.full_like(t, speed)], 1), np.zeros_like(t))
    yaw = np.where(t < 3.0, 0.0, np.pi / 2)
    out["turn90"] = (speed * np.stack([np.sin(yaw), np.cos(yaw)], 1), yaw)
    go = ((t < 3.0) | (t >= 5.0)).astype(float)
    out["stop_and_go"] = (np.stack([np.zeros_like(t), speed * go], 1), np.zeros_like(t))
    w = speed / 3.0
    yaw = w * t
    out["circle"] = (speed * np.stack([np.sin(yaw), np.cos(yaw)], 1), yaw)
    return out


def track(db, skeleton, units, label, sync=None):
    feet = foot_bones(skeleton)
    res = {}
    for name, (vel, yaw) in paths().items():
        p = MatchingPlayer(db, 1) if sync is None else MatchingPlayer(db, 1, sync=sync)
        n = vel.shape[0]
        pred = np.zeros((n, 2))
        root = np.zeros((n, 2))
        head_err = []
        skate = []
        prev_feet = None
        tmp_p, tmp_y = np.zeros((1, 1, 2)), np.zeros((1, 1))
        for i in range(n):
            p.desired_velocity[0] = vel[i] * units
            p.desired_yaw[0] = yaw[i]
            p.step(1 / FPS)
            predict_trajectory(p.trajectory, p.desired_velocity, p.desired_yaw, p.position_halflife,
                               p.rotation_halflife, np.array([1.0]), tmp_p, tmp_y)
            pred[i] = tmp_p[0, 0]
            root[i] = p.state.root_xz[0]
            if i >= FPS:
                head_err.append(abs((p.state.root_yaw[0] - yaw[i] + np.pi) % (2 * np.pi) - np.pi))
            hip = np.array([[0.0, float(p.root_height[0]), 0.0]])
            _, mp = local_to_model(skeleton, p.local_rotations[:1].astype(np.float64), None, hip)
            ry = p.state.root_yaw[0]
            c, s = np.cos(ry), np.sin(ry)
            fx = mp[0, list(feet), 0]
            fz = mp[0, list(feet), 2]
            world = np.stack([fx * c + fz * s + root[i, 0], -fx * s + fz * c + root[i, 1]], 1)
            contact = db.contacts[p.frame[0]]
            if prev_feet is not None:
                v = np.linalg.norm(world - prev_feet, axis=1) * FPS / units
                skate += list(v[contact])
            prev_feet = world
        err = np.linalg.norm(pred[:-FPS] - root[FPS:], axis=1) / units
        res[name] = {"pos_err_1s_m": float(err.mean()), "heading_err_deg": float(np.degrees(np.mean(head_err))),
                     "skate_m_per_s": float(np.mean(skate)) if skate else float("nan")}
        r = res[name]
        print(f"{label:10s} {name:12s} 1 s position error {r['pos_err_1s_m']:.3f} m   heading error "
              f"{r['heading_err_deg']:5.1f} deg   foot skate in contact {r['skate_m_per_s']:.3f} m/s", flush=True)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracking", action="store_true", help="also run the tracking report")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--bvh", default=None, help="folder with accad_Female1_*.bvh (default ../shared/data/bvh)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    s = humanoid()
    db = build_database(locomotion_clips(s), s, scheduler="serial")
    out = {}
    if not args.no_speed:
        out["search"] = bench_search(db)
    if args.tracking:
        out["tracking_procedural"] = track(db, s, 1.0, "procedural")
        folder = Path(args.bvh) if args.bvh else Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bvh"
        files = [f for f in sorted(folder.glob("accad_Female1_*.bvh")) if "CartWheel" not in f.name]
        if files:
            from loci_ecs.io import load_bvh

            sk = load_bvh(files[0]).skeleton
            adb = build_database(files)
            out["tracking_accad"] = track(adb, sk, 100.0, "accad")  # ACCAD files are in centimetres
    if args.json:
        print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
