"""Inertialized activity switches (systems/transitions.py, loci_ecs/kernels/inertial.py): the
pose is continuous across the switch, follows an independent scipy reference of the decaying
offset, and converges to the new activity played alone; only the new activity is sampled."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as R

from loci_ecs.activity import ACTIVITY_WEIGHTS
from loci_ecs.errors import LociValueError
from loci_ecs.script import load_script
from loci_ecs.systems.simulation import Simulation

SCRIPT = """<actor>
  <activities default="a" fade="200">
    <activity id="a"><clip name="procedural:walk"/></activity>
    <activity id="b"><clip name="procedural:run"/></activity>
  </activities>
</actor>"""
DT = 1 / 60


@pytest.fixture(scope="module")
def script(tmp_path_factory):
    path = tmp_path_factory.mktemp("script") / "actor.xml"
    path.write_text(SCRIPT)
    return load_script(path)


def _angle(p, q):
    """(B,) angles between two poses (B, 4), rad."""
    return (R.from_quat(p.astype(np.float64)).inv() * R.from_quat(q.astype(np.float64))).magnitude()


def _switch(script, transition, steps_before=37):
    sim = Simulation()
    a = sim.spawn_script(script)
    if transition == "inertial":   # its own activity: no switch, but the pose's velocity is tracked from now
        sim.set_activity(a, "a", transition="inertial")
    for _ in range(steps_before):
        sim.step(DT)
    before = [sim.pose(a).rotations.copy()]
    sim.step(DT)
    before.append(sim.pose(a).rotations.copy())
    if transition == "inertial":
        sim.set_activity(a, "b", transition="inertial", halflife=0.1)
    else:
        sim.set_activity(a, "b", fade_ms=0.0)
    b = sim.spawn_script(script, activity="b")   # the new activity alone, from the same start
    return sim, a, b, before


def test_inertial_switch_is_continuous_and_matches_the_reference(script):
    sim, a, b, (prev2, prev) = _switch(script, "inertial")
    cols = sim.anim(a).template.param_slice(ACTIVITY_WEIGHTS)
    w_prev = (R.from_quat(prev.astype(np.float64)) * R.from_quat(prev2.astype(np.float64)).inv()).as_rotvec() / DT
    shown = prev
    for k in range(1, 31):
        sim.step(DT)
        if k == 1:
            np.testing.assert_allclose(sim.anim(a).params[cols], [0.0, 1.0])   # the old activity is not sampled
            off0 = (R.from_quat(prev.astype(np.float64)) * R.from_quat(
                sim.pose(b).rotations.astype(np.float64)).inv()).as_rotvec()
        got = sim.pose(a).rotations
        target = sim.pose(b).rotations.astype(np.float64)
        # independent reference: x(t) = e^(-y t) (x0 + (v0 + y x0) t), y = 2 ln 2 / h
        y, t = 2 * np.log(2) / 0.1, k * DT
        off = np.exp(-y * t) * (off0 + (w_prev + y * off0) * t)
        want = (R.from_rotvec(off) * R.from_quat(target)).as_quat()
        assert _angle(got, want).max() < 2e-3, k
        if k == 1:
            step = _angle(shown, got).max()
        shown = got.copy()
    jump = _angle(prev, sim.pose(b).rotations).max()
    assert step < 0.25 * _angle(prev, target).max()        # continuous: no jump to the new pose
    for _ in range(60):
        sim.step(DT)
    assert _angle(sim.pose(a).rotations, sim.pose(b).rotations).max() < 1e-3   # converged
    assert jump > 0.2   # the activities differ enough for the checks above to mean something


def test_an_instant_crossfade_jumps(script):
    """Control: the same switch with fade_ms=0 and no inertialization jumps straight to the run."""
    sim, a, b, (_, prev) = _switch(script, "crossfade")
    sim.step(DT)
    got = sim.pose(a).rotations
    assert _angle(got, sim.pose(b).rotations).max() < 1e-5
    assert _angle(prev, got).max() > 0.2


def test_untracked_first_switch_starts_from_rest(script):
    """A bank's first inertial switch without tracking knows no velocity: the offset starts at rest
    (still continuous: the first frame shows the previous pose up to the decay of one step)."""
    sim = Simulation()
    a = sim.spawn_script(script)
    for _ in range(38):
        sim.step(DT)
    prev = sim.pose(a).rotations.copy()
    sim.set_activity(a, "b", transition="inertial")
    b = sim.spawn_script(script, activity="b")
    sim.step(DT)
    target = R.from_quat(sim.pose(b).rotations.astype(np.float64))
    off0 = (R.from_quat(prev.astype(np.float64)) * target.inv()).as_rotvec()
    y = 2 * np.log(2) / 0.1
    want = R.from_rotvec(np.exp(-y * DT) * off0 * (1 + y * DT)) * target
    assert _angle(sim.pose(a).rotations, want.as_quat()).max() < 2e-3


def test_fields_only_where_used_and_bad_arguments(script):
    sim = Simulation()
    a = sim.spawn_script(script)
    sim.step(DT)
    assert not [n for n in sim.actor(a).bank.fields if n.startswith("inert_")]
    with pytest.raises(LociValueError):
        sim.set_activity(a, "b", transition="snap")
    with pytest.raises(LociValueError):
        sim.set_activity(a, "b", transition="inertial", halflife=0.0)
    sim.set_activity(a, "b", transition="inertial")
    assert "inert_offset" in sim.actor(a).bank.fields
    sim.set_activity(a, "a", transition="inertial")   # a second switch reuses the system and fields
    for _ in range(5):
        sim.step(DT)
    assert np.all(np.isfinite(sim.pose(a).rotations))


# -- inertial sequence stages (spec.Stage(transition="inertial"), kernels/inertial.py) ----------------

from loci_ecs.animtree import Blend, Clip, Sequence, Stage, TimeScale, Tree   # noqa: E402
from loci_ecs.procedural import humanoid, locomotion_clips                    # noqa: E402

SKELETON = humanoid()
CLIPS = locomotion_clips(SKELETON)


def _stage_tree(transition, halflife_ms=None, rate=None):
    """walk once, then run once, looping; both changes (walk -> run, and run -> walk at the loop) use
    ``transition`` with no overlap, so the crossfade version is a hard cut at the same instants."""
    kw = {"transition": transition, "halflife_ms": halflife_ms} if transition == "inertial" else {}
    seq = Sequence((Stage(Clip("walk", loop=False), **kw), Stage(Clip("run", loop=False), **kw)), loop=True)
    if rate is None:
        return Tree(seq)
    return Tree(TimeScale(seq, scale="rate"), params={"rate": 1.0})


def _joints(rotations, root):
    """(B, 3) model-space joint positions of one pose: an independent scipy forward kinematics."""
    parents, offsets = SKELETON.parents, np.array(SKELETON.rest_offsets)
    rots, pos = [None] * len(parents), np.zeros((len(parents), 3))
    for i, p in enumerate(parents):
        r = R.from_quat(rotations[i].astype(np.float64))
        if p < 0:
            rots[i], pos[i] = r, root
        else:
            rots[i], pos[i] = rots[p] * r, pos[p] + rots[p].apply(offsets[i])
    return pos


def _play(tree, steps, dt=DT):
    """Poses (steps, B, 4), joint positions (steps, B, 3) and the recorded frames where the heaviest
    leaf changed (a stage change) of one actor playing ``tree``."""
    sim = Simulation()
    a = sim.spawn_actor(SKELETON, tree, clips=CLIPS)
    rots, joints, lead = [], [], []
    for _ in range(steps):
        sim.step(dt)
        pose = sim.pose(a)
        rots.append(pose.rotations.copy())
        joints.append(_joints(pose.rotations, sim.actor(a).bank.root_positions[sim.actor(a).index]))
        lead.append(int(np.argmax(sim.actor(a).bank.state.weight[sim.actor(a).index])))
    return np.array(rots), np.array(joints), [i for i in range(1, steps) if lead[i] != lead[i - 1]]


def _per_frame(joints):
    """max over joints of the per-frame displacement (steps - 1,) and of its change (steps - 2,)."""
    d = np.diff(joints, axis=0)
    return np.linalg.norm(d, axis=-1).max(axis=1), np.linalg.norm(np.diff(d, axis=0), axis=-1).max(axis=1)


@pytest.fixture(scope="module")
def stage_runs():
    walk = float(CLIPS["walk"].duration)
    steps = int(round((walk + float(CLIPS["run"].duration) + 1.05) / DT))   # ten half-lives past the 2nd change
    clip_step, clip_accel = 0.0, 0.0
    for name in ("walk", "run"):   # the two clips alone: how far a joint moves, and how fast that changes
        _, j, _ = _play(Tree(Clip(name)), steps)
        s, acc = _per_frame(j)
        clip_step, clip_accel = max(clip_step, s.max()), max(clip_accel, acc.max())
    runs = {t: _play(_stage_tree(t), steps) for t in ("inertial", "crossfade")}
    changes = runs["crossfade"][2]
    assert changes == runs["inertial"][2] and len(changes) == 2   # walk -> run, and run -> walk at the loop
    return {t: r[:2] for t, r in runs.items()}, changes, clip_step, clip_accel


def test_inertial_stage_change_is_continuous_and_a_hard_cut_is_not(stage_runs):
    runs, changes, clip_step, clip_accel = stage_runs
    for transition, (_, joints) in runs.items():
        step, accel = _per_frame(joints)
        for k in changes:   # recorded frame k is the first of the new stage: its step is step[k - 1]
            near = slice(k - 3, k + 2)
            jump_ok = step[near].max() <= 1.5 * clip_step
            vel_ok = accel[k - 4:k + 2].max() <= 1.5 * clip_accel
            if transition == "inertial":
                assert jump_ok and vel_ok, (k, step[near].max() / clip_step, accel[k - 4:k + 2].max() / clip_accel)
            else:
                assert not jump_ok, (k, step[near].max() / clip_step)   # the control: the cut jumps


def test_inertial_stage_change_continues_the_shown_motion_then_converges(stage_runs):
    """At the change the shown pose is the last one moved on by its own angular velocity (scipy);
    ten half-lives later it is the hard cut's pose (the same clocks, the offsets gone)."""
    runs, changes, _, _ = stage_runs
    rots, _ = runs["inertial"]
    cut, _ = runs["crossfade"]
    for i in changes:
        s1, s2 = R.from_quat(rots[i - 1].astype(np.float64)), R.from_quat(rots[i - 2].astype(np.float64))
        want = R.from_rotvec((s1 * s2.inv()).as_rotvec()) * s1
        assert _angle(rots[i], want.as_quat()).max() < 2e-3
        assert _angle(rots[i - 1], cut[i]).max() > 0.2        # there was a jump to hide
        assert _angle(rots[i], cut[i]).max() > 0.1            # and it is hidden
    later = changes[1] + int(1.0 / DT) + 1                     # ten half-lives of 0.1 s
    assert _angle(rots[later], cut[later]).max() < 1e-3


