"""``loci-ecs mm build DIR -o db.npz [--scheduler ADDRESS]``: build a motion-matching database from BVH files.

The clips' features are computed in a local process pool (default), serially (``--scheduler
serial``) or on a Dask cluster (``--scheduler tcp://host:8786``); see
:func:`loci_ecs.matching.build_database`. Prints a one-line summary and the file written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from loci_ecs.errors import LociError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="build a database .npz from a folder (or glob) of BVH files")
    b.add_argument("source", help="a folder of .bvh files, or a glob pattern")
    b.add_argument("-o", "--output", required=True, help="the .npz to write")
    b.add_argument("--scheduler", default=None,
                   help="'serial', or a Dask scheduler address (default: a local process pool)")
    b.add_argument("--workers", type=int, default=None, help="process-pool size (default: the CPU count)")


def run(args: argparse.Namespace) -> int:
    from loci_ecs.matching import build_database

    t = time.perf_counter()
    try:
        db = build_database(args.source, scheduler=args.scheduler, max_workers=args.workers)
        path = db.save(Path(args.output))
    except (LociError, OSError) as exc:
        print(f"loci-ecs mm build: {exc}", file=sys.stderr)
        return 1
    print(f"{db!r} in {time.perf_counter() - t:.1f} s -> {path}")
    return 0
