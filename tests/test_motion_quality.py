"""Motion quality of synced blends, measured from the public API (definitions in tests/_quality.py).

Procedural walk (1.4 m/s) and run (3.5 m/s) in a BlendSpace1D on speed, 10 s at 60 Hz with root
motion on. The floor is each foot joint's lowest height with either clip played alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from _quality import below_floor_mm, contacts, event_agreement, foot_floor, record, skate_stats
from loci_ecs.animtree import BlendSpace1D, Clip, Tree
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.systems.simulation import Simulation

SKEL = humanoid()
CLIPS = locomotion_clips(SKEL)


def play(tree, seconds=10.0):
    sim = Simulation()
    e = sim.spawn_actor(SKEL, tree, clips=CLIPS)
    rec = record(sim, e, SKEL, seconds)
    sim.close()
    return rec


def gait(v, **kw):
    return Tree(BlendSpace1D("v", (Clip("walk"), Clip("run")), (1.4, 3.5), **kw), {"v": v})


@pytest.fixture(scope="module")
def alone():
    walk, run = play(Tree(Clip("walk"))), play(Tree(Clip("run")))
    return walk, run, np.minimum(foot_floor(walk), foot_floor(run))


@pytest.mark.parametrize("v", [1.5, 1.8, 2.2, 2.6, 3.0, 3.4])
def test_synced_blend_keeps_feet_on_the_floor_and_planted(alone, v):
    walk, run, floor = alone
    rec = play(gait(v, floor_lift=True))
    assert below_floor_mm(rec, floor) <= 5.0
    mean, p95, frac = skate_stats(rec)
    assert mean <= (1.5 if v < 1.8 else 1.0), (mean, p95)  # the planting offsets (animtree.lift)
    # never less contact than the faster leaf alone (the issue's "within 10 points of the slower
    # leaf" is not reached: see the report)
    assert frac >= skate_stats(run)[2] - 0.02
    assert event_agreement(rec) >= 0.93  # the group's step table (loci_ecs.animtree.steps)


def test_unsynced_blend_fails_the_same_checks(alone):
    """Negative control: per-leaf clocks sink and skate the feet and lose the contacts."""
    _, run, floor = alone
    rec = play(gait(2.4, sync=False))
    mean, _, frac = skate_stats(rec)
    assert below_floor_mm(rec, floor) > 50.0 and mean > 3.0 and frac < 0.1
    assert event_agreement(rec) < 0.6


def test_sync_alone_without_floor_lift_sinks_the_feet(alone):
    _, _, floor = alone
    assert below_floor_mm(play(gait(2.4)), floor) > 10.0  # why floor_lift exists


def test_a_synced_blend_fires_one_footstep_per_step():
    counts = {}
    for sync in (True, False):
        sim = Simulation()
        sim.spawn_actor(SKEL, gait(2.4, sync=sync), clips=CLIPS)
        n = {"down": 0}
        sim.on_event("foot_down", lambda batch, n=n: n.__setitem__("down", n["down"] + len(batch)))
        for _ in range(600):
            sim.step(1 / 60)
        counts[sync] = n["down"]
        sim.close()
    # the group steps at the weight-mean step rate: 10 s of a 0.7 s / 1.1 s cycle mix, 2 steps a cycle
    u = (2.4 - 1.4) / 2.1
    steps = 10.0 * 2 * ((1 - u) / 1.1 + u / 0.7)
    assert abs(counts[True] - steps) <= 2
    assert counts[False] > 1.6 * counts[True]  # both leaves step without the group


def test_a_turning_crowd_actor_between_walk_and_run_keeps_its_feet_planted():
    """The crowd's tree is a synced blend of (the gait blend space, turn_left, turn_right): the
    space joins the turn clips' group (spec.SYNC_DOC), so all five clips share one phase. While
    it turns between walk and run, each on its own clock, the feet slid 3.3-3.6 mm per contact
    frame, touched on 10% of frames and the footsteps agreed with them on 35-61%."""
    from loci_ecs.animtree import Blend
    from loci_ecs.demos.crowd import crowd_tree

    def run(tree, turn):
        sim = Simulation()
        e = sim.spawn_actor(SKEL, tree, clips=CLIPS)
        sim.set_param(e, "turn", turn)
        sim.set_param(e, "speed", 1.5)
        rec = record(sim, e, SKEL, 10.0)
        sim.close()
        return skate_stats(rec), event_agreement(rec)

    tree = crowd_tree()
    assert len(tree.root.children) == 3 and tree.root.sync and tree.root.children[0].sync
    for turn in ((0.6, 0.4, 0.0), (0.5, 0.25, 0.25), (0.3, 0.0, 0.7)):
        # measured 1.04-1.24 mm, 41-47%, 0.86-0.91 (0.76-0.99 with the heaviest partner's table only)
        (skate, _, frac), agree = run(tree, turn)
        assert skate <= 1.5 and frac >= 0.35 and agree >= 0.8, turn
    apart = Tree(Blend(tree.root.children, "turn", sync=False), tree.params)  # turn clips on their own clocks
    (skate, _, frac), agree = run(apart, (0.5, 0.25, 0.25))
    assert skate > 2.5 and frac < 0.2  # negative control


def test_a_turning_crowd_actor_steps_from_one_group():
    """Turning does not double the steps: the crowd's locomotion and turn clips are one sync group
    (and were two before the gait space joined the turn clips' group: then only the louder one
    fired footsteps)."""
    from loci_ecs.demos.crowd import crowd_tree

    def steps(turn):
        sim = Simulation()
        e = sim.spawn_actor(SKEL, crowd_tree(), clips=CLIPS)
        sim.set_param(e, "turn", turn)
        n = {"down": 0}
        sim.on_event("foot_down", lambda batch, n=n: n.__setitem__("down", n["down"] + len(batch)))
        for _ in range(600):
            sim.step(1 / 60)
        sim.close()
        return n["down"]

    straight, left = steps((1.0, 0.0, 0.0)), steps((0.0, 1.0, 0.0))
    assert straight > 10 and left > 10
    for turn in ((0.6, 0.4, 0.0), (0.4, 0.0, 0.6), (0.5, 0.25, 0.25)):
        assert steps(turn) <= 1.15 * max(straight, left), turn  # both groups stepping: about 2x


def test_contact_helper_finds_the_walks_stances():
    """The metric itself: a walk alone is planted about its duty factor (0.6), skating under 1 mm."""
    rec = play(Tree(Clip("walk")))
    mean, _, frac = skate_stats(rec)
    assert 0.5 < frac < 0.7 and mean < 1.0
    on, foot, _, _ = contacts(rec)
    assert not np.array_equal(foot["LeftFoot"], foot["RightFoot"])


def test_floor_lift_table_is_zero_for_a_member_alone_and_only_on_root_groups():
    from loci_ecs.animtree import Blend, TimeScale, compile_tree
    from loci_ecs.motion import ClipLibrary

    lib = ClipLibrary(SKEL, CLIPS)
    tpl = compile_tree(Tree(TimeScale(BlendSpace1D("v", (Clip("walk"), Clip("run")), (1.4, 3.5), floor_lift=True)),
                            {"v": 2.0}), lib)
    table = tpl.lift.table  # (pairs, weights, phases)
    # a clip alone lifts only by its own between-frames dip (run: 3.5 mm, see test_plant)
    assert table.shape[0] == 1 and np.abs(table[0, [0, -1]]).max() < 0.005
    assert table[0, table.shape[1] // 2].max() > 0.01  # halfway, the blend sinks ~2 cm without the lift
    nested = Tree(Blend((BlendSpace1D("v", (Clip("walk"), Clip("run")), (1.4, 3.5), floor_lift=True),
                         Clip("idle")), (0.5, 0.5)), {"v": 2.0})
    assert compile_tree(nested, lib).lift is None  # not the tree's pose: the flag does nothing
    assert compile_tree(gait(2.0), lib).lift is None  # off by default


def _accad(bvh_dir, tree, seconds=10.0, pin_feet=True):
    from loci_ecs.io import load_bvh

    w = load_bvh(bvh_dir / "accad_Female1_B03_Walk1.bvh")
    r = load_bvh(bvh_dir / "accad_Female1_C03_Run.bvh")
    sim = Simulation()
    lib = sim.add_clips(w.skeleton, {"walk": w.clip, "run": r.clip}, loop_seams=True, floor_contact=True,
                        pin_feet=pin_feet)
    e = sim.spawn_actor(w.skeleton, tree)
    rec = record(sim, e, w.skeleton, seconds)
    tpl = sim.banks[0].template
    sim.close()
    return rec, lib, tpl


def tpl_of(bvh_dir):
    from loci_ecs.animtree import Blend

    return _accad(bvh_dir, Tree(Blend((Clip("walk"), Clip("run")), (0.5, 0.5), floor_lift=True)), seconds=0.1)[2]


def test_accad_walk_run_blends(bvh_dir):
    from loci_ecs.animtree import Blend

    from _quality import vertical_pops

    walk, lib, _ = _accad(bvh_dir, Tree(Clip("walk")))
    run, _, _ = _accad(bvh_dir, Tree(Clip("run")))
    floor = np.minimum(foot_floor(walk), foot_floor(run))
    assert list(tpl_of(bvh_dir).knot_count) == [11, 3]  # 5 left-right cycles of the walk, 1 of the (trimmed) run
    own = np.linalg.norm(np.diff(walk.pos[:200], axis=0), axis=-1).max()
    # measured 1.23 / 1.25 / 0.76 / 1.11 / 1.21 / 1.24 / 1.33 / 1.30 / 1.30 / 1.38 (the run alone slides
    # 1.29); 3.39 / 3.21 / 2.85 unplanted at 25 / 50 / 75%
    for u in (0.05, 0.07, 0.09, 0.25, 0.5, 0.75, 0.79, 0.9, 0.95, 0.99):
        rec, _, _ = _accad(bvh_dir, Tree(Blend((Clip("walk"), Clip("run")), (1 - u, u), floor_lift=True)))
        assert below_floor_mm(rec, floor) <= 5.0
        assert event_agreement(rec) >= 0.9, u
        assert vertical_pops(rec).max() <= 1.5 * own
        assert skate_stats(rec)[0] <= 1.5, u
    free, _, _ = _accad(bvh_dir, Tree(Blend((Clip("walk"), Clip("run")), (0.5, 0.5), sync=False)))
    assert below_floor_mm(free, floor) > 20.0 and event_agreement(free) < 0.8  # negative control


def test_next_to_a_member_alone_the_planting_rows_are_kept_whole(bvh_dir, monkeypatch):
    """The planting rows next to a member alone: the growth allowance (lift.PLANT_SLOPE) keeps the
    ACCAD blend's rows near the walk and the run, where the 20% ramp alone cut them to a fraction
    and a 7 / 90 / 95% run slid 1.70 / 1.56 / 1.60 mm per contact frame (now 1.25 / 1.30 / 1.30;
    at the old slope of 0.26, 1.61 at 7%)."""
    from loci_ecs.animtree import Blend, lift

    def skate(u):
        return skate_stats(_accad(bvh_dir, Tree(Blend((Clip("walk"), Clip("run")), (1 - u, u), floor_lift=True)))[0])[0]

    us = (0.07, 0.9, 0.95)
    kept = [skate(u) for u in us]
    monkeypatch.setattr(lift, "PLANT_SLOPE", 0.0)  # the ramp alone (negative control)
    ramped = [skate(u) for u in us]
    assert max(kept) <= 1.45 and min(ramped) > 1.5, (kept, ramped)


def test_planting_offsets_are_what_keeps_the_accad_blend_planted(bvh_dir, monkeypatch):
    """Negative control for the planting table: zeroed, the 50/50 ACCAD blend slides 3 mm again."""
    from loci_ecs.animtree import Blend, lift

    tree = Tree(Blend((Clip("walk"), Clip("run")), (0.5, 0.5), floor_lift=True))
    tpl = tpl_of(bvh_dir)
    plant = tpl.lift.plant  # (pairs, weights, phases + 1, 2) model-space root x, z offsets
    assert np.abs(plant[:, [0, -1]]).max() == 0.0  # a member alone keeps its own motion
    assert np.allclose(plant[:, :, 0], plant[:, :, -1])  # wraps
    from loci_ecs.contacts import skeleton_size

    assert 0.0 < np.abs(plant).max() < 0.04 * skeleton_size(tpl.skeleton)  # a few cm at most (68 mm at 1.7 m)
    planted = skate_stats(_accad(bvh_dir, tree)[0])[0]
    for solve in ("_plant", "_plant_frames"):
        monkeypatch.setattr(lift, solve, lambda p, *a: np.zeros((p.shape[0], 2)))
    sliding = skate_stats(_accad(bvh_dir, tree)[0])[0]
    assert planted <= 1.5 and sliding > 2.5, (planted, sliding)


def test_a_zero_frame_row_leaves_the_velocity_row(monkeypatch):
    """Where the frame solve finds nothing to lower (a zero row), the weight keeps its velocity row:
    with the frame solve zeroed the table is the velocity rows' table, not zeros."""
    from loci_ecs.animtree import compile_tree, lift
    from loci_ecs.motion import ClipLibrary

    lib = ClipLibrary(SKEL, CLIPS)

    def plant():
        return compile_tree(gait(2.0, floor_lift=True), lib).lift.plant

    monkeypatch.setattr(lift, "_plant_frames", lift._plant)
    velocity = plant()
    monkeypatch.setattr(lift, "_plant_frames", lambda p, *a: np.zeros((p.shape[0], 2)))
    zeroed = plant()
    assert np.abs(velocity).max() > 0.0
    assert np.array_equal(zeroed, velocity)


