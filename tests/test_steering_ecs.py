"""Steering through the real Simulation: attach_steering's fields and systems, used as a user would."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from loci_ecs.demos.crowd import crowd_tree
from loci_ecs.errors import LociValueError
from loci_ecs.procedural import humanoid, locomotion_clips
from loci_ecs.steering import circle
from loci_ecs.systems.simulation import Simulation
from loci_ecs.systems.steering import attach_steering

DT = 1.0 / 60.0
RADIUS = 0.3
SLACK = 0.01  # no pair closer than the sum of radii minus 1 cm


@pytest.fixture(scope="module")
def content():
    skeleton = humanoid()
    return skeleton, locomotion_clips(skeleton)


def _sim(content, **steer):
    skeleton, clips = content
    sim = Simulation()
    sim.add_clips(skeleton, clips)
    return sim, attach_steering(sim, **steer)


def _spawn(sim, content, position, goal, rng, tree=None, **fields):
    skeleton, _ = content
    position = np.asarray(position, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    n = len(position)
    heading = np.arctan2(goal[:, 0] - position[:, 0], goal[:, 1] - position[:, 1])
    return sim.spawn_actors(skeleton, tree or crowd_tree(), n, positions=position, headings=heading,
                            params={"speed": 0.0, "phase": rng.uniform(0.0, 1.1, n)},
                            fields={"steer_goal": goal, **fields})


def _positions(sim):
    return np.concatenate([b.position[:b.n][:, [0, 2]] for b in sim.banks])


def _run_circle(content, n, seconds, **steer):
    rng = np.random.default_rng(3)
    sc = circle(n)
    sim, steering = _sim(content, **steer)
    start = sc.position + rng.uniform(-0.05, 0.05, sc.position.shape)  # break ORCA's perfect symmetry
    _spawn(sim, content, start, sc.goal, rng)
    arrived = np.zeros(n, bool)
    closest = np.inf
    for _ in range(int(seconds / DT)):
        sim.step(DT)
        p = _positions(sim)
        pairs = cKDTree(p).query_pairs(2 * RADIUS + 0.2, output_type="ndarray")
        if len(pairs):
            closest = min(closest, float(np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1).min()))
        arrived |= np.linalg.norm(p - sc.goal, axis=1) < RADIUS
        if arrived.all():
            break
    return arrived, closest, steering, sim


def test_circle_every_actor_reaches_its_antipode_without_contact(content):
    arrived, closest, steering, sim = _run_circle(content, 20, 40.0)
    assert arrived.all(), f"{np.count_nonzero(~arrived)} of 20 never reached their antipode"
    assert closest > 2 * RADIUS - SLACK, f"two actors came within {closest:.3f} m"
    bound = 0.05 * DT  # max_correction_speed * dt
    assert steering.corrections.max_m <= bound + 1e-12
    assert steering.corrections.frames == sim.frame
    print(f"\ncircle 20 in the ECS: arrived by {sim.time:.1f} s, closest {closest:.3f} m, {steering.corrections}")


def test_contact_check_can_fail_without_neighbours(content):
    # negative control: k = 0 means nobody is avoided; the same check must see contact
    _, closest, _, _ = _run_circle(content, 20, 12.0, k=0)
    assert closest < 2 * RADIUS - SLACK


def _pref_velocity(p, goal, pref_speed, arrival_time):
    """Reference: per agent, plain Python (seek the goal, slow down on arrival)."""
    out = np.zeros_like(p)
    for i in range(len(p)):
        d = goal[i] - p[i]
        dist = float(np.hypot(*d))
        if dist > 0:
            out[i] = d / dist * min(pref_speed[i], dist / arrival_time[i])
    return out


def test_fields_survive_despawns_and_each_actor_steers_to_its_own_goal(content):
    rng = np.random.default_rng(11)
    sim, steering = _sim(content)
    n = 40
    # a sparse lattice: nobody within the 5 m neighbour range, so ORCA keeps the preferred velocity
    position = np.stack(np.divmod(np.arange(n), 8), 1) * 12.0
    goal = position + rng.uniform(-4.0, 4.0, (n, 2))
    pref = rng.uniform(0.5, 1.5, n)
    ids = _spawn(sim, content, position, goal, rng, steer_pref_speed=pref)
    mine = {int(e): (goal[k], pref[k]) for k, e in enumerate(ids)}
    doomed = [int(e) for e in rng.choice(ids, 15, replace=False)]
    for frame in range(45):
        if frame % 3 == 0 and doomed:
            sim.despawn(doomed.pop())
        sim.step(DT)
    bank = sim.banks[0]
    bank.check()
    assert bank.n == n - 15
    for e in (int(x) for x in bank.entity[:bank.n]):
        g, s = mine[e]
        np.testing.assert_array_equal(sim.field(e, "steer_goal"), g)
        assert float(sim.field(e, "steer_pref_speed")) == s
    # the velocity chosen last step was for the positions the step started from; step once more
    # and compare with the reference computed from those
    start = bank.position[:bank.n][:, [0, 2]].copy()
    sim.step(DT)
    ref = _pref_velocity(start, bank.field("steer_goal"), bank.field("steer_pref_speed"), bank.field("steer_arrival_time"))
    np.testing.assert_allclose(bank.field("steer_velocity"), ref, atol=1e-9)


def test_crowds_span_banks(content):
    rng = np.random.default_rng(5)
    sim, steering = _sim(content)
    _spawn(sim, content, [(-4.0, 0.0)], [(4.0, 0.0)], rng)
    _spawn(sim, content, [(4.0, 0.02)], [(-4.0, 0.02)], rng)  # a second tree object: a second bank
    assert len(sim.banks) == 2
    closest = np.inf
    for _ in range(int(10 / DT)):
        sim.step(DT)
        p = _positions(sim)
        closest = min(closest, float(np.linalg.norm(p[0] - p[1])))
    assert closest > 2 * RADIUS - SLACK, closest
    assert np.linalg.norm(_positions(sim) - [(4.0, 0.0), (-4.0, 0.02)], axis=1).max() < RADIUS


def test_root_motion_walks_where_the_solver_says(content):
    sim, steering = _sim(content)
    # start facing +z, goal off to the right and behind: a turn, a walk, an arrival
    e = sim.spawn_actor(content[0], crowd_tree(), position=(0.0, 0.0), heading=0.0,
                        params={"speed": 0.0, "phase": 0.3}, fields={"steer_goal": (6.0, -5.0)})
    for _ in range(int(12 / DT)):
        sim.step(DT)
    p = sim.transform(e).position[[0, 2]]
    assert np.linalg.norm(p - (6.0, -5.0)) < RADIUS, p
    assert steering.corrections.mean_mm < 0.6, steering.corrections


def test_a_steady_frame_allocates_nothing_that_scales_with_the_actor_count(content):
    import tracemalloc

    n = 4000
    side = int(np.ceil(np.sqrt(n)))
    position = np.stack(np.divmod(np.arange(n), side), 1) * 1.5
    rng = np.random.default_rng(4)
    goal = position + rng.uniform(-5.0, 5.0, (n, 2))

    import loci_ecs

    class Gather(loci_ecs.BankSystem):
        """Negative control: gathers x, z the easy way, a fresh (n, 2) array every frame."""

        def process_bank(self, bank, dt):
            self.xz = bank.position[: bank.n][:, [0, 2]]

    def peak(steer: bool, control: bool = False) -> int:
        skeleton, clips = content
        sim = Simulation()
        sim.add_clips(skeleton, clips)
        if steer:
            attach_steering(sim)
        if control:
            sim.add_system(Gather(), before="playheads")
        tree = crowd_tree()
        sim.spawn_actors(skeleton, tree, n, positions=position, params={"speed": 1.0},
                         **({"fields": {"steer_goal": goal}} if steer else {}))
        for _ in range(3):
            sim.step(DT)
        worst = 0
        tracemalloc.start()
        try:
            for _ in range(3):
                tracemalloc.reset_peak()
                base = tracemalloc.get_traced_memory()[0]
                sim.step(DT)
                worst = max(worst, tracemalloc.get_traced_memory()[1] - base)
        finally:
            tracemalloc.stop()
        sim.close()
        return worst

    without, with_steering, control = peak(False), peak(True), peak(True, control=True)
    # a (n,) bool temporary would be 4000 bytes, an (n, 2) float64 one 64000
    assert with_steering - without < 3000, (without, with_steering)
    assert control - without > 3000, (without, control)


def _steady_turn(content, table, speed, angle, seconds=4.0):
    """Ask for ``speed`` m/s at ``angle`` rad off the heading every frame (a steady wanted turn of
    ``gain x angle`` rad/s); returns (measured, wanted) yaw rate and (measured, wanted) speed."""
    from loci_ecs.steering.locomotion import follow_velocity

    skeleton, clips = content
    sim = Simulation()
    sim.add_clips(skeleton, clips)
    sim.spawn_actor(skeleton, crowd_tree(), params={"speed": 1.0})
    bank = sim.banks[0]
    params = sim.params(bank)
    vel = np.zeros((1, 2))
    heads, pos = [], []
    for k in range(int(seconds / DT)):
        h = float(bank.heading[0])
        vel[0] = speed * np.sin(h + angle), speed * np.cos(h + angle)
        follow_velocity(vel, table, DT, 1, bank.heading[:1], params["speed"], params["turn"])
        sim.step(DT)
        heads.append(float(bank.heading[0]))
        pos.append(bank.position[0, [0, 2]].copy())
    sim.close()
    half = len(heads) // 2  # the second half: the gait has settled
    rate = (heads[-1] - heads[half]) / ((len(heads) - 1 - half) * DT)
    path = np.linalg.norm(np.diff(np.array(pos[half:]), axis=0), axis=1).sum() / ((len(pos) - 1 - half) * DT)
    wanted_rate = float(np.clip(table.control[0] * angle, -table.control[1], table.control[1]))
    return rate, wanted_rate, path, speed * max(0.0, np.cos(angle))


def test_the_locomotion_model_knows_the_sync_groups_playback_rates(content):
    """The crowd's gait and turn clips share one sync group, so a walking turn blended with the idle
    steps (and turns) at the group's rate, not its own. The table's sync rates make the turn and
    the speed come out as asked; without them (every clip on its own clock) they do not."""
    from loci_ecs.animtree import compile_tree
    from loci_ecs.motion import ClipLibrary
    from loci_ecs.steering.locomotion import locomotion_table, sync_rates

    skeleton, clips = content
    lib = ClipLibrary(skeleton, clips)
    gaits, turns = ("idle", "walk", "run"), ("turn_left", "turn_right")
    rates = sync_rates(compile_tree(crowd_tree(), lib), gaits, turns)
    assert np.all(rates > 0) and rates[1] == rates[3] == rates[4]  # one group; the turns step as the walk
    synced = locomotion_table(lib, gaits, (0.0, 1.0, 2.0), turns, sync_rates=rates)
    plain = locomotion_table(lib, gaits, (0.0, 1.0, 2.0), turns)
    # measured (yaw, speed error): synced 2 / 5%, 5 / 8%, 5 / 4%; plain 14 / 46%, 17 / 43%, 10 / 23%
    for speed, angle in ((0.5, 0.3), (0.6, -0.25), (1.0, 0.4)):
        rate, want, path, forward = _steady_turn(content, synced, speed, angle)
        assert abs(rate - want) <= 0.08 * abs(want) and abs(path - forward) <= 0.1 * forward, (speed, angle)
        rate, want, path, forward = _steady_turn(content, plain, speed, angle)
        assert abs(path - forward) > 0.2 * forward, (speed, angle)  # negative control
    with pytest.raises(LociValueError, match="sync_rates"):
        locomotion_table(lib, gaits, (0.0, 1.0, 2.0), turns, sync_rates=(1.0, 2.0))
