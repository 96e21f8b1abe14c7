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
