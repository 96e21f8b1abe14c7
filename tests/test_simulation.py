"""The ECS front door: spawn/despawn, handles, exactly-once events, root motion, bank integrity."""

from __future__ import annotations

import esper
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from _reference import brute
from loci_ecs.components import StaleHandleError
from loci_ecs.animtree import Blend, Clip, Tree
from loci_ecs.events import STEP_MARKERS
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.systems.simulation import Simulation


@pytest.fixture(scope="module")
def content():
    skel = humanoid()
    return skel, locomotion_clips(skel)


def walk_tree(speed="speed"):
    return Tree(Clip("walk", speed=speed, start="phase"), params={"speed": 1.0, "phase": 0.0})


def test_two_simulations_do_not_collide(content):
    skel, clips = content
    a, b = Simulation(), Simulation()
    a.spawn_actor(skel, walk_tree(), clips=clips)
    assert a.n_actors == 1 and b.n_actors == 0
    assert esper.current_world == "default"
    with pytest.raises(ValueError):
        Simulation(name=a.world.name)


def test_spawn_validates_inputs(content):
    skel, clips = content
    sim = Simulation()
    with pytest.raises(ValueError):
        sim.spawn_actor(skel, walk_tree(), clips=clips, position=(1.0, 2.0, 3.0, 4.0))
    with pytest.raises(ValueError):
        sim.spawn_actor(skel, walk_tree(), clips=clips, position=(np.nan, 0.0))
    with pytest.raises(KeyError):
        sim.spawn_actor(skel, walk_tree(), clips=clips, params={"nope": 1.0})
    assert sim.n_actors == 0  # a failed spawn leaves nothing behind
    with pytest.raises(ValueError):
        sim.step(float("nan"))


def test_handles_follow_swaps_and_go_stale(content):
    skel, clips = content
    sim = Simulation()
    tree = walk_tree()
    ids = [sim.spawn_actor(skel, tree, clips=clips, position=(float(i), 0.0)) for i in range(5)]
    transforms = {e: sim.transform(e) for e in ids}
    sim.despawn(ids[1])
    for e in ids:
        if e == ids[1]:
            with pytest.raises(StaleHandleError):
                _ = transforms[e].position
        else:
            assert transforms[e].position[0] == pytest.approx(ids.index(e))
    with pytest.raises(KeyError):
        sim.pose(ids[1])