def test_inertial_stages_batched_equal_each_actor_alone():
    """Actors at other rates, spawned at other times, one despawned mid-way (swap-remove), against each
    actor alone in its own simulation; and the threaded kernel against the serial one."""
    tree = _stage_tree("inertial", halflife_ms=60.0, rate=True)
    rates = [1.0, 1.3, 0.7, 1.9, 1.1]
    spawn_at = [0, 0, 17, 40, 5]
    steps, gone, gone_at = 130, 1, 70
    crowd = Simulation()
    alone = [Simulation() for _ in rates]
    ids, solo = {}, {}
    changed = 0
    for k in range(steps):
        for i, (rate, t0) in enumerate(zip(rates, spawn_at)):
            if k == t0:
                ids[i] = crowd.spawn_actor(SKELETON, tree, clips=CLIPS, params={"rate": rate})
                solo[i] = alone[i].spawn_actor(SKELETON, tree, clips=CLIPS, params={"rate": rate})
        if k == gone_at:
            crowd.despawn(ids.pop(gone))
        crowd.step(DT)
        for i, sim in enumerate(alone):
            if i in solo and not (i == gone and k >= gone_at):
                sim.step(DT)
        for i, e in ids.items():
            np.testing.assert_allclose(crowd.pose(e).rotations, alone[i].pose(solo[i]).rotations, atol=1e-6)
        bank = crowd.actor(ids[0]).bank
        changed += int(np.count_nonzero(bank.state.stage_phase[:bank.n] == 2))
    assert changed >= 6   # every actor went through at least one inertial change


