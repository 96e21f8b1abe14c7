"""Root motion on the real ACCAD turn clips: a turn turns by its own yaw per cycle, and a turn
faded out of a blend leaves only the walk's own heading changes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loci_ecs.animtree import Blend, Clip, Tree
from loci_ecs.systems.simulation import Simulation


def _heading_scipy(q):
    """Independent heading: the root's forward (+Z) axis projected on the ground, as an angle."""
    f = Rotation.from_quat(q).apply([0.0, 0.0, 1.0])
    return np.unwrap(np.arctan2(f[:, 0], f[:, 2]))


@pytest.fixture(scope="module")
def accad(bvh_dir):
    from loci_ecs.io import load_bvh

    turn = load_bvh(bvh_dir / "accad_Female1_B09_WalkTurnLeft90.bvh")
    walk = load_bvh(bvh_dir / "accad_Female1_B03_Walk1.bvh")
    return turn, walk


@pytest.mark.parametrize("file,expected_deg", [("accad_Female1_B09_WalkTurnLeft90.bvh", 90.0),
                                                ("accad_Female1_B12_WalkTurnRight90.bvh", -90.0),
                                                ("accad_Female1_C11_RunTurnLeft90.bvh", None)])
def test_turn_clip_turns_by_its_yaw_per_cycle(bvh_dir, file, expected_deg):
    from loci_ecs.io import load_bvh

    mocap = load_bvh(bvh_dir / file)
    clip = mocap.clip
    sim = Simulation()
    a = sim.spawn_actor(mocap.skeleton, Tree(Clip("turn")), clips={"turn": clip})
    lib = sim.banks[0].library
    yaw = lib.root_yaw[lib.frames(0)]
    clip_yaw = yaw[-1] - yaw[0]
    rng = np.random.default_rng(0)
    cycles = 2
    total = cycles * clip.duration
    cuts = np.sort(rng.uniform(0, total, 200))
    for dt in np.diff(np.concatenate([[0], cuts, [total]])):
        sim.step(float(dt))
    heading = sim.transform(a).heading
    assert heading == pytest.approx(cycles * clip_yaw, abs=1e-6)
    # the track's yaw agrees with an independent heading measure, and is about the 90 degrees of the name
    ref = _heading_scipy(clip.rotations[:, 0])
    assert np.degrees(abs((ref[-1] - ref[0]) - clip_yaw)) < 3.0
    if expected_deg is None:  # C11's take starts and ends inside the turn: ~59 degrees, still a left turn
        assert clip_yaw > np.radians(30)
    else:
        assert np.degrees(clip_yaw) == pytest.approx(expected_deg, abs=20.0)


def test_fading_the_turn_out_leaves_only_the_walks_heading(accad):
    turn, walk = accad
    assert turn.skeleton.same_topology(walk.skeleton)
    sim = Simulation()
    # start the turn leaf where the take turns fastest, so the blend really turns before it fades
    # (own clocks: in a sync group only the first member's start offset counts)
    yaw = _heading_scipy(turn.clip.rotations[:, 0])
    fastest = float(np.argmax(np.abs(np.gradient(yaw))) * turn.clip.frame_time)
    tree = Tree(Blend((Clip("walk"), Clip("turn", start=max(fastest - 0.75, 0.0))), weights="mix", sync=False),
                params={"mix": (0.0, 1.0)})
    a = sim.spawn_actor(turn.skeleton, tree, clips={"walk": walk.clip, "turn": turn.clip})
    for k in range(90):
        x = max(0.0, 1.0 - k / 60)
        sim.set_param(a, "mix", (1 - x, x))
        sim.step(1 / 60)
    h0 = sim.transform(a).heading
    assert abs(h0) > np.radians(10)  # it turned while the turn was weighted
    lib = sim.banks[0].library
    walk_leaf = 0
    t0 = float(sim.anim(a).playheads[walk_leaf])
    for _ in range(60):
        sim.step(1 / 60)
    t1 = float(sim.anim(a).playheads[walk_leaf])
    frames = lib.frames(lib.clip_id("walk"))
    times = np.arange(frames.stop - frames.start) * lib.frame_time[lib.clip_id("walk")]
    yaw = lib.root_yaw[frames]
    d = lib.duration[lib.clip_id("walk")]
    assert np.floor(t0 / d) == np.floor(t1 / d), "pick a window inside one walk cycle"
    expected = np.interp(t1 % d, times, yaw) - np.interp(t0 % d, times, yaw)
    assert sim.transform(a).heading - h0 == pytest.approx(expected, abs=1e-6)
