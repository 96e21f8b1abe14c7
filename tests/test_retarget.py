"""Retargeting: name tables, the batched transfer against per-frame calls, and real walks (ACCAD,
CMU BVH) onto the glTF sample humanoids, checked by bone directions and foot contacts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.contacts import foot_contacts
from loci_ecs.fk import forward_kinematics, local_to_model
from loci_ecs.io import load_bvh
from loci_ecs.io.gltf import load_gltf
from loci_ecs.io.mocap import Mocap
from loci_ecs.procedural.humanoid import humanoid
from loci_ecs.retarget import CONVENTIONS, Retargeter, detect_convention, joint_map, rotation_between

WALKS = {"accad": "accad_Female1_B03_Walk1.bvh", "cmu": "cmu_walk_bvhmatlab_mixedEOL.bvh"}
TARGETS = {"CesiumMan": "CesiumMan/CesiumMan.glb", "RiggedFigure": "RiggedFigure/RiggedFigure.glb"}


@pytest.fixture(scope="module")
def gltf_skeletons(shared_data: Path):
    d = shared_data / "gltf"
    if not d.is_dir():
        pytest.skip(f"{d} not found")
    return {k: load_gltf(d / v).skins[0].skeleton for k, v in TARGETS.items()}


@pytest.fixture(scope="module")
def walks(bvh_dir: Path):
    return {k: load_bvh(bvh_dir / v) for k, v in WALKS.items()}


def test_rotation_between():
    rng = np.random.default_rng(0)
    u, v = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    v[0] = -u[0]  # antiparallel
    q = rotation_between(u, v)
    got = Rotation.from_quat(q).apply(u / np.linalg.norm(u, axis=1, keepdims=True))
    np.testing.assert_allclose(got, v / np.linalg.norm(v, axis=1, keepdims=True), atol=1e-12)


def test_conventions_detected(bvh_dir, gltf_skeletons):
    assert detect_convention(humanoid()) == "procedural"
    assert detect_convention(load_bvh(bvh_dir / "mixamo_Standard_Walk.bvh").skeleton) == "mixamo"
    assert detect_convention(load_bvh(bvh_dir / "swat_namespaced_6ch.bvh").skeleton) == "mixamo"  # mixamorig:
    assert detect_convention(load_bvh(bvh_dir / WALKS["accad"]).skeleton) == "accad"
    for sk in gltf_skeletons.values():
        assert detect_convention(sk) == "cesium"
        assert len(joint_map(sk)) == 19  # every canonical joint but the two clavicles
    cmu = load_bvh(bvh_dir / WALKS["cmu"]).skeleton
    m = joint_map(cmu, "cmu")
    assert cmu.names[m["chest"]] == "Spine1" and cmu.names[m["l_thigh"]] == "LeftUpLeg"
    assert set(CONVENTIONS) >= {"procedural", "mixamo", "accad", "cmu", "cesium"}


def test_identity_retarget_reproduces_the_motion(walks):
    m = walks["accad"]
    r = Retargeter(m.skeleton, m.skeleton)
    rot = r.rotations(m.clip.rotations[:40])
    _, a = local_to_model(m.skeleton, rot)
    _, b = local_to_model(m.skeleton, m.clip.rotations[:40])
    # unmapped joints (ToSpine) keep their rest pose, so compare the mapped ones
    np.testing.assert_allclose(a[:, r.mapped_target_bones], b[:, r.mapped_target_bones], atol=2.0)  # cm


def test_batched_equals_per_frame(walks, gltf_skeletons):
    m = walks["cmu"]
    r = Retargeter(m.skeleton, gltf_skeletons["CesiumMan"])
    rng = np.random.default_rng(4)
    frames = rng.choice(m.clip.n_frames, 12, replace=False)
    batched = r.rotations(m.clip.rotations[frames])
    for k, f in enumerate(frames):
        one = r.rotations(m.clip.rotations[f:f + 1])[0]
        np.testing.assert_allclose(np.abs(np.sum(one * batched[k], -1)), 1.0, atol=1e-12)


def _directions(r: Retargeter, src: Mocap, out_clip) -> tuple[np.ndarray, list[str]]:
    """Angle (degrees) between source and target world bone directions, (n_frames, n_dir_pairs)."""
    ps = forward_kinematics(src)
    _, pt = local_to_model(r.target, out_clip.rotations, None, out_clip.root_positions)
    angles, labels = [], []
    for p in r.pairs:
        if p.source_child < 0:
            continue
        ds = ps[:, p.source_child] - ps[:, p.source]
        dt = pt[:, p.target_child] - pt[:, p.target]
        c = np.sum(ds * dt, -1) / (np.linalg.norm(ds, axis=-1) * np.linalg.norm(dt, axis=-1))
        angles.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
        labels.append(r.target.names[p.target])
    return np.stack(angles, axis=1), labels


@pytest.mark.parametrize("walk", sorted(WALKS))
@pytest.mark.parametrize("target", sorted(TARGETS))
def test_walk_onto_gltf_humanoid(walks, gltf_skeletons, walk, target):
    src = walks[walk]
    tgt = gltf_skeletons[target]
    r = Retargeter(src.skeleton, tgt)
    out = r.clip(src.clip)
    ang, labels = _directions(r, src, out)
    assert len(labels) >= 13  # CMU: Spine1 -> Neck has zero length, so the chest has no direction
    worst = ang.max(axis=0)
    assert worst.max() < 10.0, dict(zip(labels, worst.round(2)))
    # negative control: without the rest alignment the (A-pose vs T-pose) arms are far off
    r0 = Retargeter(src.skeleton, tgt, align_rest=False)
    ang0, _ = _directions(r0, src, r0.clip(src.clip))
    assert ang0.max() > 20.0
    # feet: contact frames kept (the project's own detector on both), target feet grounded in contact
    ps = forward_kinematics(src)
    _, pt = local_to_model(tgt, out.rotations, None, out.root_positions)
    smap, tmap = joint_map(src.skeleton), joint_map(tgt)
    chain = lambda m, s: [m[f"{s}_foot"], m[f"{s}_toe"]]
    _, cs_all = foot_contacts(src.skeleton, src.clip, feet=[chain(smap, "l"), chain(smap, "r")])
    _, ct_all = foot_contacts(tgt, out, feet=[chain(tmap, "l"), chain(tmap, "r")])
    leg_t = r._leg_length(local_to_model(tgt, tgt.bind_rotations)[1], r.canonical, 1)
    leg_s = r._leg_length(local_to_model(src.skeleton, src.skeleton.bind_rotations)[1], r.canonical, 0)
    report = {}
    for k, side in enumerate(("l", "r")):
        cs, ct = cs_all[:, k], ct_all[:, k]
        assert 0.15 < cs.mean() < 0.9  # the take really has stance and swing phases
        agree = float(np.mean(cs == ct))
        assert agree > 0.9, (side, agree)
        # ankle height over its lowest stance height, in leg lengths: the target's follows the
        # source's (capture floors are not level, so the source's own is not ~0 either)
        ht = pt[:, tmap[f"{side}_foot"], 1]
        hs = ps[:, smap[f"{side}_foot"], 1]
        lift_t = (ht[cs] - ht[cs].min()) / leg_t
        lift_s = (hs[cs] - hs[cs].min()) / leg_s
        report[side] = dict(agree=round(agree, 3), lift_t=round(float(np.median(lift_t)), 4),
                            lift_s=round(float(np.median(lift_s)), 4),
                            diff_max=round(float(np.abs(lift_t - lift_s).max()), 4))
        assert np.abs(lift_t - lift_s).max() < 0.03
        # flat-footed (lowest tenth of the stance frames; heel-off raises the ankle), the target ankle
        # is at its own rest ankle height: on the ground, neither sunk into it nor floating
        rest_ankle = local_to_model(tgt, tgt.bind_rotations)[1][tmap[f"{side}_foot"], 1]
        flat = float(np.percentile(ht[cs], 10))
        report[side]["flat_ankle_minus_rest_m"] = round(flat - rest_ankle, 4)
        report[side]["stance_ankle_median_minus_rest_m"] = round(float(np.median(ht[cs])) - rest_ankle, 4)
        assert abs(flat - rest_ankle) < 0.05 * leg_t, str(report)  # CMU's floor rises ~6% of a leg
        assert abs(flat - rest_ankle) < 0.02, str(report)  # the bar: within 2 cm (both models in metres)
    # facing: the hips' forward direction (left-right x up) matches the source's
    def forward(pos, m):
        side = pos[:, m["l_thigh"]] - pos[:, m["r_thigh"]]
        up = pos[:, m["spine"]] - pos[:, m["hips"]]
        f = np.cross(side, up)
        f[:, 1] = 0.0
        return f / np.linalg.norm(f, axis=1, keepdims=True)
    facing = np.degrees(np.arccos(np.clip(np.sum(forward(ps, smap) * forward(pt, tmap), 1), -1, 1)))
    assert facing.max() < 10.0, facing.max()
    # root motion scaled by the leg ratio
    hs_idx, ht_idx = r.canonical["hips"]
    travel_s = np.linalg.norm(ps[-1, hs_idx, [0, 2]] - ps[0, hs_idx, [0, 2]])
    travel_t = np.linalg.norm(pt[-1, ht_idx, [0, 2]] - pt[0, ht_idx, [0, 2]])
    np.testing.assert_allclose(travel_t, r.leg_ratio * travel_s, rtol=1e-6)
    print(f"{walk}->{target}: worst bone angle {worst.max():.3f} deg; feet "
          f"{report}")


def test_user_mapping_overrides(walks, gltf_skeletons):
    src = walks["accad"]
    tgt = gltf_skeletons["RiggedFigure"]
    # swap the arms on purpose: the target's left arm follows the source's right arm
    swap = {"LeftArm": "arm_joint_R_1", "RightArm": "arm_joint_L_1"}
    r = Retargeter(src.skeleton, tgt, mapping=swap)
    pairs = {tgt.names[p.target]: src.skeleton.names[p.source] for p in r.pairs}
    assert pairs["arm_joint_R_1"] == "LeftArm" and pairs["arm_joint_L_1"] == "RightArm"
    out = r.rotations(src.clip.rotations[:5])
    assert out.shape == (5, tgt.n_bones, 4)
    with pytest.raises(KeyError):
        Retargeter(src.skeleton, tgt, mapping={"NoSuchBone": "arm_joint_R_1"})
