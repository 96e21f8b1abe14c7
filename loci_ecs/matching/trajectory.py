"""Desired trajectories: per-actor desired velocity and facing -> spring-damper prediction -> query rows.

Each actor carries a *simulation* state on the ground plane (position, velocity, acceleration,
yaw, yaw rate) that follows the desired velocity and facing with critically damped springs
(Holden's ``simulation_positions_update`` / ``simulation_rotations_update``, closed form, so one
call predicts any horizon). The query's trajectory part is the predicted position and facing at
the database horizons (1/3, 2/3, 1 s), expressed relative to the *character's* root position and
heading: drift between character and simulation then shows in the query and is corrected by the
search. The query's pose part (feet, hip velocity) is the database row of the actor's current
frame, as in Holden's code. Yaw: radians, positive from +Z towards +X; direction = (sin, cos).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from loci_ecs.matching.features import HORIZONS_60HZ

__all__ = [
    "HORIZON_SECONDS", "DEFAULT_POSITION_HALFLIFE", "DEFAULT_ROTATION_HALFLIFE", "TrajectoryState", "QueryTables",
    "trajectory_state", "trajectory_update", "predict_trajectory", "build_queries", "wrap_angle",
]

HORIZON_SECONDS = np.array(HORIZONS_60HZ, dtype=np.float64) / 60.0
DEFAULT_POSITION_HALFLIFE = 0.27
DEFAULT_ROTATION_HALFLIFE = 0.27
_LN2 = 0.69314718056


class TrajectoryState(NamedTuple):
    """Simulation state of N actors on the ground plane (world x, z).

    position, velocity, acceleration : (N, 2) float64 ; yaw, yaw_rate : (N,) float64
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray


class QueryTables(NamedTuple):
    """Database rows the query builder reads.

    features : (F, D) float32 normalised ; mean, scale : (D,) float64 ; horizons : (3,) float64 seconds
    """

    features: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    horizons: np.ndarray


def trajectory_state(n_actors: int, positions: np.ndarray | None = None, yaws: np.ndarray | None = None
                     ) -> TrajectoryState:
    """Actors at rest at ``positions (N, 2)`` (default origin) facing ``yaws (N,)`` (default 0)."""
    pos = np.zeros((n_actors, 2)) if positions is None else np.array(positions, dtype=np.float64).reshape(n_actors, 2)
    yaw = np.zeros(n_actors) if yaws is None else np.array(yaws, dtype=np.float64).reshape(n_actors)
    return TrajectoryState(pos, np.zeros((n_actors, 2)), np.zeros((n_actors, 2)), yaw, np.zeros(n_actors))


@njit(cache=True, inline="always")
def wrap_angle(a):
    """``a`` wrapped into [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True, inline="always")
def _spring_position(x, v, a, vd, h, t):
    y = 2.0 * _LN2 / max(h, 1e-5)
    j0 = v - vd
    j1 = a + j0 * y
    e = np.exp(-y * t)
    xn = e * ((-j1) / (y * y) + (-j0 - j1 * t) / y) + j1 / (y * y) + j0 / y + vd * t + x
    vn = e * (j0 + j1 * t) + vd
    an = e * (a - j1 * y * t)
    return xn, vn, an


@njit(cache=True, inline="always")
def _spring_yaw(r, w, rd, h, t):
    y = 2.0 * _LN2 / max(h, 1e-5)
    j0 = wrap_angle(r - rd)
    j1 = w + j0 * y
    e = np.exp(-y * t)
    return rd + e * (j0 + j1 * t), e * (w - j1 * y * t)


@njit(cache=True)
def trajectory_update(state, desired_velocity, desired_yaw, position_halflife, rotation_halflife, dt):
    """Advance every actor's simulation state by ``dt`` towards its desired velocity and facing.

    state : TrajectoryState (updated in place)
    desired_velocity : (N, 2) float64 — world (vx, vz), units/s ; desired_yaw : (N,) float64 — radians
    position_halflife, rotation_halflife : (N,) float64 — seconds
    """
    for a in range(state.yaw.shape[0]):
        for k in range(2):
            x, v, ac = _spring_position(state.position[a, k], state.velocity[a, k], state.acceleration[a, k],
                                        desired_velocity[a, k], position_halflife[a], dt)
            state.position[a, k] = x
            state.velocity[a, k] = v
            state.acceleration[a, k] = ac
        r, w = _spring_yaw(state.yaw[a], state.yaw_rate[a], desired_yaw[a], rotation_halflife[a], dt)
        state.yaw[a] = wrap_angle(r)
        state.yaw_rate[a] = w
    return state


@njit(cache=True)
def predict_trajectory(state, desired_velocity, desired_yaw, position_halflife, rotation_halflife, horizons,
                       out_position, out_yaw):
    """Predicted world position ``out_position (N, H, 2)`` and yaw ``out_yaw (N, H)`` at ``horizons (H,)`` s."""
    for a in range(state.yaw.shape[0]):
        for h in range(horizons.shape[0]):
            t = horizons[h]
            for k in range(2):
                x, _, _ = _spring_position(state.position[a, k], state.velocity[a, k], state.acceleration[a, k],
                                           desired_velocity[a, k], position_halflife[a], t)
                out_position[a, h, k] = x
            r, _ = _spring_yaw(state.yaw[a], state.yaw_rate[a], desired_yaw[a], rotation_halflife[a], t)
            out_yaw[a, h] = r
    return out_position


@njit(cache=True)
def build_queries(tables, state, desired_velocity, desired_yaw, position_halflife, rotation_halflife, root_xz,
                  root_yaw, current_frame, actors, n_actors, out):
    """Normalised query rows ``out (N, D) float32`` for ``actors[:n_actors]``.

    tables : QueryTables ; state, desired_*, *_halflife : as :func:`trajectory_update`
    root_xz : (N, 2) float64 ; root_yaw : (N,) float64 — the character's root on the ground plane
    current_frame : (N,) int32 — the pose part is copied from this database row (-1: the mean pose, 0)
    """
    d = out.shape[1]
    nh = tables.horizons.shape[0]
    for a_i in range(n_actors):
        a = actors[a_i]
        cur = current_frame[a]
        for k in range(4 * nh, d):
            out[a, k] = tables.features[cur, k] if cur >= 0 else 0.0
        ry = root_yaw[a]
        c = np.cos(ry)
        s = np.sin(ry)
        for h in range(nh):
            t = tables.horizons[h]
            px, _, _ = _spring_position(state.position[a, 0], state.velocity[a, 0], state.acceleration[a, 0],
                                        desired_velocity[a, 0], position_halflife[a], t)
            pz, _, _ = _spring_position(state.position[a, 1], state.velocity[a, 1], state.acceleration[a, 1],
                                        desired_velocity[a, 1], position_halflife[a], t)
            r, _ = _spring_yaw(state.yaw[a], state.yaw_rate[a], desired_yaw[a], rotation_halflife[a], t)
            dx = px - root_xz[a, 0]
            dz = pz - root_xz[a, 1]
            # rotate by -root_yaw (rootmotion.rotate_xz convention)
            lx = dx * c - dz * s
            lz = dx * s + dz * c
            raw = (lx, lz, np.sin(r - ry), np.cos(r - ry))
            cols = (2 * h, 2 * h + 1, 2 * nh + 2 * h, 2 * nh + 2 * h + 1)
            for k in range(4):
                j = cols[k]
                out[a, j] = (raw[k] - tables.mean[j]) / tables.scale[j]
    return out
