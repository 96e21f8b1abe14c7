"""B5 skinned rendering (B3 with glTF humanoids): headless EGL, 1280x720, reflection and floor on.

A grid of skinned glTF characters (default CesiumMan: 19 bones, 3,273 vertices, 4,672 triangles)
each at its own phase of the file's walk, framed whole by the camera. Per frame we time (a) the
pose gather (stand-in for the simulation, reported apart), (b) the palette kernel
(``character.palettes``: what SkinningSystem does each step) and (c) the renderer: palette + tint
upload, culling and level-of-detail choice, the instanced draws, glFinish (wall time, and the
process CPU time of (c), which a busy shared machine inflates less). fps = 1000 / (b + c).
Prints medians, the draw calls, skinned instances and triangles of a frame.

``--compare`` draws every frame twice, alternating: once as configured and once at full detail
without culling (``lod_tolerance = 0``, no frustum or back-face culling: the work of the renderer
before levels of detail), and reports both, same run, same frames.

    .venv/bin/python benchmarks/bench_skinned.py                        # 100 and 1000 actors
    .venv/bin/python benchmarks/bench_skinned.py --actors 100 1000 --model RiggedFigure/RiggedFigure.glb --compare
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from loci_ecs.character import load_character  # noqa: E402
from loci_ecs.fk import local_to_model  # noqa: E402
from loci_ecs.systems.render import Renderer  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "gltf"


def _frame(r, c, pal, tints, pos, first):
    t0, c0 = time.perf_counter(), time.process_time()
    r.clear()
    r.submit_skinned(c, pal, tints, pos)
    if first:
        r.frame_scene()
    r.draw()
    r.finish()
    return time.perf_counter() - t0, time.process_time() - c0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--actors", type=int, nargs="+", default=[100, 1000])
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--model", default="CesiumMan/CesiumMan.glb", help="path, or relative to shared/data/gltf")
    p.add_argument("--size", default="1280x720")
    p.add_argument("--lod-tolerance", type=float, default=None, help="pixels (default: the renderer's)")
    p.add_argument("--compare", action="store_true", help="also draw each frame at full detail, no culling")
    p.add_argument("--shot", default=None, help="save the last frame of the largest run to this PNG")
    a = p.parse_args()
    path = Path(a.model) if Path(a.model).is_file() else Path(os.environ.get("LOCI_GLTF", DATA)) / a.model
    c = load_character(path)
    clip = next(iter(c.clips.values()))
    mr, mp = local_to_model(c.skeleton, clip.rotations, clip.translations, clip.root_positions)
    mp = mp - mp[:, :1] * np.array([1.0, 0.0, 1.0])  # walk in place: the grid stays put
    mr, mp = mr.astype(np.float32), mp.astype(np.float32)
    w, h = (int(v) for v in a.size.split("x"))
    r = Renderer(w, h, "headless")
    if a.lod_tolerance is not None:
        r.lod_tolerance = a.lod_tolerance
    configs = [("new", r)]
    if a.compare:
        full = Renderer(w, h, "headless")
        full.lod_tolerance, full.cull_instances, full.cull_back_faces = 0.0, False, False
        configs.append(("full", full))
    levels = [pt.lods.triangles(i) for pt in c.parts for i in range(pt.lods.n_levels)]
    print(f"{path.name}: {c.n_bones} bones, {sum(pt.n_vertices for pt in c.parts)} vertices, "
          f"{sum(pt.n_triangles for pt in c.parts)} triangles (levels {levels}); {w}x{h}, reflection + floor; "
          f"{r.mode}; lod_tolerance {r.lod_tolerance} px")
    print(f"{'actors':>7} {'config':>6} {'gather ms':>10} {'palette ms':>11} {'render ms':>10} {'cpu ms':>7} "
          f"{'fps':>7} {'draws':>6} {'inst':>6} {'triangles':>10}")
    rng = np.random.default_rng(0)
    gc.freeze()  # numba's and llvmlite's long-lived objects: keep the collector from re-walking them
    for n in a.actors:
        side = math.ceil(math.sqrt(n))
        spacing = 1.2 * float(np.ptp(mp[0], axis=0).max())
        grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * spacing
        offset = np.zeros((n, 1, 3), np.float32)
        offset[:, 0, 0], offset[:, 0, 2] = grid[:, 0], grid[:, 1]
        phase = rng.integers(0, clip.n_frames, n)
        rot = np.empty((n, c.n_bones, 4), np.float32)
        pos = np.empty((n, c.n_bones, 3), np.float32)
        pal = np.empty((n, c.n_bones, 3, 4), np.float32)
        tints = rng.uniform(0.3, 0.9, (n, 3)).astype(np.float32)
        gather, palette = [], []
        render = {name: [] for name, _ in configs}
        cpu = {name: [] for name, _ in configs}
        for f in range(a.frames + 3):
            t0 = time.perf_counter()
            k = (phase + f) % clip.n_frames
            np.take(mr, k, axis=0, out=rot)
            np.add(mp[k], offset, out=pos)
            t1 = time.perf_counter()
            c.palettes(rot, pos, pal)
            t2 = time.perf_counter()
            for name, rr in configs[::1 if f % 2 else -1]:  # alternate which config goes first
                wall, proc = _frame(rr, c, pal, tints, pos, f == 0)
                if f >= 3:  # warm-up: compile, first uploads
                    render[name].append(wall)
                    cpu[name].append(proc)
            if f >= 3:
                gather.append(t1 - t0)
                palette.append(t2 - t1)
        g, pl = (1e3 * float(np.median(x)) for x in (gather, palette))
        for name, rr in configs:
            rd, cp = 1e3 * float(np.median(render[name])), 1e3 * float(np.median(cpu[name]))
            st = rr.stats
            print(f"{n:>7} {name:>6} {g:>10.2f} {pl:>11.2f} {rd:>10.2f} {cp:>7.1f} {1e3 / (pl + rd):>7.1f} "
                  f"{st.draw_calls:>6} {st.skinned_instances:>6} {st.triangles:>10}", flush=True)
    if a.shot:
        from loci_ecs.render.output import save_png

        r.window.switch_to()
        save_png(a.shot, r.read_pixels())
    for _, rr in configs:
        rr.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
