"""Loop seams: measurement, closing, the library hook, and the ACCAD walk looped in a Simulation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _quality import record, vertical_pops
from loci_ecs.animtree import Clip, Tree
from loci_ecs.motion import ClipLibrary, SampledClip
from loci_ecs.motion.seams import SEAM_FACTOR, close_seam, measure_seam
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.skeleton import Skeleton

SKEL = Skeleton(["root", "a", "b"], [-1, 0, 1], np.ones((3, 3)))


def smooth_clip(n=61, jump=0.0, seed=0):
    """A slow random-walk clip (small frame steps); ``jump`` radians/metres added at the seam."""
    rng = np.random.default_rng(seed)
    rv = np.cumsum(rng.normal(0, 0.01, (n, 3, 3)), axis=0)
    rv[:, :, 0] += np.linspace(0.0, jump, n)[:, None]
    q = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(n, 3, 4)
    root = np.zeros((n, 3))
    root[:, 1] = 1.0 + np.linspace(0.0, jump, n) + rng.normal(0, 1e-3, n)
    return q, root


def periodic_clip(n=61):
    u = np.linspace(0.0, 1.0, n)
    rv = 0.3 * np.sin(2 * np.pi * u)[:, None, None] * np.array([1.0, 0.5, -0.2])[None, None, :] * np.ones((1, 3, 1))
    q = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(n, 3, 4)
    root = np.zeros((n, 3))
    root[:, 1] = 1.0 + 0.02 * np.cos(4 * np.pi * u)
    return q, root


def test_measure_seam_against_scipy_angles():
    q, root = smooth_clip(jump=0.6)
    rep = measure_seam(q, root)
    want = max((Rotation.from_quat(q[0, b]).inv() * Rotation.from_quat(q[-1, b])).magnitude() for b in range(3))
    assert rep.pose_error == pytest.approx(want, abs=1e-6)
    assert rep.height_error == pytest.approx(root[-1, 1] - root[0, 1])
    steps = [(Rotation.from_quat(q[k + 1, b]).inv() * Rotation.from_quat(q[k, b])).magnitude()
             for k in range(len(q) - 1) for b in range(3)]
    assert rep.max_step_angle == pytest.approx(max(steps), abs=1e-6)
    assert rep.bad()
    assert not measure_seam(q[:5], root[:5]).bad(factor=1e6)  # negative control for bad()


def test_procedural_cycles_loop_cleanly():
    lib = ClipLibrary(humanoid(), locomotion_clips(humanoid()))
    for name in lib.names:
        rep = lib.seam(name)
        assert not rep.bad() and rep.pose_error < 1e-5 and abs(rep.height_error) < 1e-6, (name, rep)


def test_close_seam_makes_the_last_frame_the_first_and_leaves_the_rest():
    q, root = smooth_clip(jump=0.8)
    out, p = close_seam(q, root, 1 / 30, window=0.2)
    k = 6  # 0.2 s at 30 fps
    np.testing.assert_allclose(out[:-k], q[:-k], atol=0)
    np.testing.assert_allclose(p[:-k], root[:-k], atol=0)
    np.testing.assert_allclose(np.abs(np.sum(out[-1] * q[0], axis=-1)), 1.0, atol=1e-9)
    assert p[-1, 1] == pytest.approx(root[0, 1])
    after = measure_seam(out, p)
    assert after.pose_error < 1e-6 and not after.bad()
    # the fade spreads the offset: no frame step in the window is larger than the seam split k ways plus
    # the clip's own step
    before = measure_seam(q, root)
    assert after.max_step_angle < before.pose_error / k * 1.6 + before.max_step_angle
    with pytest.raises(ValueError, match="seam window"):
        close_seam(q, root, 1 / 30, window=0.0)


def test_library_closes_only_requested_bad_seams():
    q, root = smooth_clip(jump=0.8)
    good_q, good_root = periodic_clip()
    clips = {"bad": SampledClip(1 / 30, q, root), "good": SampledClip(1 / 30, good_q, good_root)}
    plain = ClipLibrary(SKEL, clips, root_motion=False)
    fixed = ClipLibrary(SKEL, clips, root_motion=False, loop_seams=True, seam_window=0.1)
    assert plain.seam("bad").bad() and not plain.seam("bad").closed
    assert fixed.seam("bad").closed and not fixed.seam("good").closed
    sl = fixed.frames("bad")
    assert np.abs(np.abs(np.sum(fixed.rotations[sl][-1] * fixed.rotations[sl][0], -1)) - 1).max() < 1e-6
    assert np.array_equal(fixed.rotations[fixed.frames("good")], plain.rotations[plain.frames("good")])
    assert np.array_equal(fixed.root_xz, plain.root_xz)  # planar travel untouched
    only = ClipLibrary(SKEL, clips, root_motion=False, loop_seams=["good"])
    assert not only.seam("bad").closed
    with pytest.raises(ValueError, match="unknown clips"):
        ClipLibrary(SKEL, clips, loop_seams=["nope"])


def _looped_walk(bvh_dir, loop_seams):
    from loci_ecs.io import load_bvh
    from loci_ecs.systems.simulation import Simulation

    mocap = load_bvh(bvh_dir / "accad_Female1_B03_Walk1.bvh")
    sim = Simulation()
    lib = sim.add_clips(mocap.skeleton, {"walk": mocap.clip}, loop_seams=loop_seams)
    e = sim.spawn_actor(mocap.skeleton, Tree(Clip("walk")))
    rec = record(sim, e, mocap.skeleton, seconds=10.0, events=False)
    sim.close()
    once = int(lib.duration[0] / rec.dt) - 2  # the first pass, before the first seam
    own = np.linalg.norm(np.diff(rec.pos[:once], axis=0), axis=-1).max()
    return vertical_pops(rec), own, lib


def test_looped_accad_walk_has_no_vertical_pop_with_seam_blending(bvh_dir):
    pops, own, lib = _looped_walk(bvh_dir, True)
    assert lib.seam("walk").closed
    assert pops.max() <= SEAM_FACTOR * own, (pops.max(), own)
    raw, own_raw, _ = _looped_walk(bvh_dir, False)  # negative control: the raw seam pops
    assert raw.max() > SEAM_FACTOR * own_raw


def test_info_reports_the_loop_seam(bvh_dir, capsys):
    from loci_ecs.demos.cli import main

    assert main(["info", str(bvh_dir / "accad_Female1_B03_Walk1.bvh")]) == 0
    line = next(s for s in capsys.readouterr().out.splitlines() if s.startswith("loop: "))
    assert "bad" in line and "deg" in line


def test_a_take_of_one_and_a_half_cycles_is_trimmed_to_one(bvh_dir):
    from loci_ecs.io import load_bvh
    from loci_ecs.motion.seams import trim_to_cycles
    from loci_ecs.systems.simulation import Simulation

    run = load_bvh(bvh_dir / "accad_Female1_C03_Run.bvh")
    sim = Simulation()
    lib = sim.add_clips(run.skeleton, {"run": run.clip}, loop_seams=True)
    t0, t1 = lib.loop_windows[0]
    downs = [(lib.marker_time[m], lib.marker_bone[m]) for m in range(lib.n_markers)
             if lib.marker_names[lib.marker_name_id[m]] == "foot_down"]
    assert len(downs) == 2 and downs[0][0] == 0.0 and downs[0][1] != downs[1][1]  # left, right: one cycle
    assert lib.duration[0] == pytest.approx(t1 - t0) and t1 - t0 < run.clip.duration - 0.3
    same, window = trim_to_cycles(SampledClip(1 / 30, *smooth_clip()))  # no markers: untouched
    assert window == (0.0, 2.0) and same.n_frames == 61
    sim.close()
