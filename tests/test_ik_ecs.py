"""IK through the real Simulation (systems/ik.py): attach_ik, walking actors on flat ground,
hills, a slope and stairs, look-at, reach, and a real ACCAD walk.

Every run records the world pose the pipeline produced (``bank.model_positions``) and is
measured with the helpers of tests/_ik_drive.py against the same run with the IK solve off
(``ik.solve = False``: ground following and contact flags still run, so both stand on the
terrain the same way):
* drift: per contact window, horizontal path length of the foot's support sole point;
* gap: the lowest sole point's height above the terrain minus its flat-ground value;
* pops: per joint, the largest per-frame displacement with IK over the same without IK.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from _ik_drive import Run, max_step, one_tread, sole_gap, support_drift
from loci_ecs import BankSystem, Simulation
from loci_ecs.animtree import Clip, Tree
from loci_ecs.errors import LociValueError
from loci_ecs.ik import build_rig, humanoid_rig
from loci_ecs.ik.footplant import EDGE_RAMP
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.skeleton import Skeleton
from loci_ecs.systems.ik import attach_ik
from loci_ecs.terrain import FlatTerrain, hills, slope, stairs

SKEL = humanoid()
CLIPS = locomotion_clips(SKEL, frame_rate=60.0) if "frame_rate" in locomotion_clips.__code__.co_varnames else \
    locomotion_clips(SKEL)
RIG = humanoid_rig(SKEL)
REST = 0.021  # the sole points (Toe joint height) sit this high above the sole on flat ground
DT = 1.0 / 60.0


class Push(BankSystem):
    """Moves every root ``extra`` x its own root-motion velocity further: the feet skate."""

    def __init__(self, extra: float):
        self.extra = extra

    def process_bank(self, bank, dt):
        n = bank.n
        bank.position[:n, 0] += self.extra * bank.linear_velocity[:n, 0] * dt
        bank.position[:n, 2] += self.extra * bank.linear_velocity[:n, 2] * dt


def simulate(terrain, ik_on=True, frames=300, push=0.0, clip="walk", position=(0.0, 0.0), heading=0.0,
             skeleton=SKEL, clips=CLIPS, rig_for=humanoid_rig, n_reach=2, setup=None):
    """One actor playing ``clip`` for ``frames`` steps; returns (Run, sim, ik, entity)."""
    sim = Simulation()
    if push:
        sim.add_system(Push(push), after="root_motion")  # before the IK stage (placed after it)
    ik = attach_ik(sim, terrain, rig_for, n_reach=n_reach)
    ik.solve = ik_on
    e = sim.spawn_actor(skeleton, Tree(Clip(clip)), clips=clips, position=position, heading=heading)
    if setup is not None:
        setup(sim, ik, e)
    b = skeleton.n_bones
    pos = np.empty((frames, b, 3))
    rot = np.empty((frames, b, 4))
    contact = np.empty((frames, 2), bool)
    base = np.empty(frames)
    drop = np.empty(frames)
    pose = sim.pose(e)
    for i in range(frames):
        sim.step(DT)
        pos[i] = pose.model_positions
        rot[i] = pose.model_rotations
        contact[i] = sim.field(e, "ik_contact")
        base[i] = sim.transform(e).position[1]
        drop[i] = sim.field(e, "ik_drop")
    return Run(pos, rot, contact, base, drop), sim, ik, e


def pair(terrain, **kw):
    return simulate(terrain, ik_on=False, **kw)[0], simulate(terrain, ik_on=True, **kw)[0]


def pops(base: Run, ik: Run) -> float:
    return float((max_step(ik) / np.maximum(max_step(base), 1e-9)).max())


# -- the stage and its fields ----------------------------------------------------------------

def test_fields_and_slot():
    sim = Simulation()
    ik = attach_ik(sim)
    for name in ("ik_contact", "ik_locked", "look_target", "look_weight", "reach_target", "reach_weight"):
        assert name in sim.fields
    assert sim.fields["ik_lock"].shape == (2, 3) and sim.fields["reach_target"].shape == (2, 3)
    order = [type(p).__name__ for p in sim.world_processors()] if hasattr(sim, "world_processors") else None
    import esper

    with sim.world:
        names = [type(p).__name__ for p in esper._processors]
    assert names.index("RootMotionSystem") < names.index("IKSystem") < names.index("AnimEventSystem")
    assert names.index("IKSystem") < names.index("WorldPoseSystem")
    with pytest.raises(LociValueError):
        attach_ik(Simulation(), contacts="guess")
    with pytest.raises(LociValueError):
        ik.look_at([1], (0.0, 1.0, 0.0), weight=2.0)
    del order


def test_contacts_follow_clip_markers():
    run, sim, ik, e = simulate(FlatTerrain(), frames=140)
    walk = CLIPS["walk"]
    # independent reference: the markers in time order, state of each foot at each frame's playhead
    t = (np.arange(1, 141) * DT) % walk.duration
    for f, bone in enumerate(("LeftFoot", "RightFoot")):
        ms = sorted((m.time, m.name) for m in walk.markers if m.bone == bone)
        want = np.empty(t.size, bool)
        for i, ti in enumerate(t):
            before = [name for mt, name in ms if mt <= ti + 1e-12]
            want[i] = (before[-1] if before else ms[-1][1]) == "foot_down"
        assert 0.2 < want.mean() < 0.9
        assert np.mean(run.contact[:, f] == want) > 0.98  # float rounding of the playhead at a marker
    # a standing clip (no foot markers) keeps both feet down
    idle, *_ = simulate(FlatTerrain(), frames=10, clip="idle")
    assert idle.contact.all()


def test_ground_following_keeps_actor_on_the_surface():
    terrain = slope(np.radians(10.0))
    run, sim, ik, e = simulate(terrain, ik_on=False, frames=200)
    root = run.positions[:, 0]
    h = terrain.height(root[:, [0, 2]])
    # the base follows the terrain under the root without lag on a constant slope
    assert np.abs(run.base[30:] - h[30:]).max() < 5e-3
    # and without ground following the base stays at the spawn height
    sim2 = Simulation()
    attach_ik(sim2, terrain, follow_ground=False)
    e2 = sim2.spawn_actor(SKEL, Tree(Clip("walk")), clips=CLIPS)
    for _ in range(100):
        sim2.step(DT)
    assert sim2.transform(e2).position[1] == 0.0


# -- acceptance: planting, terrain, pops ---------------------------------------------------------

def _holding_rig(skeleton):
    return humanoid_rig(skeleton, lock_drop=1.0)  # locks hold at any pelvis drop (up to max_drop)


def test_flat_locked_feet_do_not_drift():
    # the root outruns the clip: the feet skate; holding them needs the pelvis lower, which the
    # default rig does only up to lock_drop before it lets go (tests/test_ik_footplant.py)
    base, ik = pair(FlatTerrain(), push=0.25, rig_for=_holding_rig)
    for f in range(2):
        d0 = support_drift(base, RIG, FlatTerrain(), f)
        d1 = support_drift(ik, RIG, FlatTerrain(), f)
        assert min(d0) > 0.03, d0  # the no-IK baseline really skates
        assert max(d1) <= 1e-3, d1
        gap = sole_gap(ik, RIG, FlatTerrain(), f, REST)
        assert np.abs(gap[ik.contact[:, f]]).max() <= 5e-3
        assert gap.min() >= -5e-3
    assert pops(base, ik) <= 1.5


def test_flat_baseline_without_push():
    base, ik = pair(FlatTerrain())
    for f in range(2):
        assert max(support_drift(ik, RIG, FlatTerrain(), f)) <= 1e-3
    assert pops(base, ik) <= 1.5


TERRAINS = {
    "hills": lambda: hills(amplitude=0.25, wavelength=5.0, seed=1),
    "slope": lambda: slope(np.radians(10.0)),
    "stairs_up": lambda: stairs(0.15, 0.35, origin=(0.0, 1.0)),
}


@pytest.mark.parametrize("name", sorted(TERRAINS))
def test_terrain_contact_penetration_and_pops(name):
    terrain = TERRAINS[name]()
    base, ik = pair(terrain)
    for f in range(2):
        gap = sole_gap(ik, RIG, terrain, f, REST)
        assert gap.min() >= -5e-3, (f, gap.min())  # no penetration at any frame
        assert sole_gap(base, RIG, terrain, f, REST).min() < -0.02  # without IK the feet sink in
        sel = ik.contact[:, f].copy()
        if name.startswith("stairs"):
            # heel, ball and toes on one tread (a foot landing across an edge cannot put all down)
            sel &= one_tread(ik, RIG, terrain, f, EDGE_RAMP)
            assert sel.sum() > 50
        assert np.abs(gap[sel]).max() <= 5e-3, (f, np.abs(gap[sel]).max())
    assert np.all(np.isfinite(ik.positions))
    # on stairs too: the swing foot rises ahead of a step edge (look-ahead, rate-limited), a ball
    # creeping over an edge in contact is carried by the edge ramp, and the pelvis comes back up
    # at a bounded rate (the knee jumped 2.0x before those)
    assert pops(base, ik) <= 1.5


# -- look-at, reach, events, scripts ---------------------------------------------------------

def _head_forward(run, i):
    from loci_ecs.math import quat_rotate

    return quat_rotate(run.rotations[i, SKEL.index("Head")], np.array([0.0, 0.0, 1.0]))


def test_look_at_from_code_turns_the_head():
    target = np.array([3.0, 1.6, 4.0])  # ahead and to the left (walk heads +Z), inside the 70 degree cone

    def setup(sim, ik, e):
        ik.look_at([e], target, 1.0)

    base, *_ = simulate(FlatTerrain(), ik_on=False, frames=30)
    run, sim, ik, e = simulate(FlatTerrain(), frames=30, setup=setup)
    head = run.positions[-1, SKEL.index("Head")]
    want = (target - head) / np.linalg.norm(target - head)
    assert np.dot(_head_forward(run, -1), want) > np.dot(_head_forward(base, -1), want) + 0.2
    assert np.degrees(np.arccos(np.clip(np.dot(_head_forward(run, -1), want), -1, 1))) < 20.0


def test_look_at_camera_and_from_an_event_handler():
    def setup(sim, ik, e):
        ik.camera[:] = (-4.0, 1.6, 6.0)

        @sim.on_event("foot_down")
        def look(batch):  # targets set from an event handler, batched by entity
            ik.look_at_camera(batch.entity, 1.0)

    run, sim, ik, e = simulate(FlatTerrain(), frames=60, setup=setup)
    assert sim.field(e, "look_mode") == 1 and sim.field(e, "look_weight") == 1.0
    head = run.positions[-1, SKEL.index("Head")]
    want = (ik.camera - head) / np.linalg.norm(ik.camera - head)
    assert np.dot(_head_forward(run, -1), want) > 0.9


def test_reach_met_and_unreachable_is_straight():
    hand = SKEL.index("LeftHand")
    captured = {}

    def setup(sim, ik, e):
        captured["e"] = e

    run0, sim, ik, e = simulate(FlatTerrain(), frames=20, clip="idle", setup=setup)
    shoulder = run0.positions[-1, SKEL.index("LeftArm")]
    near = shoulder + np.array([0.25, -0.2, 0.25])
    ik.reach([e], 0, near, 1.0)
    for _ in range(3):
        sim.step(DT)
    got = sim.pose(e).model_positions[hand]
    assert np.linalg.norm(got - near) <= 1e-3, np.linalg.norm(got - near)
    far = shoulder + np.array([2.0, 0.5, 1.0])
    ik.reach([e], 0, far, 1.0)
    sim.step(DT)
    p = sim.pose(e).model_positions
    assert np.all(np.isfinite(p))
    a, b, c = p[SKEL.index("LeftArm")], p[SKEL.index("LeftForeArm")], p[hand]
    u1, u2 = (b - a) / np.linalg.norm(b - a), (c - b) / np.linalg.norm(c - b)
    assert np.degrees(np.arccos(np.clip(np.dot(u1, u2), -1, 1))) < 10.0  # straight, pointing at it
    assert np.dot((c - a) / np.linalg.norm(c - a), (far - a) / np.linalg.norm(far - a)) > 0.99


def test_script_ik_element(tmp_path):
    from loci_ecs.script import load_script
    from loci_ecs.script.errors import ScriptError

    path = tmp_path / "looker.xml"
    path.write_text("""<actor>
  <ik look-at="camera" weight="0.5"/>
  <activities><activity id="walk"><clip name="procedural:walk"/></activity></activities>
