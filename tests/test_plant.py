"""Planted feet between frames: the dip measurement and the packing-time resampling that removes it."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.contacts import skeleton_size
from loci_ecs.fk import local_to_model
from loci_ecs.motion import ClipLibrary
from loci_ecs.motion.plant import interpolation_dip, upsample_for_contacts
from loci_ecs.procedural import humanoid, locomotion_clips

SKEL = humanoid()
CLIPS = locomotion_clips(SKEL)


def mm(x, skel=SKEL):
    return x * 1.7 / skeleton_size(skel) * 1000.0


def brute_dip(skel, clip, sub=16):
    """Sample the packed path finely with the library's own sampler (SampledClip nlerp) and FK."""
    from loci_ecs.contacts import find_feet

    joints = [j for f in find_feet(skel) for j in f.joints]
    _, pos = local_to_model(skel, clip.rotations, None, clip.root_positions)
    y = pos[:, joints, 1]
    near = y - y.min(0) < 0.012 * skeleton_size(skel)
    worst = 0.0
    rot, root = np.empty((skel.n_bones, 4)), np.empty(3)
    for i in range(clip.n_frames - 1):
        ok = near[i] & near[i + 1]
        if not ok.any():
            continue
        low = np.minimum(y[i], y[i + 1])
        for k in range(1, sub):
            clip.sample((i + k / sub) * clip.frame_time, rot, root)
            _, p = local_to_model(skel, rot, None, root)
            worst = max(worst, float((low - p[joints, 1])[ok].max()))
    return worst


def test_dip_matches_a_fine_brute_force_sampling():
    run = CLIPS["run"]
    d = interpolation_dip(SKEL, run.rotations, run.root_positions, sub=16)
    assert d == pytest.approx(brute_dip(SKEL, run), rel=1e-6, abs=1e-9)
    assert mm(d) > 2.0  # the 30 fps run really dips (the fix below has something to fix)


@pytest.mark.parametrize("name", ["walk", "run"])
def test_resampling_keeps_planted_feet_above_their_recorded_height(name):
    clip = CLIPS[name]
    up, rep = upsample_for_contacts(SKEL, clip)
    assert rep.factor >= 2 and mm(rep.before) > 0.5
    assert mm(rep.after) <= 0.5 and mm(brute_dip(SKEL, up, sub=8)) <= 0.5
    np.testing.assert_allclose(up.rotations[::rep.factor], clip.rotations, atol=1e-9)  # through the frames
    np.testing.assert_allclose(up.root_positions[::rep.factor], clip.root_positions, atol=1e-9)
    assert up.duration == pytest.approx(clip.duration) and up.markers == clip.markers
    same, r2 = upsample_for_contacts(SKEL, clip, tolerance=1.0)  # tolerant: nothing to do
    assert same is clip and r2.factor == 1


def test_accad_run_dip_before_and_after(bvh_dir):
    from loci_ecs.io import load_bvh

    m = load_bvh(bvh_dir / "accad_Female1_C03_Run.bvh")
    up, rep = upsample_for_contacts(m.skeleton, m.clip)
    assert mm(rep.before, m.skeleton) > 3.0 and mm(rep.after, m.skeleton) <= 0.5


def test_library_hook_reports_dips_and_resamples():
    lib = ClipLibrary(SKEL, {"run": CLIPS["run"], "idle": CLIPS["idle"]}, floor_contact=True)
    rep = lib.dips[lib.clip_id("run")]
    assert rep.factor >= 2 and lib.n_frames[0] == (CLIPS["run"].n_frames - 1) * rep.factor + 1
    assert lib.duration[0] == pytest.approx(CLIPS["run"].duration)
    assert ClipLibrary(SKEL, {"run": CLIPS["run"]}).dips == (None,)
