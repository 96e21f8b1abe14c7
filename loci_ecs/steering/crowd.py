"""One steering frame for a crowd, with every buffer owned up front: goals -> neighbours -> ORCA.

:class:`CrowdSteering` is the array-level front door a system calls once per frame: it writes
the preferred velocities into ``agents.pref_velocity``, rebuilds the neighbour grid and writes
the ORCA velocities into the caller's ``out``. A steady-state frame allocates nothing that
scales with the agent count.
"""

from __future__ import annotations

import numpy as np

from loci_ecs.errors import LociValueError
from loci_ecs.steering.goals import FlowField, Goals, no_flow, preferred_velocity
from loci_ecs.steering.grid import Neighbours, build_grid, new_grid, new_neighbours, query_neighbours, \
    query_neighbours_parallel
from loci_ecs.steering.orca import Agents, Obstacles, _check_agents, new_scratch, no_obstacles, orca_velocities, \
    orca_velocities_parallel

__all__ = ["CrowdSteering"]


class CrowdSteering:
    """Buffers and parameters of crowd steering for up to ``capacity`` agents.

    capacity : int — most agents per call.
    k : int — neighbours per agent (RVO2 ``maxNeighbors``).
    neighbour_dist : float — m; neighbours must be strictly closer (RVO2 ``neighborDist``).
    obstacles : Obstacles — static edges (:func:`~loci_ecs.steering.orca.build_obstacles`).
    cell_size : float — smallest grid cell, m (default ``neighbour_dist / 2``).
    """

    def __init__(self, capacity: int, k: int = 10, neighbour_dist: float = 5.0, obstacles: Obstacles | None = None,
                 cell_size: float | None = None):
        if not float(neighbour_dist) > 0.0:
            raise LociValueError(f"Expected `neighbour_dist` > 0, got {neighbour_dist}.")
        self.capacity = int(capacity)
        self.k = int(k)
        self.neighbour_dist = float(neighbour_dist)
        self.cell_size = self.neighbour_dist / 2.0 if cell_size is None else float(cell_size)
        if not self.cell_size > 0.0:
            raise LociValueError(f"Expected `cell_size` > 0, got {cell_size}.")
        self.obstacles = no_obstacles() if obstacles is None else obstacles
        self.grid = new_grid(self.capacity)
        self.neighbours: Neighbours = new_neighbours(self.capacity, self.k)
        self.scratch = new_scratch(self.k, self.obstacles)

    def neighbours_of(self, position: np.ndarray, n: int, parallel: bool = False) -> Neighbours:
        """Rebuild the grid from ``position[:n]`` and query every agent's neighbours (rows ``:n``)."""
        build_grid(position, n, self.cell_size, self.grid)
        (query_neighbours_parallel if parallel else query_neighbours)(position, n, self.grid, self.neighbour_dist,
                                                                       self.neighbours)
        return self.neighbours

    def step(self, agents: Agents, goals: Goals | None, dt: float, out: np.ndarray, flow: FlowField | None = None,
             parallel: bool = False, validate: bool = True) -> np.ndarray:
        """One frame: preferred velocities (skipped when ``goals`` is None), neighbours, ORCA.

        agents : Agents with n rows (``agents.pref_velocity`` is overwritten from ``goals``).
        out : ndarray, shape (n, 2), float64 — chosen velocities, written and returned.
        validate : check shapes and values first (a per-frame caller that built the arrays
            itself may turn it off).
        """
        n = agents.position.shape[0]
        if validate:
            _check_agents(agents)
            if n > self.capacity:
                raise LociValueError(f"{n} agents exceed the steering capacity {self.capacity}.")
            if out.shape != (n, 2) or out.dtype != np.float64:
                raise LociValueError(f"Expected `out` to have shape ({n}, 2) float64, got {out.shape} {out.dtype}.")
            if not float(dt) > 0.0:
                raise LociValueError(f"Expected `dt` > 0, got {dt}.")
            if not np.isfinite(agents.position).all():
                raise LociValueError("Expected finite agent positions.")
            if goals is not None:
                for name in ("point",):
                    if getattr(goals, name).shape != (n, 2):
                        raise LociValueError(f"Expected goals `{name}` to have shape ({n}, 2), "
                                             f"got {getattr(goals, name).shape}.")
                for name in ("pref_speed", "arrival_time", "use_flow"):
                    if getattr(goals, name).shape != (n,):
                        raise LociValueError(f"Expected goals `{name}` to have shape ({n},), "
                                             f"got {getattr(goals, name).shape}.")
                if not (goals.arrival_time > 0.0).all():
                    raise LociValueError("Expected goals `arrival_time` > 0 for every agent.")
        if goals is not None:
            preferred_velocity(agents.position, goals, no_flow() if flow is None else flow, n, agents.pref_velocity)
        nb = self.neighbours_of(agents.position, n, parallel)
        if parallel:
            return orca_velocities_parallel(agents, nb, self.obstacles, float(dt), n, out)
        return orca_velocities(agents, nb, self.obstacles, float(dt), n, self.grid.order, self.scratch, out)
