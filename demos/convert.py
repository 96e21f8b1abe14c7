"""``loci-ecs convert IN.bvh OUT.glb``: a BVH take as glTF (one node per joint, a skin over them,
one LINEAR animation); ``.gltf`` gets an embedded buffer. ``--validate`` reloads the written file
and checks that its skeleton and frames equal the take's."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="BVH file")
    parser.add_argument("output", help="glTF file to write (.glb binary or .gltf with an embedded buffer)")
    parser.add_argument("--validate", action="store_true", help="reload the output and compare joint positions")


def run(args: argparse.Namespace) -> int:
    from loci_ecs.fk import local_to_model
    from loci_ecs.io import BvhError, load_bvh
    from loci_ecs.io.gltf import GltfError, load_gltf, save_gltf

    src, dst = Path(args.input), Path(args.output)
    if not src.is_file():
        print(f"loci-ecs convert: no such file: {src}", file=sys.stderr)
        return 2
    if dst.suffix.lower() not in (".glb", ".gltf"):
        print(f"loci-ecs convert: the output must end in .glb or .gltf, got {dst.name}", file=sys.stderr)
        return 2
    try:
        mocap = load_bvh(src)
    except BvhError as err:
        print(f"loci-ecs convert: {err}", file=sys.stderr)
        return 2
    clip = mocap.clip
    if not clip.name:
        import dataclasses
        clip = dataclasses.replace(clip, name=src.stem)
    dst.parent.mkdir(parents=True, exist_ok=True)
    save_gltf(dst, mocap.skeleton, clip)
    print(f"{src.name} -> {dst}: {mocap.skeleton.n_bones} joints, {clip.n_frames} frames at "
          f"{1.0 / clip.frame_time:.1f} fps, {dst.stat().st_size} bytes")
    if args.validate:
        try:
            back = load_gltf(dst).mocap(0, rate=1.0 / clip.frame_time)
        except GltfError as err:
            print(f"loci-ecs convert: the written file does not load: {err}", file=sys.stderr)
            return 1
        _, p0 = local_to_model(mocap.skeleton, clip.rotations, clip.translations, clip.root_positions)
        c1 = back.clip
        _, p1 = local_to_model(back.skeleton, c1.rotations, c1.translations, c1.root_positions)
        n = min(p0.shape[0], p1.shape[0])
        err = float(np.abs(p0[:n] - p1[:n]).max())
        size = float(np.ptp(p0[0], axis=0).max())
        ok = p0.shape == p1.shape and err <= 1e-4 * max(size, 1.0)
        print(f"validate: {'ok' if ok else 'MISMATCH'}, worst joint difference {err:.3g} (figure size {size:.3g})")
        return 0 if ok else 1
    return 0
