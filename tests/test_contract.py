"""The extension contract: user fields, user systems by named slot, the public esper world,
strong event handlers and batched parameter views, used as a user would."""

from __future__ import annotations

import gc

import esper
import numpy as np
import pytest

import loci_ecs
from loci_ecs.animtree import Blend, Clip, Tree
from loci_ecs.components import Transform
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.systems.pipeline import SLOT_NAMES
from loci_ecs.systems.simulation import Simulation


@pytest.fixture(scope="module")
def content():
    skeleton = humanoid()
    return skeleton, locomotion_clips(skeleton)


def _walk_tree():
    return Tree(Clip("walk", speed="speed"), params={"speed": 1.0})


# -- fields ------------------------------------------------------------------------------------
def test_fields_follow_their_actor_through_random_despawns_inside_and_outside_handlers(content):
    skeleton, clips = content
    rng = np.random.default_rng(7)
    sim = Simulation()
    sim.add_field("tag", (), np.int64, default=-1)
    sim.add_field("home", (3,), np.float64)
    tree = Tree(Blend((Clip("walk"), Clip("run")), weights="w"), params={"w": (0.5, 0.5)})
    ids = sim.spawn_actors(skeleton, tree, 1000, clips=clips, positions=rng.uniform(-50, 50, (1000, 2)),
                           params={"w": rng.dirichlet((1, 1), 1000)},
                           fields={"tag": np.arange(1000) * 7 + 3})
    expected_tag = {int(e): int(k) * 7 + 3 for k, e in enumerate(ids)}
    for e in ids[:50]:
        sim.set_field(int(e), "home", (float(e), 1.0, -float(e)))
    # 150 despawned from inside footstep handlers, 150 outside
    doomed = [int(e) for e in rng.choice(ids, 300, replace=False)]
    doomed_in_handler, doomed_outside = doomed[:150], doomed[150:]
    alive = set(int(e) for e in ids)

    @sim.on_event("foot_down")
    def kill_some(batch):
        for _ in range(min(5, len(doomed_in_handler))):
            e = doomed_in_handler.pop()
            sim.despawn(e)
            alive.discard(e)

    for frame in range(400):
        sim.step(1 / 30)
        if doomed_outside and frame % 2 == 0:
            e = doomed_outside.pop()
            sim.despawn(e)
            alive.discard(e)
        if not doomed_outside and not doomed_in_handler:
            break
    assert len(alive) == 700, len(alive)
    for e in alive:
        assert int(sim.field(e, "tag")) == expected_tag[e], e
        home = sim.field(e, "home")
        assert np.array_equal(home, [e, 1.0, -e] if e in set(int(x) for x in ids[:50]) else [0.0, 0.0, 0.0])
    bank = sim.banks[0]
    bank.check()
    assert sorted(bank.field("tag").tolist()) == sorted(expected_tag[e] for e in alive)


def test_fields_grow_with_the_bank_and_late_fields_reach_live_actors(content):
    skeleton, clips = content
    sim = Simulation()
    sim.add_field("hp", (), np.float32, default=100.0)
    tree = _walk_tree()
    first = sim.spawn_actors(skeleton, tree, 3, clips=clips)
    more = sim.spawn_actors(skeleton, tree, 200, clips=clips, fields={"hp": 5.0})  # capacity doubles
    assert len(sim.banks) == 1 and sim.banks[0].n == 203
    sim.add_field("team", (2,), np.int32, default=(1, 2))
    assert [float(sim.field(int(e), "hp")) for e in first] == [100.0] * 3
    assert np.all(sim.banks[0].field("hp")[3:] == 5.0)
    assert np.all(sim.banks[0].field("team") == (1, 2))
    view = sim.field(int(more[0]), "hp")
    view[...] = 42.0  # a view: writes reach the bank
    assert sim.banks[0].field("hp")[3] == 42.0


