"""The motion-matching ECS stage against the pure-core MatchingPlayer run side by side."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.animtree import Clip, Tree
from loci_ecs.matching import MatchingPlayer, build_database
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.systems.matching import attach_motion_matching
from loci_ecs.systems.simulation import Simulation


@pytest.fixture(scope="module")
def content():
    s = humanoid()
    clips = locomotion_clips(s)
    return s, clips, build_database(clips, s, scheduler="serial")


def _desires(rng, n, steps):
    vel = np.zeros((steps, n, 2))
    yaw = np.zeros((steps, n))
    for a in range(n):
        cut = rng.integers(20, steps - 20)
        v0, v1 = rng.uniform(-1.5, 1.5, 2), rng.uniform(-1.5, 1.5, 2)
        vel[:cut, a], vel[cut:, a] = v0, v1
        yaw[:cut, a], yaw[cut:, a] = np.arctan2(v0[0], v0[1]), np.arctan2(v1[0], v1[1])
    return vel, yaw


def test_stage_matches_the_player_and_survives_despawns(content):
    skeleton, clips, db = content
    rng = np.random.default_rng(4)
    n, steps, dt = 6, 150, 1 / 60
    pos = rng.uniform(-5, 5, (n, 2))
    head = rng.uniform(-np.pi, np.pi, n)
    sim = Simulation()
    mm = attach_motion_matching(sim, db, skeleton, clips)
    ids = mm.spawn(n, positions=pos, headings=head)
    other = sim.spawn_actor(skeleton, Tree(Clip("walk")), clips=clips)   # a tree actor in its own bank
    ref = MatchingPlayer(db, n, positions=pos, yaws=head)
    ref.state.timer[:] = 0.0
    ref.force_search[:] = True
    vel, yaw = _desires(rng, n, steps)
    alive = list(range(n))
    for i in range(steps):
        for a in alive:
            sim.field(int(ids[a]), "desired_velocity")[:] = vel[i, a]
            sim.field(int(ids[a]), "desired_yaw")[...] = yaw[i, a]
        ref.desired_velocity[:] = vel[i]
        ref.desired_yaw[:] = yaw[i]
        sim.step(dt)
        ref.step(dt)
        if i == 60:   # swap-remove: the last row moves into actor 1's slot
            sim.despawn(int(ids[1]))
            alive.remove(1)
    moved = 0.0
    for a in alive:
        e = int(ids[a])
        pose = sim.pose(e)
        tr = sim.transform(e)
        np.testing.assert_allclose(sim.actor(e).bank.local_rotations[sim.actor(e).index], ref.local_rotations[a],
                                   atol=1e-6)
        np.testing.assert_allclose([tr.position[0], tr.position[2]], ref.state.root_xz[a], atol=1e-9)
        assert abs(tr.heading - ref.state.root_yaw[a]) < 1e-9
        assert int(sim.field(e, "mm_frame")) == int(ref.frame[a])
        moved += np.linalg.norm(ref.state.root_xz[a] - pos[a])
        assert pose is not None
    assert moved > 1.0                       # they travelled: the comparison is not of idle actors
    # the tree actor still blends and moves by its own clip
    tr = sim.transform(other)
    assert np.linalg.norm([tr.position[0], tr.position[2]]) > 0.5


def test_tree_actor_is_unaffected_by_the_stage(content):
    skeleton, clips, db = content
    a = Simulation()
    attach_motion_matching(a, db, skeleton, clips).spawn(3)
    ea = a.spawn_actor(skeleton, Tree(Clip("walk")), clips=clips)
    b = Simulation()
    eb = b.spawn_actor(skeleton, Tree(Clip("walk")), clips=clips)
    for _ in range(40):
        a.step(1 / 60)
        b.step(1 / 60)
    pa, pb = a.actor(ea), b.actor(eb)
    np.testing.assert_array_equal(pa.bank.local_rotations[pa.index], pb.bank.local_rotations[pb.index])
    np.testing.assert_array_equal(a.transform(ea).position, b.transform(eb).position)


def test_footstep_batches_fire_for_walking_actors(content):
    """The clips' own foot_down / foot_up markers, in the anim-event batches tree actors use."""
    skeleton, clips, db = content
    sim = Simulation()
    mm = attach_motion_matching(sim, db, skeleton, clips)
    ids = mm.spawn(4, positions=np.zeros((4, 2)))
    got = {"foot_down": 0, "foot_up": 0, "mm_foot_down": 0}
    for name in got:
        sim.on_event(name, lambda b, name=name: got.__setitem__(name, got[name] + len(b)))
    for e in ids:
        sim.field(int(e), "desired_velocity")[:] = (0.0, 1.4)
    for _ in range(240):
        sim.step(1 / 60)
    # 4 s of walking: several steps per actor, each foot touching down and lifting
    assert got["foot_down"] >= 4 * 3 and got["foot_up"] >= 4 * 3
    assert got["mm_foot_down"] == 0   # the old contact-flag events are gone


