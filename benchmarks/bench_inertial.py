"""Inertialization kernels benchmark: the activity-switch and the motion-matching inertializer.

N actors (10,000) of B bones (24), random unit rotations, half-life 0.1 s, dt = 1/60. Times
``inertialize_blended`` (loci_ecs/kernels/inertial.py) on a frame where every row switches and on
a steady frame (offsets only decay and apply), and ``inertialize_update`` plus
``inertialize_transition`` for every actor (loci_ecs/matching/inertialize.py). Both run on the
spring maths of loci_ecs/kernels/spring.py. Reports median wall time per call (single thread).

    python benchmarks/bench_inertial.py [--actors N] [--bones B] [--repeats K]
"""

from __future__ import annotations

import argparse
import time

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actors", type=int, default=10_000)
    ap.add_argument("--bones", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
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


if __name__ == "__main__":
    main()