def test_bad_fields_are_refused_and_nothing_is_spawned(content):
    skeleton, clips = content
    sim = Simulation()
    sim.add_field("hp", (), np.float32)
    with pytest.raises(loci_ecs.LociKeyError, match="mana"):
        sim.spawn_actors(skeleton, _walk_tree(), 2, clips=clips, fields={"mana": 1.0})
    with pytest.raises(loci_ecs.LociValueError, match=r"shape"):
        sim.spawn_actors(skeleton, _walk_tree(), 2, clips=clips, fields={"hp": [1.0, 2.0, 3.0]})
    with pytest.raises(loci_ecs.LociValueError, match="finite"):
        sim.spawn_actors(skeleton, _walk_tree(), 2, clips=clips, fields={"hp": np.nan})
    with pytest.raises(loci_ecs.LociValueError, match="already"):
        sim.add_field("hp")
    with pytest.raises(loci_ecs.LociValueError, match="identifier"):
        sim.add_field("not a name")
    assert sim.n_actors == 0


# -- systems -----------------------------------------------------------------------------------
class SetSpeed(loci_ecs.BankSystem):
    """Sets every actor's speed parameter to 3 on the frame named by ``on_frame``."""

    def __init__(self, on_frame: int):
        self.on_frame = on_frame
        self.frame = 0

    def process_bank(self, bank, dt):
        if self.frame == self.on_frame:
            self.sim.params(bank)["speed"][:] = 3.0
        self.frame += 1


@pytest.mark.parametrize("side,same_frame", [("before", True), ("after", False)])
def test_a_system_writing_speed_before_playheads_changes_that_frame(content, side, same_frame):
    skeleton, clips = content
    sim = Simulation()
    e = sim.spawn_actor(skeleton, _walk_tree(), clips=clips)
    sim.add_system(SetSpeed(on_frame=2), **{side: "playheads"})
    dt = 0.01
    times = [float(sim.anim(e).playheads[0])]
    for _ in range(5):
        sim.step(dt)
        times.append(float(sim.anim(e).playheads[0]))
    steps = np.round(np.diff(times) / dt, 6).tolist()
    if same_frame:
        assert steps == [1.0, 1.0, 3.0, 3.0, 3.0], steps
    else:
        assert steps == [1.0, 1.0, 1.0, 3.0, 3.0], steps


def test_systems_on_one_slot_run_in_the_order_added_and_slots_in_pipeline_order():
    sim = Simulation()
    ran = []

    class Mark(esper.Processor):
        def __init__(self, label):
            self.label = label

        def process(self, dt):
            ran.append(self.label)

    sim.add_system(Mark("end"))                       # default: after world_pose
    sim.add_system(Mark("b1"), before="blend")
    sim.add_system(Mark("a-root"), after="root_motion")
    sim.add_system(Mark("b2"), before="blend")
    sim.add_system(Mark("first"), before="activities")
    sim.add_system(Mark("after-play"), after="playheads")
    sim.step(0.01)
    assert ran == ["first", "after-play", "b1", "b2", "a-root", "end"]
    assert SLOT_NAMES[:6] == ("activities", "playheads", "blend", "root_motion", "events", "world_pose")


def test_unknown_slots_and_wrong_systems_are_refused():
    sim = Simulation()
    with pytest.raises(loci_ecs.LociKeyError, match="playheads"):  # the message lists the slots
        sim.add_system(SetSpeed(0), before="sampling")
    with pytest.raises(loci_ecs.LociValueError):
        sim.add_system(SetSpeed(0), before="blend", after="blend")
    with pytest.raises(loci_ecs.LociTypeError, match="Processor"):
        sim.add_system(lambda dt: None)


def test_bank_system_without_process_bank_says_so(content):
    skeleton, clips = content
    sim = Simulation()
    sim.spawn_actor(skeleton, _walk_tree(), clips=clips)
    sim.add_system(loci_ecs.BankSystem())
    with pytest.raises(NotImplementedError, match="process_bank"):
        sim.step(0.01)


# -- the world, per-entity processors, handlers --------------------------------------------------
class Health:
    def __init__(self, hp):
        self.hp = hp


def test_plain_esper_components_and_processors_work_in_the_world(content):
    skeleton, clips = content
    sim = Simulation()
    a, b = sim.spawn_actors(skeleton, _walk_tree(), 2, clips=clips, positions=[(0.0, 0.0), (5.0, 0.0)])
    with sim.world:
        esper.add_component(int(a), Health(10))
    seen = []

    class Report(esper.Processor):  # per-entity logic, as any esper tutorial writes it
        def process(self, dt):
            for ent, (tr, hp) in esper.get_components(Transform, Health):
                seen.append((ent, hp.hp, float(tr.position[2])))

    sim.add_system(Report(), after="root_motion")
    sim.step(0.5)
    assert [s[:2] for s in seen] == [(int(a), 10)]
    assert seen[0][2] > 0.1  # root motion ran before it: the walker moved forward
    assert esper.current_world == "default"  # the world is switched back after the step
    with pytest.raises(KeyError):
        esper.component_for_entity(int(a), Health)  # not in the default world
    sim.despawn(int(a))
    with sim.world:
        assert not esper.entity_exists(int(a))


