"""Terrain too steep to walk on becomes ORCA obstacles: agents whose straight paths clip a steep
mound slide round it, and without the obstacles they walk over it (the control). ORCA is local
avoidance, not path planning: an agent aimed at the middle of a wide obstacle needs a route
(goals or a flow field) around it."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.errors import LociValueError
from loci_ecs.steering import Scenario, simulate, slope_obstacles, steep_cells
from loci_ecs.terrain import Heightfield


def _mound():
    """A flat 40 m field with a steep cone (about 55 degrees) of radius 3 m at the origin."""
    x = np.linspace(-20.0, 20.0, 161)
    xx, zz = np.meshgrid(x, x)
    h = np.clip(3.0 - np.hypot(xx, zz), 0.0, None) * 1.4
    return Heightfield(h, size=(40.0, 40.0), origin=(-20.0, -20.0))


def _scene(obstacles):
    z = np.linspace(1.6, 2.8, 4)  # paths that clip the mound's side: ORCA slides them round it
    pos = np.stack([np.full(z.size, -10.0), z], axis=1)
    goal = np.stack([np.full(z.size, 10.0), z], axis=1)
    n = len(pos)
    return Scenario("mound", pos, goal, np.full(n, 0.3), np.full(n, 1.3), np.full(n, 1.6), obstacles=obstacles)


def test_steep_cells_match_the_slope():
    terrain = _mound()
    mask, xe, ze = steep_cells(terrain, 40.0, (-5.0, -5.0, 5.0, 5.0), 0.5)
    cx = 0.5 * (xe[:-1] + xe[1:])
    r = np.hypot(*np.meshgrid(cx, cx))
    assert mask[(r > 0.5) & (r < 2.5)].all() and not mask[r > 3.5].any()
    polys = slope_obstacles(terrain, 40.0, (-5.0, -5.0, 5.0, 5.0), 0.5)
    areas = [0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]) for p in polys]
    assert min(areas) > 0  # counter-clockwise: positive signed area
    assert len(polys) == 1  # one connected steep region: one convex polygon
    assert sum(areas) >= mask.sum() * 0.25  # its hull covers every steep cell
    assert sum(areas) <= np.pi * 3.6 ** 2    # and not much more than the mound


def test_agents_route_around_a_steep_mound_and_walk_over_it_without():
    terrain = _mound()
    polys = slope_obstacles(terrain, 40.0, (-6.0, -6.0, 6.0, 6.0), 0.5)
    for obstacles, expect_over in ((polys, False), ([], True)):
        res = simulate(_scene(obstacles), 0.05, 600, record=True)
        traj = np.asarray(res.trajectory)  # (frames, n, 2)
        _, normals = terrain.query(traj.reshape(-1, 2))
        on_steep = normals[:, 1] < np.cos(np.radians(40.0))
        assert bool(on_steep.any()) == expect_over
        if not expect_over:
            assert np.all(np.isfinite(res.arrival_time)), "every agent still reaches its goal"


def test_bad_regions_are_refused():
    with pytest.raises(LociValueError):
        steep_cells(_mound(), 40.0, (1.0, 0.0, 0.0, 1.0), 0.5)
    with pytest.raises(LociValueError):
        steep_cells(_mound(), 95.0, (0.0, 0.0, 1.0, 1.0), 0.5)
