"""Motion-matching benchmark (B5) and tracking report.

Speed: search cost per query and per frame for 1,000 / 10,000 actors searching at 10 Hz (a sixth
of them per 60 Hz frame) over databases of 20,000 / 100,000 frames, the procedural database tiled
with jitter. Queries are a random frame's features plus noise, searched from that frame (as a
playing actor does). One numba thread (the kernel is serial). Medians over repeats.

Tracking (``--tracking``): MatchingPlayer on the procedural and ACCAD Female1 databases following
scripted desired paths (straight, 90-degree turn, stop and go, circle); mean position error at the
1 s horizon (the predicted 1 s point vs where the character is 1 s later), mean heading error and
foot skate (horizontal foot speed while the playing frame marks that foot in contact).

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

from loci_ecs.fk import local_to_model  # noqa: E402
from loci_ecs.matching import (ALL_TAGS, MatchingPlayer, build_database, predict_trajectory,  # noqa: E402
                               search_frames, search_tables)
from loci_ecs.matching.features import foot_bones  # noqa: E402
from loci_ecs.procedural import humanoid, locomotion_clips  # noqa: E402

FPS = 60
SEARCH_HZ = 10


def tiled(db, n_frames, rng):
    copies = int(np.ceil(n_frames / db.n_frames))
    feat = np.concatenate([db.features + rng.normal(0, 0.1, db.features.shape).astype(np.float32)
                           for _ in range(copies)])[:n_frames]
    tags = np.tile(db.frame_tags, copies)[:n_frames]
    return search_tables(feat, tags)


def bench_search(db, sizes=(20_000, 100_000), actors=(1_000, 10_000), repeats=7):
    rng = np.random.default_rng(0)
    rows_out = []
    for f in sizes:
        tables = tiled(db, f, rng)
        ok = np.flatnonzero(tables.frame_tags)
        for n in actors:
            k = n * SEARCH_HZ // FPS
            cur = rng.choice(ok, n).astype(np.int32)
            q = np.ascontiguousarray(tables.features[cur] + rng.normal(0, 0.1, (n, tables.features.shape[1]))
                                     .astype(np.float32))
            masks = np.full(n, ALL_TAGS, np.uint64)
            out_f = np.zeros(n, np.int32)
            out_c = np.zeros(n, np.float32)
            search_frames(tables, q, np.arange(k), k, cur, masks, out_f, out_c)  # compile
            times = []
            for r in range(repeats):
                rows = rng.choice(n, k, replace=False)
                t = time.perf_counter()
                search_frames(tables, q, rows, k, cur, masks, out_f, out_c)
                times.append(time.perf_counter() - t)
            ms = float(np.median(times)) * 1e3
            rows_out.append({"frames": f, "actors": n, "queries_per_frame": k, "ms_per_frame": ms,
                             "us_per_query": ms * 1e3 / k})
            print(f"db {f:>7,} frames  {n:>6,} actors  {k:>5} queries/frame  {ms:8.3f} ms/frame  "
                  f"{ms * 1e3 / k:8.2f} us/query", flush=True)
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


def track(db, skeleton, units, label):
    feet = foot_bones(skeleton)
    res = {}
    for name, (vel, yaw) in paths().items():
        p = MatchingPlayer(db, 1)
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
