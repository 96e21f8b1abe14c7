"""Crowd steering: k-nearest neighbours on a grid, ORCA local avoidance, goals and flow fields.

The algorithm is ORCA, optimal reciprocal collision avoidance (J. van den Berg, S. J. Guy,
M. Lin, D. Manocha, "Reciprocal n-body collision avoidance", ISRR 2009), as implemented in the
RVO2 library (https://gamma.cs.unc.edu/RVO2/, Apache-2.0; ``Agent.cpp``). Each frame:

1. ``preferred_velocity``: every agent wants to walk to its goal (slowing down on arrival) or
   along a flow field.
2. ``build_grid`` + ``query_neighbours``: a uniform grid over the XZ plane, rebuilt by a counting
   sort, gives every agent its ``k`` nearest neighbours within ``neighbour_dist``.
3. ``orca_velocities``: each neighbour B defines a velocity obstacle for agent A — the relative
   velocities that collide within the time horizon ``tau`` (a cone truncated by a disk of radius
   ``(r_A + r_B) / tau``). ORCA takes ``u``, the smallest change of the current relative velocity
   that leaves that obstacle, and lets A take half of it: the allowed velocities are the
   half-plane through ``v_A + u / 2`` whose boundary is orthogonal to ``u``. Static obstacle edges
   give half-planes that A must respect alone, with their own horizon. A's new velocity is the
   point of the intersection of all half-planes and the ``max_speed`` disk closest to its
   preferred velocity — an incremental 2-D linear program; when the intersection is empty (a
   dense crowd), a 3-D program picks the velocity that violates the agent half-planes least
   while keeping the obstacle ones. Overlapping agents use the cut-off disk of one time step.

Everything is batched over arrays whose first axis is the agent, with caller-owned outputs;
serial kernels are the deterministic default, ``*_parallel`` variants spread rows over numba
threads with identical results. :class:`CrowdSteering` bundles one frame; ``scenarios`` holds
standard scenes and a plain stepping helper for tests and reports; ``locomotion`` turns a chosen
velocity into anim-tree parameters and reconciles root motion with it (the ECS systems in
``loci_ecs.systems.steering`` call it).
"""

from __future__ import annotations

from loci_ecs.steering.crowd import CrowdSteering
from loci_ecs.steering.goals import FlowField, Goals, flow_towards, no_flow, preferred_velocity, sample_flow
from loci_ecs.steering.locomotion import (LocomotionTable, ReconcileParams, follow_velocity, locomotion_table,
                                        measured_clip_motion, reconcile)
from loci_ecs.steering.grid import (GridBuffers, Neighbours, brute_force_neighbours, build_grid, find_neighbours,
                                    new_grid, new_neighbours, query_neighbours, query_neighbours_parallel)
from loci_ecs.steering.orca import (RVO_EPSILON, Agents, Obstacles, OrcaScratch, build_obstacles, compute_velocities,
                                    new_scratch, no_obstacles, orca_velocities, orca_velocities_parallel)
from loci_ecs.steering.scenarios import (Scenario, SimulationResult, bottleneck, circle, crossing, simulate,
                                         wander)
from loci_ecs.steering.terrain import slope_obstacles, steep_cells

__all__ = [
    "Agents", "CrowdSteering", "FlowField", "Goals", "GridBuffers", "LocomotionTable", "Neighbours", "Obstacles",
    "OrcaScratch", "ReconcileParams", "follow_velocity", "locomotion_table", "measured_clip_motion", "reconcile",
    "RVO_EPSILON", "Scenario", "SimulationResult",
    "bottleneck", "brute_force_neighbours", "build_grid", "build_obstacles", "circle", "compute_velocities",
    "crossing", "find_neighbours", "flow_towards", "new_grid", "new_neighbours", "new_scratch", "no_flow",
    "no_obstacles", "orca_velocities", "orca_velocities_parallel", "preferred_velocity", "query_neighbours",
    "query_neighbours_parallel", "sample_flow", "simulate", "slope_obstacles", "steep_cells", "wander",
]
