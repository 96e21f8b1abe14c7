"""B1 A/B for sync groups: the base commit, this tree with ``sync=False`` and with ``sync=True``.

Each configuration runs in its own process (fresh numba state), interleaved ``--rounds`` times so
the shared machine's noise hits all of them alike; per-stage medians of the rounds' medians are
printed. ``--base-python`` is an interpreter whose ``loci_ecs`` is the commit to compare against
(its ``measure`` has no ``sync`` argument: its B1 blend has per-leaf clocks).

    python benchmarks/bench_sync.py --base-python /path/to/base/venv/bin/python
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np

SNIPPET = ("import json, sys; from loci_ecs.demos.bench import measure; "
           "kw = {} if sys.argv[4] == 'base' else {'sync': sys.argv[4] == 'on'}; "
           "print(json.dumps(measure(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), **kw)))")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base-python", default=None)
    p.add_argument("--actors", type=int, default=10000)
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    configs = [("sync off", sys.executable, "off"), ("sync on", sys.executable, "on")]
    if a.base_python:
        configs.insert(0, ("base", a.base_python, "base"))
    runs: dict[str, list[dict]] = {name: [] for name, _, _ in configs}
    for _ in range(a.rounds):
        for name, py, mode in configs:
            out = subprocess.run([py, "-c", SNIPPET, str(a.actors), str(a.frames), str(a.threads), mode],
                                 check=True, capture_output=True, text=True).stdout
            runs[name].append(json.loads(out.strip().splitlines()[-1]))
    stages = list(runs[configs[0][0]][0]["stages_ms"])
    print(f"B1 {a.actors} actors, {a.threads} thread(s), {a.frames} frames, median of {a.rounds} interleaved rounds (ms)")
    print(f"{'stage':<14}" + "".join(f"{name:>12}" for name, _, _ in configs))
    for st in stages + ["frame"]:
        vals = [float(np.median([r["stages_ms"][st] if st != "frame" else r["median_ms"] for r in runs[name]]))
                for name, _, _ in configs]
        print(f"{st:<14}" + "".join(f"{v:12.3f}" for v in vals))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