def _record(sim):
    """Per-entity (prev_time, time, weight) rows and leaf tables for every bank."""
    snap = {}
    for bank in sim.banks:
        s = bank.state
        for i in range(bank.n):
            snap[int(bank.entity[i])] = (bank, s.prev_time[i].copy(), s.time[i].copy(), s.weight[i].copy())
    return snap


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1))
def test_events_fire_exactly_once_against_brute_force(content, seed):
    skel, clips = content
    rng = np.random.default_rng(seed)
    sim = Simulation()
    # a synced blend (one footstep per step from the leading leaf) and an unsynced one, side by side
    trees = [Tree(Blend((Clip("walk", speed="speed", start="phase"), Clip("run", speed="speed", start="phase")),
                        weights="mix", sync=sync), params={"speed": 1.0, "phase": 0.0, "mix": (0.5, 0.5)})
             for sync in (True, False)]
    dur = clips["walk"].duration

    def spawn():
        x = float(rng.choice([0.0, 0.1, 0.3, 0.5, 1.0]))
        return sim.spawn_actor(skel, trees[int(rng.integers(0, 2))], clips=clips, position=tuple(rng.normal(0, 5, 2)),
                               params={"speed": float(rng.choice([1.0, -1.0, 0.5, 2.0])),
                                       "phase": float(rng.uniform(0, dur)), "mix": (1 - x, x)})

    for _ in range(200):
        spawn()
    got: dict[tuple[int, int], int] = {}

    def on_any(batch):
        for e, m in zip(batch.entity.tolist(), batch.marker.tolist()):
            got[(e, m)] = got.get((e, m), 0) + 1

    sim.on_event("anim_event", on_any)
    want: dict[tuple[int, int], int] = {}
    feet: dict = {}  # each actor's feet's last group footstep: they alternate (loci_ecs.events)
    for _ in range(25):
        dt = float(rng.choice([0.0, 1e-4, 1 / 60, 0.2, dur * rng.uniform(1.0, 3.5)]))
        sim.step(dt)
        snap = _record(sim)
        for e, (bank, prev, cur, w) in snap.items():
            lib, t = bank.library, bank.template
            step = np.isin(np.asarray(lib.marker_names)[np.asarray(lib.marker_name_id)], list(STEP_MARKERS))
            shift = None
            if t.n_sync:  # the bank's step table is in marker-table row order; brute takes library order
                shift = np.empty_like(bank.step_shifts)
                shift[:, bank.markers.marker_id] = bank.step_shifts
            passed = brute(np.asarray(lib.marker_clip), np.asarray(lib.marker_time), np.asarray(lib.duration),
                           np.asarray(t.leaf_clip), np.asarray(t.leaf_loop), prev[None], cur[None], w[None],
                           sim.event_weight_threshold, np.asarray(t.leaf_sync), step, shift)
            for (_, l, m, x) in sorted(passed, key=lambda c: c[3]):  # in time: a group's footsteps alternate
                name, bone = lib.marker_names[int(lib.marker_name_id[m])], int(lib.marker_bone[m])
                if step[m] and bone >= 0 and t.leaf_sync[l] >= 0:
                    if feet.get((e, bone)) == name:
                        continue
                    feet[(e, bone)] = name
                want[(e, m)] = want.get((e, m), 0) + 1
        # random despawns and spawns between steps
        live = sim.entities()
        for e in rng.choice(live, size=min(len(live), int(rng.integers(0, 15))), replace=False):
            sim.despawn(int(e))
        for _ in range(int(rng.integers(0, 15))):
            spawn()
    assert got == want
    assert sum(got.values()) > 0
    assert {b.template.n_sync for b in sim.banks} == {0, 1}


def test_despawn_inside_an_event_handler(content):
    skel, clips = content
    sim = Simulation()
    tree = walk_tree()
    for i in range(20):
        sim.spawn_actor(skel, tree, clips=clips, params={"phase": 0.05 * i})
    seen = []

    def handler(batch):
        for ev in batch:
            seen.append(ev.entity)
            if sim.exists(ev.entity):
                sim.despawn(ev.entity)

    sim.on_event("foot_down", handler)
    for _ in range(120):
        sim.step(1 / 60)
    assert seen and sim.n_actors == 20 - len(set(seen))
    for bank in sim.banks:
        bank.check()


def test_plain_esper_handler_receives_batches(content):
    skel, clips = content
    sim = Simulation()
    sim.spawn_actor(skel, walk_tree(), clips=clips)
    got = []

    def handler(batch):
        got.append(len(batch))

    with sim.world:
        esper.set_handler("foot_down", handler)
    for _ in range(120):
        sim.step(1 / 60)
    with sim.world:
        esper.remove_handler("foot_down", handler)  # esper's weak-ref cleanup assumes the same world
    assert sum(got) >= 2


def _cycle(clips, name):
    from loci_ecs.procedural import CYCLE_INFO

    return CYCLE_INFO[name]


def test_walk_travels_n_cycles_with_constant_heading(content):
    skel, clips = content
    info = _cycle(clips, "walk")
    sim = Simulation()
    a = sim.spawn_actor(skel, walk_tree(), clips=clips, heading=0.3)
    dur = clips["walk"].duration
    n = 5
    steps = 300
    for _ in range(steps):
        sim.step(n * dur / steps)
    d = info.cycle_distance
    tr = sim.transform(a)
    assert abs(np.hypot(tr.position[0], tr.position[2]) - n * d) <= 1e-3 * d
    assert tr.heading == pytest.approx(0.3, abs=1e-9)
    # it walked along its heading
    assert np.arctan2(tr.position[0], tr.position[2]) == pytest.approx(0.3, abs=1e-3)


