"""``loci-ecs bench``: the B1 crowd-frame benchmark through the real Simulation.

B1 (../shared/BENCHMARKS.md): a 31-joint humanoid, two looping 120-frame 30 fps clips, every actor
at its own phase in each, a 2-way blend with a per-actor weight, root-motion integration,
anim-event detection and local-to-model; dt = 1/60 with playheads advancing inside the timed
region. All pipeline stages run (``sim.step``), so the figure is the whole frame; each stage is
also timed on its own (``stages_ms``, by pipeline slot name).

Reports, per N: median ms/frame, ns per joint (ms / (N * 31)), actors that fit in 16.7 ms, bytes of
per-actor state; for 1 thread and for all cores (numba threads).

The steering row, measured beside B1 in the same run (``--no-steering`` skips it): the crowd
demo's tree (idle/walk/run blend space plus turn clips) on N actors wandering at 0.25 actors/m^2
with :func:`loci_ecs.systems.steering.attach_steering`; it reports the whole frame and, timed
apart, the steering system alone (gather + preferred velocities + neighbours + ORCA + scatter).

The motion-matching row (``--mm``): search cost per query and per frame for 1,000 and 10,000
actors searching at 10 Hz (a sixth of them per 60 Hz frame) over databases of 20,000 and 100,000
frames, one core (:func:`measure_matching`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

__all__ = ["b1_clips", "build_b1", "measure", "build_steered", "measure_steering", "matching_database",
           "measure_matching", "add_arguments", "run"]

FRAME_BUDGET_MS = 1000.0 / 60.0
MM_FRAMES = (20_000, 100_000)   # database sizes of the motion-matching row
MM_ACTORS = (1_000, 10_000)     # actors searching at 10 Hz


B1_FRAMES = 120          # frames per clip (121 samples, both seam frames)
B1_DURATION = 4.0        # seconds per clip (BENCHMARKS.md: 120 frames at 30 fps)


def b1_clips(skeleton, six_channel: bool = False) -> dict:
    """The two B1 clips: the procedural walk and run, each ONE cycle sampled at 121 frames and
    *stretched* in time to 4 s (``frame_time = 4 / 120``; markers moved with it), so they are
    120-frame 30 fps loops as B1 states. The stretch slows the gait (walk 1.1 s -> 4 s per cycle,
    run 0.7 s -> 4 s) and its root motion by the same factor; the per-frame work is unchanged.

    ``six_channel``: every non-root bone also gets a translation track (its rest offset scaled
    by ``1 + 0.03 sin(2 pi k / 120 + b)`` at frame k, periodic so the loop seam is exact), so
    the library packs 30 translated bones and the blend and local-to-model run their
    translation paths (a 6-channel skeleton, as 6-channel BVH files give).
    """
    from dataclasses import replace

    from loci_ecs.procedural import make_cycle

    ft = B1_DURATION / B1_FRAMES
    rest = np.asarray(skeleton.rest_offsets, dtype=np.float64)
    out = {}
    for kind in ("walk", "run"):
        c = make_cycle(kind, skeleton, frame_rate=30.0, n_frames=B1_FRAMES + 1)
        scale = ft / c.frame_time
        c.frame_time = ft
        c.markers = [replace(m, time=min(m.time * scale, B1_DURATION)) for m in c.markers]
        if six_channel:
            k = np.arange(c.n_frames, dtype=np.float64)[:, None, None]
            b = np.arange(skeleton.n_bones, dtype=np.float64)[None, :, None]
            c.translations = rest[None] * (1.0 + 0.03 * np.sin(2.0 * np.pi * k / B1_FRAMES + b))
        out[kind] = c
    return out


def build_b1(n_actors: int, seed: int = 0, six_channel: bool = False, sync: bool = False,
             adaptive_threads: bool = False):
    """A Simulation holding the B1 workload with ``n_actors`` actors (``six_channel``: every
    bone also plays a translation track, see :func:`b1_clips`).

    B1's tree is a 2-way Blend of walk and run with every actor at its own phase in EACH clip, as
    BENCHMARKS.md states it, so its blend is not synced (``sync=True`` measures the cost of a sync
    group, where ``start="phase_walk"`` sets the group phase and the run's own phase is unused).
    """
    from loci_ecs.animtree import Blend, Clip, Tree
    from loci_ecs.procedural import humanoid
    from loci_ecs.systems.simulation import Simulation

    skel = humanoid()
    clips = b1_clips(skel, six_channel)
    tree = Tree(
        Blend((Clip("walk", start="phase_walk"), Clip("run", start="phase_run")), weights="mix", sync=sync),
        params={"phase_walk": 0.0, "phase_run": 0.0, "mix": (0.5, 0.5)},
    )
    sim = Simulation(adaptive_threads=adaptive_threads)
    sim.add_clips(skel, clips)
    rng = np.random.default_rng(seed)
    duration = clips["walk"].duration
    side = max(1.0, np.sqrt(n_actors)) * 2.0
    x = rng.uniform(size=n_actors)
    sim.spawn_actors(skel, tree, n_actors, positions=rng.uniform(-side, side, (n_actors, 2)),
                     headings=rng.uniform(-np.pi, np.pi, n_actors),
                     params={"phase_walk": rng.uniform(0, duration, n_actors),
                             "phase_run": rng.uniform(0, clips["run"].duration, n_actors),
                             "mix": np.stack([1.0 - x, x], axis=1)})
    steps = {"n": 0}
    sim.on_event("foot_down", lambda batch: steps.__setitem__("n", steps["n"] + len(batch)))
    return sim, skel, steps


def _attach_b5_ik(sim, terrain_name: str):
    """B5 IK on the B1 crowd: two-leg planting on ``terrain_name`` plus look-at for every actor."""
    from loci_ecs.systems.ik import attach_ik
    from loci_ecs.terrain import FlatTerrain, hills

    side = float(np.abs(sim.banks[0].position[: sim.banks[0].n, [0, 2]]).max()) + 20.0
    terrain = FlatTerrain() if terrain_name == "flat" else hills(size=2 * side, origin=(-side, -side), resolution=0.25)
    ik = attach_ik(sim, terrain)
    bank = sim.banks[0]
    rng = np.random.default_rng(1)
    bank.field("look_target")[:] = bank.position[: bank.n] + rng.normal(0.0, 2.0, (bank.n, 3)) + [0.0, 1.6, 0.0]
    bank.field("look_weight")[:] = 1.0
    return ik


def _time_system(system, frames: int) -> np.ndarray:
    """Wrap ``system.process`` with a timer; returns (frames,) seconds, filled as the simulation
    steps (the first ``frames`` calls)."""
    row = np.zeros(frames)
    counter = {"k": 0}
    inner = system.process

    def timed(dt):
        t0 = time.perf_counter()
        inner(dt)
        k = counter["k"]
        if k < frames:
            row[k] = time.perf_counter() - t0
        counter["k"] = k + 1

    system.process = timed
    return row


def _time_stages(sim, frames: int) -> dict[str, np.ndarray]:
    """Every pipeline stage timed by :func:`_time_system`: slot -> (frames,) seconds."""
    from loci_ecs.systems.pipeline import STAGES

    return {slot: _time_system(sim.get_system(kind), frames) for slot, kind in STAGES}


def measure(n_actors: int, frames: int, threads: int, warmup: int = 5, ik: str | None = None,
            channels: int = 3, sync: bool = False, adaptive: bool = False) -> dict:
    """B1 for ``n_actors`` on ``threads`` numba threads; ``ik`` ("flat" or "hills") adds the IK
    stage (B5: planting + look-at), timed on its own as ``stages_ms["ik"]``; ``channels`` 6 runs
    the 6-channel variant (every bone with a translation track, :func:`b1_clips`); ``sync=True``
    syncs the blend (the cost of a sync group); ``adaptive=True`` steps with
    ``Simulation(adaptive_threads=True)`` (after enough warm-up frames for its first choice)."""
    from loci_ecs.threads import set_threads

    set_threads(threads)
    sim, skel, steps = build_b1(n_actors, six_channel=channels == 6, sync=sync, adaptive_threads=adaptive)
    ik_system = _attach_b5_ik(sim, ik) if ik else None
    dt = 1.0 / 60.0
    gov = sim.thread_governor
    for _ in range(max(warmup, 3 * gov.probe) if gov is not None else warmup):
        sim.step(dt)
    stage_times = _time_stages(sim, frames)
    if ik_system is not None:
        stage_times["ik"] = _time_system(ik_system, frames)
    times = np.empty(frames)
    for k in range(frames):
        t0 = time.perf_counter()
        sim.step(dt)
        times[k] = time.perf_counter() - t0
    med_ms = float(np.median(times) * 1e3)
    bank = sim.banks[0]
    result = {
        "actors": n_actors,
        "sync": bool(sync),
        "threads": set_threads(threads),
        "frames": frames,
        "median_ms": med_ms,
        "p90_ms": float(np.percentile(times, 90) * 1e3),
        "ns_per_joint": med_ms * 1e6 / (n_actors * skel.n_bones),
        "actors_in_16_7ms": int(n_actors * FRAME_BUDGET_MS / med_ms) if med_ms > 0 else 0,
        "bytes_per_actor": bank.bytes_per_actor(),
        "footsteps": steps["n"],
        "ik": ik,
        "adaptive": bool(adaptive),
        "threads_chosen": gov.keep if gov is not None else None,
        "channels": channels,
        "translated_bones": int(bank.library.n_translated),
        "stages_ms": {slot: float(np.median(t) * 1e3) for slot, t in stage_times.items()},
    }
    sim.close()
    return result


def measure_contended(n_actors: int, frames: int, threads: int) -> list[dict]:
    """B1 while another process spins on one core: one thread, ``threads`` threads, and ``threads``
    with the adaptive governor (:class:`~loci_ecs.threads.ThreadGovernor`); rows as :func:`measure`
    with ``"contended": True``."""
    import subprocess

    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        rows = [measure(n_actors, frames, 1), measure(n_actors, frames, threads),
                measure(n_actors, frames, threads, adaptive=True)]
    finally:
        hog.kill()
        hog.wait()
    for r in rows:
        r["contended"] = True
    return rows


def build_steered(n_actors: int, seed: int = 0):
    """A Simulation of ``n_actors`` steered crowd actors on the wander scene, and its Steering."""
    from loci_ecs.demos.crowd import crowd_tree
    from loci_ecs.procedural import humanoid, locomotion_clips
    from loci_ecs.steering import wander
    from loci_ecs.systems.simulation import Simulation
    from loci_ecs.systems.steering import attach_steering

    skel = humanoid()
    clips = locomotion_clips(skel)
    sc = wander(n_actors, seed=seed)
    sim = Simulation()
    sim.add_clips(skel, clips)
    steering = attach_steering(sim)
    rng = np.random.default_rng(seed)
    heading = np.arctan2(sc.goal[:, 0] - sc.position[:, 0], sc.goal[:, 1] - sc.position[:, 1])
    sim.spawn_actors(skel, crowd_tree(), n_actors, positions=sc.position, headings=heading,
                     params={"speed": 0.0, "phase": rng.uniform(0, clips["walk"].duration, n_actors)},
                     fields={"steer_goal": sc.goal})
    return sim, steering


def measure_steering(n_actors: int, frames: int, threads: int, warmup: int = 30) -> dict:
    from loci_ecs.threads import set_threads

    set_threads(threads)
    sim, steering = build_steered(n_actors)
    dt = 1.0 / 60.0
    for _ in range(warmup):
        sim.step(dt)
    frame = np.empty(frames)
    system = _time_system(steering.steering, frames)  # the solve inside each step, timed on its own
    for k in range(frames):
        t0 = time.perf_counter()
        sim.step(dt)
        frame[k] = time.perf_counter() - t0
    result = {
        "actors": n_actors,
        "threads": set_threads(threads),
        "frames": frames,
        "frame_ms": float(np.median(frame) * 1e3),
        "steering_ms": float(np.median(system) * 1e3),
        "correction_mean_mm": steering.corrections.mean_mm,
        "correction_max_mm": steering.corrections.max_mm,
    }
    sim.close()
    return result


def matching_database(n_frames: int, seed: int = 0):
    """A motion-matching database of at least ``n_frames`` frames: the procedural locomotion clips,
    then copies of them each played U(0.8, 1.25) times as fast (frame time scaled; every feature
    is computed from the retimed motion), as a take library holds takes of the same moves at
    other speeds."""
    from dataclasses import replace

    from loci_ecs.matching import build_database
    from loci_ecs.procedural import humanoid, locomotion_clips

    skel = humanoid()
    base = locomotion_clips(skel)
    rng = np.random.default_rng(seed)
    clips, total, copy = {}, 0, 0
    while total < n_frames:
        for name, clip in base.items():
            speed = 1.0 if copy == 0 else rng.uniform(0.8, 1.25)
            clips[f"{name}_{copy}"] = replace(clip, frame_time=clip.frame_time / speed)
            total += clip.n_frames
        copy += 1
    return build_database(clips, skel, scheduler="serial")   # a process pool's start costs more here than it saves


def measure_matching(db, n_actors: int, frames: int, seed: int = 0) -> dict:
    """Search cost on ``db`` for ``n_actors`` searching at 10 Hz, one core: a MatchingPlayer of
    ``n_actors`` steered by random desired velocities (0 to 4 m/s, changed after 0.5 s) plays 1 s,
    then each timed frame searches the player's queries of a random sixth of the actors from the
    frames they play (``search_frames``, as the player calls it); the time is the thread's CPU time."""
    from loci_ecs.matching import MatchingPlayer, search_frames
    from loci_ecs.threads import set_threads

    set_threads(1)
    rng = np.random.default_rng(seed)
    p = MatchingPlayer(db, n_actors, start_frame=rng.choice(np.flatnonzero(db.searchable), n_actors))
    for step in range(60):
        if step % 30 == 0:
            speed = rng.uniform(0.0, 4.0, n_actors)
            yaw = rng.uniform(-np.pi, np.pi, n_actors)
            p.desired_velocity[:] = np.stack([speed * np.sin(yaw), speed * np.cos(yaw)], 1)
            p.desired_yaw[:] = yaw
        p.step(1.0 / 60.0)
    k = max(1, n_actors // 6)
    out_frame = np.zeros(n_actors, np.int32)
    out_cost = np.zeros(n_actors, np.float32)
    times = np.empty(frames)
    for i in range(frames):
        rows = rng.choice(n_actors, k, replace=False)
        t0 = time.thread_time()
        search_frames(db.search, p.queries, rows, k, p.frame, p.tag_mask, out_frame, out_cost)
        times[i] = time.thread_time() - t0
    ms = float(np.median(times) * 1e3)
    return {"frames": int(db.n_frames), "actors": n_actors, "queries_per_frame": k, "timed_frames": frames,
            "ms_per_frame": ms, "us_per_query": ms * 1e3 / k}


def _threading_layer() -> str:
    """numba's threading layer in use ("workqueue", "omp", "tbb"), or "none" before any parallel call."""
    import numba

    try:
        return str(numba.threading_layer())
    except ValueError:
        return "none"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--actors", type=int, nargs="+", default=[1000, 10000, 100000], help="crowd sizes (default: 1k 10k 100k)")
    p.add_argument("--frames", type=int, default=60, help="timed frames per run (median is reported)")
    p.add_argument("--threads", type=int, nargs="+", default=None,
                   help="numba thread counts to run (default: 1 and all cores)")
    p.add_argument("--channels", type=int, nargs="+", choices=(3, 6), default=[3, 6],
                   help="B1 rows per size and thread count: 3 (rotations only) and/or 6 (every bone also "
                        "plays a translation track); default both")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON instead of a table")
    p.add_argument("--no-steering", action="store_true", help="skip the steered-crowd row")
    p.add_argument("--sync", action="store_true", help="also run each size with B1's blend synced (sync group cost)")
    p.add_argument("--ik", choices=("flat", "hills"), default=None,
                   help="also run each size with the IK stage (B5: two-leg planting + look-at) on this terrain")
    p.add_argument("--contended", action="store_true",
                   help="also run each size while another process spins on one core: one thread, all threads, "
                        "and all threads with Simulation(adaptive_threads=True)")
    p.add_argument("--mm", action="store_true",
                   help="also run the motion-matching search row (1k and 10k actors at 10 Hz over 20k and 100k "
                        "frames, one core)")


def run(args: argparse.Namespace) -> int:
    threads = args.threads or sorted({1, os.cpu_count() or 1})
    rows = []
    steer_rows = []
    for n in args.actors:
        if n < 1:
            print("--actors must be positive", file=sys.stderr)
            return 2
        for th in threads:
            frames = args.frames if n <= 20000 else max(10, args.frames // 4)
            for ch in getattr(args, "channels", None) or [3]:
                rows.append(measure(n, frames, th, channels=ch))
                if not args.json:
                    r = rows[-1]
                    print(f"  measured N={n} threads={r['threads']} channels={ch}: {r['median_ms']:.2f} ms",
                          file=sys.stderr)
            if getattr(args, "sync", False):
                rows.append(measure(n, frames, th, sync=True))
            if getattr(args, "ik", None):
                rows.append(measure(n, frames, th, ik=args.ik))
            if not args.no_steering:
                steer_rows.append(measure_steering(n, frames, th))
        if getattr(args, "contended", False) and max(threads) > 1:
            rows += measure_contended(n, args.frames if n <= 20000 else max(10, args.frames // 4), max(threads))
    mm_rows = []
    if getattr(args, "mm", False):
        for size in MM_FRAMES:
            db = matching_database(size)
            mm_rows += [measure_matching(db, n, args.frames) for n in MM_ACTORS]
    if args.json:
        print(json.dumps({"benchmark": "B1", "joints": 31, "dt": 1 / 60, "clip_frames": B1_FRAMES,
                          "clip_seconds": B1_DURATION, "threading_layer": _threading_layer(), "results": rows,
                          "steering": steer_rows, "matching": mm_rows}, indent=2))
        return 0
    print("B1 crowd frame (all five stages via Simulation.step; median over timed frames)")
    print(f"{'actors':>8} {'threads':>7} {'ch':>3} {'ms/frame':>9} {'p90':>7} {'ns/joint':>9} {'fit 16.7ms':>11} "
          f"{'B/actor':>8} {'IK':>6} {'sync':>5} {'busy core':>10}")
    for r in rows:
        th = f"auto {r['threads_chosen']}" if r.get("adaptive") else str(r["threads"])
        print(f"{r['actors']:>8} {th:>7} {r['channels']:>3} {r['median_ms']:>9.2f} {r['p90_ms']:>7.2f} "
              f"{r['ns_per_joint']:>9.1f} {r['actors_in_16_7ms']:>11} {r['bytes_per_actor']:>8} {r['ik'] or '-':>6} "
              f"{'yes' if r['sync'] else '-':>5} {'yes' if r.get('contended') else '-':>10}")
    print("per stage, median ms:")
    slots = list(rows[0]["stages_ms"]) if rows else []
    if any(r["ik"] for r in rows):
        slots.append("ik")
    print(f"{'actors':>8} {'threads':>7} {'ch':>3} " + " ".join(f"{s:>11}" for s in slots))
    for r in rows:
        print(f"{r['actors']:>8} {r['threads']:>7} {r['channels']:>3} "
              + " ".join(f"{r['stages_ms'][s]:>11.3f}" if s in r["stages_ms"] else f"{'-':>11}" for s in slots))
    if steer_rows:
        print("Steered crowd (crowd tree + attach_steering, wander at 0.25 /m^2; same run)")
        print(f"{'actors':>8} {'threads':>7} {'frame ms':>9} {'steer ms':>9} {'corr mean mm':>13} {'corr max mm':>12}")
        for r in steer_rows:
            print(f"{r['actors']:>8} {r['threads']:>7} {r['frame_ms']:>9.2f} {r['steering_ms']:>9.2f} "
                  f"{r['correction_mean_mm']:>13.3f} {r['correction_max_mm']:>12.3f}")
    if mm_rows:
        print("Motion-matching search (MatchingPlayer queries at 10 Hz, procedural + retimed copies; one core)")
        print(f"{'frames':>8} {'actors':>8} {'queries':>8} {'ms/frame':>9} {'us/query':>9}")
        for r in mm_rows:
            print(f"{r['frames']:>8} {r['actors']:>8} {r['queries_per_frame']:>8} {r['ms_per_frame']:>9.3f} "
                  f"{r['us_per_query']:>9.2f}")
    return 0
