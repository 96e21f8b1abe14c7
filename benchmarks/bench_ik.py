"""IK benchmark (B5): two-leg foot planting plus look-at for a crowd, one numba thread.

10,000 actors of the 31-joint procedural humanoid, each at its own phase of the walk cycle
(poses pre-sampled; every frame the bank buffers are refilled from them outside the timed
region, as blending would), contact flags from the cycle's foot markers, look-at targets around
each actor, terrain = rolling hills (bilinear heightfield) or flat. Times :func:`solve_ik` (one
kernel call for all actors) and, for scale, the local-to-model kernel on the same bank.

    python benchmarks/bench_ik.py [--actors N] [--frames K] [--terrain hills|flat|stairs]
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from loci_ecs.ik import IKPose, humanoid_rig, new_inputs, new_state, solve_ik
from loci_ecs.kernels import local_to_model_kernel
from loci_ecs.procedural import cycle_info, humanoid, make_cycle
from loci_ecs.terrain import FlatTerrain, hills, stairs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actors", type=int, default=10_000)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--terrain", choices=("hills", "flat", "stairs"), default="hills")
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    n = args.actors
    rng = np.random.default_rng(3)
    skel = humanoid()
    rig = humanoid_rig(skel)
    fps = 60.0
    clip = make_cycle("walk", skel, frame_rate=fps)
    info = cycle_info("walk", skel, frame_rate=fps)
    terrain = {"hills": lambda: hills(size=200.0, origin=(-100.0, -100.0), resolution=0.25),
               "flat": FlatTerrain, "stairs": lambda: stairs(0.15, 0.3, origin=(0.0, -100.0))}[args.terrain]()
    k = clip.n_frames - 1
    pool_rot = clip.rotations[:k].astype(np.float32)
    pool_root = clip.root_positions[:k].astype(np.float32)
    t = np.arange(k) * clip.frame_time
    contact_pool = np.zeros((k, 2), bool)
    for f, bone in enumerate(("LeftFoot", "RightFoot")):
        down, up = info.step_times[bone]
        contact_pool[:, f] = ((t >= down) & (t < up)) if down < up else ((t >= down) | (t < up))
    phase = rng.integers(0, k, n)
    spots = rng.uniform(-80.0, 80.0, (n, 2))
    world_pos = np.zeros((n, 3), np.float32)
    world_pos[:, 0], world_pos[:, 2] = spots[:, 0], spots[:, 1]
    world_pos[:, 1] = terrain.height(spots)
    world_yaw = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
    local_rot = np.empty((n, skel.n_bones, 4), np.float32)
    root_pos = np.empty((n, 3), np.float32)
    state = new_state(rig, n)
    inputs = new_inputs(rig, n)
    inputs.look_weight[:] = 1.0
    inputs.look_target[:] = world_pos + rng.normal(0.0, 2.0, (n, 3)).astype(np.float32) + [0.0, 1.6, 0.0]
    pose = IKPose(local_rot, root_pos, world_pos, world_yaw)
    model_rot = np.empty_like(local_rot)
    model_pos = np.empty((n, skel.n_bones, 3), np.float32)
    parents = np.ascontiguousarray(skel.parents, np.int32)
    offsets = np.ascontiguousarray(skel.rest_offsets, np.float32)
    ik_ms, l2m_ms = [], []
    for frame in range(args.frames + 3):
        i = (phase + frame) % k
        np.take(pool_rot, i, axis=0, out=local_rot)
        np.take(pool_root, i, axis=0, out=root_pos)
        root_pos[:, [0, 2]] = 0.0  # in-place root, as the bank holds it
        np.take(contact_pool, i, axis=0, out=inputs.contact)
        t0 = time.perf_counter()
        solve_ik(rig, terrain, pose, inputs, state, 1.0 / fps)
        t1 = time.perf_counter()
        local_to_model_kernel(parents, offsets, local_rot, root_pos, world_pos, world_yaw, model_rot, model_pos)
        t2 = time.perf_counter()
        if frame >= 3:  # the first calls compile or load the cache
            ik_ms.append((t1 - t0) * 1e3)
            l2m_ms.append((t2 - t1) * 1e3)
    assert np.all(np.isfinite(model_pos)), "non-finite pose"
    ik = float(np.median(ik_ms))
    l2m = float(np.median(l2m_ms))
    print(f"IK: {n} actors, 31 joints, two-leg planting + look-at, terrain {args.terrain}, 1 thread")
    print(f"  solve_ik          median {ik:.3f} ms/frame  ({ik * 1e6 / n:.0f} ns/actor)")
    print(f"  local-to-model    median {l2m:.3f} ms/frame  (same bank, for scale)")
    print(f"  locked feet {int((state.locked == 1).sum())} / {2 * n} (let go {int((state.locked == 2).sum())}), mean pelvis drop {float(state.drop.mean()) * 100:.1f} cm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
