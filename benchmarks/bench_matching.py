"""Motion-matching benchmark (B5) and tracking report.

Speed: search cost per query and per frame for 1,000 / 10,000 actors searching at 10 Hz (a sixth
of them per 60 Hz frame) over databases of 20,000 / 100,000 frames, one core (one numba thread;
the kernel is serial; times are the calling thread's CPU time, ``time.thread_time``, so time the
thread spent waiting for a shared core is not counted; medians over 9 frames; the JSON rows also
carry wall-clock medians, ``wall_ms_per_frame``).

- The acceptance rows (``accad``): a real database, the 16 ACCAD Female1 locomotion takes plus
  retimed copies up to the size (:func:`accad_database`), and queries recorded from
  :class:`MatchingPlayer` (1,000 actors steered by random desired velocities), each searched from
  the frame its actor played (:func:`player_queries`).
- Synthetic stress rows, from the 245 procedural frames: "tiled" (near-identical copies plus
  N(0, 0.1) noise) and "varied" (copies mirrored, time-warped and reordered: see :func:`varied`);
  queries "noisy" (a frame plus N(0, 0.1) in all 27 features: no frame lies near such a point) or
  "player" (only the 12 trajectory features moved, by N(0, 0.3)); see :func:`make_queries`.

The previous kernel (``search_prev.py``: 16/64-frame blocks, scalar 16-frame loops) runs on the
same queries in the same run for the 1,000-actor rows, frames alternating, and must return the
same best costs.

Tracking (``--tracking``): MatchingPlayer on the procedural and ACCAD Female1 databases following
scripted desired paths (straight, 90-degree turn, stop and go, circle); mean position error at the
1 s horizon (the predicted 1 s point vs where the character is 1 s later), mean heading error and
foot skate (horizontal foot speed while the playing frame marks that foot in contact). The player
runs with its default sync (the character adjusted towards the simulation by velocity, no clamps);
``track(..., sync=sync_params(0, 0, 0, 0))`` gives the unsynchronised figures.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_matching.py [--tracking] [--no-speed] [--bvh DIR] [--json]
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

from search_prev import prev_search_frames, prev_tables  # noqa: E402  (benchmarks/ is on sys.path as the script's folder)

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


def _time_rows(tables, prev, q, cur, n, k, sets, label, extra):
    """ms per frame of this kernel and the previous one on the same query sets, rounds alternating."""
    masks = np.full(q.shape[0], ALL_TAGS, np.uint64)
    out_f = np.zeros(q.shape[0], np.int32)
    out_c = np.zeros(q.shape[0], np.float32)
    prev_f, prev_c = out_f.copy(), out_c.copy()
    search_frames(tables, q, sets[0], 1, cur, masks, out_f, out_c)  # compile
    new_t, old_t, new_wall, old_wall = [], [], [], []
    for rows in sets:
        w, t = time.perf_counter(), time.thread_time()
        search_frames(tables, q, rows, k, cur, masks, out_f, out_c)
        new_t.append(time.thread_time() - t)
        new_wall.append(time.perf_counter() - w)
        if prev is not None:
            w, t = time.perf_counter(), time.thread_time()
            prev_search_frames(prev, q, rows, k, cur, masks, prev_f, prev_c)
            old_t.append(time.thread_time() - t)
            old_wall.append(time.perf_counter() - w)
            # same best cost (summation orders differ: float32 rounding only)
            r = rows[:k]
            assert np.allclose(out_c[r], prev_c[r], rtol=1e-5, atol=1e-6), label
    new_ms = float(np.median(new_t)) * 1e3
    row = {**extra, "actors": n, "queries_per_frame": k, "ms_per_frame": new_ms, "us_per_query": new_ms * 1e3 / k,
           "wall_ms_per_frame": float(np.median(new_wall)) * 1e3}
    txt = ""
    if old_t:
        row["prev_ms_per_frame"] = float(np.median(old_t)) * 1e3
        row["prev_wall_ms_per_frame"] = float(np.median(old_wall)) * 1e3
        row["speedup"] = float(np.median(np.array(old_t) / np.array(new_t)))
        txt = f"   prev {row['prev_ms_per_frame']:8.3f} ms/frame  x{row['speedup']:.2f}"
    print(f"{label}  {n:>6,} actors  {k:>5} queries/frame  {new_ms:8.3f} ms/frame  {new_ms * 1e3 / k:8.2f} us/query{txt}",
          flush=True)
    return row


def bench_search(db, sizes=(20_000, 100_000), actors=(1_000, 10_000), repeats=9, kinds=("tiled", "varied"),
                 prev_max_actors=1_000, models=("noisy", "player")):
    """ms per frame of this kernel and the previous one (``search_prev``) on the same queries."""
    rows_out = []
    for kind, model in [(k, m) for k in kinds for m in models]:
        for f in sizes:
            rng = np.random.default_rng(0)
            feat, tags = (tiled if kind == "tiled" else varied)(db, f, rng)
            t0 = time.perf_counter()
            tables = search_tables(feat, tags)
            build_s = time.perf_counter() - t0
            prev = prev_tables(feat, tags) if prev_max_actors else None
            ok = np.flatnonzero(tags)
            for n in actors:
                k = n * SEARCH_HZ // FPS
                cur = rng.choice(ok, n).astype(np.int32)
                q = make_queries(feat, cur, model, rng)
                sets = [rng.choice(n, k, replace=False) for _ in range(repeats)]
                label = f"{kind:6s} db {model:6s} queries {f:>7,} frames"
                rows_out.append(_time_rows(tables, prev if n <= prev_max_actors else None, q, cur, n, k, sets, label,
                                           {"db": kind, "queries": model, "frames": f, "layout_build_s": build_s}))
    return rows_out


# -- the real corpus: ACCAD Female1 locomotion, queries recorded from MatchingPlayer --------------
def accad_files(folder):
    return [f for f in sorted(Path(folder).glob("accad_Female1_*.bvh")) if "CartWheel" not in f.name]


def accad_database(files, n_frames, rng):
    """A real database of at least ``n_frames`` frames: the 16 ACCAD Female1 locomotion takes (2,576
    frames at 30 fps), then copies of them each played U(0.8, 1.25) times as fast (their frame
    time scaled: every feature is computed again from the retimed motion), as a take library of one
    performer holds many takes of the same moves at other speeds."""
    from dataclasses import replace

    from loci_ecs.io import load_bvh

    mocap = [load_bvh(f) for f in files]
    clips, total, copy = {}, 0, 0
    while total < n_frames:
        for f, m in zip(files, mocap):
            s = 1.0 if copy == 0 else rng.uniform(0.8, 1.25)
            clips[f"{f.stem}_{copy}"] = replace(m.clip, frame_time=m.clip.frame_time / s)
            total += m.clip.n_frames
        copy += 1
    return build_database(clips, mocap[0].skeleton, scheduler="serial")


def player_queries(db, n_actors, frames, rng, units=100.0, warm_s=3.0):
    """Query batches as MatchingPlayer makes them: ``n_actors`` actors on ``db`` steered by random
    desired velocities (0 to 4 m/s, a new one every U(1, 3) s per actor, facing along it), their
    searches recorded for ``frames`` frames after ``warm_s`` s. Returns (queries (Q, D), current
    frames (Q,)), one row per search, in the order made."""
    from loci_ecs.matching import player as player_mod

    p = MatchingPlayer(db, n_actors, start_frame=rng.choice(np.flatnonzero(db.searchable), n_actors))
    got_q, got_f = [], []
    real = player_mod.search_frames

    def recording(tables, queries, rows, k, current, masks, out_f, out_c):
        if recording.on:
            got_q.append(queries[rows[:k]].copy())
            got_f.append(current[rows[:k]].copy())
        return real(tables, queries, rows, k, current, masks, out_f, out_c)

    recording.on = False
    player_mod.search_frames = recording
    try:
        change = rng.uniform(0.0, 1.0, n_actors)
        for i in range(int(warm_s * FPS) + frames):
            recording.on = i >= int(warm_s * FPS)
            change -= 1.0 / FPS
            new = np.flatnonzero(change <= 0.0)
            if new.size:
                speed = rng.uniform(0.0, 4.0, new.size) * units
                yaw = rng.uniform(-np.pi, np.pi, new.size)
                p.desired_velocity[new] = np.stack([speed * np.sin(yaw), speed * np.cos(yaw)], 1)
                p.desired_yaw[new] = yaw
                change[new] = rng.uniform(1.0, 3.0, new.size)
            p.step(1.0 / FPS)
    finally:
        player_mod.search_frames = real
    return np.ascontiguousarray(np.concatenate(got_q)), np.concatenate(got_f).astype(np.int32)


def bench_real(files, sizes=(20_000, 100_000), actors=(1_000, 10_000), repeats=9, prev_max_actors=1_000,
               record_actors=1_000, record_frames=60):
    """The acceptance rows: a real ACCAD database, queries recorded from MatchingPlayer (1,000 actors,
    ``record_frames`` frames); each timed frame searches ``actors / 6`` of the recorded queries
    (drawn without replacement), from the frame the actor played when it made the query."""
    rows_out = []
    for f in sizes:
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        db = accad_database(files, f, rng)
        print(f"accad database: {db} ({time.perf_counter() - t0:.1f} s to build)", flush=True)
        q, cur = player_queries(db, record_actors, record_frames, rng)
        prev = prev_tables(db.features, db.frame_tags) if prev_max_actors else None
        for n in actors:
            k = n * SEARCH_HZ // FPS
            sets = [rng.choice(q.shape[0], k, replace=False) for _ in range(repeats)]
            label = f"accad  db recorded queries {db.n_frames:>7,} frames"
            rows_out.append(_time_rows(db.search, prev if n <= prev_max_actors else None, q, cur, n, k, sets, label,
                                       {"db": "accad", "queries": "recorded", "frames": db.n_frames,
                                        "recorded_queries": int(q.shape[0])}))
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
    folder = Path(args.bvh) if args.bvh else Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bvh"
    if not args.no_speed:
        files = accad_files(folder)
        if files:
            out["search_accad"] = bench_real(files)
        else:
            print(f"no accad_Female1_*.bvh in {folder}: the real-corpus rows are skipped", flush=True)
        out["search"] = bench_search(db)
    if args.tracking:
        out["tracking_procedural"] = track(db, s, 1.0, "procedural")
        files = accad_files(folder)
        if files:
            from loci_ecs.io import load_bvh

            sk = load_bvh(files[0]).skeleton
            adb = build_database(files)
            out["tracking_accad"] = track(adb, sk, 100.0, "accad")  # ACCAD files are in centimetres
    if args.json:
        print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
