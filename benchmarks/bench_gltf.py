"""glTF / skinning / retarget benchmark.

- load_gltf on each Khronos sample model (median of 5 loads);
- BVH -> save_gltf -> load_gltf for one corpus take;
- bone_matrices + skin_vertices for N actors of CesiumMan (19 bones, 3,273 vertices, 4 influences)
  and of a synthetic 8-influence mesh, single thread, median per frame;
- Retargeter.rotations for a batch of ACCAD walk frames onto CesiumMan.

    python benchmarks/bench_gltf.py [--actors N] [--data PATH]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from loci_ecs.fk import local_to_model
from loci_ecs.io import load_bvh, load_gltf, save_gltf
from loci_ecs.retarget import Retargeter
from loci_ecs.skinning import bone_matrices, skin_mesh, skin_vertices


def median_time(fn, repeat: int = 7) -> float:
    fn()  # warm up (numba compile, caches)
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--actors", type=int, default=100)
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    args = ap.parse_args()
    gdir = args.data / "gltf"
    for f in sorted(gdir.glob("*/*.gl*")):
        print(f"load_gltf {f.name:28s} {median_time(lambda: load_gltf(f), 5) * 1e3:8.1f} ms")
    m = load_bvh(args.data / "bvh" / "accad_Female1_B03_Walk1.bvh")
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "w.glb"
        t_save = median_time(lambda: save_gltf(p, m.skeleton, m.clip), 5)
        t_load = median_time(lambda: load_gltf(p).sampled_clip(0, 0, rate=1 / m.clip.frame_time), 5)
    print(f"ACCAD walk ({m.clip.n_frames} frames, {m.skeleton.n_bones} bones): save {t_save * 1e3:.1f} ms, "
          f"load+resample {t_load * 1e3:.1f} ms")

    asset = load_gltf(gdir / "CesiumMan" / "CesiumMan.glb")
    skin = asset.skins[0]
    mesh = skin_mesh(asset.meshes[0])
    clip = asset.sampled_clip(0, 0)
    n = args.actors
    frames = np.random.default_rng(0).integers(0, clip.n_frames, n)
    mr, mp = local_to_model(skin.skeleton, clip.rotations[frames], clip.translations[frames], clip.root_positions[frames])
    pal = np.empty((n, skin.n_bones, 4, 4), dtype=np.float32)
    out = np.empty((n, mesh.positions.shape[0], 3), dtype=np.float32)
    t_pal = median_time(lambda: bone_matrices(mr, mp, skin.inverse_bind_matrices, out=pal))
    t_skin = median_time(lambda: skin_vertices(pal, mesh, out=out))
    nv = mesh.positions.shape[0]
    print(f"CesiumMan x{n}: bone_matrices {t_pal * 1e3:.3f} ms, skin_vertices {t_skin * 1e3:.2f} ms "
          f"({t_skin / (n * nv) * 1e9:.1f} ns/vertex, 4 influences)")
    rng = np.random.default_rng(1)
    j8 = np.stack([rng.permutation(skin.n_bones)[:8] for _ in range(nv)])
    w8 = rng.random((nv, 8))
    mesh8 = skin_mesh(mesh.positions, j8, w8, mesh.normals)
    t8 = median_time(lambda: skin_vertices(pal, mesh8, out=out))
    print(f"8-influence mesh x{n}: skin_vertices {t8 * 1e3:.2f} ms ({t8 / (n * nv) * 1e9:.1f} ns/vertex)")

    r = Retargeter(m.skeleton, skin.skeleton)
    rot = m.clip.rotations
    t_r = median_time(lambda: r.rotations(rot), 5)
    print(f"Retargeter.rotations ACCAD -> CesiumMan, {rot.shape[0]} frames: {t_r * 1e3:.2f} ms "
          f"({t_r / rot.shape[0] * 1e6:.1f} us/frame)")


if __name__ == "__main__":
    main()
