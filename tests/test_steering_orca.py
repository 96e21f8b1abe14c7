"""ORCA kernel vs an independent per-agent port of RVO2 written here in plain Python.

The reference below follows RVO2's Agent.cpp line by line with small 2-vector helpers, one agent
at a time, no numba and no shared code with loci_ecs.steering (it finds its own neighbours by
brute force and its own obstacle neighbours). Random scenes cover: agents only, with obstacles
(walls and convex/non-convex polygons), and dense overlapping crowds whose 2-D program is
infeasible so that linearProgram3 runs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from loci_ecs.errors import LociValueError
from loci_ecs.steering import (Agents, build_obstacles, compute_velocities, find_neighbours, new_grid,
                               new_neighbours, new_scratch, no_obstacles, orca_velocities_parallel)

EPS = 1e-5


# --- plain-Python RVO2 -------------------------------------------------------------------------
class V:
    __slots__ = ("x", "y")

    def __init__(self, x, y):
        self.x = float(x)
        self.y = float(y)

    def __add__(self, o):
        return V(self.x + o.x, self.y + o.y)

    def __sub__(self, o):
        return V(self.x - o.x, self.y - o.y)

    def __neg__(self):
        return V(-self.x, -self.y)

    def __mul__(self, o):  # dot product with a vector, scaling with a number
        if isinstance(o, V):
            return self.x * o.x + self.y * o.y
        return V(self.x * o, self.y * o)

    def __rmul__(self, s):
        return V(s * self.x, s * self.y)

    def __truediv__(self, s):
        return V(self.x / s, self.y / s)


def det(a, b):
    return a.x * b.y - a.y * b.x


def abs_sq(a):
    return a * a


def absv(a):
    return math.sqrt(abs_sq(a))


def normalize(a):
    return a / absv(a)


def left_of(a, b, c):
    return det(a - c, b - a)


def dist_sq_point_segment(a, b, c):
    r = ((c - a) * (b - a)) / abs_sq(b - a)
    if r < 0.0:
        return abs_sq(c - a)
    if r > 1.0:
        return abs_sq(c - b)
    return abs_sq(c - (a + r * (b - a)))


class Line:
    def __init__(self, point, direction):
        self.point = point
        self.direction = direction


class Obstacle:
    def __init__(self, point):
        self.point = point
        self.next = self.prev = None
        self.unit_dir = None
        self.convex = True


def make_obstacles(polygons):
    """RVO2 RVOSimulator::addObstacle."""
    out = []
    for poly in polygons:
        verts = [V(*p) for p in poly]
        obs = [Obstacle(v) for v in verts]
        m = len(verts)
        for i in range(m):
            o = obs[i]
            o.prev = obs[i - 1]
            o.next = obs[(i + 1) % m]
            o.convex = True if m == 2 else left_of(verts[i - 1], verts[i], verts[(i + 1) % m]) >= 0.0
            o.unit_dir = normalize(verts[(i + 1) % m] - verts[i])
        out.extend(obs)
    return out


def linear_program1(lines, line_no, radius, opt, direction_opt):
    line = lines[line_no]
    dot = line.point * line.direction
    disc = dot * dot + radius * radius - abs_sq(line.point)
    if disc < 0.0:
        return None
    sq = math.sqrt(disc)
    t_left, t_right = -dot - sq, -dot + sq
    for i in range(line_no):
        denom = det(line.direction, lines[i].direction)
        numer = det(lines[i].direction, line.point - lines[i].point)
        if abs(denom) <= EPS:
            if numer < 0.0:
                return None
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if opt * line.direction > 0.0 else t_left
    else:
        t = line.direction * (opt - line.point)
        t = t_left if t < t_left else (t_right if t > t_right else t)
    return line.point + t * line.direction


def linear_program2(lines, radius, opt, direction_opt):
    if direction_opt:
        result = opt * radius
    elif abs_sq(opt) > radius * radius:
        result = normalize(opt) * radius
    else:
        result = opt
    for i, line in enumerate(lines):
        if det(line.direction, line.point - result) > 0.0:
            new = linear_program1(lines, i, radius, opt, direction_opt)
            if new is None:
                return i, result
            result = new
    return len(lines), result


def linear_program3(lines, num_obst, begin, radius, result):
    distance = 0.0
    for i in range(begin, len(lines)):
        li = lines[i]
        if det(li.direction, li.point - result) > distance:
            proj = list(lines[:num_obst])
            for j in range(num_obst, i):
                lj = lines[j]
                determinant = det(li.direction, lj.direction)
                if abs(determinant) <= EPS:
                    if li.direction * lj.direction > 0.0:
                        continue
                    point = 0.5 * (li.point + lj.point)
                else:
                    point = li.point + (det(lj.direction, li.point - lj.point) / determinant) * li.direction
                proj.append(Line(point, normalize(lj.direction - li.direction)))
            fail, new = linear_program2(proj, radius, V(-li.direction.y, li.direction.x), True)
            if fail >= len(proj):
                result = new
            distance = det(li.direction, li.point - result)
    return result


def rvo2_velocity(i, pos, vel, pref, rad, vmax, th, tho, obstacles, dt, neighbour_dist, k):
    """RVO2 computeNeighbors + computeNewVelocity for agent i, in plain Python."""
    p, v, r = V(*pos[i]), V(*vel[i]), float(rad[i])
    # obstacle neighbours: visible from the right side, within range, nearest first (stable)
    range_sq = (tho[i] * vmax[i] + r) ** 2
    near = []
    for e, o in enumerate(obstacles):
        if left_of(o.point, o.next.point, p) < 0.0:
            d = dist_sq_point_segment(o.point, o.next.point, p)
            if d < range_sq:
                near.append((d, e, o))
    near.sort(key=lambda t: (t[0], t[1]))
    # agent neighbours: k nearest strictly within neighbour_dist, ties by index
    cand = []
    for j in range(len(pos)):
        if j != i:
            d = (pos[j][0] - pos[i][0]) ** 2 + (pos[j][1] - pos[i][1]) ** 2
            if d < neighbour_dist ** 2:
                cand.append((d, j))
    cand.sort()
    agent_nb = [j for _, j in cand[:k]]

    lines = []
    inv_tho = 1.0 / tho[i]
    for _, _, obstacle1 in near:
        obstacle2 = obstacle1.next
        rel1 = obstacle1.point - p
        rel2 = obstacle2.point - p
        if any(det(inv_tho * rel1 - ln.point, ln.direction) - inv_tho * r >= -EPS
               and det(inv_tho * rel2 - ln.point, ln.direction) - inv_tho * r >= -EPS for ln in lines):
            continue
        dist_sq1, dist_sq2, radius_sq = abs_sq(rel1), abs_sq(rel2), r * r
        ov = obstacle2.point - obstacle1.point
        s = (-rel1 * ov) / abs_sq(ov)
        dist_sq_line = abs_sq(-rel1 - s * ov)
        if s < 0.0 and dist_sq1 <= radius_sq:
            if obstacle1.convex:
                lines.append(Line(V(0, 0), normalize(V(-rel1.y, rel1.x))))
            continue
        if s > 1.0 and dist_sq2 <= radius_sq:
            if obstacle2.convex and det(rel2, obstacle2.unit_dir) >= 0.0:
                lines.append(Line(V(0, 0), normalize(V(-rel2.y, rel2.x))))
            continue
        if 0.0 <= s < 1.0 and dist_sq_line <= radius_sq:
            lines.append(Line(V(0, 0), -obstacle1.unit_dir))
            continue
        if s < 0.0 and dist_sq_line <= radius_sq:
            if not obstacle1.convex:
                continue
            obstacle2 = obstacle1
            leg1 = math.sqrt(dist_sq1 - radius_sq)
            left_leg = V(rel1.x * leg1 - rel1.y * r, rel1.x * r + rel1.y * leg1) / dist_sq1
            right_leg = V(rel1.x * leg1 + rel1.y * r, -rel1.x * r + rel1.y * leg1) / dist_sq1
        elif s > 1.0 and dist_sq_line <= radius_sq:
            if not obstacle2.convex:
                continue
            obstacle1 = obstacle2
            leg2 = math.sqrt(dist_sq2 - radius_sq)
            left_leg = V(rel2.x * leg2 - rel2.y * r, rel2.x * r + rel2.y * leg2) / dist_sq2
            right_leg = V(rel2.x * leg2 + rel2.y * r, -rel2.x * r + rel2.y * leg2) / dist_sq2
        else:
            if obstacle1.convex:
                leg1 = math.sqrt(dist_sq1 - radius_sq)
                left_leg = V(rel1.x * leg1 - rel1.y * r, rel1.x * r + rel1.y * leg1) / dist_sq1
            else:
                left_leg = -obstacle1.unit_dir
            if obstacle2.convex:
                leg2 = math.sqrt(dist_sq2 - radius_sq)
                right_leg = V(rel2.x * leg2 + rel2.y * r, -rel2.x * r + rel2.y * leg2) / dist_sq2
            else:
                right_leg = obstacle1.unit_dir
        left_neighbor = obstacle1.prev
        left_foreign = right_foreign = False
        if obstacle1.convex and det(left_leg, -left_neighbor.unit_dir) >= 0.0:
            left_leg = -left_neighbor.unit_dir
            left_foreign = True
        if obstacle2.convex and det(right_leg, obstacle2.unit_dir) <= 0.0:
            right_leg = obstacle2.unit_dir
            right_foreign = True
        left_cut = inv_tho * (obstacle1.point - p)
        right_cut = inv_tho * (obstacle2.point - p)
        cut_vec = right_cut - left_cut
        same = obstacle1 is obstacle2
        t = 0.5 if same else ((v - left_cut) * cut_vec) / abs_sq(cut_vec)
        t_left = (v - left_cut) * left_leg
        t_right = (v - right_cut) * right_leg
        if (t < 0.0 and t_left < 0.0) or (same and t_left < 0.0 and t_right < 0.0):
            unit_w = normalize(v - left_cut)
            lines.append(Line(left_cut + r * inv_tho * unit_w, V(unit_w.y, -unit_w.x)))
            continue
        if t > 1.0 and t_right < 0.0:
            unit_w = normalize(v - right_cut)
            lines.append(Line(right_cut + r * inv_tho * unit_w, V(unit_w.y, -unit_w.x)))
            continue
        d_cut = math.inf if (t < 0.0 or t > 1.0 or same) else abs_sq(v - (left_cut + t * cut_vec))
        d_left = math.inf if t_left < 0.0 else abs_sq(v - (left_cut + t_left * left_leg))
        d_right = math.inf if t_right < 0.0 else abs_sq(v - (right_cut + t_right * right_leg))
        if d_cut <= d_left and d_cut <= d_right:
            d = -obstacle1.unit_dir
            lines.append(Line(left_cut + r * inv_tho * V(-d.y, d.x), d))
        elif d_left <= d_right:
            if not left_foreign:
                lines.append(Line(left_cut + r * inv_tho * V(-left_leg.y, left_leg.x), left_leg))
        elif not right_foreign:
            d = -right_leg
            lines.append(Line(right_cut + r * inv_tho * V(-d.y, d.x), d))
    num_obst = len(lines)

    inv_th = 1.0 / th[i]
    for j in agent_nb:
        rel_p = V(*pos[j]) - p
        rel_v = v - V(*vel[j])
        dist_sq = abs_sq(rel_p)
        comb = r + float(rad[j])
        comb_sq = comb * comb
        if dist_sq > comb_sq:
            w = rel_v - inv_th * rel_p
            w_len_sq = abs_sq(w)
            dot1 = w * rel_p
            if dot1 < 0.0 and dot1 * dot1 > comb_sq * w_len_sq:
                w_len = math.sqrt(w_len_sq)
                unit_w = w / w_len
                direction = V(unit_w.y, -unit_w.x)
                u = (comb * inv_th - w_len) * unit_w
            else:
                leg = math.sqrt(dist_sq - comb_sq)
                if det(rel_p, w) > 0.0:
                    direction = V(rel_p.x * leg - rel_p.y * comb, rel_p.x * comb + rel_p.y * leg) / dist_sq
                else:
                    direction = -V(rel_p.x * leg + rel_p.y * comb, -rel_p.x * comb + rel_p.y * leg) / dist_sq
                u = (rel_v * direction) * direction - rel_v
        else:
            inv_dt = 1.0 / dt
            w = rel_v - inv_dt * rel_p
            w_len = absv(w)
            unit_w = w / w_len
            direction = V(unit_w.y, -unit_w.x)
            u = (comb * inv_dt - w_len) * unit_w
        lines.append(Line(v + 0.5 * u, direction))

    fail, result = linear_program2(lines, float(vmax[i]), V(*pref[i]), False)
    used_lp3 = fail < len(lines)
    if used_lp3:
        result = linear_program3(lines, num_obst, fail, float(vmax[i]), result)
    return (result.x, result.y), used_lp3


# --- scenes --------------------------------------------------------------------------------------
def random_scene(rng, n, box, with_obstacles):
    pos = rng.uniform(-box, box, (n, 2))
    vel = rng.normal(scale=0.8, size=(n, 2))
    pref = rng.normal(scale=1.0, size=(n, 2))
    rad = rng.uniform(0.2, 0.5, n)
    vmax = rng.uniform(1.0, 2.0, n)
    th = rng.uniform(1.0, 4.0, n)
    tho = rng.uniform(0.5, 3.0, n)
    polys = []
    if with_obstacles:
        polys = [
            np.array([[-box * 0.6, 0.3 * box], [box * 0.2, 0.35 * box]]),               # thin wall
            np.array([[0.4, -0.5], [1.6, -0.4], [1.2, 0.8]]) * box * 0.4,             # convex triangle
            # non-convex "L" (counter-clockwise)
            np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 0.6], [0.6, 0.6], [0.6, 2.0], [0.0, 2.0]]) * box * 0.25
            + [-0.7 * box, -0.8 * box],
        ]
    return pos, vel, pref, rad, vmax, th, tho, polys


def run_both(scene, dt=0.1, neighbour_dist=3.0, k=8, parallel=False):
    pos, vel, pref, rad, vmax, th, tho, polys = scene
    n = pos.shape[0]
    obstacles = build_obstacles(polys)
    grid, nb = new_grid(n), new_neighbours(n, k)
    find_neighbours(pos, neighbour_dist, grid, nb)
    agents = Agents(pos, vel, pref, rad, vmax, th, tho)
    out = np.zeros((n, 2))
    if parallel:
        orca_velocities_parallel(agents, nb, obstacles, dt, n, out)
    else:
        compute_velocities(agents, nb, obstacles, dt, out, new_scratch(k, obstacles))
    ref_obs = make_obstacles(polys)
    ref = np.zeros((n, 2))
    lp3 = 0
    for i in range(n):
        ref[i], used = rvo2_velocity(i, pos, vel, pref, rad, vmax, th, tho, ref_obs, dt, neighbour_dist, k)
        lp3 += used
    return out, ref, lp3


@pytest.mark.parametrize("seed", range(4))
def test_orca_matches_reference_agents_only(seed):
    rng = np.random.default_rng(seed)
    out, ref, _ = run_both(random_scene(rng, 120, 8.0, False))
    np.testing.assert_allclose(out, ref, atol=1e-5, rtol=0)


@pytest.mark.parametrize("seed", range(4))
def test_orca_matches_reference_with_obstacles(seed):
    rng = np.random.default_rng(100 + seed)
    scene = random_scene(rng, 120, 6.0, True)
    out, ref, _ = run_both(scene)
    np.testing.assert_allclose(out, ref, atol=1e-5, rtol=0)


@pytest.mark.parametrize("with_obstacles", [False, True])
def test_orca_matches_reference_dense_infeasible(with_obstacles):
    # 150 agents in a 5 m box overlap each other: the 2-D program fails and linearProgram3 runs
    rng = np.random.default_rng(7 + with_obstacles)
    out, ref, lp3 = run_both(random_scene(rng, 150, 2.5, with_obstacles), k=10)
    assert lp3 > 20, f"only {lp3} agents hit the 3-D fallback; the scene is not dense enough to test it"
    np.testing.assert_allclose(out, ref, atol=1e-5, rtol=0)


def test_parallel_kernel_is_identical():
    rng = np.random.default_rng(11)
    scene = random_scene(rng, 700, 10.0, True)
    serial, _, _ = run_both(scene)
    par, _, _ = run_both(scene, parallel=True)
    assert np.array_equal(serial, par)


def test_reference_comparison_can_fail():
    # negative control: a perturbed velocity input must change the kernel's answer beyond 1e-5
    rng = np.random.default_rng(3)
    pos, vel, pref, rad, vmax, th, tho, polys = random_scene(rng, 60, 4.0, True)
    out, _, _ = run_both((pos, vel, pref, rad, vmax, th, tho, polys))
    vel2 = vel.copy()
    vel2[:, 0] += 0.05
    out2, _, _ = run_both((pos, vel2, pref, rad, vmax, th, tho, polys))
    assert np.abs(out - out2).max() > 1e-3


def test_free_agent_gets_its_preferred_velocity_clamped():
    pos = np.array([[0.0, 0.0], [100.0, 0.0]])
    pref = np.array([[3.0, 4.0], [0.5, 0.0]])
    agents = Agents(pos, np.zeros((2, 2)), pref, np.full(2, 0.3), np.full(2, 1.0), np.full(2, 2.0), np.full(2, 2.0))
    nb = find_neighbours(pos, 5.0, new_grid(2), new_neighbours(2, 4))
    out = compute_velocities(agents, nb, no_obstacles(), 0.1, np.zeros((2, 2)))
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.5, 0.0]], atol=1e-12)


def test_head_on_pair_turns_aside_symmetrically():
    pos = np.array([[-2.0, 0.0], [2.0, 0.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    agents = Agents(pos, vel, vel.copy(), np.full(2, 0.4), np.full(2, 1.5), np.full(2, 3.0), np.full(2, 1.0))
    nb = find_neighbours(pos, 10.0, new_grid(2), new_neighbours(2, 4))
    out = compute_velocities(agents, nb, no_obstacles(), 0.1, np.zeros((2, 2)))
    assert abs(out[0, 1]) > 0.05  # a sidestep
    np.testing.assert_allclose(out[0], -out[1], atol=1e-12)  # reciprocity: each takes half


def test_bad_inputs_raise():
    pos = np.zeros((3, 2))
    good = dict(position=pos, velocity=np.zeros((3, 2)), pref_velocity=np.zeros((3, 2)), radius=np.ones(3),
                max_speed=np.ones(3), time_horizon=np.ones(3), time_horizon_obst=np.ones(3))
    nb = new_neighbours(3, 2)
    with pytest.raises(LociValueError, match="radius"):
        compute_velocities(Agents(**{**good, "radius": np.ones(2)}), nb, no_obstacles(), 0.1, np.zeros((3, 2)))
    with pytest.raises(LociValueError, match="time_horizon"):
        compute_velocities(Agents(**{**good, "time_horizon": np.zeros(3)}), nb, no_obstacles(), 0.1,
                           np.zeros((3, 2)))
    with pytest.raises(LociValueError, match="dt"):
        compute_velocities(Agents(**good), nb, no_obstacles(), 0.0, np.zeros((3, 2)))
    with pytest.raises(LociValueError, match="out"):
        compute_velocities(Agents(**good), nb, no_obstacles(), 0.1, np.zeros((2, 2)))
    with pytest.raises(LociValueError, match="counter-clockwise"):
        build_obstacles([np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]])])
    with pytest.raises(LociValueError, match="shape"):
        build_obstacles([np.array([[0.0, 0.0]])])
