"""B5 skinned rendering (B3 with glTF humanoids): headless EGL, 1280x720, reflection and floor on.

A grid of skinned glTF characters (default CesiumMan: 19 bones, 3,273 vertices, 4,672 triangles)
each at its own phase of the file's walk. Per frame we time (a) the pose gather (stand-in for the
simulation, reported apart), (b) the palette kernel (``character.palettes``: what SkinningSystem
does each step) and (c) the renderer: palette + tint upload, the instanced draws, glFinish.
fps = 1000 / (b + c). Prints medians and the draw calls per frame (constant in the actor count).

    .venv/bin/python benchmarks/bench_skinned.py                        # 100 and 1000 actors
    .venv/bin/python benchmarks/bench_skinned.py --actors 100 1000 10000 --model RiggedFigure/RiggedFigure.glb
"""

from __future__ import annotations

import argparse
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


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--actors", type=int, nargs="+", default=[100, 1000])
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--model", default="CesiumMan/CesiumMan.glb", help="path, or relative to shared/data/gltf")
    p.add_argument("--size", default="1280x720")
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
    print(f"{path.name}: {c.n_bones} bones, {sum(pt.n_vertices for pt in c.parts)} vertices, "
          f"{sum(pt.n_triangles for pt in c.parts)} triangles; {w}x{h}, reflection + floor; {r.mode}")
    print(f"{'actors':>7} {'gather ms':>10} {'palette ms':>11} {'render ms':>10} {'fps':>7} {'draws':>6}")
    rng = np.random.default_rng(0)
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
        gather, palette, render, draws = [], [], [], 0
        for f in range(a.frames + 3):
            t0 = time.perf_counter()
            k = (phase + f) % clip.n_frames
            np.take(mr, k, axis=0, out=rot)
            np.add(mp[k], offset, out=pos)
            t1 = time.perf_counter()
            c.palettes(rot, pos, pal)
            t2 = time.perf_counter()
            r.clear()
            r.submit_skinned(c, pal, tints, pos)
            if f == 0:
                r.frame_scene()
            r.draw()
            r.finish()
            t3 = time.perf_counter()
            draws = r.stats.draw_calls
            if f >= 3:  # warm-up: compile, first uploads
                gather.append(t1 - t0); palette.append(t2 - t1); render.append(t3 - t2)
        g, pl, rd = (1e3 * float(np.median(x)) for x in (gather, palette, render))
        print(f"{n:>7} {g:>10.2f} {pl:>11.2f} {rd:>10.2f} {1e3 / (pl + rd):>7.1f} {draws:>6}", flush=True)
    if a.shot:
        from loci_ecs.render.output import save_png

        save_png(a.shot, r.read_pixels())
    r.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