@pytest.mark.parametrize("name", ["turn_left", "turn_right"])
def test_turn_clip_turns_by_its_yaw_per_cycle(content, name):
    skel, clips = content
    info = _cycle(clips, name)
    sim = Simulation()
    a = sim.spawn_actor(skel, Tree(Clip(name)), clips=clips)
    dur = clips[name].duration
    for _ in range(180):
        sim.step(3 * dur / 180)
    assert sim.transform(a).heading == pytest.approx(3 * info.cycle_yaw, abs=1e-6)


def test_leaving_a_turn_for_a_walk_stops_turning(content):
    skel, clips = content
    sim = Simulation()
    tree = Tree(Blend((Clip("walk"), Clip("turn_left")), weights="mix"), params={"mix": (0.0, 1.0)})
    a = sim.spawn_actor(skel, tree, clips=clips)
    for k in range(120):
        x = max(0.0, 1.0 - k / 60)
        sim.set_param(a, "mix", (1 - x, x))
        sim.step(1 / 60)
    h = sim.transform(a).heading
    assert abs(h) > 0.05  # it did turn
    # The walk's pelvis twists within a cycle, so compare whole walk cycles: no net turn is left.
    dur = clips["walk"].duration
    for cycles in (1, 2, 3):
        for _ in range(60):
            sim.step(dur / 60)
        assert sim.transform(a).heading == pytest.approx(h, abs=1e-9)


def test_bank_integrity_under_random_spawn_and_despawn(content):
    skel, clips = content
    rng = np.random.default_rng(7)
    sim = Simulation()
    tree = walk_tree()
    live: dict[int, float] = {}  # entity -> marker value stored in its tint
    for op in range(10_000):
        if live and rng.random() < 0.45:
            e = int(rng.choice(list(live)))
            sim.despawn(e)
            del live[e]
        else:
            v = float(rng.random())
            e = sim.spawn_actor(skel, tree, clips=clips, tint=(v, v, v))
            live[e] = v
        if op % 500 == 0:
            sim.step(1 / 60)
        for bank in sim.banks:
            bank.check()
        if op % 50 == 0:
            for e, v in live.items():
                assert sim.actor(e).tint[0] == pytest.approx(v)
    assert sim.n_actors == len(live)


def test_steady_frame_allocates_nothing_that_scales_with_actors(content):
    """A frame of 4,000 actors may allocate small bookkeeping (event batches), never per-actor buffers."""
    import tracemalloc

    skel, clips = content
    sim = Simulation()
    tree = Tree(Blend((Clip("walk", start="phase"), Clip("run", start="phase")), weights="mix"),
                params={"phase": 0.0, "mix": (0.5, 0.5)})
    rng = np.random.default_rng(2)
    for _ in range(4000):
        sim.spawn_actor(skel, tree, clips=clips, params={"phase": float(rng.uniform(0, 1))})
    sim.on_event("foot_down", lambda batch: None)
    for _ in range(5):
        sim.step(1 / 60)
    tracemalloc.start()
    try:
        for _ in range(10):
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
            sim.step(1 / 60)
            peak = tracemalloc.get_traced_memory()[1] - base
            assert peak < 64 * 1024, f"a frame allocated {peak} bytes for 4000 actors"
    finally:
        tracemalloc.stop()
    assert sim.banks[0].bytes_per_actor() < 2048


def test_bvh_clips_get_footstep_events_without_authoring(bvh_dir):
    from loci_ecs.io import load_bvh

    mocap = load_bvh(bvh_dir / "accad_Female1_B03_Walk1.bvh")
    assert not mocap.clip.markers
    sim = Simulation()
    sim.spawn_actor(mocap.skeleton, Tree(Clip("walk")), clips={"walk": mocap.clip})
    assert not mocap.clip.markers  # the caller's clip is left alone
    feet = []
    sim.on_event("foot_down", lambda batch: feet.extend(ev.bone for ev in batch))
    for _ in range(int(mocap.clip.duration * 30)):
        sim.step(1 / 30)
    assert len(feet) >= 6 and {"LeftFoot", "RightFoot"} <= set(feet)
    assert all(a != b for a, b in zip(feet, feet[1:])), f"steps should alternate: {feet}"