def test_on_event_holds_inline_lambdas_strongly_and_weak_ones_go(content):
    skeleton, clips = content
    sim = Simulation()
    sim.spawn_actor(skeleton, _walk_tree(), clips=clips)
    strong, weak = [], []
    sim.on_event("foot_down", lambda batch: strong.append(len(batch)))

    class Owner:
        def handler(self, batch):
            weak.append(len(batch))

    owner = Owner()
    sim.on_event("foot_down", owner.handler, weak=True)
    for _ in range(40):
        sim.step(1 / 30)
    assert strong and weak
    n_strong, n_weak = len(strong), len(weak)
    del owner
    gc.collect()
    for _ in range(40):
        sim.step(1 / 30)
    assert len(strong) > n_strong
    assert len(weak) == n_weak


def test_param_views_are_live_and_batched(content):
    skeleton, clips = content
    sim = Simulation()
    tree = Tree(Blend((Clip("walk"), Clip("run")), weights="w"), params={"w": (1.0, 0.0), "speed": 1.0})
    sim.spawn_actors(skeleton, tree, 4, clips=clips)
    bank = sim.banks[0]
    views = sim.params(bank)
    assert set(views.keys()) == {"w", "speed"} and "w" in views
    assert views["w"].shape == (4, 2) and views["speed"].shape == (4,)
    views["speed"][1] = 2.5
    views["w"] = [0.25, 0.75]
    assert float(bank.state.params[1, bank.template.param_slice("speed")][0]) == 2.5
    assert np.allclose(views["w"], [[0.25, 0.75]] * 4)
    with pytest.raises(loci_ecs.LociKeyError):
        views["nosuch"]


# -- pose source -----------------------------------------------------------------------------
@pytest.mark.parametrize("claim", [True, False])
def test_a_bank_whose_pose_a_system_claimed_is_not_blended_moved_or_evented(content, claim):
    skeleton, clips = content
    sim = Simulation()
    e = sim.spawn_actor(skeleton, _walk_tree(), clips=clips)
    bank = sim.actor(e).bank
    fixed = np.zeros((skeleton.n_bones, 4), np.float32)
    fixed[:, 1] = 1.0   # 180 degrees about +Y for every bone: no clip frame looks like this

    class Puppet(loci_ecs.BankSystem):
        def process_bank(self, bank, dt):
            bank.local_rotations[: bank.n] = fixed
            bank.position[: bank.n] = (3.0, 0.0, -2.0)

    puppet = sim.add_system(Puppet(), before="blend")
    if claim:
        bank.pose_source = puppet
    fired = []
    sim.on_event("foot_down", lambda b: fired.append(len(b)))
    for _ in range(90):
        sim.step(1 / 30)
    row = sim.actor(e).index
    kept = np.array_equal(bank.local_rotations[row], fixed) and np.array_equal(bank.position[row], (3.0, 0.0, -2.0))
    assert kept == claim            # unclaimed (the control), blend and root motion overwrite the puppet
    assert (not fired) == claim     # and the walk's footsteps fire only for the tree-driven bank
    # world pose still runs on a claimed bank
    assert np.isfinite(bank.model_positions[row]).all() and np.any(bank.model_positions[row] != 0)