def test_parallel_stage_kernel_matches_serial():
    from loci_ecs.kernels.inertial import inertialize_stages, inertialize_stages_parallel

    sim = Simulation()
    tree = _stage_tree("inertial", rate=True)
    ids = sim.spawn_actors(SKELETON, tree, 300, clips=CLIPS, params={"rate": np.linspace(0.9, 1.1, 300)})
    for _ in range(int(0.95 * float(CLIPS["walk"].duration) / DT)):
        sim.step(DT)
    bank = sim.actor(ids[0]).bank
    st, tpl, n = bank.state, bank.template, bank.n
    tpl.advance(st, n, 3 * DT)    # a long step: most rows cross the change now
    tpl.update_weights(st, n)
    # by hand: the same blended input through both kernels
    base_rot, base_root = bank.local_rotations.copy(), bank.root_positions.copy()
    saved = {f: getattr(st, "stage_" + f).copy() for f in st.stage._fields}
    results = []
    for kernel in (inertialize_stages, inertialize_stages_parallel):
        for f, v in saved.items():
            getattr(st, "stage_" + f)[...] = v
        frames = []
        for _ in range(2):   # the change (or the decay), then the rates frame: several 64-row chunks
            rot, root = base_rot.copy(), base_root.copy()
            kernel(n, 3 * DT, tpl.stage_inertia, st.stage, st.seq_time, st.weight, rot, root)
            frames.append((rot, root, st.stage_phase.copy(), st.stage_gv.copy()))
        results.append(frames)
    assert results[0][0][2][:n].max() == 2 and np.count_nonzero(results[0][1][2][:n] == 1) > 64   # rows changed
    for fa, fb in zip(results[0], results[1]):
        for a, b in zip(fa, fb):
            np.testing.assert_array_equal(a, b)


