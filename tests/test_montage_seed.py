"""The seed's first script, run verbatim on the real ACCAD Female1 files through the Simulation.

Stated bound for "no pose jump": at 120 Hz no bone may turn more per step than 1.5 x the fastest
per-step turn found in any of the five source clips (scaled to the same step). The same run with
the crossfades removed must break that bound, so the test can fail.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loci_ecs.math import quat_angle

SEED = Path(__file__).resolve().parent.parent / "demos" / "scripts" / "montage.xml"
DT = 1 / 120


@pytest.fixture(scope="module")
def clip_dir(bvh_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("seed")
    (root / "female").mkdir()
    for f in bvh_dir.glob("accad_Female1_*.bvh"):
        (root / "female" / f.name.removeprefix("accad_")).symlink_to(f)
    return root


def run_montage(script_path, clip_dir, loops=1.15):
    from loci_ecs.script import load_script
    from loci_ecs.systems.simulation import Simulation

    script = load_script(script_path, search_paths=[clip_dir])
    sim = Simulation()
    sim.spawn_script(script)
    bank = sim.banks[0]
    period = float(bank.template.seq_period[0])
    rots, weights, pos, speed = [], [], [], []
    for _ in range(int(loops * period / DT)):
        sim.step(DT)
        rots.append(bank.local_rotations[0].astype(np.float64).copy())
        weights.append(bank.state.weight[0].copy())
        pos.append(bank.position[0, [0, 2]].copy())
        speed.append(np.linalg.norm(bank.linear_velocity[0]))
    return script, bank.template, np.array(rots), np.array(weights), np.array(pos), np.array(speed)


def source_bound(script):
    fastest = 0.0
    for clip in script.clips.values():
        q = clip.rotations
        fastest = max(fastest, float(np.degrees(quat_angle(q[1:], q[:-1])).max()) * DT / clip.frame_time)
    return 1.5 * fastest


def test_stages_play_their_clip_lengths_with_500ms_crossfades(clip_dir):
    script, t, _, w, _, _ = run_montage(SEED, clip_dir)
    names = [st for st in script.clips]
    durations = np.array([script.clips[n].duration for n in names])
    np.testing.assert_allclose(t.stage_len, durations, rtol=1e-6)
    np.testing.assert_allclose(t.stage_overlap, 0.5)
    np.testing.assert_allclose(t.stage_start[1:], np.cumsum(durations - 0.5)[:-1], atol=1e-4)
    times = (np.arange(len(w)) + 1) * DT
    for k in range(1, 5):
        start = t.stage_start[k]
        inside = (times > start + 0.5 + DT) & (times < start + t.stage_len[k] - 0.5 - DT)
        assert np.allclose(w[inside, k], 1.0, atol=1e-5), f"stage {k} not alone inside its span"
        fade = (times > start + DT) & (times < start + 0.5 - DT)
        np.testing.assert_allclose(w[fade, k], (times[fade] - start) / 0.5, atol=0.02)
        np.testing.assert_allclose(w[fade, k] + w[fade, k - 1], 1.0, atol=1e-5)
    # the loop back: the first stage's overlap blends the last stage into the cartwheel again
    period = t.seq_period[0]
    back = (times > period + DT) & (times < period + 0.5 - DT)
    assert back.any()
    np.testing.assert_allclose(w[back, 0], (times[back] - period) / 0.5, atol=0.02)


def test_no_pose_jump_including_the_loop_point(clip_dir):
    script, t, rots, _, _, _ = run_montage(SEED, clip_dir)
    step = np.degrees(quat_angle(rots[1:], rots[:-1])).max(axis=1)
    bound = source_bound(script)
    assert step.max() <= bound, f"largest step {step.max():.2f} deg > bound {bound:.2f} deg"


def test_without_crossfades_the_same_bound_fails(clip_dir, tmp_path):
    hard = tmp_path / "hard.xml"
    hard.write_text(SEED.read_text().replace('overlap="500"', 'overlap="0"'))
    script, _, rots, _, _, _ = run_montage(hard, clip_dir)
    step = np.degrees(quat_angle(rots[1:], rots[:-1])).max(axis=1)
    assert step.max() > source_bound(script)


def test_root_keeps_moving_forward_through_transitions(clip_dir):
    script, t, _, _, pos, speed = run_montage(SEED, clip_dir)
    times = (np.arange(len(pos)) + 1) * DT
    disp = np.diff(pos, axis=0)
    fastest = max(np.linalg.norm(np.diff(c.root_positions[:, [0, 2]], axis=0), axis=1).max() / c.frame_time
                  for c in script.clips.values())
    assert np.linalg.norm(disp, axis=1).max() <= 1.5 * fastest * DT  # no snap anywhere, loop point included
    for start in list(t.stage_start[1:]) + [t.seq_period[0]]:
        win = (times[1:] > start) & (times[1:] < start + 0.5)
        d = disp[win]
        assert np.all(speed[1:][win] > 0), "the root stopped during a transition"
        # forward: consecutive steps never reverse direction, and the window makes net progress
        assert np.all(np.sum(d[1:] * d[:-1], axis=1) > 0)
        assert np.linalg.norm(d.sum(axis=0)) > 0.5 * np.linalg.norm(d, axis=1).sum()
