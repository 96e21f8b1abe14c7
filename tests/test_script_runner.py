"""Hot reload inside a running Simulation: an edit is applied on the next frame, a broken edit
keeps the last good version playing, and actors keep their place."""

from __future__ import annotations

import io
import os

import numpy as np

from loci_ecs.demos.script import ScriptRunner

SCRIPT = """<actor>
  <activities default="a" fade="200">
    <activity id="a"><clip name="procedural:walk" speed="{speed}"/></activity>
    <activity id="b"><clip name="procedural:run"/></activity>
  </activities>
</actor>"""


def _write(path, text, tick):
    path.write_text(text)
    os.utime(path, (tick, tick))  # stat-based polling: make each edit visibly newer


def test_edit_applies_next_frame_and_broken_edit_keeps_old(tmp_path):
    path = tmp_path / "actor.xml"
    _write(path, SCRIPT.format(speed="1"), 1_000_000)
    log = io.StringIO()
    runner = ScriptRunner(path, actors=2, stream=log)
    for _ in range(30):
        runner.step(1 / 30)
    before = [tuple(runner.sim.transform(e).position) for e in runner.entities]
    assert runner.watcher.reloads == 1
    leaf_speed = lambda: runner.sim.banks[-1].template.tree.root.children[0].speed

    _write(path, SCRIPT.format(speed="2"), 1_000_010)
    runner.step(1 / 30)  # the very next frame re-applies it
    assert runner.watcher.reloads == 2
    assert leaf_speed() == 2.0
    after = [tuple(runner.sim.transform(e).position) for e in runner.entities]
    assert np.allclose(np.array(after)[:, [0, 2]], np.array(before)[:, [0, 2]], atol=0.2)  # kept their place
    assert runner.sim.n_actors == 2

    _write(path, SCRIPT.format(speed="fast"), 1_000_020)  # broken: not a number nor a declared param
    runner.step(1 / 30)
    assert runner.watcher.reloads == 2 and runner.watcher.last_error is not None
    assert "fast" in str(runner.watcher.last_error)
    assert leaf_speed() == 2.0 and runner.sim.n_actors == 2
    for _ in range(10):
        runner.step(1 / 30)  # still playing the last good version


def test_cycle_switches_activities_with_a_fade(tmp_path):
    path = tmp_path / "actor.xml"
    _write(path, SCRIPT.format(speed="1"), 1_000_000)
    runner = ScriptRunner(path, cycle=0.5, stream=io.StringIO())
    e = runner.entities[0]
    assert runner.sim.activity(e) == "a"
    seen = set()
    for _ in range(40):
        runner.step(1 / 30)
        seen.add(runner.sim.activity(e))
    assert seen == {"a", "b"}
    w = runner.sim.anim(e).leaf_weights
    assert np.isclose(w.sum(), 1.0, atol=1e-5)


def test_set_activity_crossfades_linearly_over_the_fade(tmp_path):
    from loci_ecs.activity import ACTIVITY_WEIGHTS
    from loci_ecs.script import load_script
    from loci_ecs.systems.simulation import Simulation

    path = tmp_path / "actor.xml"
    _write(path, SCRIPT.format(speed="1"), 1_000_000)
    script = load_script(path)
    sim = Simulation()
    a = sim.spawn_script(script)
    b = sim.spawn_script(script, activity="b")
    assert sim.activity(a) == "a" and sim.activity(b) == "b"
    sim.set_activity(a, "b")  # the script's fade: 200 ms
    cols = sim.anim(a).template.param_slice(ACTIVITY_WEIGHTS)
    for k in range(1, 6):
        sim.step(0.05)
        w = sim.anim(a).params[cols]
        np.testing.assert_allclose(w, [1 - min(k * 0.25, 1), min(k * 0.25, 1)], atol=1e-5)
    np.testing.assert_allclose(sim.anim(b).params[cols], [0.0, 1.0])  # the other actor is untouched
    import pytest

    with pytest.raises(KeyError):
        sim.set_activity(a, "nope")


def test_switching_restarts_the_target_activity(tmp_path):
    from loci_ecs.script import load_script
    from loci_ecs.systems.simulation import Simulation

    path = tmp_path / "actor.xml"
    path.write_text("""<actor><activities default="walk">
      <activity id="walk"><clip name="procedural:walk"/></activity>
      <activity id="tour"><sequence><stage><clip name="procedural:run"/></stage>
                                    <stage overlap="200"><clip name="procedural:idle"/></stage></sequence></activity>
    </activities></actor>""")
    script = load_script(path)
    sim = Simulation()
    a = sim.spawn_script(script)
    for _ in range(90):
        sim.step(1 / 60)  # the tour's clock ran on in the background
    bank = sim.banks[0]
    leaves, seqs = bank.activities.leaves[1]
    assert leaves.size == 2 and seqs.size == 1
    assert bank.state.seq_time[0, seqs[0]] > 1.0
    walk_time = float(sim.anim(a).playheads[bank.activities.leaves[0][0][0]])
    sim.set_activity(a, "tour")
    assert bank.state.seq_time[0, seqs[0]] == 0.0
    np.testing.assert_allclose(sim.anim(a).playheads[leaves[0]], 0.0)  # the run stage from its start
    assert float(sim.anim(a).playheads[bank.activities.leaves[0][0][0]]) == walk_time  # walk untouched
    sim.set_activity(a, "tour", restart=True)  # already there: no restart
    sim.step(0.1)
    t = bank.state.seq_time[0, seqs[0]]
    sim.set_activity(a, "tour")
    assert bank.state.seq_time[0, seqs[0]] == t
