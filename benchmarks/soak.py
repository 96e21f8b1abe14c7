"""Soak: many frames of scripted actors with random parameters, random dt and random activity
switches; poses stay finite and unit-length and memory stays flat.

Usage: python benchmarks/soak.py [--frames 1000000] [--actors 100] [--script demos/scripts/locomotion.xml]
                                 [--seed 0] [--check-every 1000] [--switch-rate 0.05] [--param-every 10]

Actors are spawned from the script (all its activities in one template). Every frame takes a
random ``dt`` uniform in [0, 0.5] s (exactly 0 on 1% of frames); every ``--param-every`` frames each
parameter gets new random values for all actors through ``bank.set_param_rows`` (chosen by the
parameter's role in the template: blend-weight vectors >= 0 with a positive sum, mask/additive
weights in [0, 1], everything else in [-2, 4]); each frame, with probability ``--switch-rate`` per
actor, ``sim.set_activity`` moves it to a random activity. Every ``--check-every`` frames (and at
the end) it checks that local/model rotations, model positions, world positions and headings are
finite and that every rotation quaternion has |norm - 1| <= 1e-5 (float64 norm of the float32
values), and prints RSS (from /proc) at 10%, 50% and 100% of the run. Exit status 1 on any failure.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
NORM_TOL = 1e-5


def rss_mib() -> float:
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def check(sim) -> tuple[bool, float]:
    """(all finite, largest |quaternion norm - 1|) over every bank."""
    finite, err = True, 0.0
    for b in sim.banks:
        n = b.n
        if not n:
            continue
        for arr in (b.local_rotations, b.model_rotations, b.model_positions, b.position, b.heading):
            finite &= bool(np.isfinite(arr[:n]).all())
        for q in (b.local_rotations[:n], b.model_rotations[:n]):
            norms = np.linalg.norm(q.astype(np.float64), axis=-1)
            err = max(err, float(np.max(np.abs(norms - 1.0))))
    return finite, err


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--actors", type=int, default=100)
    ap.add_argument("--script", type=Path, default=REPO / "demos" / "scripts" / "locomotion.xml")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--check-every", type=int, default=1000)
    ap.add_argument("--switch-rate", type=float, default=0.05, help="per actor and frame")
    ap.add_argument("--param-every", type=int, default=10)
    args = ap.parse_args(argv)

    sys.path.insert(0, str(REPO))
    from loci_ecs.animtree.compiler import ROLE_BLEND_WEIGHTS
    from loci_ecs.script import load_script
    from loci_ecs.systems.simulation import Simulation

    rng = np.random.default_rng(args.seed)
    script = load_script(args.script)
    sim = Simulation()
    ids = [sim.spawn_script(script, position=tuple(rng.uniform(-50, 50, 2))) for _ in range(args.actors)]
    bank = sim.actor(ids[0]).bank
    names = list(script.activities)
    roles = bank.template.param_roles
    params = []  # (name, width, kind)
    for name in script.params:
        sl = bank.template.param_slice(name)
        r = roles.get(name, frozenset())
        kind = "weights" if ROLE_BLEND_WEIGHTS in r else "unit" if "weight" in r else "any"
        params.append((name, sl.stop - sl.start, kind))
    print(f"soak: {args.actors} actors of {args.script.name} ({len(names)} activities: {', '.join(names)}), "
          f"params {[(p[0], p[2]) for p in params]}, {args.frames} frames, seed {args.seed}", flush=True)

    marks = {max(1, args.frames // 10): "10%", max(1, args.frames // 2): "50%", args.frames: "100%"}
    worst, ok, switches, sim_time = 0.0, True, 0, 0.0
    t0 = time.perf_counter()
    for frame in range(1, args.frames + 1):
        if frame % args.param_every == 0:
            rows = np.arange(bank.n)
            for name, width, kind in params:
                if kind == "weights":
                    v = rng.random((bank.n, width))
                    v[np.arange(bank.n), rng.integers(width, size=bank.n)] += 0.01  # never all zero
                elif kind == "unit":
                    v = rng.random((bank.n, width))
                else:
                    v = rng.uniform(-2.0, 4.0, (bank.n, width))
                bank.set_param_rows(rows, name, v if width > 1 else v[:, 0])
        for k in np.flatnonzero(rng.random(len(ids)) < args.switch_rate):
            sim.set_activity(ids[k], names[int(rng.integers(len(names)))])
            switches += 1
        dt = 0.0 if rng.random() < 0.01 else float(rng.uniform(0.0, 0.5))
        sim.step(dt)
        sim_time += dt
        if frame % args.check_every == 0 or frame in marks:
            finite, err = check(sim)
            worst = max(worst, err)
            if not finite or err > NORM_TOL:
                ok = False
                print(f"FAIL at frame {frame}: finite={finite}, norm error {err:.3g}", flush=True)
                break
        if frame in marks:
            wall = time.perf_counter() - t0
            print(f"  {marks[frame]:>4s} frame {frame:8d}: RSS {rss_mib():8.1f} MiB, {frame / wall:7.0f} frames/s, "
                  f"worst |q|-1 {worst:.2e}, {switches} activity switches, {sim_time:.0f} s simulated", flush=True)
    wall = time.perf_counter() - t0
    print(f"soak {'OK' if ok else 'FAILED'}: {frame} frames in {wall:.0f} s ({frame / wall:.0f} frames/s, "
          f"{frame * args.actors / wall:.0f} actor-frames/s), worst quaternion norm error {worst:.2e} "
          f"(tolerance {NORM_TOL:g})", flush=True)
    sim.close()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
