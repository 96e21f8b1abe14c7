"""Soak: 100,000 frames of 100 actors stay finite, unit-length and flat in memory."""

from __future__ import annotations

import os

import numpy as np
import pytest

from loci_ecs.animtree import Blend, BlendSpace1D, Clip, Tree
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.systems.simulation import Simulation


def _rss_bytes() -> int:
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc for RSS")
def test_soak_100k_frames():
    skel = humanoid()
    clips = locomotion_clips(skel)
    loco = BlendSpace1D("speed", (Clip("idle"), Clip("walk"), Clip("run")), thresholds=(0.0, 1.4, 3.5))
    tree = Tree(Blend((loco, Clip("turn_left"), Clip("turn_right")), weights="turn"),
                params={"speed": 1.0, "turn": (1.0, 0.0, 0.0)})
    sim = Simulation()
    rng = np.random.default_rng(3)
    for i in range(100):
        sim.spawn_actor(skel, tree, clips=clips, position=tuple(rng.normal(0, 10, 2)),
                        params={"speed": float(rng.uniform(0, 3.5))})
    steps = [0]
    sim.on_event("foot_down", lambda b: steps.__setitem__(0, steps[0] + len(b)))
    bank = sim.banks[0]
    speed_cols = bank.template.param_slice("speed")
    turn_cols = bank.template.param_slice("turn")
    rss_mid = None
    for frame in range(100_000):
        if frame % 600 == 0:  # new wander targets every 10 s, written straight into the bank
            bank.state.params[: bank.n, speed_cols] = rng.uniform(0, 3.5, (bank.n, 1))
            x = rng.uniform(-1, 1, bank.n)
            turn = np.stack([1 - np.abs(x), np.maximum(x, 0), np.maximum(-x, 0)], 1)
            bank.state.params[: bank.n, turn_cols] = turn
        sim.step(1 / 60)
        if frame == 10_000:
            rss_mid = _rss_bytes()
    n = bank.n
    assert np.all(np.isfinite(bank.local_rotations[:n])) and np.all(np.isfinite(bank.model_positions[:n]))
    assert np.all(np.isfinite(bank.position[:n])) and np.all(np.isfinite(bank.heading[:n]))
    norms = np.linalg.norm(bank.model_rotations[:n].astype(np.float64), axis=-1)
    assert np.max(np.abs(norms - 1.0)) < 1e-5
    norms = np.linalg.norm(bank.local_rotations[:n].astype(np.float64), axis=-1)
    assert np.max(np.abs(norms - 1.0)) < 1e-5
    growth = _rss_bytes() - rss_mid
    assert growth < 8 * 2**20, f"RSS grew by {growth / 2**20:.1f} MiB between frame 10k and 100k"
    assert steps[0] > 0
