"""Motion-matching actors fire the playing clip's own markers (systems/matching.py,
loci_ecs.matching.player.playhead_crossings), checked against a brute-force per-actor walk over
every marker occurrence, across motion-matching jumps, loops and uneven steps."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.animtree import Clip, Tree
from loci_ecs.matching import build_database
from loci_ecs.motion import Marker
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.systems.matching import attach_motion_matching
from loci_ecs.systems.simulation import Simulation


@pytest.fixture(scope="module")
def content():
    s = humanoid()
    clips = locomotion_clips(s)
    # a user marker besides the footsteps, on a frame time (where a jump may land) of the walk
    walk = clips["walk"]
    clips["walk"] = type(walk)(walk.frame_time, walk.rotations, walk.root_positions,
                               markers=[*walk.markers, Marker("clap", 10 * walk.frame_time, payload="hands")])
    return s, clips, build_database(clips, s, scheduler="serial")


def _advance(db, p, dt):
    """The playhead rule of advance_playheads, in plain Python."""
    c = int(db.frame_clip[int(np.floor(p))])
    off, n = int(db.clip_offset[c]), int(db.clip_n_frames[c])
    p += dt / float(db.clip_frame_time[c])
    if db.clip_loop[c]:
        while p >= off + n - 1:
            p -= n - 1
    else:
        p = min(p, off + n - 1)
    return p


def _expected(db, lib, p_before, p_after, dt):
    """Brute force: (marker id, ...) one actor's playhead passed in one step, from its packed playhead
    before and after, in the clip's marker order. A step that is not the plain continuation began
    with a jump to an integer frame, found by undoing the advance; the window is then closed at
    that frame."""
    cont = _advance(db, p_before, dt)
    start, closed = p_before, False
    if abs(cont - p_after) > 1e-9:
        c = int(db.frame_clip[int(np.floor(p_after))])
        ft, off, n = float(db.clip_frame_time[c]), int(db.clip_offset[c]), int(db.clip_n_frames[c])
        for wraps in range(0, 50):   # the advance after the jump may have wrapped the loop
            dest = p_after - dt / ft + wraps * (n - 1)
            if abs(dest - round(dest)) < 1e-6 and off <= round(dest) < off + n:
                break
        else:
            raise AssertionError(f"no jump destination explains {p_before} -> {p_after}")
        start, closed = float(round(dest)), True
        assert abs(_advance(db, start, dt) - p_after) < 1e-9
    c = int(db.frame_clip[int(np.floor(start))])
    ft, off, n = float(db.clip_frame_time[c]), int(db.clip_offset[c]), int(db.clip_n_frames[c])
    # window ends from the playheads, as the stage computes them: consecutive windows share a boundary
    # float exactly, so a marker on it (frame-time markers at half-frame steps) is in one window only
    period = (n - 1) * ft
    t0 = (start - off) * ft
    t1 = (p_after - off) * ft
    if db.clip_loop[c]:
        t1 += round((t0 + dt - t1) / period) * period
    lc = lib.clip_id(db.clip_names[c])
    out = []
    mids = np.flatnonzero(np.asarray(lib.marker_clip) == lc)
    for mid in mids[np.argsort(np.asarray(lib.marker_time)[mids], kind="stable")]:
        t = float(lib.marker_time[mid])
        if db.clip_loop[c]:
            t %= period
            occurrences = [t + k * period for k in range(-2, int(dt / period) + 4)]
        else:
            occurrences = [t]
        for x in occurrences:
            inside = (t0 <= x if closed else t0 < x) and x <= t1
            if inside:
                out.append(int(mid))
    return out


def _alternating(lib, state, e, mids):
    """``mids`` without the footsteps that repeat their foot's last one (``state[(e, bone)]``, updated)."""
    out = []
    for mid in mids:
        name, bone = lib.marker_names[int(lib.marker_name_id[mid])], int(lib.marker_bone[mid])
        if name in ("foot_down", "foot_up") and bone >= 0:
            if state.get((e, bone)) == name:
                continue
            state[(e, bone)] = name
        out.append(mid)
    return out