def test_batch_spawn_equals_one_by_one(content):
    skel, clips = content
    tree = Tree(Blend((Clip("walk", start="phase"), Clip("run", start="phase")), weights="mix"),
                params={"phase": 0.0, "mix": (0.5, 0.5)})
    rng = np.random.default_rng(4)
    n = 50
    pos = rng.normal(0, 5, (n, 2))
    head = rng.uniform(-3, 3, n)
    phase = rng.uniform(0, 1, n)
    x = rng.uniform(0, 1, n)
    mix = np.stack([1 - x, x], 1)
    a, b = Simulation(), Simulation()
    ids = a.spawn_actors(skel, tree, n, positions=pos, headings=head, params={"phase": phase, "mix": mix}, clips=clips)
    one = [b.spawn_actor(skel, tree, position=tuple(pos[i]), heading=float(head[i]),
                         params={"phase": float(phase[i]), "mix": tuple(mix[i])}, clips=clips) for i in range(n)]
    for _ in range(20):
        a.step(1 / 60)
        b.step(1 / 60)
    for ea, eb in zip(ids, one):
        np.testing.assert_array_equal(a.pose(int(ea)).model_positions, b.pose(eb).model_positions)
    # one value for every row, and validation that leaves nothing behind
    c = Simulation()
    c.spawn_actors(skel, tree, 3, params={"mix": (0.2, 0.8)}, clips=clips)
    np.testing.assert_allclose(c.banks[0].state.params[:3, c.banks[0].template.param_slice("mix")], [[0.2, 0.8]] * 3)
    for bad in ({"positions": np.zeros((2, 2))}, {"headings": [0.0, np.inf, 0.0]}, {"params": {"mix": np.ones((3, 3))}},
                {"params": {"nope": 1.0}}):
        with pytest.raises((ValueError, KeyError)):
            c.spawn_actors(skel, tree, 3, clips=clips, **bad)
    assert c.n_actors == 3
    c.banks[0].check()


def test_new_clip_objects_under_old_names_are_not_served_from_the_old_library(content):
    """A hot-reloaded script hands over fresh clips with the same names: they must be packed anew."""
    import dataclasses

    skel, clips = content
    sim = Simulation()
    tree = walk_tree()
    a = sim.spawn_actor(skel, tree, clips=clips)
    b = sim.spawn_actor(skel, tree, clips=clips)
    assert sim.actor(a).bank is sim.actor(b).bank  # same clips: one library, one template, one bank
    slower = dict(clips, walk=dataclasses.replace(clips["walk"], frame_time=clips["walk"].frame_time * 2))
    c = sim.spawn_actor(skel, tree, clips=slower)
    assert sim.actor(c).bank is not sim.actor(a).bank
    lib = sim.actor(c).bank.library
    assert lib.duration[lib.clip_id("walk")] == pytest.approx(2 * clips["walk"].duration)


def test_bytes_per_actor_counts_stacked_additive_scratch(content):
    from loci_ecs.animtree import Additive

    skel, clips = content
    sim = Simulation()
    plain = sim.spawn_actor(skel, walk_tree(), clips=clips)
    layered = sim.spawn_actor(skel, Tree(Additive(Clip("walk"), Clip("idle"), reference="idle")), clips=clips)
    extra = sim.actor(layered).bank.bytes_per_actor() - sim.actor(plain).bank.bytes_per_actor()
    # two float64 group buffers of (B, 4) plus their roots (3,)
    assert extra >= 2 * (skel.n_bones * 4 + 3) * 8
