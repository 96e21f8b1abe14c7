"""World joint positions of every corpus file agree with an independent per-joint scipy reference.

The reference reads the parse tree's raw channel values and does its own per-frame, per-joint
maths with ``scipy.spatial.transform.Rotation`` (never ``loci_ecs.math``), including position
channels on non-root joints (they replace the OFFSET) and per-joint mixed rotation orders.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import SHARED_DATA
from loci_ecs.fk import forward_kinematics
from loci_ecs.io import BvhDocument

FILES = sorted(p.name for p in (SHARED_DATA / "bvh").glob("*.bvh")) if SHARED_DATA else []
N_SAMPLE = 12


def reference_positions(doc: BvhDocument, frame: int) -> np.ndarray:
    row = doc.motion[frame]
    world_rot: list[Rotation] = []
    world_pos: list[np.ndarray] = []
    col = 0
    for joint in doc.joints:
        local_t = np.array(joint.offset, dtype=float)
        rot = Rotation.identity()
        for ch in joint.channels:
            v = row[col]
            col += 1
            axis = ch[0].lower()
            if ch.endswith("position"):
                local_t["xyz".index(axis)] = v
            else:
                rot = rot * Rotation.from_euler(axis, v, degrees=True)  # intrinsic: right-multiply
        if joint.parent < 0:
            world_rot.append(rot)
            world_pos.append(local_t)
        else:
            pr, pp = world_rot[joint.parent], world_pos[joint.parent]
            world_rot.append(pr * rot)
            world_pos.append(pp + pr.apply(local_t))
    return np.array(world_pos)


def skeleton_height(doc: BvhDocument) -> float:
    rest = np.zeros((len(doc.joints), 3))
    for i, j in enumerate(doc.joints):
        rest[i] = j.offset + (rest[j.parent] if j.parent >= 0 else 0)
    h = float(np.ptp(rest, axis=0).max())
    return h if h > 0 else 1.0


@pytest.mark.parametrize("name", FILES)
def test_world_positions_match_scipy_reference(name, bvh_dir):
    doc = BvhDocument.parse(bvh_dir / name)
    mocap = doc.compile()
    rng = np.random.default_rng(sum(map(ord, name)))
    F = doc.n_frames
    frames = np.arange(F) if F <= N_SAMPLE else np.sort(rng.choice(F, N_SAMPLE, replace=False))
    ours = forward_kinematics(mocap, frames)
    ref = np.array([reference_positions(doc, int(f)) for f in frames])
    tol = 1e-4 * skeleton_height(doc)
    err = np.abs(ours - ref).max()
    assert err <= tol, f"max error {err:.3g} > {tol:.3g}"


def test_reference_can_fail(bvh_dir):
    """The comparison notices a wrong convention (extrinsic instead of intrinsic angles)."""
    doc = BvhDocument.parse(bvh_dir / "cmu_14_14_short_armsZXY.bvh")
    mocap = doc.compile()
    ref = reference_positions(doc, 5)
    wrong = mocap.clip.rotations.copy()
    wrong[5, 1:] = wrong[5, 1:, [2, 1, 0, 3]].transpose(1, 0)  # scramble rotation axes
    from loci_ecs.fk import local_to_model
    _, pos = local_to_model(mocap.skeleton, wrong[5], mocap.clip.translations, mocap.clip.root_positions[5])
    assert np.abs(pos - ref).max() > 1e-2 * skeleton_height(doc)
