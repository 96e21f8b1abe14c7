"""ORCA local avoidance, batched: RVO2's ``Agent::computeNewVelocity`` for every agent in one kernel.

For each agent the kernel builds ORCA half-planes (``Line``: a point and a unit direction; the
allowed side is to the left of the direction), first one per nearby static obstacle edge, then
one per neighbour agent, and solves for the velocity closest to the preferred velocity inside
the max-speed disk and all half-planes with RVO2's incremental 2-D linear program
(``linearProgram1`` / ``linearProgram2``). When that program is infeasible (a dense crowd), the
3-D program (``linearProgram3``) finds the velocity that violates the agent half-planes the
least, keeping obstacle half-planes hard. Agents already overlapping use the cut-off disk of one
time step (``dt``) so that they separate within a step. Everything is float64 and follows RVO2's
operation order; obstacle neighbours are found by a brute-force scan of the edges (RVO2 uses a
kd-tree; the set and its distance order are the same, ties by edge index).

Coordinates: the (x, z) ground plane is used as RVO2's (x, y); ``det(a, b) = a.x b.z - a.z b.x``.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from numba import njit, prange

from loci_ecs.errors import LociValueError
from loci_ecs.steering.grid import PARALLEL_CHUNKS, Neighbours

__all__ = [
    "RVO_EPSILON", "Agents", "Obstacles", "OrcaScratch", "build_obstacles", "no_obstacles", "new_scratch",
    "orca_velocities", "orca_velocities_parallel", "compute_velocities",
]

RVO_EPSILON = 1e-5  # RVO2's RVO_EPSILON


class Agents(NamedTuple):
    """Per-agent steering state, rows ``0..n-1`` used (first axis: agents).

    position, velocity, pref_velocity : ndarray, shape (n, 2), float64 — (x, z); m, m/s, m/s.
        ``velocity`` is the current velocity (last frame's chosen one).
    radius, max_speed : ndarray, shape (n,), float64 — m, m/s.
    time_horizon, time_horizon_obst : ndarray, shape (n,), float64 — s, > 0; how far ahead ORCA
        looks for other agents / for obstacles.
    """

    position: np.ndarray
    velocity: np.ndarray
    pref_velocity: np.ndarray
    radius: np.ndarray
    max_speed: np.ndarray
    time_horizon: np.ndarray
    time_horizon_obst: np.ndarray


class Obstacles(NamedTuple):
    """Static obstacle edges in RVO2's linked-polygon form (first axis: edges).

    point : ndarray, shape (m, 2), float64 — the edge's first vertex.
    unit_dir : ndarray, shape (m, 2), float64 — unit vector to the next vertex.
    next, prev : ndarray, shape (m,), int64 — neighbouring edges of the same polygon.
    convex : ndarray, shape (m,), bool — vertex ``point`` is convex (always true for 2-vertex walls).
    """

    point: np.ndarray
    unit_dir: np.ndarray
    next: np.ndarray
    prev: np.ndarray
    convex: np.ndarray


class OrcaScratch(NamedTuple):
    """Per-agent work space of the serial kernel (:func:`new_scratch`); rows are lines / edges.

    lines, proj : ndarray, shape (max_lines, 4), float64 — ORCA lines (px, pz, dx, dz).
    obst_index : ndarray, shape (n_edges,), int64; obst_dist : ndarray, shape (n_edges,), float64.
    """

    lines: np.ndarray
    proj: np.ndarray
    obst_index: np.ndarray
    obst_dist: np.ndarray


def build_obstacles(polygons: Sequence[np.ndarray]) -> Obstacles:
    """RVO2's ``addObstacle`` for each polygon.

    polygons : sequence of arrays, each shape (v, 2) with v >= 2, (x, z) vertices.
        Two vertices make a thin wall that blocks from both sides. Three or more make a solid
        polygon whose vertices go counter-clockwise under ``det`` (positive signed area
        ``sum(det(p[i], p[i+1])) / 2``); agents stay outside.
    """
    pts, nxt, prv, conv = [], [], [], []
    for pi, poly in enumerate(polygons):
        v = np.asarray(poly, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 2:
            raise LociValueError(f"Expected obstacle polygon {pi} to have shape (v >= 2, 2), got {v.shape}.")
        if not np.isfinite(v).all():
            raise LociValueError(f"Expected finite vertices in obstacle polygon {pi}.")
        m = v.shape[0]
        if m >= 3:
            area = 0.5 * float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - v[:, 1] * np.roll(v[:, 0], -1)))
            if not area > 0.0:
                raise LociValueError(f"Obstacle polygon {pi} has signed area {area:g}; expected its vertices "
                                     "counter-clockwise (positive area), reverse them.")
        if np.any(np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1) == 0.0):
            raise LociValueError(f"Obstacle polygon {pi} repeats a vertex (zero-length edge).")
        base = len(pts)
        for i in range(m):
            pts.append(v[i])
            nxt.append(base + (i + 1) % m)
            prv.append(base + (i - 1) % m)
            if m == 2:
                conv.append(True)
            else:
                a, b, c = v[(i - 1) % m], v[i], v[(i + 1) % m]
                # RVO2 leftOf(prev, this, next) >= 0
                conv.append(bool((a[0] - c[0]) * (b[1] - a[1]) - (a[1] - c[1]) * (b[0] - a[0]) >= 0.0))
    m = len(pts)
    point = np.array(pts, dtype=np.float64).reshape(m, 2)
    nxt_a = np.array(nxt, dtype=np.int64)
    unit = np.zeros((m, 2))
    if m:
        d = point[nxt_a] - point
        unit = d / np.sqrt((d ** 2).sum(1))[:, None]
    return Obstacles(point, unit, nxt_a, np.array(prv, dtype=np.int64), np.array(conv, dtype=np.bool_))


def no_obstacles() -> Obstacles:
    """An empty obstacle table."""
    return build_obstacles([])


def new_scratch(k: int, obstacles: Obstacles) -> OrcaScratch:
    """Work space for ``k`` agent neighbours plus every obstacle edge."""
    m = obstacles.point.shape[0]
    return OrcaScratch(np.zeros((m + k, 4)), np.zeros((m + k, 4)), np.zeros(m, np.int64), np.zeros(m))


@njit(cache=True, error_model="numpy", inline="always")
def _det(ax, az, bx, bz):
    return ax * bz - az * bx


@njit(cache=True, error_model="numpy", inline="always")
def _lp1(lines, line_no, radius, opt_x, opt_z, direction_opt, res_x, res_z):
    """RVO2 linearProgram1: optimum on line ``line_no`` subject to lines ``< line_no`` and the disk."""
    px = lines[line_no, 0]
    pz = lines[line_no, 1]
    dx = lines[line_no, 2]
    dz = lines[line_no, 3]
    dot = px * dx + pz * dz
    disc = dot * dot + radius * radius - (px * px + pz * pz)
    if disc < 0.0:
        return False, res_x, res_z  # the max-speed disk fully invalidates this line
    sq = np.sqrt(disc)
    t_left = -dot - sq
    t_right = -dot + sq
    for i in range(line_no):
        denom = _det(dx, dz, lines[i, 2], lines[i, 3])
        numer = _det(lines[i, 2], lines[i, 3], px - lines[i, 0], pz - lines[i, 1])
        if abs(denom) <= RVO_EPSILON:
            if numer < 0.0:
                return False, res_x, res_z  # (almost) parallel and on the wrong side
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False, res_x, res_z
    if direction_opt:
        t = t_right if opt_x * dx + opt_z * dz > 0.0 else t_left
    else:
        t = dx * (opt_x - px) + dz * (opt_z - pz)
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    return True, px + t * dx, pz + t * dz


@njit(cache=True, error_model="numpy", inline="always")
def _lp2(lines, n_lines, radius, opt_x, opt_z, direction_opt):
    """RVO2 linearProgram2: returns (index of the first failing line or n_lines, result x, z)."""
    if direction_opt:
        rx = opt_x * radius
        rz = opt_z * radius
    elif opt_x * opt_x + opt_z * opt_z > radius * radius:
        ln = np.sqrt(opt_x * opt_x + opt_z * opt_z)
        rx = opt_x / ln * radius
        rz = opt_z / ln * radius
    else:
        rx = opt_x
        rz = opt_z
    for i in range(n_lines):
        if _det(lines[i, 2], lines[i, 3], lines[i, 0] - rx, lines[i, 1] - rz) > 0.0:
            ok, nx, nz = _lp1(lines, i, radius, opt_x, opt_z, direction_opt, rx, rz)
            if not ok:
                return i, rx, rz
            rx = nx
            rz = nz
    return n_lines, rx, rz


@njit(cache=True, error_model="numpy", inline="always")
def _lp3(lines, n_lines, n_obst, begin, radius, rx, rz, proj):
    """RVO2 linearProgram3: least violation of agent lines, obstacle lines kept hard."""
    distance = 0.0
    for i in range(begin, n_lines):
        pix = lines[i, 0]
        piz = lines[i, 1]
        dix = lines[i, 2]
        diz = lines[i, 3]
        if _det(dix, diz, pix - rx, piz - rz) > distance:
            for j in range(n_obst):
                for c in range(4):
                    proj[j, c] = lines[j, c]
            m = n_obst
            for j in range(n_obst, i):
                pjx = lines[j, 0]
                pjz = lines[j, 1]
                djx = lines[j, 2]
                djz = lines[j, 3]
                determinant = _det(dix, diz, djx, djz)
                if abs(determinant) <= RVO_EPSILON:
                    if dix * djx + diz * djz > 0.0:
                        continue  # parallel, same direction
                    ppx = 0.5 * (pix + pjx)
                    ppz = 0.5 * (piz + pjz)
                else:
                    s = _det(djx, djz, pix - pjx, piz - pjz) / determinant
                    ppx = pix + s * dix
                    ppz = piz + s * diz
                ddx = djx - dix
                ddz = djz - diz
                ln = np.sqrt(ddx * ddx + ddz * ddz)
                proj[m, 0] = ppx
                proj[m, 1] = ppz
                proj[m, 2] = ddx / ln
                proj[m, 3] = ddz / ln
                m += 1
            fail, nx, nz = _lp2(proj, m, radius, -diz, dix, True)
            if fail >= m:
                # on failure (floating-point error only) RVO2 keeps the current result
                rx = nx
                rz = nz
            distance = _det(dix, diz, pix - rx, piz - rz)
    return rx, rz


@njit(cache=True, error_model="numpy", inline="always")
def _obstacle_lines(i, agents, obstacles, lines, obst_index, obst_dist):
    """Obstacle ORCA lines of agent i into lines[0:]; returns their count."""
    px = agents.position[i, 0]
    pz = agents.position[i, 1]
    vx = agents.velocity[i, 0]
    vz = agents.velocity[i, 1]
    radius = agents.radius[i]
    tho = agents.time_horizon_obst[i]
    point = obstacles.point
    unit = obstacles.unit_dir
    nxt = obstacles.next
    prv = obstacles.prev
    convex = obstacles.convex
    # neighbours: edges within range that the agent sees from their outer (right) side, nearest first
    rng = tho * agents.max_speed[i] + radius
    range_sq = rng * rng
    n_near = 0
    for e in range(point.shape[0]):
        ax = point[e, 0]
        az = point[e, 1]
        bx = point[nxt[e], 0]
        bz = point[nxt[e], 1]
        left_of = _det(ax - px, az - pz, bx - ax, bz - az)  # RVO2 leftOf(a, b, p)
        if left_of >= 0.0:
            continue
        abx = bx - ax
        abz = bz - az
        r = ((px - ax) * abx + (pz - az) * abz) / (abx * abx + abz * abz)
        if r < 0.0:
            d = (px - ax) ** 2 + (pz - az) ** 2
        elif r > 1.0:
            d = (px - bx) ** 2 + (pz - bz) ** 2
        else:
            qx = px - (ax + r * abx)
            qz = pz - (az + r * abz)
            d = qx * qx + qz * qz
        if d < range_sq:
            p = n_near
            while p > 0 and d < obst_dist[p - 1]:
                obst_dist[p] = obst_dist[p - 1]
                obst_index[p] = obst_index[p - 1]
                p -= 1
            obst_dist[p] = d
            obst_index[p] = e
            n_near += 1

    inv_t = 1.0 / tho
    radius_sq = radius * radius
    n_lines = 0
    for q in range(n_near):
        o1 = obst_index[q]
        o2 = nxt[o1]
        r1x = point[o1, 0] - px
        r1z = point[o1, 1] - pz
        r2x = point[o2, 0] - px
        r2z = point[o2, 1] - pz
        covered = False
        for j in range(n_lines):
            if (_det(inv_t * r1x - lines[j, 0], inv_t * r1z - lines[j, 1], lines[j, 2], lines[j, 3])
                    - inv_t * radius >= -RVO_EPSILON
                    and _det(inv_t * r2x - lines[j, 0], inv_t * r2z - lines[j, 1], lines[j, 2], lines[j, 3])
                    - inv_t * radius >= -RVO_EPSILON):
                covered = True
                break
        if covered:
            continue
        dist_sq1 = r1x * r1x + r1z * r1z
        dist_sq2 = r2x * r2x + r2z * r2z
        ovx = point[o2, 0] - point[o1, 0]
        ovz = point[o2, 1] - point[o1, 1]
        s = (-r1x * ovx - r1z * ovz) / (ovx * ovx + ovz * ovz)
        lx = -r1x - s * ovx
        lz = -r1z - s * ovz
        dist_sq_line = lx * lx + lz * lz

        if s < 0.0 and dist_sq1 <= radius_sq:
            # collision with the left vertex; ignored when non-convex
            if convex[o1]:
                ln = np.sqrt(r1z * r1z + r1x * r1x)
                lines[n_lines, 0] = 0.0
                lines[n_lines, 1] = 0.0
                lines[n_lines, 2] = -r1z / ln
                lines[n_lines, 3] = r1x / ln
                n_lines += 1
            continue
        elif s > 1.0 and dist_sq2 <= radius_sq:
            # collision with the right vertex; ignored when non-convex or left to the next edge
            if convex[o2] and _det(r2x, r2z, unit[o2, 0], unit[o2, 1]) >= 0.0:
                ln = np.sqrt(r2z * r2z + r2x * r2x)
                lines[n_lines, 0] = 0.0
                lines[n_lines, 1] = 0.0
                lines[n_lines, 2] = -r2z / ln
                lines[n_lines, 3] = r2x / ln
                n_lines += 1
            continue
        elif s >= 0.0 and s < 1.0 and dist_sq_line <= radius_sq:
            # collision with the edge itself
            lines[n_lines, 0] = 0.0
            lines[n_lines, 1] = 0.0
            lines[n_lines, 2] = -unit[o1, 0]
            lines[n_lines, 3] = -unit[o1, 1]
            n_lines += 1
            continue

        # no collision: the legs (both from one vertex when seen obliquely)
        if s < 0.0 and dist_sq_line <= radius_sq:
            if not convex[o1]:
                continue
            o2 = o1
            leg1 = np.sqrt(dist_sq1 - radius_sq)
            llx = (r1x * leg1 - r1z * radius) / dist_sq1
            llz = (r1x * radius + r1z * leg1) / dist_sq1
            rlx = (r1x * leg1 + r1z * radius) / dist_sq1
            rlz = (-r1x * radius + r1z * leg1) / dist_sq1
        elif s > 1.0 and dist_sq_line <= radius_sq:
            if not convex[o2]:
                continue
            o1 = o2
            leg2 = np.sqrt(dist_sq2 - radius_sq)
            llx = (r2x * leg2 - r2z * radius) / dist_sq2
            llz = (r2x * radius + r2z * leg2) / dist_sq2
            rlx = (r2x * leg2 + r2z * radius) / dist_sq2
            rlz = (-r2x * radius + r2z * leg2) / dist_sq2
        else:
            if convex[o1]:
                leg1 = np.sqrt(dist_sq1 - radius_sq)
                llx = (r1x * leg1 - r1z * radius) / dist_sq1
                llz = (r1x * radius + r1z * leg1) / dist_sq1
            else:
                llx = -unit[o1, 0]
                llz = -unit[o1, 1]
            if convex[o2]:
                leg2 = np.sqrt(dist_sq2 - radius_sq)
                rlx = (r2x * leg2 + r2z * radius) / dist_sq2
                rlz = (-r2x * radius + r2z * leg2) / dist_sq2
            else:
                rlx = unit[o1, 0]
                rlz = unit[o1, 1]

        # legs never point into a neighbouring edge at a convex vertex: take that edge's cut-off line
        left_nb = prv[o1]
        left_foreign = False
        right_foreign = False
        if convex[o1] and _det(llx, llz, -unit[left_nb, 0], -unit[left_nb, 1]) >= 0.0:
            llx = -unit[left_nb, 0]
            llz = -unit[left_nb, 1]
            left_foreign = True
        if convex[o2] and _det(rlx, rlz, unit[o2, 0], unit[o2, 1]) <= 0.0:
            rlx = unit[o2, 0]
            rlz = unit[o2, 1]
            right_foreign = True

        lcx = inv_t * (point[o1, 0] - px)
        lcz = inv_t * (point[o1, 1] - pz)
        rcx = inv_t * (point[o2, 0] - px)
        rcz = inv_t * (point[o2, 1] - pz)
        cvx = rcx - lcx
        cvz = rcz - lcz
        same = o1 == o2
        t = 0.5 if same else ((vx - lcx) * cvx + (vz - lcz) * cvz) / (cvx * cvx + cvz * cvz)
        t_left = (vx - lcx) * llx + (vz - lcz) * llz
        t_right = (vx - rcx) * rlx + (vz - rcz) * rlz

        if (t < 0.0 and t_left < 0.0) or (same and t_left < 0.0 and t_right < 0.0):
            # project on the left cut-off circle
            wx = vx - lcx
            wz = vz - lcz
            ln = np.sqrt(wx * wx + wz * wz)
            ux = wx / ln
            uz = wz / ln
            lines[n_lines, 2] = uz
            lines[n_lines, 3] = -ux
            lines[n_lines, 0] = lcx + radius * inv_t * ux
            lines[n_lines, 1] = lcz + radius * inv_t * uz
            n_lines += 1
            continue
        elif t > 1.0 and t_right < 0.0:
            # project on the right cut-off circle
            wx = vx - rcx
            wz = vz - rcz
            ln = np.sqrt(wx * wx + wz * wz)
            ux = wx / ln
            uz = wz / ln
            lines[n_lines, 2] = uz
            lines[n_lines, 3] = -ux
            lines[n_lines, 0] = rcx + radius * inv_t * ux
            lines[n_lines, 1] = rcz + radius * inv_t * uz
            n_lines += 1
            continue

        # project on the left leg, the right leg or the cut-off line, whichever is closest
        if t < 0.0 or t > 1.0 or same:
            d_cut = np.inf
        else:
            ex = vx - (lcx + t * cvx)
            ez = vz - (lcz + t * cvz)
            d_cut = ex * ex + ez * ez
        if t_left < 0.0:
            d_left = np.inf
        else:
            ex = vx - (lcx + t_left * llx)
            ez = vz - (lcz + t_left * llz)
            d_left = ex * ex + ez * ez
        if t_right < 0.0:
            d_right = np.inf
        else:
            ex = vx - (rcx + t_right * rlx)
            ez = vz - (rcz + t_right * rlz)
            d_right = ex * ex + ez * ez

        if d_cut <= d_left and d_cut <= d_right:
            dx = -unit[o1, 0]
            dz = -unit[o1, 1]
            lines[n_lines, 2] = dx
            lines[n_lines, 3] = dz
            lines[n_lines, 0] = lcx + radius * inv_t * -dz
            lines[n_lines, 1] = lcz + radius * inv_t * dx
            n_lines += 1
        elif d_left <= d_right:
            if left_foreign:
                continue
            lines[n_lines, 2] = llx
            lines[n_lines, 3] = llz
            lines[n_lines, 0] = lcx + radius * inv_t * -llz
            lines[n_lines, 1] = lcz + radius * inv_t * llx
            n_lines += 1
        else:
            if right_foreign:
                continue
            dx = -rlx
            dz = -rlz
            lines[n_lines, 2] = dx
            lines[n_lines, 3] = dz
            lines[n_lines, 0] = rcx + radius * inv_t * -dz
            lines[n_lines, 1] = rcz + radius * inv_t * dx
            n_lines += 1
    return n_lines


@njit(cache=True, error_model="numpy", inline="always")
def _agent_lines(i, agents, neighbours, dt, lines, n_lines, soa):
    """Agent ORCA lines of agent i into lines[n_lines:], in neighbour order; returns the new count.

    The neighbours' relative state is first gathered into the rows of ``soa`` (shape (9, k)),
    then every case (cut-off circle, legs, one-step circle when overlapping) is computed for every
    neighbour and the right one selected: a loop without branches or indirection over contiguous
    rows, which the compiler turns into vector code. Each case repeats RVO2's arithmetic exactly.
    """
    position = agents.position
    velocity = agents.velocity
    radii = agents.radius
    index = neighbours.index
    px = position[i, 0]
    pz = position[i, 1]
    vx = velocity[i, 0]
    vz = velocity[i, 1]
    radius = agents.radius[i]
    inv_t = 1.0 / agents.time_horizon[i]
    inv_dt = 1.0 / dt
    m = neighbours.count[i]
    for q in range(m):
        o = index[i, q]
        soa[0, q] = position[o, 0] - px
        soa[1, q] = position[o, 1] - pz
        soa[2, q] = vx - velocity[o, 0]
        soa[3, q] = vz - velocity[o, 1]
        soa[4, q] = radius + radii[o]
    for q in range(m):
        rpx = soa[0, q]
        rpz = soa[1, q]
        rvx = soa[2, q]
        rvz = soa[3, q]
        comb = soa[4, q]
        dist_sq = rpx * rpx + rpz * rpz
        comb_sq = comb * comb
        wx = rvx - inv_t * rpx
        wz = rvz - inv_t * rpz
        w_len_sq = wx * wx + wz * wz
        dot1 = wx * rpx + wz * rpz
        overlap = dist_sq <= comb_sq
        circle = overlap | ((dot1 < 0.0) & (dot1 * dot1 > comb_sq * w_len_sq))
        # the cut-off circle: of the time horizon, or of one time step when overlapping
        inv_c = inv_dt if overlap else inv_t
        cwx = rvx - inv_c * rpx
        cwz = rvz - inv_c * rpz
        w_len = np.sqrt(cwx * cwx + cwz * cwz)
        ux = cwx / w_len
        uz = cwz / w_len
        f = comb * inv_c - w_len
        # the legs (the left one when w is left of the relative position)
        leg = np.sqrt(max(dist_sq - comb_sq, 0.0))
        sgn = 1.0 if _det(rpx, rpz, wx, wz) > 0.0 else -1.0
        ldx = (sgn * rpx * leg - rpz * comb) / dist_sq
        ldz = (rpx * comb + sgn * rpz * leg) / dist_sq
        dot2 = rvx * ldx + rvz * ldz
        dx = uz if circle else ldx
        dz = -ux if circle else ldz
        uux = f * ux if circle else dot2 * ldx - rvx
        uuz = f * uz if circle else dot2 * ldz - rvz
        soa[5, q] = vx + 0.5 * uux
        soa[6, q] = vz + 0.5 * uuz
        soa[7, q] = dx
        soa[8, q] = dz
    for q in range(m):
        lines[n_lines + q, 0] = soa[5, q]
        lines[n_lines + q, 1] = soa[6, q]
        lines[n_lines + q, 2] = soa[7, q]
        lines[n_lines + q, 3] = soa[8, q]
    return n_lines + m


@njit(cache=True, error_model="numpy")
def _velocity_rows(rows, lo, hi, agents, neighbours, obstacles, dt, lines, proj, obst_index, obst_dist, out):
    """RVO2 computeNewVelocity for agents ``rows[lo:hi]`` (``lo:hi`` when rows is None) into ``out``.

    The per-agent work is inlined here and every array is bound once outside the loop: a call
    per agent that takes the named tuples (even one that never runs) costs numba reference
    counting of all their arrays on every iteration, more than the avoidance itself.
    """
    n_edges = obstacles.point.shape[0]
    max_speed = agents.max_speed
    pref = agents.pref_velocity
    soa = np.empty((9, neighbours.index.shape[1]))
    for s in range(lo, hi):
        if rows is None:
            i = s
        else:
            i = rows[s]
        n_obst = 0
        if n_edges > 0:
            n_obst = _obstacle_lines(i, agents, obstacles, lines, obst_index, obst_dist)
        n_lines = _agent_lines(i, agents, neighbours, dt, lines, n_obst, soa)
        fail, rx, rz = _lp2(lines, n_lines, max_speed[i], pref[i, 0], pref[i, 1], False)
        if fail < n_lines:
            rx, rz = _lp3(lines, n_lines, n_obst, fail, max_speed[i], rx, rz, proj)
        out[i, 0] = rx
        out[i, 1] = rz


@njit(cache=True, error_model="numpy")
def orca_velocities(agents, neighbours, obstacles, dt, n, rows, scratch, out):
    """Chosen velocity of agents ``0..n-1`` (serial, deterministic).

    agents : Agents; neighbours : Neighbours (from the same positions); obstacles : Obstacles;
    dt : f64 > 0, the time step (collision case); rows : (>=n,) int64, a permutation of
    ``0..n-1`` giving the processing order only (results do not depend on it; the grid's
    ``order`` keeps neighbours' data in cache); scratch : OrcaScratch with at least
    ``k + n_edges`` lines; out : (>=n, 2) f64, written. Returns ``out``.
    """
    _velocity_rows(rows, 0, n, agents, neighbours, obstacles, dt, scratch.lines, scratch.proj, scratch.obst_index,
                   scratch.obst_dist, out)
    return out


@njit(cache=True, error_model="numpy", parallel=True)
def orca_velocities_parallel(agents, neighbours, obstacles, dt, n, out):
    """:func:`orca_velocities` with rows spread over numba threads (identical results).

    Each of the fixed number of row chunks allocates its own small scratch (size ``k + n_edges``),
    which does not scale with ``n``.
    """
    k = neighbours.index.shape[1]
    m = obstacles.point.shape[0]
    chunk = (n + PARALLEL_CHUNKS - 1) // PARALLEL_CHUNKS
    for c in prange(PARALLEL_CHUNKS):
        lo = c * chunk
        hi = min(n, lo + chunk)
        if lo < hi:
            _velocity_rows(None, lo, hi, agents, neighbours, obstacles, dt, np.empty((m + k, 4)), np.empty((m + k, 4)),
                           np.empty(m, np.int64), np.empty(m), out)
    return out


def _check_agents(agents: Agents) -> int:
    n = agents.position.shape[0]
    for name in ("position", "velocity", "pref_velocity"):
        a = getattr(agents, name)
        if a.shape != (n, 2) or a.dtype != np.float64:
            raise LociValueError(f"Expected `{name}` to have shape ({n}, 2) float64, got {a.shape} {a.dtype}.")
    for name in ("radius", "max_speed", "time_horizon", "time_horizon_obst"):
        a = getattr(agents, name)
        if a.shape != (n,) or a.dtype != np.float64:
            raise LociValueError(f"Expected `{name}` to have shape ({n},) float64, got {a.shape} {a.dtype}.")
    for name in ("time_horizon", "time_horizon_obst"):
        if not (getattr(agents, name) > 0.0).all():
            raise LociValueError(f"Expected `{name}` > 0 for every agent.")
    if not ((agents.radius >= 0.0).all() and (agents.max_speed >= 0.0).all()):
        raise LociValueError("Expected `radius` and `max_speed` >= 0 for every agent.")
    return n


def compute_velocities(agents: Agents, neighbours: Neighbours, obstacles: Obstacles, dt: float,
                       out: np.ndarray, scratch: OrcaScratch | None = None, parallel: bool = False) -> np.ndarray:
    """Validate, then run :func:`orca_velocities` (or the parallel variant) over all agents.

    out : ndarray, shape (n, 2), float64 — the chosen velocities, written and returned.
    """
    n = _check_agents(agents)
    dt = float(dt)
    if not dt > 0.0:
        raise LociValueError(f"Expected `dt` > 0, got {dt}.")
    if out.shape != (n, 2) or out.dtype != np.float64:
        raise LociValueError(f"Expected `out` to have shape ({n}, 2) float64, got {out.shape} {out.dtype}.")
    if neighbours.count.shape[0] < n:
        raise LociValueError(f"Neighbour lists hold {neighbours.count.shape[0]} agents, expected >= {n}.")
    if parallel:
        return orca_velocities_parallel(agents, neighbours, obstacles, dt, n, out)
    k = neighbours.index.shape[1]
    m = obstacles.point.shape[0]
    if scratch is None:
        scratch = new_scratch(k, obstacles)
    elif scratch.lines.shape[0] < k + m or scratch.obst_index.shape[0] < m:
        raise LociValueError(f"Expected `scratch` for >= {k + m} lines and {m} edges, "
                             f"got {scratch.lines.shape[0]} and {scratch.obst_index.shape[0]}.")
    return orca_velocities(agents, neighbours, obstacles, dt, n, np.arange(n, dtype=np.int64), scratch, out)
