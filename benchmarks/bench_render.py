"""B3: renderer throughput, headless (EGL), 1280x720, reflection and floor on.

A grid of procedural 31-bone humanoids walking (each at its own phase of one walk cycle) is framed
whole by the camera. Per frame we time (a) the stand-in simulation (gathering each actor's pose
into bank-like buffers; not the renderer's cost, reported apart) and (b) the renderer: instance
kernel + upload + the three draws + glFinish. Prints fps per actor count and the draw calls per
frame (constant in the number of actors).

    .venv/bin/python benchmarks/bench_render.py                 # 100, 1000, 10000 actors
    .venv/bin/python benchmarks/bench_render.py --actors 1000 --frames 30 --shot docs/crowd.png
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from loci_ecs.fk import local_to_model  # noqa: E402
from loci_ecs.skeleton import BonePose, SkeletonBuilder  # noqa: E402
from loci_ecs.systems.render import Renderer  # noqa: E402


def _fallback_walk():
    """A 31-bone stand-in humanoid with a swinging pose, used when loci_ecs.procedural is unavailable."""
    b = SkeletonBuilder("hips", BonePose(offset=(0, 0.95, 0)))
    spine = b.root()
    for i in range(3):
        spine = b.add_bone(spine, f"spine{i}", BonePose(offset=(0, 0.14, 0)))
    head = b.add_bone(b.add_bone(spine, "neck", BonePose(offset=(0, 0.1, 0))), "head", BonePose(offset=(0, 0.12, 0)))
    b.add_bone(head, "head_end", BonePose(offset=(0, 0.12, 0)))
    for s in (-1, 1):
        sh = b.add_bone(spine, f"clav{s}", BonePose(offset=(0.15 * s, 0.0, 0)))
        arm = b.add_bone(sh, f"arm{s}", BonePose(offset=(0.1 * s, -0.02, 0)))
        fore = b.add_bone(arm, f"fore{s}", BonePose(offset=(0, -0.28, 0)))
        hand = b.add_bone(fore, f"hand{s}", BonePose(offset=(0, -0.25, 0)))
        b.add_bone(hand, f"hand_end{s}", BonePose(offset=(0, -0.08, 0)))
        th = b.add_bone(b.root(), f"thigh{s}", BonePose(offset=(0.09 * s, -0.05, 0)))
        sh2 = b.add_bone(th, f"shin{s}", BonePose(offset=(0, -0.42, 0)))
        ft = b.add_bone(sh2, f"foot{s}", BonePose(offset=(0, -0.42, 0)))
        toe = b.add_bone(ft, f"toe{s}", BonePose(offset=(0, -0.05, 0.12)))
        b.add_bone(toe, f"toe_end{s}", BonePose(offset=(0, 0, 0.05)))
        b.add_bone(b.root(), f"pelvis{s}", BonePose(offset=(0.06 * s, 0.05, -0.03)))
    b.add_bone(head, "jaw", BonePose(offset=(0, -0.03, 0.08)))
    b.add_bone(b.root(), "tail", BonePose(offset=(0, 0.02, -0.1)))
    skel = b.build()
    F = 32
    phase = 2 * np.pi * np.arange(F) / F
    rot = np.zeros((F, skel.n_bones, 4))
    rot[..., 3] = 1.0
    for name, amp, sign in (("thigh-1", 0.5, 1), ("thigh1", 0.5, -1), ("arm-1", 0.4, -1), ("arm1", 0.4, 1)):
        half = 0.5 * amp * sign * np.sin(phase)
        rot[:, skel.index(name)] = np.stack([np.sin(half), 0 * half, 0 * half, np.cos(half)], -1)
    root = np.zeros((F, 3))
    root[:, 1] = 0.95
    return skel, rot, None, root


def _walk_cycle():
    try:
        from loci_ecs.procedural import humanoid, make_cycle

        skel = humanoid()
        clip = make_cycle("walk", skel)
        return skel, clip.rotations, clip.translations, clip.root_positions
    except Exception as err:  # the procedural module is optional for this benchmark
        print(f"# loci_ecs.procedural unavailable ({type(err).__name__}); using a stand-in humanoid", file=sys.stderr)
        return _fallback_walk()


def _crowd(n: int, rng: np.random.Generator):
    skel, local_rot, local_trans, root = _walk_cycle()
    rot, pos = local_to_model(skel, local_rot, local_trans, root)
    root_xz = pos[:, :1, :].copy()
    root_xz[..., 1] = 0.0
    pos = pos - root_xz  # walk in place: the grid stays framed
    side = int(math.ceil(math.sqrt(n)))
    spacing = 1.3
    gx, gz = np.meshgrid(np.arange(side), np.arange(side))
    offsets = np.zeros((side * side, 3))
    offsets[:, 0] = (gx.ravel() - (side - 1) / 2) * spacing
    offsets[:, 2] = (gz.ravel() - (side - 1) / 2) * spacing
    offsets = offsets[:n] + rng.uniform(-0.2, 0.2, size=(n, 3)) * [1, 0, 1]
    phase = rng.integers(0, rot.shape[0], n)
    tints = rng.uniform(0.35, 0.95, size=(n, 3)).astype(np.float32)
    return skel, rot.astype(np.float32), pos.astype(np.float32), offsets.astype(np.float32), phase, tints


def bench(renderer: Renderer, n: int, frames: int, warmup: int, seed: int = 0, shot: str | None = None,
          zoom: float = 1.0) -> dict:
    rng = np.random.default_rng(seed)
    skel, cyc_rot, cyc_pos, offsets, phase, tints = _crowd(n, rng)
    B = skel.n_bones
    rot = np.empty((n, B, 4), np.float32)  # bank-like buffers, allocated once
    pos = np.empty((n, B, 3), np.float32)
    F = cyc_rot.shape[0]

    def gather(frame: int) -> None:
        idx = (phase + frame) % F
        np.take(cyc_rot, idx, axis=0, out=rot)
        np.take(cyc_pos, idx, axis=0, out=pos)
        np.add(pos, offsets[:, None, :], out=pos)

    renderer.clear()
    gather(0)
    renderer.submit(skel, rot, pos, tints)
    renderer.camera.yaw, renderer.camera.pitch = 30.0, 28.0
    renderer.frame_scene()
    renderer.set_scale(1.0)
    renderer.camera.zoom(zoom)
    sim_t, draw_t = 0.0, 0.0
    for f in range(warmup + frames):
        t0 = time.perf_counter()
        gather(f)
        t1 = time.perf_counter()
        stats = renderer.draw()
        renderer.finish()
        t2 = time.perf_counter()
        if f >= warmup:
            sim_t += t1 - t0
            draw_t += t2 - t1
    if shot:
        from PIL import Image

        # A palette PNG keeps the README image small (the scene has few distinct colours).
        Image.fromarray(renderer.read_pixels()[..., :3]).quantize(128).save(shot, optimize=True)
    return {"actors": n, "bones": B, "instances": stats.instances, "draw_calls": stats.draw_calls,
            "render_fps": frames / draw_t, "render_ms": 1000 * draw_t / frames, "gather_ms": 1000 * sim_t / frames}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actors", type=int, nargs="+", default=[100, 1000, 10000])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--no-reflection", action="store_true")
    ap.add_argument("--no-floor", action="store_true")
    ap.add_argument("--joints", action="store_true")
    ap.add_argument("--shot", default=None, help="save the last frame of the last run as this PNG")
    ap.add_argument("--zoom", type=float, default=1.0, help="camera distance factor after framing (< 1: closer)")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.split("x"))
    r = Renderer(w, h, "headless", reflection=not args.no_reflection, floor=not args.no_floor, joints=args.joints)
    from pyglet.gl import gl_info

    print(f"# {gl_info.get_renderer()} | {w}x{h} | reflection {'off' if args.no_reflection else 'on'} | "
          f"floor {'off' if args.no_floor else 'on'} | load avg {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus")
    print(f"{'actors':>7} {'instances':>9} {'draws':>5} {'render fps':>10} {'render ms':>9} {'gather ms':>9}")
    for i, n in enumerate(args.actors):
        res = bench(r, n, args.frames, args.warmup, shot=args.shot if i == len(args.actors) - 1 else None,
                    zoom=args.zoom)
        print(f"{res['actors']:>7} {res['instances']:>9} {res['draw_calls']:>5} {res['render_fps']:>10.1f} "
              f"{res['render_ms']:>9.2f} {res['gather_ms']:>9.2f}", flush=True)
    r.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
