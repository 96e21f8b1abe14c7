"""Preferred velocities vs a per-agent Python loop: goal seeking with arrival slowdown, flow fields."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loci_ecs.errors import LociValueError
from loci_ecs.steering import FlowField, Goals, flow_towards, no_flow, preferred_velocity, sample_flow


def _ref_bilinear(flow, x, z):
    d = flow.direction
    nx, nz = d.shape[:2]
    u = (x - flow.origin[0]) / flow.cell_size[0]
    v = (z - flow.origin[1]) / flow.cell_size[0]
    if nx < 2 or nz < 2 or not (0 <= u <= nx - 1 and 0 <= v <= nz - 1):
        return np.zeros(2)
    i, j = min(math.floor(u), nx - 2), min(math.floor(v), nz - 2)
    a, b = u - i, v - j
    return (1 - a) * (1 - b) * d[i, j] + a * (1 - b) * d[i + 1, j] + (1 - a) * b * d[i, j + 1] + a * b * d[i + 1, j + 1]


def _ref(position, goals, flow):
    out = np.zeros_like(position)
    for i in range(len(position)):
        g = goals.point[i] - position[i]
        dist = math.hypot(*g)
        speed = min(goals.pref_speed[i], dist / goals.arrival_time[i])
        f = _ref_bilinear(flow, *position[i]) if goals.use_flow[i] else np.zeros(2)
        m = math.hypot(*f)
        if m > 1e-9:
            out[i] = f / m * speed * min(1.0, m)
        elif dist > 0:
            out[i] = g / dist * speed
    return out


def test_goal_seeking_matches_reference():
    rng = np.random.default_rng(0)
    n = 400
    pos = rng.uniform(-10, 10, (n, 2))
    goals = Goals(pos + rng.normal(scale=2.0, size=(n, 2)), rng.uniform(0.5, 2.0, n), rng.uniform(0.2, 2.0, n),
                  np.zeros(n, bool))
    goals.point[:5] = pos[:5]  # standing on the goal: zero velocity
    out = preferred_velocity(pos, goals, no_flow(), n, np.full((n, 2), np.nan))
    np.testing.assert_allclose(out, _ref(pos, goals, no_flow()), atol=1e-12)
    np.testing.assert_array_equal(out[:5], 0.0)
    speed = np.linalg.norm(out, axis=1)
    assert np.all(speed <= goals.pref_speed + 1e-12)
    dist = np.linalg.norm(goals.point - pos, axis=1)
    slow = dist < goals.pref_speed * goals.arrival_time
    np.testing.assert_allclose(speed[slow], dist[slow] / goals.arrival_time[slow], atol=1e-12)  # slowdown


def test_flow_field_matches_reference_and_falls_back_to_goal():
    rng = np.random.default_rng(1)
    n = 500
    flow = FlowField(np.array([-5.0, -3.0]), np.array([0.7]), rng.normal(size=(12, 9, 2)) * 0.8)
    flow.direction[3:5, 2:4] = 0.0  # a hole with no flow
    pos = rng.uniform(-8, 8, (n, 2))  # some outside the grid
    goals = Goals(rng.uniform(-8, 8, (n, 2)), np.full(n, 1.3), np.full(n, 0.5), rng.random(n) < 0.8)
    out = preferred_velocity(pos, goals, flow, n, np.zeros((n, 2)))
    np.testing.assert_allclose(out, _ref(pos, goals, flow), atol=1e-12)
    # samples at nodes are the node values; between nodes they are the bilinear mix
    fx, fz = sample_flow(flow, -5.0 + 0.7 * 4, -3.0 + 0.7 * 6)
    np.testing.assert_allclose([fx, fz], flow.direction[4, 6], atol=1e-12)
    assert sample_flow(flow, -6.0, 0.0) == (0.0, 0.0)


def test_flow_towards_points_at_target():
    f = flow_towards((1.0, 0.0), (-10.0, 0.0), (-5.0, 5.0), 0.5)
    x, z = -4.3, 2.2
    v = np.array(sample_flow(f, x, z))
    want = np.array([1.0 - x, -z]) / math.hypot(1.0 - x, z)
    assert np.dot(v / np.linalg.norm(v), want) > 0.999


def test_reference_can_fail():
    rng = np.random.default_rng(2)
    pos = rng.uniform(-3, 3, (50, 2))
    goals = Goals(rng.uniform(-3, 3, (50, 2)), np.full(50, 1.0), np.full(50, 1.0), np.zeros(50, bool))
    out = preferred_velocity(pos, goals, no_flow(), 50, np.zeros((50, 2)))
    goals2 = goals._replace(arrival_time=np.full(50, 3.0))
    assert np.abs(out - _ref(pos, goals2, no_flow())).max() > 0.1


def test_flow_towards_rejects_bad_boxes():
    with pytest.raises(LociValueError):
        flow_towards((0, 0), (0, 0.1), (0, 1), 0.5)
    with pytest.raises(LociValueError):
        flow_towards((0, 0), (0, 5), (0, 5), 0.0)