def test_a_pose_source_reports_its_own_markers_through_the_standard_batches(content):
    """The event hook of the contract: ``pose_source.find_crossings`` fills the caller's buffers
    (rows, library marker indices, times) and may ask for more room by returning a larger count."""
    skeleton, clips = content
    sim = Simulation()
    ids = [int(e) for e in sim.spawn_actors(skeleton, _walk_tree(), 3, clips=clips)]
    bank = sim.actor(ids[0]).bank
    lib = bank.library
    down = [m for m in range(lib.marker_clip.size) if lib.marker_names[lib.marker_name_id[m]] == "foot_down"]
    calls = []

    class Source(loci_ecs.BankSystem):
        def process_bank(self, bank, dt):
            pass

        def find_crossings(self, bank, out_row, out_marker, out_time):
            calls.append(out_row.size)
            want = 2000  # more than the default buffers hold: the stage must grow them and call again
            if out_row.size < want:
                return want, 0
            out_row[:want] = np.arange(want) % bank.n
            out_marker[:want] = down[0]
            out_time[:want] = 0.25
            return want, 0

    bank.pose_source = sim.add_system(Source(), before="blend")
    got = []
    sim.on_event("foot_down", lambda b: got.append((b.entity.copy(), b.time.copy(), [ev.bone for ev in b])))
    sim.step(1 / 60)
    assert len(calls) == 2 and calls[1] >= 2000      # grown, then called again
    (ent, tim, bones), = got
    assert ent.size == 2000 and set(ent.tolist()) == set(ids)
    assert np.all(tim == 0.25) and bones[0] == skeleton.names[lib.marker_bone[down[0]]]


# -- fields on some banks only -------------------------------------------------------------------
def test_a_field_scoped_to_templates_lives_only_in_their_banks(content):
    skeleton, clips = content
    rng = np.random.default_rng(11)
    sim = Simulation()
    walk = sim.template(skeleton, _walk_tree(), clips)
    run = sim.template(skeleton, Tree(Clip("run")), clips)
    plain = sim.spawn_actors(skeleton, run, 5, clips=clips)             # its bank exists before the field
    sim.add_field("hp", (4,), np.float32, default=(1, 2, 3, 4), templates=(walk,))
    sim.add_field("everyone", (), np.int64, default=7)
    ids = sim.spawn_actors(skeleton, walk, 40, clips=clips, fields={"hp": rng.normal(size=(40, 4))})
    want = {int(e): sim.field(int(e), "hp").copy() for e in ids}
    wb, rb = sim.actor(int(ids[0])).bank, sim.actor(int(plain[0])).bank
    assert "hp" in wb.fields and "hp" not in rb.fields and "everyone" in rb.fields and "everyone" in wb.fields
    assert wb.bytes_per_actor() - rb.bytes_per_actor() >= 16 - 1   # the 4 float32s, on walkers only
    with pytest.raises(loci_ecs.errors.LociKeyError, match="other templates"):
        sim.field(int(plain[0]), "hp")
    with pytest.raises(loci_ecs.errors.LociLookupError):
        rb.field("hp")
    n = sim.n_actors
    with pytest.raises(loci_ecs.errors.LociKeyError, match="other templates"):
        sim.spawn_actors(skeleton, run, 3, clips=clips, fields={"hp": 0.0})
    assert sim.n_actors == n   # nothing spawned
    for e in rng.choice(ids, 15, replace=False):   # values move with their actor on swap-remove
        sim.despawn(int(e))
        del want[int(e)]
    sim.step(1 / 60)
    for e, v in want.items():
        np.testing.assert_array_equal(sim.field(e, "hp"), v)
    np.testing.assert_array_equal(sim.actor(int(plain[1])).bank.field("everyone"), 7)
    with pytest.raises(loci_ecs.errors.LociTypeError):
        sim.add_field("bad", templates=(_walk_tree(),))   # a Tree spec is not a compiled template
    assert "bad" not in sim.fields


def test_registering_a_scoped_field_again_widens_its_scope(content):
    skeleton, clips = content
    sim = Simulation()
    walk = sim.template(skeleton, _walk_tree(), clips)
    run = sim.template(skeleton, Tree(Clip("run")), clips)
    w = sim.spawn_actors(skeleton, walk, 3, clips=clips)
    r = sim.spawn_actors(skeleton, run, 3, clips=clips)
    sim.add_field("hp", (), np.float32, default=5.0, templates=walk)
    sim.set_field(int(w[0]), "hp", 9.0)
    sim.add_field("hp", (), np.float32, default=5.0, templates=(run, walk))   # walk again: kept as it is
    assert float(sim.field(int(w[0]), "hp")) == 9.0 and float(sim.field(int(r[2]), "hp")) == 5.0
    with pytest.raises(loci_ecs.errors.LociValueError):
        sim.add_field("hp", (2,), np.float32, default=5.0, templates=(run,))   # not the same field
    with pytest.raises(loci_ecs.errors.LociValueError):
        sim.add_field("hp", (), np.float32, default=5.0)                       # unscoped: already registered
