"""Inertialization benchmark: the activity-switch, the motion-matching and the sequence-stage inertializers.

(``--only-matching``: motion matching's frame, one clip's sampling against sampling with the
offsets applied in the same pass, see :func:`_matching_cases`.)

N actors (10,000) of B bones (24), random unit rotations, half-life 0.1 s, dt = 1/60. Times
``inertialize_blended`` (loci_ecs/kernels/inertial.py) on a frame where every row switches and on
a steady frame (offsets only decay and apply), and ``inertialize_update`` plus
``inertialize_transition`` for every actor (loci_ecs/matching/inertialize.py). Both run on the
spring maths of loci_ecs/kernels/spring.py. Reports median wall time per call (single thread).

Then what a transition costs against playing one clip, as whole template frames (advance,
weights, blend; bench_blend's random 31-joint skeleton and 30 fps clips, every actor at its own
phase): one looping clip (the reference); a two-stage sequence with ``transition="inertial"``
while every actor's offsets decay (the frames after a change), on the frame of the change
itself, and far from a change; the same sequence crossfading over 200 ms while every actor is in
the overlap; and the clip followed by the activity-switch kernel (``inertialize_blended``, what
``set_activity(..., transition="inertial")`` adds to every frame of a tracked bank). The cases
run in alternating rounds; before its timed frame each case gets its state back and the caches
are flushed (both outside the timing); the report gives each case's median and its ratio to the
clip's median.

    python benchmarks/bench_inertial.py [--actors N] [--bones B] [--repeats K] [--rounds R] [--only-stages] [--only-matching]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from loci_ecs.kernels.inertial import SwitchState, inertialize_blended
from loci_ecs.matching.inertialize import inertial_state, inertialize_transition, inertialize_update, pose_buffers


def _unit_quats(rng: np.random.Generator, n: int, b: int) -> np.ndarray:
    q = rng.normal(size=(n, b, 4))
    return (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)


def _median_ms(fn, repeats: int) -> float:
    fn()  # compile / warm
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def _matching_cases(n: int, rounds: int) -> None:
    """Motion matching's frame: one clip's sampling (``sample_frames`` of the pose, as a frame
    samples it; with the bones' rates too, as a switch's destination is sampled) against sampling
    with the offsets applied in the same pass (``sample_inertialized``) while every actor's offsets
    decay and once they settled, and against the two-pass form (``sample_frames`` then
    ``inertialize_update``).
    The offsets are those of a real jump: every actor switches from the pose it shows at one random
    frame to another random frame (``inertialize_transition``) and plays 2 frames; that spring state
    is put back before each timed frame (outside the timing). Procedural database, every actor at its
    own frame, alternating rounds (round 0 warms, is dropped), medians."""
    from loci_ecs.matching import build_database
    from loci_ecs.matching.sampling import sample_frames, sample_inertialized
    from loci_ecs.procedural import humanoid, locomotion_clips

    sk = humanoid()
    db = build_database(locomotion_clips(sk), sk, scheduler="serial")
    pb = db.playback
    b = pb.rotations.shape[1]
    rng = np.random.default_rng(5)
    nf = pb.rotations.shape[0]
    head = rng.uniform(0, nf - 2, n)
    rows = np.arange(n, dtype=np.int64)
    play, shown, dest = pose_buffers(n, b), pose_buffers(n, b), pose_buffers(n, b)
    st = inertial_state(n, b)
    halflife = np.full(n, 0.1)
    dt = 1.0 / 60.0
    work = np.zeros(n, np.int64)
    sample_frames(pb, rng.uniform(0, nf - 2, n), rows, n, shown)      # what each actor shows before its jump
    sample_frames(pb, head, rows, n, dest)                            # where it jumps to
    inertialize_transition(st, shown, dest, rows, n, np.ones(n, bool))
    for _ in range(2):
        sample_inertialized(pb, head, rows, n, st, halflife, dt, shown, work)
    decay0 = st.decay.copy()
    moving = float(np.mean(decay0[:, 0] != 0.0))  # an actor whose two poses agree has no offset: settled at once

    def decaying():
        st.decay[:] = decay0

    def settled():
        st.decay[:] = 0.0

    cases = {
        "one clip's sampling": (None, lambda: sample_frames(pb, head, rows, n, play, False)),
        "one clip's sampling + its rates": (None, lambda: sample_frames(pb, head, rows, n, play)),
        "sampling + offsets decaying": (decaying, lambda: sample_inertialized(pb, head, rows, n, st, halflife, dt,
                                                                              shown, work)),
        "sampling + offsets settled": (settled, lambda: sample_inertialized(pb, head, rows, n, st, halflife, dt,
                                                                            shown, work)),
        "two passes, decaying": (decaying, lambda: (sample_frames(pb, head, rows, n, play),
                                                    inertialize_update(st, halflife, dt, play, shown))),
    }
    times = {k: [] for k in cases}
    for _ in range(rounds + 1):
        for name, (prep, fn) in cases.items():
            if prep is not None:
                prep()
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    ref = float(np.median(times["one clip's sampling"][1:]))
    print(f"motion matching frame, actors={n} bones={b} ({rounds} alternating rounds, median ms, 1 thread; "
          f"rows with offsets while decaying {moving:.2%})")
    for name in cases:
        ms = float(np.median(times[name][1:]))
        print(f"  {name:34s} {ms * 1e3:8.2f} ms  {ms / ref:5.2f}x")


def _stage_cases(n: int, rounds: int) -> None:
    """Template frames: one clip against the inertial and crossfading sequences (module docstring)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_blend import random_clip, random_skeleton

    from loci_ecs.animtree import Clip, Sequence, Stage, Tree, compile_tree
    from loci_ecs.motion import ClipLibrary

    rng = np.random.default_rng(7)
    b, dt = 31, 1.0 / 60.0
    skel = random_skeleton(rng, b)
    lib = ClipLibrary(skel, {"walk": random_clip(rng, b), "run": random_clip(rng, b)})
    d = float(lib.duration[0])

    def sequence(transition: str, overlap_ms: float = 0.0) -> Tree:
        stages = (Stage(Clip("walk", loop=False), transition=transition, overlap_ms=overlap_ms),
                  Stage(Clip("run", loop=False), transition=transition, overlap_ms=overlap_ms))
        return Tree(Sequence(stages, loop=True))

    def prepared(tree: Tree, clock: float, spread: float):
        """A template and a state of n rows whose sequence clocks (or clip phases) sit at ``clock``
        plus a per-row offset in [0, spread), stepped up to there frame by frame."""
        tpl = compile_tree(tree, lib)
        st = tpl.new_state(n)
        rot, root = np.zeros((n, b, 4), np.float32), np.zeros((n, 3), np.float32)
        if "phase" in tpl.param_names:
            st.params[:n, tpl.param_slice("phase")] = (rng.random(n) * d)[:, None]
            st.restart_rows(np.arange(n))
        else:  # sequences start from 0: move each row's clock, then play 8 frames into place
            st.seq_time[:n] = clock - 8 * dt + rng.random((n, 1)) * spread
            st.stage_seq_prev[:n] = st.seq_time[:n, tpl.stage_inertia_seqs] if tpl.n_inertial_seqs else 0.0
        for _ in range(8):
            tpl.advance(st, n, dt)
            tpl.update_weights(st, n)
            tpl.blend(st, n, rot, root)
        snap = {f: getattr(st, f).copy() for f in st._ROW_FIELDS}
        return tpl, st, rot, root, snap

    def frame(case):
        tpl, st, rot, root, snap = case
        tpl.advance(st, n, dt)
        tpl.update_weights(st, n)
        tpl.blend(st, n, rot, root)

    def frame_then_switch_kernel(case, sw):
        frame(case)
        inertialize_blended(sw, case[2], case[3], n, dt)

    # the inertial sequence: every row changed 1-2 frames ago (decaying), on the change, or far from it
    cases = {
        "one clip (reference)": prepared(Tree(Clip("walk", start="phase"), {"phase": 0.0}), 0.0, 0.0),
        "inertial stage, decaying": prepared(sequence("inertial"), d + 2.5 * dt, dt),
        "inertial stage, change frame": prepared(sequence("inertial"), d - 0.5 * dt, 0.0),
        "inertial stage, far from a change": prepared(sequence("inertial"), 0.5 * d, 0.1 * d),
        "crossfade 200 ms, in the overlap": prepared(sequence("crossfade", 200.0), d - 0.1, 0.05),
        "plain sequence, far from a change": prepared(sequence("crossfade"), 0.5 * d, 0.1 * d),
        "one clip + activity-switch kernel": prepared(Tree(Clip("walk", start="phase"), {"phase": 0.0}), 0.0, 0.0),
    }
    sw = SwitchState(np.zeros((n, b, 4), np.float32), np.zeros((n, b, 3), np.float32),
                     np.zeros((n, b, 3), np.float32), np.zeros((n, b, 3), np.float32),
                     np.zeros((n, 4), np.float32), np.zeros(n, np.uint8), np.full(n, 0.1, np.float32),
                     np.zeros(n, bool))
    inertialize_blended(sw, cases["one clip + activity-switch kernel"][2], cases["one clip + activity-switch kernel"][3],
                        n, dt)
    sw_snap = tuple(a.copy() for a in sw)
    run = {name: (lambda c=case: frame(c)) for name, case in cases.items()}
    run["one clip + activity-switch kernel"] = lambda c=cases["one clip + activity-switch kernel"]: \
        frame_then_switch_kernel(c, sw)
    times: dict[str, list[float]] = {name: [] for name in cases}
    flush = np.zeros(8 << 20)  # 64 MB written before each timed frame: every case starts with cold caches,
    for _ in range(rounds + 1):  # not with the state its restore just pulled in; round 0 warms, is dropped
        for name, case in cases.items():
            st, snap = case[1], case[4]
            for f, v in snap.items():
                getattr(st, f)[...] = v
            for a, v in zip(sw, sw_snap):
                a[...] = v
            flush += 1.0
            t0 = time.perf_counter()
            run[name]()
            times[name].append(time.perf_counter() - t0)
    decaying = cases["inertial stage, decaying"][1].stage_phase[:n]
    changing = cases["inertial stage, change frame"][1].stage_phase[:n]
    print(f"\ntemplate frames, actors={n} bones={b} rounds={rounds} (median ms per frame, 1 thread; "
          f"decaying rows {np.mean(decaying == 1):.0%}, changing rows {np.mean(changing == 2):.0%})")
    ref = float(np.median(times["one clip (reference)"][1:]))
    for name in cases:
        ms = float(np.median(times[name][1:]))
        print(f"  {name:38s} {ms * 1e3:8.2f} ms  {ms / ref:5.2f}x the clip")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actors", type=int, default=10_000)
    ap.add_argument("--bones", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--rounds", type=int, default=21)
    ap.add_argument("--only-stages", action="store_true", help="only the template-frame comparison")
    ap.add_argument("--only-matching", action="store_true", help="only the motion-matching frame comparison")
    args = ap.parse_args()
    if args.only_matching:
        _matching_cases(args.actors, args.rounds)
        return
    if args.only_stages:
        _stage_cases(args.actors, args.rounds)
        return
    n, b, dt = args.actors, args.bones, 1.0 / 60.0
    rng = np.random.default_rng(0)
    pose = _unit_quats(rng, n, b)
    root = rng.normal(size=(n, 3)).astype(np.float32)

    st = SwitchState(np.zeros((n, b, 4), np.float32), np.zeros((n, b, 3), np.float32),
                     np.zeros((n, b, 3), np.float32), np.zeros((n, b, 3), np.float32),
                     np.zeros((n, 4), np.float32), np.zeros(n, bool), np.full(n, 0.1, np.float32),
                     np.zeros(n, bool))
    lr, rp = pose.copy(), root.copy()
    inertialize_blended(st, lr, rp, n, dt)  # first frame: rows become ready

    def blended(switch: bool):
        def run():
            lr[:] = pose
            if switch:
                st.pending[:] = True
            inertialize_blended(st, lr, rp, n, dt)
        return run

    s = inertial_state(n, b)
    src, dst, out = pose_buffers(n, b), pose_buffers(n, b), pose_buffers(n, b)
    src.rotations[:] = _unit_quats(rng, n, b)
    dst.rotations[:] = pose
    actors = np.arange(n, dtype=np.int64)
    switch = np.ones(n, bool)
    halflife = np.full(n, 0.1)

    rows = [
        ("inertialize_blended, every row switches", blended(True)),
        ("inertialize_blended, steady frame", blended(False)),
        ("inertialize_transition, every actor", lambda: inertialize_transition(s, src, dst, actors, n, switch)),
        ("inertialize_update", lambda: inertialize_update(s, halflife, dt, dst, out)),
    ]
    print(f"actors={n} bones={b} repeats={args.repeats} (median ms per call, 1 thread)")
    for name, fn in rows:
        ms = _median_ms(fn, args.repeats)
        print(f"  {name:42s} {ms:8.2f} ms  {ms * 1e6 / (n * b):6.1f} ns/bone")
    _matching_cases(n, args.rounds)
    _stage_cases(n, args.rounds)


if __name__ == "__main__":
    main()