def test_frame_rows_hold_a_landing_foot_over_its_frame(bvh_dir, monkeypatch):
    """The frame rows (lift._plant_frames) hold each touching joint still over the 60 Hz frame that
    ends at it, where the velocity rows (lift._plant) hold it from the sample it touches at: a foot
    that lands mid-frame slid up to 1.54 mm per contact frame at 69-79% run with velocity rows alone
    (measured 1.29 / 1.24 with the frame rows at 73 / 75%, 1.54 / 1.54 without)."""
    from loci_ecs.animtree import Blend, lift

    def skate(u):
        return skate_stats(_accad(bvh_dir, Tree(Blend((Clip("walk"), Clip("run")), (1 - u, u), floor_lift=True)))[0])

    framed = [skate(u) for u in (0.73, 0.75)]
    monkeypatch.setattr(lift, "_plant_frames", lift._plant)  # the velocity rows everywhere (negative control)
    velocity = [skate(u) for u in (0.73, 0.75)]
    assert max(f[0] for f in framed) <= 1.4 and min(v[0] for v in velocity) > 1.5, (framed, velocity)
    assert all(f[1] < v[1] for f, v in zip(framed, velocity))  # and the worst frames (p95) slide less


def test_step_table_gives_either_leader_the_same_blended_steps():
    """At equal weights either member may lead (ties, or a speed change crossing the midpoint): both
    members' tables must put each foot's step at the same group phase, or a change of leader would
    repeat or skip it. The table is zero without a partner weight and for other markers."""
    from loci_ecs.animtree import compile_tree
    from loci_ecs.animtree.lift import _synced
    from loci_ecs.animtree.steps import STEP_WEIGHTS, _phase, build_step_shifts
    from loci_ecs.events import MarkerTable
    from loci_ecs.motion import ClipLibrary

    lib = ClipLibrary(SKEL, CLIPS)
    tpl = compile_tree(gait(2.0), lib)
    table = MarkerTable.from_library(lib)
    shift = build_step_shifts(tpl, table, lib.marker_bone)
    assert shift.shape == (2, table.time.shape[0], 2, STEP_WEIGHTS)
    half = STEP_WEIGHTS // 2  # u = 0.5
    names = np.asarray(lib.marker_names)[np.asarray(lib.marker_name_id)[table.marker_id]]
    bones = np.asarray(lib.marker_bone)[table.marker_id]
    knots = [tpl.knots[tpl.knot_start[lf]:tpl.knot_start[lf] + tpl.knot_count[lf]] for lf in range(2)]

    def steps(lf):
        c = int(tpl.leaf_clip[lf])
        out = {}
        for j in range(table.start[c], table.start[c + 1]):
            if names[j] in ("foot_down", "foot_up"):
                t = float(table.time[j]) + shift[lf, j, 1 - lf, half]
                # back to the group phase through the leader's warp (inverse of _synced)
                ph, _ = _phase(knots[lf], float(tpl.leaf_duration[lf]), t)
                assert abs(_synced(np.array([ph]), knots[lf])[0] - (knots[lf][0] + (t - knots[lf][0])
                                                                   % tpl.leaf_duration[lf])) < 1e-9
                out[(names[j], int(bones[j]))] = ph % (len(knots[lf]) - 1)
            else:
                assert not shift[lf, j].any()
        return out

    a, b = steps(0), steps(1)
    assert a.keys() == b.keys() and len(a) == 4
    for k in a:
        d = (a[k] - b[k] + 1.0) % 2.0 - 1.0
        assert abs(d) <= 2.5 / 48, (k, a[k], b[k])  # within the table's phase sampling
    assert any(abs(shift[0, j, 1, half]) > 0.05 for j in range(table.time.shape[0]))  # it does move steps