def test_wrong_skeleton_is_refused(content):
    skeleton, clips, db = content
    from loci_ecs.errors import LociValueError
    other = db.__class__.__new__(db.__class__)
    other.__dict__.update(db.__dict__)
    other.bone_names = db.bone_names[:-1]
    with pytest.raises(LociValueError, match="bones differ"):
        attach_motion_matching(Simulation(), other, skeleton, clips)


def _frame_peaks(content, n, frames=6):
    import tracemalloc

    skeleton, clips, db = content
    rng = np.random.default_rng(9)
    sim = Simulation()
    mm = attach_motion_matching(sim, db, skeleton, clips)
    mm.spawn(n, positions=rng.uniform(-50, 50, (n, 2)), headings=rng.uniform(-np.pi, np.pi, n))
    bank = sim.banks[0]
    yaw = rng.uniform(-np.pi, np.pi, n)
    bank.field("desired_velocity")[:] = 1.4 * np.stack([np.sin(yaw), np.cos(yaw)], 1)
    bank.field("desired_yaw")[:] = yaw
    batch_bytes = [0]

    def count(batch):   # the batch's own arrays, and the event-sized temporaries the event stage splits them from
        batch_bytes[0] += 3 * (batch.entity.nbytes + batch.marker.nbytes + batch.time.nbytes)

    sim.on_event("anim_event", count)
    for _ in range(90):   # past the spawn frame, the first searches and the start from idle
        sim.step(1 / 60)
    peaks, events = [], 0
    tracemalloc.start()
    try:
        for _ in range(frames):
            batch_bytes[0] = 0
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
            sim.step(1 / 60)
            peaks.append(tracemalloc.get_traced_memory()[1] - base - batch_bytes[0])
            events += batch_bytes[0]
    finally:
        tracemalloc.stop()
    assert events > 0   # footstep batches were built and dispatched while measuring
    return max(peaks)


def test_steady_frame_allocates_nothing_that_scales_with_actors(content):
    """8,000 matching actors: beyond the event batches (copies a handler may keep, sized by the
    events, subtracted here with the event stage's event-sized temporaries) a frame allocates small
    bookkeeping only, never
    per-actor temporaries (an (n, 2) bool alone is 16 KB here; the old flatnonzero(~ready) and
    contact comparison made several)."""
    peak = _frame_peaks(content, 8000)
    assert peak < 8 * 1024, f"a frame allocated {peak} bytes for 8000 actors besides its event batches"


def test_tree_actors_carry_no_matching_state(content):
    """The mm_* and input fields live in the matching bank only (add_field(templates=...))."""
    skeleton, clips, db = content
    plain = Simulation()
    e0 = plain.spawn_actor(skeleton, Tree(Clip("walk")), clips=clips)
    sim = Simulation()
    mm = attach_motion_matching(sim, db, skeleton, clips)
    ids = mm.spawn(2)
    e1 = sim.spawn_actor(skeleton, Tree(Clip("walk")), clips=clips)
    tree_bank, mm_bank = sim.actor(e1).bank, sim.actor(int(ids[0])).bank
    assert not [name for name in tree_bank.fields if name.startswith("mm_") or name == "desired_velocity"]
    assert tree_bank.bytes_per_actor() == plain.actor(e0).bank.bytes_per_actor()
    assert mm_bank.bytes_per_actor() - tree_bank.bytes_per_actor() > 1000   # what a tree actor used to carry