def test_an_unseen_inertial_sequence_changes_nothing():
    """The gate: a sequence at blend weight 0 crosses its stage starts without touching the pose."""
    seq = _stage_tree("inertial").root
    hidden = Tree(Blend((Clip("idle"), seq), weights=(1.0, 0.0), sync=False))
    plain = Tree(Blend((Clip("idle"), Clip("walk")), weights=(1.0, 0.0), sync=False))
    steps = int(1.2 * float(CLIPS["walk"].duration) / DT)
    a, _, _ = _play(hidden, steps)
    b, _, _ = _play(plain, steps)
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_inertial_stage_spec_errors():
    from loci_ecs.animtree import TreeError, compile_tree
    from loci_ecs.motion import ClipLibrary

    lib = ClipLibrary(SKELETON, CLIPS)
    bad = [Stage(Clip("run"), transition="snap"), Stage(Clip("run"), transition="inertial", overlap_ms=50.0),
           Stage(Clip("run"), halflife_ms=50.0), Stage(Clip("run"), transition="inertial", halflife_ms=0.0),
           Stage(Clip("run"), transition="inertial", halflife_ms=float("nan")),
           Stage(Clip("run"), transition="inertial", halflife_ms=2e4)]
    for stage in bad:
        with pytest.raises(TreeError) as info:
            compile_tree(Tree(Sequence((Stage(Clip("walk")), stage))), lib)
        assert info.value.node_kind == "Sequence", stage
    tpl = compile_tree(_stage_tree("inertial", halflife_ms=80.0), lib)
    assert tpl.n_inertial_seqs == 1
    np.testing.assert_allclose(tpl.stage_inertia.bound_halflife, [0.08, 0.08])
    np.testing.assert_array_equal(tpl.stage_inertia.bound_first, [True, False])
    # a first stage that does not loop has nothing before it: no change there
    once = compile_tree(Tree(Sequence((Stage(Clip("walk"), transition="inertial"), Stage(Clip("run"))))), lib)
    assert once.n_inertial_seqs == 0
    plain = compile_tree(_stage_tree("crossfade"), lib)
    assert plain.n_inertial_seqs == 0 and plain.new_state(4).stage_g0.shape == (4, 3, 0)   # pays nothing


STAGE_SCRIPT = """<actor>
  <activities default="plain">
    <activity id="plain"><clip name="procedural:idle"/></activity>
    <activity id="tour">
      <sequence loop="true">
        <stage><clip name="procedural:walk"/></stage>
        <stage transition="inertial" halflife="{h}"><clip name="procedural:run"/></stage>
      </sequence>
    </activity>
  </activities>
</actor>"""


@pytest.mark.parametrize("halflife", [60, 150])
def test_inertial_stage_from_a_script_and_an_activity_restart(tmp_path, halflife):
    """A script's inertial stage hides its change like the spec's; entering the activity (which
    restarts its sequence clock, a jump back) is not taken for a stage change."""
    path = tmp_path / "tour.xml"
    path.write_text(STAGE_SCRIPT.format(h=halflife))
    script = load_script(path)
    stage = script.activities["tour"].root.stages[1]
    assert (stage.transition, stage.halflife_ms) == ("inertial", float(halflife))
    sim = Simulation()
    a = sim.spawn_script(script, activity="tour")
    for _ in range(30):
        sim.step(DT)
    sim.set_activity(a, "plain", fade_ms=0.0)
    for _ in range(10):
        sim.step(DT)
    sim.set_activity(a, "tour", fade_ms=0.0)   # restarts the sequence at clock 0
    state = sim.actor(a).bank.state
    sim.step(DT)
    assert state.stage_phase[sim.actor(a).index] == 0 and state.stage_hist_n[sim.actor(a).index] == 0
    poses = []
    for _ in range(int(1.4 / DT)):
        sim.step(DT)
        poses.append(sim.pose(a).rotations.copy())
        assert state.stage_halflife[sim.actor(a).index] in (0.0, pytest.approx(halflife / 1000.0))
    steps = [_angle(p, q).max() for p, q in zip(poses, poses[1:])]
    assert max(steps) < 0.3   # the hard cut of this change jumps by more than 1 rad (stage_runs)