def test_an_unmarked_idle_leading_the_group_does_not_silence_the_walks_steps():
    """idle / walk / run on speed at 0.3 m/s: the idle (no foot markers) weighs most; the walk
    leads the footsteps, moved by the table to where the blended feet step. With the idle leading
    (the old rule) no footstep fired at all and events agreed on 12% of frames."""
    tree = Tree(BlendSpace1D("v", (Clip("idle"), Clip("walk"), Clip("run")), (0.0, 1.4, 3.5)), {"v": 0.3})
    rec = play(tree, seconds=6.0)
    assert event_agreement(rec) >= 0.85


def _slowing_walker(monkeypatch=None, old_rule=False):
    """A crowd actor whose gait swings between idle and walk (0.6 +- 0.2 at 0.2 Hz, 10 s): every
    foot's events in order, and the recording. ``old_rule``: the event stage forgets the weights of
    its last call (each footstep taken only where the step table puts it now)."""
    from loci_ecs.demos.crowd import crowd_tree
    from loci_ecs.systems.events import AnimEventSystem

    if old_rule:
        detect = AnimEventSystem._detect

        def forgetful(self, bank):
            np.copyto(bank.state.prev_weight, bank.state.weight)
            return detect(self, bank)

        monkeypatch.setattr(AnimEventSystem, "_detect", forgetful)
    from _quality import Recording
    from loci_ecs.contacts import find_feet, skeleton_size

    sim = Simulation()
    e = sim.spawn_actor(SKEL, crowd_tree(), clips=CLIPS)
    feet = find_feet(SKEL)
    order = {f.bone: [] for f in feet}

    def log(kind):
        def handler(batch):
            for ev in batch.for_entity(e):
                if ev.bone in order:
                    order[ev.bone].append(kind)
        return handler

    for kind in ("foot_down", "foot_up"):
        sim.on_event(kind, log(kind))
    dt, n = 1.0 / 60.0, 600
    pos = np.empty((n, SKEL.n_bones, 3))
    down = {f.bone: np.zeros(n, bool) for f in feet}
    for i in range(n):
        sim.set_param(e, "speed", 0.6 + 0.2 * np.sin(2 * np.pi * 0.2 * i * dt))
        sim.step(dt)
        pos[i] = sim.pose(e).model_positions
        for b in down:
            down[b][i] = bool(order[b]) and order[b][-1] == "foot_down"
    sim.close()
    return order, Recording(pos, dt, skeleton_size(SKEL), feet, down)


def test_footsteps_of_a_changing_gait_fire_once_each(monkeypatch):
    """While the weights change the step table moves each footstep; the event stage passes a
    footstep where it was against the playhead at its last call and where it is now (loci_ecs.events),
    so a walker slowing into an idle and back neither skips nor repeats one. With the old rule (only
    where it is now) a foot_down was skipped and the events agreed with the contacts on 0.87."""
    order, rec = _slowing_walker()
    for bone, kinds in order.items():
        assert len(kinds) >= 10 and all(a != b for a, b in zip(kinds, kinds[1:])), (bone, kinds)
    assert event_agreement(rec) >= 0.92  # measured 0.946
    old, old_rec = _slowing_walker(monkeypatch, old_rule=True)
    downs = sum(k.count("foot_down") for k in order.values())
    assert sum(k.count("foot_down") for k in old.values()) < downs  # negative control: steps were skipped
    assert event_agreement(old_rec) < 0.9