</actor>""")
    script = load_script(path)
    assert script.ik.look_at == "camera" and script.ik.weight == 0.5
    sim = Simulation()
    ik = attach_ik(sim)
    e = ik.spawn_script(script)
    assert sim.field(e, "look_mode") == 1 and sim.field(e, "look_weight") == 0.5
    path.write_text(path.read_text().replace('"camera" weight="0.5"', '"1, 2, 3"'))
    assert load_script(path).ik.look_at == (1.0, 2.0, 3.0)
    for bad in ('look-at="up"', 'weight="2"', 'colour="red"'):
        path.write_text(f"""<actor><ik {bad}/>
  <activities><activity id="w"><clip name="procedural:walk"/></activity></activities></actor>""")
        with pytest.raises(ScriptError) as info:
            load_script(path)
        assert info.value.line == 1


# -- a real ACCAD walk ----------------------------------------------------------------------------

def test_accad_walk_through_the_simulation(bvh_dir):
    from loci_ecs import load_bvh

    path = bvh_dir / "accad_Female1_B03_Walk1.bvh"
    if not path.exists():
        pytest.skip(f"{path} not found")
    m = load_bvh(path)
    sk = m.skeleton
    metres = Skeleton(sk.names, sk.parents, sk.rest_offsets * 0.01, sk.bind_rotations)
    clip = dataclasses.replace(m.clip, root_positions=m.clip.root_positions * 0.01, markers=[])
    legs = [(s + "UpLeg", s + "Leg", s + "Foot") for s in ("Left", "Right")]
    rig = build_rig(metres, legs=legs)
    frames = int(m.clip.duration / DT) - 2
    kw = dict(frames=frames, skeleton=metres, clips={"walk": clip}, rig_for=lambda s: build_rig(s, legs=legs),
              n_reach=0)
    base = simulate(FlatTerrain(), ik_on=False, **kw)[0]
    ik = simulate(FlatTerrain(), ik_on=True, **kw)[0]
    assert ik.contact.any(axis=0).all()  # the contact detector gave both feet windows
    assert np.all(np.isfinite(ik.positions))
    for f in range(2):
        d0 = support_drift(base, rig, FlatTerrain(), f)
        d1 = support_drift(ik, rig, FlatTerrain(), f)
        assert max(d0) > 2e-3, d0  # real capture slides
        assert max(d1) <= 1e-3, d1
    assert pops(base, ik) <= 1.5
