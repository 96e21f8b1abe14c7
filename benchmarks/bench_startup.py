"""B4: seconds from process start to the first simulated frame, cold and warm numba cache.

    python benchmarks/bench_startup.py [--runs 3] [--actors 200]

Cold: a fresh, empty NUMBA_CACHE_DIR (every kernel compiles). Warm: the same directory again
(every kernel loads from the cache). Each figure is one new Python process, timed from before it
starts to the moment its first ``sim.step`` returns (the child reports its own clock offset).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

CHILD = """
import time, sys
t_import = time.time()
import numpy as np
import loci_ecs as loci
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.animtree import Blend, Clip, Tree
s = humanoid()
sim = loci.Simulation()
sim.spawn_actors(s, Tree(Blend((Clip("walk"), Clip("run")), weights="w"), params={"w": (0.5, 0.5)}), {n},
                 clips=locomotion_clips(s), positions=np.random.default_rng(0).uniform(-20, 20, ({n}, 2)))
sim.step(1 / 60)
print(time.time())
"""


def one(cache: str, actors: int) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0 = time.time()
    out = subprocess.run([sys.executable, "-c", CHILD.replace("{n}", str(actors))], env=env, check=True,
                         capture_output=True, text=True).stdout.strip().splitlines()[-1]
    return float(out) - t0


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--actors", type=int, default=200)
    a = p.parse_args()
    cold, warm = [], []
    for _ in range(a.runs):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(one(cache, a.actors))
            warm.append(one(cache, a.actors))
    cold.sort()
    warm.sort()
    print(f"B4 start-up to first frame ({a.actors} actors), {a.runs} runs: "
          f"cold median {cold[len(cold) // 2]:.2f} s (min {cold[0]:.2f}, max {cold[-1]:.2f}); "
          f"warm median {warm[len(warm) // 2]:.2f} s (min {warm[0]:.2f}, max {warm[-1]:.2f})")


if __name__ == "__main__":
    main()
