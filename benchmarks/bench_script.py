"""Script loading and hot-reload polling costs (not a test: prints timings).

    python benchmarks/bench_script.py [--bvh-dir ../shared/data/bvh]

Measures: parsing the seed montage cold (BVH files read) and warm (a DefaultClipLoader that has
the files cached, as ScriptWatcher keeps it), the procedural locomotion example, and one
``ScriptWatcher.poll()`` when nothing changed (the per-frame cost).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from loci_ecs.script import DefaultClipLoader, ScriptWatcher, load_script

REPO = Path(__file__).resolve().parent.parent


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bvh-dir", type=Path, default=REPO.parent / "shared" / "data" / "bvh")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "female").mkdir()
        for f in sorted(args.bvh_dir.glob("accad_Female1_*.bvh")):
            (root / "female" / f.name[len("accad_"):]).symlink_to(f)
        montage = REPO / "demos" / "scripts" / "montage.xml"
        if any((root / "female").iterdir()):
            cold = _best(lambda: load_script(montage, [root]), args.repeat)
            loader = DefaultClipLoader()
            load_script(montage, [root], loader)
            warm = _best(lambda: load_script(montage, [root], loader), args.repeat)
            print(f"montage.xml (5 BVH clips): cold {cold * 1e3:.1f} ms, warm (cached clips) {warm * 1e3:.1f} ms")
        else:
            print(f"no accad_Female1_*.bvh under {args.bvh_dir}: montage skipped")
        loco = REPO / "demos" / "scripts" / "locomotion.xml"
        loader = DefaultClipLoader()
        load_script(loco, clip_loader=loader)
        print(f"locomotion.xml (procedural, cached): {_best(lambda: load_script(loco, clip_loader=loader), args.repeat) * 1e3:.1f} ms")
        w = ScriptWatcher(loco, clip_loader=loader, stream=None)
        w.poll()
        n = 10_000
        t = time.perf_counter()
        for _ in range(n):
            w.poll()
        print(f"ScriptWatcher.poll() with no change: {(time.perf_counter() - t) / n * 1e6:.1f} us")


if __name__ == "__main__":
    main()