def test_mm_events_match_a_brute_force_walk_over_the_markers(content):
    skeleton, clips, db = content
    rng = np.random.default_rng(11)
    n, steps = 6, 260
    sim = Simulation()
    mm = attach_motion_matching(sim, db, skeleton, clips)
    ids = mm.spawn(n, positions=rng.uniform(-4, 4, (n, 2)), headings=rng.uniform(-np.pi, np.pi, n))
    bank = sim.actor(int(ids[0])).bank
    lib = bank.library
    got: dict = {}
    fields_seen = []

    def record(batch):
        fields_seen.append((batch.name, batch.bank is bank, batch.entity.dtype, batch.marker.dtype, batch.time.dtype))
        for e, m, t in zip(batch.entity, batch.marker, batch.time):
            got.setdefault(int(e), []).append(int(m))
            assert lib.marker_names[int(lib.marker_name_id[m])] == batch.name
            c = db.clip_names.index(lib.names[int(lib.marker_clip[m])])
            period = (int(db.clip_n_frames[c]) - 1) * float(db.clip_frame_time[c])
            assert abs(float(t) - float(lib.marker_time[m]) % period) < 1e-9   # the marker's clip-local time
    sim.on_event("anim_event", record)
    speeds = [0.0, 1.4, 3.5, 2.0]
    jumps = 0
    feet: dict = {}   # each actor's feet's last footsteps: they alternate (systems/matching.py)
    replayed = 0
    for i in range(steps):
        if i % 40 == 0:   # new goals: searches, jumps between clips and within them
            for e in ids:
                v = rng.choice(speeds)
                yaw = rng.uniform(-np.pi, np.pi)
                sim.field(int(e), "desired_velocity")[:] = (v * np.sin(yaw), v * np.cos(yaw))
                sim.field(int(e), "desired_yaw")[...] = yaw
        dt = float(rng.choice([1 / 60, 1 / 30, 1 / 24, 0.07]))
        before = {int(e): float(sim.field(int(e), "mm_playhead")) for e in ids}
        got.clear()
        sim.step(dt)
        jumps += mm.n_switched
        for e in ids:
            e = int(e)
            p_after = float(sim.field(e, "mm_playhead"))
            if i == 0:
                before[e] = float(mm.start_frame)   # the spawn step starts at the start frame
            passed = _expected(db, lib, before[e], p_after, dt)
            want = _alternating(lib, feet, e, passed)
            replayed += len(passed) - len(want)
            assert sorted(got.get(e, [])) == sorted(want), (i, e, before[e], p_after, dt)
    assert jumps >= 10           # motion matching jumped, so windows across jumps were checked
    assert replayed > 0          # and some jumps replayed a footstep the foot had made
    names = {f[0] for f in fields_seen}
    assert {"foot_down", "foot_up", "clap"} <= names
    assert all(f[1:] == (True, np.dtype(np.int64), np.dtype(np.int64), np.dtype(np.float64)) for f in fields_seen)


def test_mm_and_tree_actors_share_the_handlers_and_the_batch_fields(content):
    """One handler serves both kinds of actor; Event records name the bone, the clip and the payload;
    a handler may despawn a matching actor mid-batch."""
    skeleton, clips, db = content
    sim = Simulation()
    mm = attach_motion_matching(sim, db, skeleton, clips)
    ids = [int(e) for e in mm.spawn(3)]
    tree_actor = sim.spawn_actor(skeleton, Tree(Clip("walk")), clips=clips)
    for e in ids:
        sim.field(e, "desired_velocity")[:] = (0.0, 1.4)
    seen: dict = {}
    claps, gone = [], []

    @sim.on_event("foot_down")
    def steps(batch):
        for ev in batch:
            seen.setdefault(ev.entity, set()).add((ev.bone, ev.clip))

    @sim.on_event("clap")
    def clap(batch):
        claps.extend((ev.entity, ev.payload) for ev in batch)
        if ids[2] in batch.entity and ids[2] not in gone:   # despawned from inside its own batch
            sim.despawn(ids[2])
            gone.append(ids[2])

    for _ in range(300):
        sim.step(1 / 60)
    assert tree_actor in seen and ids[0] in seen and ids[1] in seen
    assert {b for b, _ in seen[ids[0]]} == {"LeftFoot", "RightFoot"}
    assert any(p == "hands" for _, p in claps)
    assert gone == [ids[2]] and not sim.handler_errors
    assert sim.actor(ids[0]).bank.n == 2   # the other two kept walking and stepping


def test_nothing_fires_twice_when_the_stage_runs_without_a_step(content):
    """The windows close when read: a second event pass in the same step finds nothing."""
    skeleton, clips, db = content
    sim = Simulation()
    mm = attach_motion_matching(sim, db, skeleton, clips)
    e = int(mm.spawn(1)[0])
    sim.field(e, "desired_velocity")[:] = (0.0, 3.5)
    bank = sim.actor(e).bank
    buf = np.zeros(64, np.int64), np.zeros(64, np.int64), np.zeros(64)
    total = 0
    for _ in range(120):
        mm.process_bank(bank, 1 / 30)   # the stage alone: its windows stay open until read
        found, _ = mm.find_crossings(bank, *buf)
        total += found
        assert mm.find_crossings(bank, *buf)[0] == 0
    assert total > 4


def test_footsteps_alternate_per_foot_through_the_jumps_of_a_turning_walk(content):
    """Searches every 0.1 s while turning jump back to just before a foot_down the foot made; the
    stage drops such a repeat (systems/matching.py), so each foot's footsteps alternate. Without
    the filter many footsteps of this walk repeated their foot's last one."""

    def run(filtered=True):
        skeleton, clips, db = content
        sim = Simulation()
        mm = attach_motion_matching(sim, db, skeleton, clips)
        e = int(mm.spawn(1)[0])
        if not filtered:
            sim.actor(e).bank.footstep_slot[:] = -1   # no marker is a footstep to the filter
        log = []
        for kind in ("foot_down", "foot_up"):
            sim.on_event(kind, lambda batch, kind=kind: log.extend((kind, ev.bone) for ev in batch.for_entity(e)))
        yaw = 0.0
        for f in range(60 * 20):
            t = f / 60
            yaw += 1.5 / 60 * ((t % 8 < 3) - (4 < t % 8 < 5))
            speed = 3.5 if 10 < t < 14 else 1.4
            sim.field(e, "desired_velocity")[:] = (speed * np.sin(yaw), speed * np.cos(yaw))
            sim.field(e, "desired_yaw")[...] = yaw
            sim.step(1 / 60)
        last, repeats = {}, 0
        for kind, bone in log:
            repeats += last.get(bone) == kind
            last[bone] = kind
        return len(log), repeats

    n, repeats = run()
    assert n >= 40 and repeats == 0
    n_raw, repeats_raw = run(filtered=False)
    assert repeats_raw > 10   # negative control: the replays are real
