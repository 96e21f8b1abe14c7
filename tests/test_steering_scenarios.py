"""Whole scenes through simulate(): arrival, no overlaps (checked every frame, independently of the
steering's own neighbour lists, with scipy's cKDTree), no deadlock, and the figures the report quotes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from loci_ecs.errors import LociValueError
from loci_ecs.steering import bottleneck, circle, crossing, simulate, wander

DT = 0.05
MARGIN = 0.1  # ORCA-only personal space (see Scenario.margin); clearances use the body radius
SLACK = 0.01  # the acceptance: no pair closer than the sum of radii minus 1 cm


def worst_overlap(trajectory: np.ndarray, radius: np.ndarray) -> float:
    """Largest (sum of radii - distance) over all pairs and all frames; <= 0 means no contact."""
    worst = -np.inf
    reach = 2.0 * float(radius.max()) + 0.5  # also measures clearances up to 0.5 m
    for frame in trajectory:
        pairs = cKDTree(frame).query_pairs(reach, output_type="ndarray")
        if len(pairs):
            d = np.linalg.norm(frame[pairs[:, 0]] - frame[pairs[:, 1]], axis=1)
            worst = max(worst, float(np.max(radius[pairs[:, 0]] + radius[pairs[:, 1]] - d)))
    return worst


def test_circle_500_every_agent_reaches_its_antipode_without_contact():
    sc = dataclasses.replace(circle(500), margin=MARGIN)
    res = simulate(sc, DT, int(300 / DT), record=True)
    assert np.all(~np.isnan(res.arrival_time)), f"{np.isnan(res.arrival_time).sum()} agents never arrived"
    overlap = worst_overlap(res.trajectory, sc.radius)
    assert overlap < SLACK, f"bodies overlapped by {overlap * 100:.1f} cm"
    print(f"\ncircle 500: all arrived, completion {res.completion_time:.1f} s simulated "
          f"(free walk {2 * np.linalg.norm(sc.position[0]) / sc.pref_speed[0]:.1f} s), "
          f"min clearance {-overlap * 100:.1f} cm")


def test_overlap_check_can_fail():
    # negative control: without neighbours (k = 0) ORCA avoids nobody and the check must catch it
    sc = dataclasses.replace(circle(60), k=0)
    res = simulate(sc, DT, int(40 / DT), record=True)
    assert worst_overlap(res.trajectory, sc.radius) > 0.3


def test_crossing_all_arrive_within_60_s():
    sc = dataclasses.replace(crossing(100, spacing=1.5), margin=MARGIN)
    res = simulate(sc, DT, int(60 / DT), record=True)
    assert np.all(~np.isnan(res.arrival_time)), f"{np.isnan(res.arrival_time).sum()} of 200 still walking at 60 s"
    assert worst_overlap(res.trajectory, sc.radius) < SLACK
    print(f"\ncrossing 2 x 100: completion {res.completion_time:.1f} s")


@pytest.mark.parametrize("door", [1.2, 1.6])
def test_bottleneck_flows_steadily_for_60_s(door):
    sc = dataclasses.replace(bottleneck(150, door_width=door), margin=MARGIN)
    res = simulate(sc, DT, int(60 / DT), record=True)
    g = res.gate_time[~np.isnan(res.gate_time)]
    per_10s = np.histogram(g, bins=6, range=(0.0, 60.0))[0]
    # no deadlock: people keep passing in every 10 s window after the first arrivals (or all are through)
    assert len(g) == sc.n or np.all(per_10s[1:] > 0), f"passages per 10 s: {per_10s}"
    assert worst_overlap(res.trajectory, sc.radius) < SLACK
    # nobody went through a wall: every x = 0 crossing happened inside the doorway
    x = res.trajectory[:, :, 0]
    z = res.trajectory[:, :, 1]
    cross = (x[:-1] < 0.0) & (x[1:] >= 0.0)
    assert np.all(np.abs(z[1:][cross]) < door / 2.0)
    g = np.sort(g)
    rate = (len(g) - 1) / (g[-1] - g[0])
    print(f"\nbottleneck door {door} m: {len(g)} of {sc.n} through in 60 s, {rate:.2f} agents/s, per 10 s {per_10s}")


def test_wander_redraws_goals_and_keeps_apart():
    sc = dataclasses.replace(wander(300, seed=3), margin=MARGIN)
    res = simulate(sc, DT, int(40 / DT), record=True)
    assert res.goals_reached > 300
    assert worst_overlap(res.trajectory, sc.radius) < SLACK
    box = sc.wander_box
    assert np.all(res.position > np.array(box[:2]) - 5.0) and np.all(res.position < np.array(box[2:]) + 5.0)


def test_scenarios_are_pure_and_seeded():
    a, b = wander(100, seed=5), wander(100, seed=5)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.goal, b.goal)
    assert not np.array_equal(a.goal, wander(100, seed=6).goal)
    r1 = simulate(a, DT, 50)
    r2 = simulate(b, DT, 50)
    np.testing.assert_array_equal(r1.position, r2.position)  # the serial kernels are deterministic
    c = circle(8)
    np.testing.assert_allclose(c.goal, -c.position)
    x = crossing(9)
    assert x.n == 18 and np.allclose(np.linalg.norm(x.goal - x.position, axis=1), x.goal[0, 0] - x.position[0, 0])


def test_generators_reject_bad_arguments():
    with pytest.raises(LociValueError):
        circle(0)
    with pytest.raises(LociValueError):
        wander(10, density=0.0)
    with pytest.raises(LociValueError, match="door"):
        bottleneck(10, door_width=0.5)
    with pytest.raises(LociValueError):
        simulate(circle(4), 0.0, 10)
