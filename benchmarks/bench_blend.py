"""Blend-stage benchmark: advance + weights + blend + local-to-model for a crowd of one template.

10,000 actors of a random 31-joint skeleton, two 120-frame 30 fps looping clips, every actor at
its own phase, a 2-way blend with a per-actor weight, dt = 1/60. Reports the median wall time
per frame (single thread) and ns per joint.

    python benchmarks/bench_blend.py [--actors N] [--frames K]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from loci_ecs.animtree import Blend, Clip, Tree, compile_tree
from loci_ecs.kernels import local_to_model_kernel
from loci_ecs.motion import ClipLibrary, SampledClip
from loci_ecs.skeleton import Skeleton


def random_skeleton(rng: np.random.Generator, n_bones: int = 31) -> Skeleton:
    # depth first: bone i hangs under bone i-1 or one of its ancestors (a random chain walk)
    parents = [-1]
    for i in range(1, n_bones):
        p = i - 1
        for _ in range(int(rng.integers(0, 3))):
            if parents[p] >= 0:
                p = parents[p]
        parents.append(p)
    return Skeleton([f"j{i}" for i in range(n_bones)], parents, rng.normal(size=(n_bones, 3)) * 0.2)


def random_clip(rng: np.random.Generator, n_bones: int, n_frames: int = 120, fps: float = 30.0) -> SampledClip:
    # smooth random rotations: a random walk of small steps, normalised
    q = np.cumsum(rng.normal(scale=0.05, size=(n_frames, n_bones, 4)), axis=0)
    q[..., 3] += 1.0
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = np.cumsum(rng.normal(scale=0.01, size=(n_frames, 3)), axis=0) + [0.0, 1.0, 0.0]
    return SampledClip(1.0 / fps, q, root)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actors", type=int, default=10_000)
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(7)
    n, b = args.actors, 31
    skel = random_skeleton(rng, b)
    lib = ClipLibrary(skel, {"walk": random_clip(rng, b), "run": random_clip(rng, b)})
    tree = Tree(Blend((Clip("walk", start="phase"), Clip("run", start="phase")), "w"),
                {"w": (0.5, 0.5), "phase": 0.0})
    tpl = compile_tree(tree, lib)
    state = tpl.new_state(n)
    w = rng.random(n).astype(np.float32)
    state.params[:n, tpl.param_slice("w")] = np.stack([1.0 - w, w], axis=1)
    state.params[:n, tpl.param_slice("phase")] = (rng.random(n) * lib.duration[0])[:, None]
    state.restart_rows(np.arange(n))
    local = np.zeros((n, b, 4), np.float32)
    root = np.zeros((n, 3), np.float32)
    model_rot = np.zeros((n, b, 4), np.float32)
    model_pos = np.zeros((n, b, 3), np.float32)
    world_pos = (rng.normal(size=(n, 3)) * 10).astype(np.float32)
    world_yaw = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
    parents = np.ascontiguousarray(skel.parents, dtype=np.int32)
    offsets = np.ascontiguousarray(skel.rest_offsets, dtype=np.float32)
    dt = 1.0 / 60.0

    stages = {"advance": [], "weights": [], "blend": [], "local_to_model": [], "total": []}
    for frame in range(args.frames + 5):  # the first frames compile / warm up
        t0 = time.perf_counter()
        tpl.advance(state, n, dt)
        t1 = time.perf_counter()
        tpl.update_weights(state, n)
        t2 = time.perf_counter()
        tpl.blend(state, n, local, root)
        t3 = time.perf_counter()
        local_to_model_kernel(parents, offsets, local, root, world_pos, world_yaw, model_rot, model_pos)
        t4 = time.perf_counter()
        if frame >= 5:
            for k, v in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0)):
                stages[k].append(v)
    joints = n * b
    print(f"bench_blend: {n} actors x {b} joints, 2-way blend of 120-frame 30 fps loops, dt=1/60, "
          f"{args.frames} frames")
    for k, v in stages.items():
        med = float(np.median(v))
        print(f"  {k:15s} median {med * 1e3:8.3f} ms  {med * 1e9 / joints:7.2f} ns/joint")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
