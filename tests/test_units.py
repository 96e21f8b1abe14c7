"""Length units: load_bvh(scale=...), unit detection on the real corpus, and the info report."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs import forward_kinematics
from loci_ecs.errors import LociValueError
from loci_ecs.io import load_bvh
from loci_ecs.io.units import detect_unit

# corpus groups of human mocap and the unit each is known to be in (MANIFEST sources)
HUMANS = {"accad_": "cm", "mixamo_": "cm", "bandai_": "cm", "xia_neutral": "cmu", "xia_rest": "cmu",
          "cmu_01_01": "cmu", "cmu_walk": "cmu", "sl_walk": "in", "sl_run": "in", "sst_": "cm", "tcd_": "cm",
          "rokoko_": "cm", "assimp_": "cm", "pymo_": "in"}


def test_scale_multiplies_every_length(bvh_dir):
    path = bvh_dir / "bandai_dataset-2_walk_normal_001.bvh"
    raw, m = load_bvh(path), load_bvh(path, scale=0.01)
    assert m.scale == 0.01
    np.testing.assert_allclose(forward_kinematics(m, [0, 50]), 0.01 * forward_kinematics(raw, [0, 50]), atol=1e-9)
    np.testing.assert_allclose(m.clip.rotations, raw.clip.rotations)
    for k, off in raw.end_sites.items():
        np.testing.assert_allclose(m.end_sites[k], 0.01 * off)
    with pytest.raises(LociValueError):
        load_bvh(path, scale="metres")
    with pytest.raises(LociValueError):
        load_bvh(path, scale=-1.0)


def test_auto_units_on_the_corpus(bvh_dir):
    seen = set()
    for path in sorted(bvh_dir.glob("*.bvh")):
        want = next((u for prefix, u in HUMANS.items() if path.name.startswith(prefix)), None)
        if want is None:
            continue
        m = load_bvh(path, scale="auto")
        assert m.detected_unit == want and m.unit == "m", path.name
        h = detect_unit(m).height  # measured again, now in metres
        # joints + End Sites; the Bandai walks crouch a little (1.29 m the lowest)
        assert 1.25 <= h <= 2.1, (path.name, h)
        seen.add(want)
    assert seen == {"cm", "cmu", "in"}


def test_non_humans_are_reported_not_forced(bvh_dir):
    ele = load_bvh(bvh_dir / "truebones_elephant_idle1_6ch.bvh", scale="auto")
    assert ele.detected_unit == "unknown" and ele.unit is None and ele.scale == 1.0
    crab_raw = load_bvh(bvh_dir / "truebones_crab_dance.bvh")
    crab = load_bvh(bvh_dir / "truebones_crab_dance.bvh", scale="auto")
    assert crab.scale == 1.0  # already metres: not stretched to a human height
    np.testing.assert_allclose(crab.skeleton.rest_offsets, crab_raw.skeleton.rest_offsets)


def test_info_reports_units_and_motion_root(bvh_dir):
    from loci_ecs.demos.info import describe

    lines = describe(load_bvh(bvh_dir / "bandai_dataset-2_walk_normal_001.bvh"))
    assert any(s.startswith("units: detected cm (scale 0.01") for s in lines)
    assert "motion root: Hips (bone 1)" in lines
    lines = describe(load_bvh(bvh_dir / "truebones_elephant_idle1_6ch.bvh"))
    assert any(s.startswith("units: unknown") for s in lines)
