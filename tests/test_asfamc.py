"""ASF/AMC loading: bad input first, then the CMU pairs against their BVH conversion and scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.fk import forward_kinematics
from loci_ecs.io import AsfAmcError, load_asf_amc, load_bvh, save_bvh

ASF = """:version 1.10
:units
  length 1
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name up
     direction 0 1 0
     length 2
     axis 0 0 30 XYZ
     dof rx ry rz
     limits (-180 180)
            (-180 180)
            (-180 180)
  end
  begin
     id 2
     name tip
     direction 1 0 0
     length 1
     axis 10 0 0 XYZ
     dof rx
  end
:hierarchy
  begin
    root up
    up tip
  end
"""
AMC = """:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 10 20 30
up 5 -15 25
tip 40
2
root 0 0 0 0 0 0
up 0 0 0
tip 0
"""


def write(tmp_path, asf=ASF, amc=AMC):
    (tmp_path / "s.asf").write_text(asf)
    (tmp_path / "s.amc").write_text(amc)
    return tmp_path / "s.asf", tmp_path / "s.amc"


@pytest.mark.parametrize("asf,amc,line,message", [
    (ASF, AMC.replace("up 5 -15 25", "up 5 -15"), 5, "expected 3 values for 'up'"),
    (ASF, AMC.replace("tip 40", "tip abc"), 6, "expected a number for 'tip', found 'abc'"),
    (ASF, AMC.replace("tip 40", "toe 40"), 6, "expected a bone from the ASF, found 'toe'"),
    (ASF, "root 1 2 3 4 5 6\n", 1, "expected a frame number"),
    (ASF.replace("direction 0 1 0", "direction 0 x 0"), AMC, 14, "expected a number for direction"),
    (ASF.replace("    up tip", "    up toe"), AMC, 33, "expected a bone from :bonedata, found 'toe'"),
    (ASF.replace("dof rx ry rz", "dof rx rq"), AMC, 17, "expected dof among"),
])
def test_bad_input_raises_with_line(tmp_path, asf, amc, line, message):
    a, m = write(tmp_path, asf, amc)
    with pytest.raises(AsfAmcError) as info:
        load_asf_amc(a, m)
    assert info.value.line == line and message in str(info.value)
    assert isinstance(info.value, ValueError)


def test_missing_file(tmp_path):
    with pytest.raises(AsfAmcError):
        load_asf_amc(tmp_path / "no.asf", tmp_path / "no.amc")


def test_small_file_matches_hand_maths(tmp_path):
    m = load_asf_amc(*write(tmp_path))
    assert m.skeleton.names == ("root", "up", "tip") and m.clip.n_frames == 2
    np.testing.assert_allclose(m.skeleton.rest_offsets, [[0, 0, 0], [0, 0, 0], [0, 2, 0]])
    np.testing.assert_allclose(m.end_sites[2], [1, 0, 0])
    # independent reference: fixed-axis XYZ = scipy extrinsic "xyz"; local = C M C^-1
    root = Rotation.from_euler("xyz", [10, 20, 30], degrees=True)
    c_up = Rotation.from_euler("xyz", [0, 0, 30], degrees=True)
    up = c_up * Rotation.from_euler("xyz", [5, -15, 25], degrees=True) * c_up.inv()
    c_tip = Rotation.from_euler("xyz", [10, 0, 0], degrees=True)
    tip = c_tip * Rotation.from_euler("x", 40, degrees=True) * c_tip.inv()
    pos = forward_kinematics(m)[0]
    p_tip = np.array([1, 2, 3]) + (root * up).apply([0, 2, 0])
    np.testing.assert_allclose(pos[2], p_tip, atol=1e-12)
    end = p_tip + (root * up * tip).apply([1, 0, 0])
    world_tip = Rotation.from_quat(m.clip.rotations[0, 0]) * Rotation.from_quat(m.clip.rotations[0, 1]) \
        * Rotation.from_quat(m.clip.rotations[0, 2])
    np.testing.assert_allclose(pos[2] + world_tip.apply(m.end_sites[2]), end, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(m)[1], [[0, 0, 0], [0, 0, 0], [0, 2, 0]], atol=1e-12)


@pytest.fixture(scope="module")
def cmu(shared_data):
    d = shared_data / "asfamc"
    return load_asf_amc(d / "01.asf", d / "01_01.amc"), load_bvh(shared_data / "bvh" / "cmu_01_01_full.bvh")


def test_cmu_01_01_matches_its_bvh_conversion(cmu):
    """BVH frame k+1 == AMC frame k. Same units; the BVH moves neck and clavicles to the base of the
    thorax (zero OFFSETs), so compare every bone's world direction, and positions where the chains agree."""
    amc, bvh = cmu
    assert amc.clip.n_frames == 2751 and bvh.clip.n_frames == 2752
    assert amc.skeleton.parents.tolist() == bvh.skeleton.parents.tolist()
    pa = forward_kinematics(amc)
    pb = forward_kinematics(bvh)[1:]
    par = amc.skeleton.parents
    da, db = pa[:, 1:] - pa[:, par[1:]], pb[:, 1:] - pb[:, par[1:]]
    la, lb = np.linalg.norm(da, axis=-1), np.linalg.norm(db, axis=-1)
    both = (la > 1e-6) & (lb > 1e-6)
    cos = np.sum(da * db, -1)[both] / (la * lb)[both]
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01  # measured 0.00044 degrees
    height = np.ptp(pb[0, :, 1])
    same_chain = np.arange(14)  # root, both legs, lowerback..thorax: identical offsets in both files
    np.testing.assert_allclose(amc.skeleton.rest_offsets[same_chain], bvh.skeleton.rest_offsets[same_chain], atol=1e-4)
    assert np.abs(pa[:, same_chain] - pb[:, same_chain]).max() < 1e-3 * height
    # and the test can fail: a one-frame shift is visible
    assert np.abs(forward_kinematics(bvh)[:-1, same_chain] - pa[:, same_chain]).max() > 1e-3 * height


def test_cmu_11_01_loads_and_saves_as_bvh(shared_data, tmp_path):
    d = shared_data / "asfamc"
    m = load_asf_amc(d / "11.asf", d / "11_01.amc")
    assert m.clip.n_frames == 597 and m.warnings == []
    save_bvh(m, tmp_path / "11.bvh")
    again = load_bvh(tmp_path / "11.bvh")
    np.testing.assert_allclose(forward_kinematics(again), forward_kinematics(m), atol=1e-4)
