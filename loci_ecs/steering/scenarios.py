"""Standard crowd scenes and a plain stepping helper for tests and reports.

Each generator is a pure function of its arguments (a seed where it draws) returning a
:class:`Scenario`: starting positions, goals, radii, speeds, obstacle polygons and optionally a
flow field. :func:`simulate` integrates the agents as disks (``position += velocity * dt``, the
ORCA velocity becoming the next frame's current velocity, as in RVO2's ``doStep``) and reports
arrival times, the closest approach of any two agents and gate crossings.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from loci_ecs.errors import LociValueError
from loci_ecs.steering.crowd import CrowdSteering
from loci_ecs.steering.goals import FlowField, Goals, flow_towards
from loci_ecs.steering.orca import Agents, build_obstacles

__all__ = ["Scenario", "SimulationResult", "circle", "crossing", "wander", "bottleneck", "simulate"]


@dataclass
class Scenario:
    """A crowd scene (first axis of every array: agents).

    position, goal : (n, 2) float64; radius, pref_speed, max_speed : (n,) float64.
    obstacles : list of (v, 2) polygons (see ``build_obstacles``).
    flow : a FlowField that every agent follows where it is defined, or None.
    wander_box : (x_min, z_min, x_max, z_max) — goals are redrawn inside it on arrival; None: keep goals.
    gate : (x, z, normal_x, normal_z) — a line whose forward crossings are timed; None: none.
    margin : m added to every radius for ORCA only (personal space); clearances are measured on
        ``radius``. ORCA alone keeps bodies apart exactly only while its programs are feasible;
        in a jam the 3-D fallback lets them overlap a little, and the margin absorbs that.
    """

    name: str
    position: np.ndarray
    goal: np.ndarray
    radius: np.ndarray
    pref_speed: np.ndarray
    max_speed: np.ndarray
    obstacles: list = field(default_factory=list)
    flow: FlowField | None = None
    time_horizon: float = 2.0
    time_horizon_obst: float = 1.0
    arrival_time: float = 0.5
    neighbour_dist: float = 5.0
    k: int = 10
    wander_box: tuple | None = None
    gate: tuple | None = None
    seed: int = 0
    margin: float = 0.0

    @property
    def n(self) -> int:
        return int(self.position.shape[0])


@dataclass
class SimulationResult:
    """What :func:`simulate` saw.

    position, velocity : (n, 2) float64 at the end.
    arrival_time : (n,) float64 — first time within ``tolerance`` of the (first) goal; NaN if never.
    min_clearance : (steps + 1,) float64 — per frame, min over neighbour pairs of distance minus
        the sum of radii (m; +inf with no neighbours), measured on the positions each step starts from
        and on the final ones.
    gate_time : (n,) float64 — first forward crossing of the scenario's gate, NaN if none.
    goals_reached : int — goals reached in total (wander counts every redraw).
    trajectory : (steps + 1, n, 2) float64 positions when ``record``; else None.
    time : float — simulated seconds.
    """

    position: np.ndarray
    velocity: np.ndarray
    arrival_time: np.ndarray
    min_clearance: np.ndarray
    gate_time: np.ndarray
    goals_reached: int
    trajectory: np.ndarray | None
    time: float

    @property
    def completion_time(self) -> float:
        """When the last agent arrived (NaN when some never did)."""
        return float(np.max(self.arrival_time)) if self.arrival_time.size else 0.0


def _agents(n, radius, pref_speed, max_speed):
    return (np.full(n, float(radius)), np.full(n, float(pref_speed)), np.full(n, float(max_speed)))


def circle(n: int, radius: float = 0.3, pref_speed: float = 1.3, max_speed: float = 1.6,
           circle_radius: float | None = None) -> Scenario:
    """``n`` agents evenly on a circle, each walking to its antipode (RVO2's Circle example).

    The circle radius defaults to ``n * 2 * radius * max_speed / (2 pi)`` (at least 5 m): agents
    start about ``max_speed`` diameters apart along the circle (1.6 at the defaults).
    """
    if n < 1:
        raise LociValueError(f"Expected `n` >= 1, got {n}.")
    big_r = max(5.0, n * 2.0 * radius * max_speed / (2.0 * np.pi)) if circle_radius is None else float(circle_radius)
    a = 2.0 * np.pi * np.arange(n) / n
    pos = big_r * np.stack([np.cos(a), np.sin(a)], axis=1)
    r, ps, ms = _agents(n, radius, pref_speed, max_speed)
    return Scenario("circle", pos, -pos, r, ps, ms)


def crossing(n_per_group: int, spacing: float = 1.0, distance: float = 12.0, radius: float = 0.3,
             pref_speed: float = 1.3, max_speed: float = 1.6, seed: int = 0) -> Scenario:
    """Two square blocks of agents crossing at right angles: one walks +x, the other +z.

    Each block starts ``distance`` m before the shared centre and ends as far past it (goals keep
    the block's formation). Positions get a small seeded jitter.
    """
    if n_per_group < 1:
        raise LociValueError(f"Expected `n_per_group` >= 1, got {n_per_group}.")
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n_per_group)))
    ij = np.stack(np.divmod(np.arange(n_per_group), side), axis=1).astype(np.float64)
    block = (ij - (side - 1) / 2.0) * spacing
    block += rng.uniform(-0.1, 0.1, block.shape) * spacing
    a = np.stack([block[:, 0] - distance - side * spacing / 2.0, block[:, 1]], axis=1)
    b = np.stack([block[:, 1], block[:, 0] - distance - side * spacing / 2.0], axis=1)
    travel = 2.0 * distance + side * spacing
    pos = np.concatenate([a, b])
    goal = np.concatenate([a + [travel, 0.0], b + [0.0, travel]])
    r, ps, ms = _agents(2 * n_per_group, radius, pref_speed, max_speed)
    return Scenario("crossing", pos, goal, r, ps, ms)


def wander(n: int, density: float = 0.25, radius: float = 0.3, pref_speed: float = 1.3, max_speed: float = 1.6,
           seed: int = 0) -> Scenario:
    """``n`` agents in a square of ``n / density`` m^2, walking to random goals redrawn on arrival."""
    if n < 1 or not density > 0.0:
        raise LociValueError(f"Expected `n` >= 1 and `density` > 0, got {n} and {density}.")
    rng = np.random.default_rng(seed)
    half = 0.5 * np.sqrt(n / density)
    # start on a jittered lattice so that nobody starts overlapping
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.divmod(np.arange(n), side), axis=1).astype(np.float64)
    step = 2.0 * half / side
    pos = (ij + 0.5) * step - half + rng.uniform(-0.25, 0.25, (n, 2)) * max(step - 2.0 * radius, 0.0)
    goal = rng.uniform(-half, half, (n, 2))
    r, ps, ms = _agents(n, radius, pref_speed, max_speed)
    return Scenario("wander", pos, goal, r, ps, ms, wander_box=(-half, -half, half, half), seed=seed)


def bottleneck(n: int, door_width: float = 1.2, wall_half_length: float = 15.0, spacing: float = 0.9,
               radius: float = 0.3, pref_speed: float = 1.3, max_speed: float = 1.6, seed: int = 0) -> Scenario:
    """``n`` agents in a block left of a wall at x = 0 with a doorway of ``door_width`` around z = 0.

    The walls are two thin segments. Left of the wall a flow field points every agent at a point
    just past the doorway; past it the field ends and agents walk to goals spread well beyond
    the door. The gate (x = 0, facing +x) times each passage.
    """
    if n < 1:
        raise LociValueError(f"Expected `n` >= 1, got {n}.")
    if not 2.0 * radius < door_width < 2.0 * wall_half_length:
        raise LociValueError(f"Expected a door wider than one agent ({2 * radius} m), got {door_width} m.")
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.divmod(np.arange(n), side), axis=1).astype(np.float64)
    pos = np.stack([-2.0 - ij[:, 0] * spacing, (ij[:, 1] - (side - 1) / 2.0) * spacing], axis=1)
    pos += rng.uniform(-0.05, 0.05, pos.shape)
    goal = np.stack([8.0 + ij[:, 0] * 1.5, (ij[:, 1] - (side - 1) / 2.0) * 1.5], axis=1)
    h = door_width / 2.0
    walls = [np.array([[0.0, h], [0.0, wall_half_length]]), np.array([[0.0, -wall_half_length], [0.0, -h]])]
    x_far = float(pos[:, 0].min()) - 2.0
    z_far = max(float(np.abs(pos[:, 1]).max()) + 2.0, wall_half_length)
    flow = flow_towards((1.0, 0.0), (x_far, 0.0), (-z_far, z_far), 0.5)
    r, ps, ms = _agents(n, radius, pref_speed, max_speed)
    return Scenario("bottleneck", pos, goal, r, ps, ms, obstacles=walls, flow=flow, gate=(0.0, 0.0, 1.0, 0.0),
                    seed=seed)


def simulate(scenario: Scenario, dt: float, steps: int, *, record: bool = False, tolerance: float | None = None,
             parallel: bool = False) -> SimulationResult:
    """Step ``scenario`` for ``steps`` frames of ``dt`` seconds with :class:`CrowdSteering`.

    tolerance : an agent has arrived when closer than this to its goal (default: its radius).
    """
    dt = float(dt)
    if not dt > 0.0 or steps < 0:
        raise LociValueError(f"Expected `dt` > 0 and `steps` >= 0, got {dt} and {steps}.")
    n = scenario.n
    position = np.array(scenario.position, dtype=np.float64)
    goal_point = np.array(scenario.goal, dtype=np.float64)
    radius = np.array(scenario.radius, dtype=np.float64)
    agents = Agents(position, np.zeros((n, 2)), np.zeros((n, 2)), radius + float(scenario.margin),
                    np.array(scenario.max_speed, dtype=np.float64), np.full(n, scenario.time_horizon),
                    np.full(n, scenario.time_horizon_obst))
    goals = Goals(goal_point, np.array(scenario.pref_speed, dtype=np.float64), np.full(n, scenario.arrival_time),
                  np.full(n, scenario.flow is not None))
    steer = CrowdSteering(max(n, 1), scenario.k, scenario.neighbour_dist, build_obstacles(scenario.obstacles))
    tol = radius if tolerance is None else np.full(n, float(tolerance))
    rng = np.random.default_rng(scenario.seed + 1)
    out = np.zeros((n, 2))
    arrival = np.full(n, np.nan)
    gate_time = np.full(n, np.nan)
    clearance = np.full(steps + 1, np.inf)
    traj = np.zeros((steps + 1, n, 2)) if record else None
    reached = 0
    if scenario.gate is not None:
        gx, gz, nx, nz = scenario.gate
        side = (position[:, 0] - gx) * nx + (position[:, 1] - gz) * nz
    for s in range(steps + 1):
        if record:
            traj[s] = position
        if s == steps:
            nb = steer.neighbours_of(position, n)
            clearance[s] = _min_clearance(position, radius, nb, n)
            break
        steer.step(agents, goals, dt, out, flow=scenario.flow, parallel=parallel, validate=(s == 0))
        clearance[s] = _min_clearance(position, radius, steer.neighbours, n)
        agents.velocity[:] = out
        position += out * dt
        t = (s + 1) * dt
        close = np.sum((position - goal_point) ** 2, axis=1) < tol * tol
        arrival[close & np.isnan(arrival)] = t
        if scenario.wander_box is not None and close.any():
            reached += int(close.sum())
            x0, z0, x1, z1 = scenario.wander_box
            goal_point[close] = rng.uniform((x0, z0), (x1, z1), (int(close.sum()), 2))
        if scenario.gate is not None:
            new_side = (position[:, 0] - gx) * nx + (position[:, 1] - gz) * nz
            crossed = (side < 0.0) & (new_side >= 0.0) & np.isnan(gate_time)
            gate_time[crossed] = t
            side = new_side
    if scenario.wander_box is None:
        reached = int(np.count_nonzero(~np.isnan(arrival)))
    return SimulationResult(position, agents.velocity.copy(), arrival, clearance, gate_time, reached, traj,
                            steps * dt)


def _min_clearance(position, radius, nb, n):
    if n == 0 or nb.index.shape[1] == 0:
        return np.inf
    idx = nb.index[:n]
    valid = idx >= 0
    if not valid.any():
        return np.inf
    j = np.where(valid, idx, 0)
    d = np.sqrt(nb.dist_sq[:n]) - radius[:n, None] - radius[j]
    return float(np.min(np.where(valid, d, np.inf)))
