"""Bones with animated translations are drawn at their animated length (render/instances.py)."""

from __future__ import annotations

import numpy as np

from loci_ecs.io import load_bvh
from loci_ecs.motion import ClipLibrary
from loci_ecs.fk import local_to_model
from loci_ecs.render.instances import build_bone_geometry, write_instances


def _tips(geometry, inst):
    """World end points of each bone instance: centre -/+ its long semi-axis (column 0)."""
    c = inst[:, [3, 7, 11]]
    ax = inst[:, [0, 4, 8]]
    return c - ax, c + ax


def test_animated_bone_spans_its_joints(bvh_dir):
    m = load_bvh(bvh_dir / "truebones_elephant_idle1_6ch.bvh")
    sk, clip = m.skeleton, m.clip
    lib = ClipLibrary(sk, {"c": clip}, root_motion=False)
    assert lib.n_translated > 0
    frames = [0, 100, 200]
    mr, mp = local_to_model(sk, clip.rotations[frames], clip.translations[frames], clip.root_positions[frames])
    mr, mp = mr.astype(np.float32), mp.astype(np.float32)
    tints = np.ones((len(frames), 3), np.float32)
    for stretch, expect_exact in ((lib.translated_bones, True), ((), False)):
        g = build_bone_geometry(sk, stretch=stretch)
        out = np.zeros((len(frames) * g.per_actor, 16), np.float32)
        write_instances(g, mr, mp, tints, out)
        lo, hi = _tips(g, out)
        rows = [int(np.nonzero(g.bones == b)[0][0]) for b in lib.translated_bones]
        err = 0.0
        for a in range(len(frames)):
            for r, b in zip(rows, lib.translated_bones):
                i = a * g.per_actor + r
                err = max(err, np.abs(lo[i] - mp[a, sk.parents[b]]).max(), np.abs(hi[i] - mp[a, b]).max())
        if expect_exact:
            assert err < 1e-5 * 3.0
        else:  # negative control: rigid rest-length bones miss the animated joints
            assert err > 1e-3


def test_three_channel_geometry_has_no_stretch(bvh_dir):
    m = load_bvh(bvh_dir / "accad_Female1_B03_Walk1.bvh")
    assert build_bone_geometry(m.skeleton).stretch.size == 0
