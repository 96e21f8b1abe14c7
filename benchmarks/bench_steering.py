"""Steering benchmark: neighbours + ORCA per frame for a wandering crowd, one numba thread.

Wander scene (density 0.25 agents/m^2, radius 0.3 m, k = 10 neighbours within 5 m, time
horizon 2 s, dt = 0.05 s). The crowd first walks for ``--warmup`` frames so that velocities
and neighbourhoods are realistic; then each timed frame runs the preferred velocities, the
grid rebuild + k-nearest query and the ORCA kernel, and moves the agents. Reports the median ms
per frame of each stage. ``--circle`` also runs the 500-agent circle and reports its completion
time and closest approach.

    python benchmarks/bench_steering.py [--agents 1000 10000] [--frames 50] [--circle] [--clock thread]

``--clock thread`` times with this thread's CPU time, which a shared, loaded machine disturbs far
less than the wall clock (descheduling does not count; cache and core sharing still do).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numba
import numpy as np

from loci_ecs.steering import Agents, CrowdSteering, Goals, circle, no_flow, preferred_velocity, simulate, wander
from loci_ecs.steering.grid import build_grid, query_neighbours
from loci_ecs.steering.orca import orca_velocities


def bench_wander(n: int, frames: int, warmup: int, dt: float = 0.05, clock=time.perf_counter) -> dict[str, float]:
    sc = wander(n, seed=1)
    agents = Agents(sc.position.copy(), np.zeros((n, 2)), np.zeros((n, 2)), sc.radius.copy(), sc.max_speed.copy(),
                    np.full(n, sc.time_horizon), np.full(n, sc.time_horizon_obst))
    goals = Goals(sc.goal.copy(), sc.pref_speed.copy(), np.full(n, sc.arrival_time), np.zeros(n, bool))
    steer = CrowdSteering(n, sc.k, sc.neighbour_dist)
    flow = no_flow()
    out = np.zeros((n, 2))
    rng = np.random.default_rng(2)
    x0, z0, x1, z1 = sc.wander_box
    times = {"preferred": [], "grid": [], "query": [], "orca": [], "neighbours+orca": []}
    for f in range(warmup + frames):
        t0 = clock()
        preferred_velocity(agents.position, goals, flow, n, agents.pref_velocity)
        t1 = clock()
        build_grid(agents.position, n, steer.cell_size, steer.grid)
        t2 = clock()
        query_neighbours(agents.position, n, steer.grid, steer.neighbour_dist, steer.neighbours)
        t3 = clock()
        orca_velocities(agents, steer.neighbours, steer.obstacles, dt, n, steer.grid.order, steer.scratch, out)
        t4 = clock()
        agents.velocity[:] = out
        agents.position[:] += out * dt
        close = np.sum((agents.position - goals.point) ** 2, axis=1) < agents.radius ** 2
        if close.any():
            goals.point[close] = rng.uniform((x0, z0), (x1, z1), (int(close.sum()), 2))
        if f >= warmup:
            for key, v in (("preferred", t1 - t0), ("grid", t2 - t1), ("query", t3 - t2), ("orca", t4 - t3),
                           ("neighbours+orca", t4 - t1)):
                times[key].append(v * 1e3)
    mean_nb = float(steer.neighbours.count[:n].mean())
    res = {k: float(np.median(v)) for k, v in times.items()}
    res["mean_neighbours"] = mean_nb
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[1_000, 10_000])
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--circle", action="store_true", help="also run the 500-agent circle")
    ap.add_argument("--clock", choices=("wall", "thread"), default="wall",
                    help="wall: perf_counter; thread: this thread's CPU time (steadier on a shared machine)")
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    clock = time.thread_time if args.clock == "thread" else time.perf_counter
    bench_wander(200, 3, 2)  # compile
    print(f"numba threads: {numba.get_num_threads()}")
    print(f"{'agents':>8} {'pref ms':>8} {'grid ms':>8} {'query ms':>9} {'orca ms':>8} {'nb+orca ms':>11} "
          f"{'ns/agent':>9} {'avg nb':>7}")
    for n in args.agents:
        r = bench_wander(n, args.frames, args.warmup, clock=clock)
        print(f"{n:>8} {r['preferred']:8.3f} {r['grid']:8.3f} {r['query']:9.3f} {r['orca']:8.3f} "
              f"{r['neighbours+orca']:11.3f} {r['neighbours+orca'] * 1e6 / n:9.0f} {r['mean_neighbours']:7.2f}")
    if args.circle:
        sc = dataclasses.replace(circle(500), margin=0.1)
        t = time.perf_counter()
        res = simulate(sc, 0.05, 6000)
        wall = time.perf_counter() - t
        print(f"circle 500 (margin 0.1 m, dt 0.05 s): arrived {np.count_nonzero(~np.isnan(res.arrival_time))}/500, "
              f"completion {res.completion_time:.1f} s simulated, min clearance (k-nearest pairs) "
              f"{res.min_clearance.min() * 100:.1f} cm, wall {wall:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
