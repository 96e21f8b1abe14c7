"""B2 — BVH load: file -> skeleton + quaternion clip, median wall time over runs, as MB/s.

Usage: python benchmarks/bench_bvh.py [--runs 7] [--data ../shared/data/bvh]
Prints the median for cmu_01_01_full.bvh (the 2 MB file), the largest file, and MB/s over the
whole corpus (sum of bytes / sum of per-file medians).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from loci_ecs.io import load_bvh

REPO = Path(__file__).resolve().parent.parent


def median_seconds(path: Path, runs: int) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        load_bvh(path)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "bvh")
    args = ap.parse_args(argv)
    files = sorted(args.data.glob("*.bvh"))
    if not files:
        print(f"no BVH files in {args.data}", file=sys.stderr)
        return 1
    load_bvh(files[0])  # warm imports
    cmu = args.data / "cmu_01_01_full.bvh"
    if cmu.exists():
        t = median_seconds(cmu, args.runs)
        mb = cmu.stat().st_size / 1e6
        print(f"cmu_01_01_full.bvh: {mb:.2f} MB, median {t * 1e3:.1f} ms over {args.runs} runs -> {mb / t:.1f} MB/s")
    total_bytes = 0
    total_time = 0.0
    largest = max(files, key=lambda p: p.stat().st_size)
    for p in files:
        t = median_seconds(p, args.runs)
        total_bytes += p.stat().st_size
        total_time += t
        if p == largest:
            print(f"largest {p.name}: {p.stat().st_size / 1e6:.2f} MB, median {t * 1e3:.1f} ms -> "
                  f"{p.stat().st_size / 1e6 / t:.1f} MB/s")
    print(f"corpus: {len(files)} files, {total_bytes / 1e6:.1f} MB, {total_time:.3f} s (sum of medians) -> "
          f"{total_bytes / 1e6 / total_time:.1f} MB/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
