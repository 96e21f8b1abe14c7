"""First run: compile (or load from numba's cache) the frame kernels up front, and say so.

numba compiles each kernel the first time it runs and caches the machine code next to the
sources (or under ``NUMBA_CACHE_DIR``), so the very first frame of a fresh install stalls for
tens of seconds with no word. Demos call :func:`warm_up` before their main loop: with a warm
cache it costs a fraction of a second and prints nothing; with a cold one it prints
"compiling kernels (first run only)" and each stage as it is compiled.
"""

from __future__ import annotations

import sys
import time
from typing import Callable

__all__ = ["kernels_cached", "warm_up"]


def _frame_kernels() -> list:
    from loci_ecs.events import find_crossings
    from loci_ecs.kernels import blend_group, local_to_model_kernel
    from loci_ecs.kernels.animtree import advance_rows, weights_rows
    from loci_ecs.rootmotion import root_deltas

    return [advance_rows, weights_rows, blend_group, root_deltas, find_crossings, local_to_model_kernel]


def kernels_cached() -> bool:
    """True when every frame kernel already has an entry in numba's on-disk cache."""
    import os

    for kernel in _frame_kernels():
        cache = getattr(kernel, "_cache", None)
        index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
        if index is None or not os.path.exists(index):
            return False
    return True


def warm_up(say: Callable[[str], None] | None = None) -> float:
    """Step a one-actor simulation once through every stage; returns the seconds it took.

    say : where messages go (default: stderr), only when the cache is cold.
    """
    from loci_ecs.animtree import Blend, Clip, Tree
    from loci_ecs.procedural import humanoid, locomotion_clips
    from loci_ecs.systems.pipeline import STAGES
    from loci_ecs.systems.simulation import Simulation

    cold = not kernels_cached()
    say = say or (lambda msg: print(msg, file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    if cold:
        say("loci-ecs: compiling kernels (first run only; later runs load them from the cache)...")
    skeleton = humanoid()
    sim = Simulation()
    sim.spawn_actor(skeleton, Tree(Blend((Clip("walk"), Clip("run")), weights=(0.5, 0.5))),
                    clips=locomotion_clips(skeleton))
    if cold:
        say(f"  {'spawn':<12} {time.perf_counter() - t0:6.1f} s")
        for slot, kind in STAGES:
            system = sim.get_system(kind)
            inner = system.process

            def timed(dt, _inner=inner, _slot=slot):
                t = time.perf_counter()
                _inner(dt)
                say(f"  {_slot:<12} {time.perf_counter() - t:6.1f} s")

            system.process = timed
    sim.step(1 / 60)
    sim.close()
    took = time.perf_counter() - t0
    if cold:
        say(f"loci-ecs: kernels ready in {took:.1f} s")
    return took
