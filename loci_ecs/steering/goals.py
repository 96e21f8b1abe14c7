"""Preferred velocities: seek a goal point with arrival slowdown, or follow a flow field.

Each agent heads for its goal at ``min(pref_speed, distance / arrival_time)``, so it slows down
smoothly over its last ``pref_speed * arrival_time`` metres and stops on the goal. An agent with
``use_flow`` set takes its direction from a :class:`FlowField` instead wherever the field is
defined (non-zero after bilinear sampling, inside the grid); outside the field or where it is
zero it falls back to the goal. A field vector shorter than 1 also scales the speed down.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from loci_ecs.errors import LociValueError

__all__ = ["Goals", "FlowField", "no_flow", "flow_towards", "preferred_velocity", "sample_flow"]

FLOW_EPS = 1e-9  # a sampled flow vector shorter than this counts as "no flow here"


class Goals(NamedTuple):
    """Per-agent goal seeking (first axis: agents).

    point : ndarray, shape (n, 2), float64 — goal (x, z), m.
    pref_speed : ndarray, shape (n,), float64 — cruising speed, m/s.
    arrival_time : ndarray, shape (n,), float64 — s > 0; the slowdown is ``distance / arrival_time``.
    use_flow : ndarray, shape (n,), bool — follow the flow field where it is defined.
    """

    point: np.ndarray
    pref_speed: np.ndarray
    arrival_time: np.ndarray
    use_flow: np.ndarray


class FlowField(NamedTuple):
    """A grid of 2-D directions over the ground plane, sampled bilinearly between its nodes.

    origin : ndarray, shape (2,), float64 — (x, z) of node (0, 0).
    cell_size : ndarray, shape (1,), float64 — node spacing, m.
    direction : ndarray, shape (nx, nz, 2), float64 — the vector at node (ix, iz), located at
        ``origin + (ix, iz) * cell_size``; zero where there is no flow.
    """

    origin: np.ndarray
    cell_size: np.ndarray
    direction: np.ndarray


def no_flow() -> FlowField:
    """An empty field (every agent seeks its goal)."""
    return FlowField(np.zeros(2), np.ones(1), np.zeros((0, 0, 2)))


def flow_towards(target: tuple[float, float], x_range: tuple[float, float], z_range: tuple[float, float],
                 cell_size: float) -> FlowField:
    """A field over the box ``x_range x z_range`` whose unit vectors point at ``target``."""
    c = float(cell_size)
    if not c > 0.0:
        raise LociValueError(f"Expected `cell_size` > 0, got {cell_size}.")
    nx = int(np.floor((x_range[1] - x_range[0]) / c)) + 1
    nz = int(np.floor((z_range[1] - z_range[0]) / c)) + 1
    if nx < 2 or nz < 2:
        raise LociValueError(f"Expected a flow box at least 2 nodes wide, got {nx} x {nz}.")
    gx, gz = np.meshgrid(x_range[0] + np.arange(nx) * c, z_range[0] + np.arange(nz) * c, indexing="ij")
    d = np.stack([target[0] - gx, target[1] - gz], axis=-1)
    ln = np.linalg.norm(d, axis=-1, keepdims=True)
    d = np.divide(d, ln, out=np.zeros_like(d), where=ln > 0)
    return FlowField(np.array([x_range[0], z_range[0]], dtype=np.float64), np.array([c]), d)


@njit(cache=True, error_model="numpy")
def sample_flow(flow, x, z):
    """Bilinear sample of ``flow`` at (x, z); (0, 0) outside the grid."""
    d = flow.direction
    nx = d.shape[0]
    nz = d.shape[1]
    if nx < 2 or nz < 2:
        return 0.0, 0.0
    c = flow.cell_size[0]
    u = (x - flow.origin[0]) / c
    v = (z - flow.origin[1]) / c
    if not (u >= 0.0 and v >= 0.0 and u <= nx - 1 and v <= nz - 1):
        return 0.0, 0.0
    i = min(int(u), nx - 2)
    j = min(int(v), nz - 2)
    a = u - i
    b = v - j
    fx = ((1 - a) * (1 - b) * d[i, j, 0] + a * (1 - b) * d[i + 1, j, 0]
          + (1 - a) * b * d[i, j + 1, 0] + a * b * d[i + 1, j + 1, 0])
    fz = ((1 - a) * (1 - b) * d[i, j, 1] + a * (1 - b) * d[i + 1, j, 1]
          + (1 - a) * b * d[i, j + 1, 1] + a * b * d[i + 1, j + 1, 1])
    return fx, fz


@njit(cache=True, error_model="numpy")
def preferred_velocity(position, goals, flow, n, out):
    """Preferred velocity of agents ``0..n-1``.

    position : (>=n, 2) f64 (x, z); goals : Goals; flow : FlowField (may be empty);
    out : (>=n, 2) f64, written. Returns ``out``.
    """
    for i in range(n):
        gx = goals.point[i, 0] - position[i, 0]
        gz = goals.point[i, 1] - position[i, 1]
        dist = np.sqrt(gx * gx + gz * gz)
        speed = min(goals.pref_speed[i], dist / goals.arrival_time[i])
        if goals.use_flow[i]:
            fx, fz = sample_flow(flow, position[i, 0], position[i, 1])
            m = np.sqrt(fx * fx + fz * fz)
            if m > FLOW_EPS:
                s = speed * min(1.0, m) / m
                out[i, 0] = fx * s
                out[i, 1] = fz * s
                continue
        if dist > 0.0:
            out[i, 0] = gx / dist * speed
            out[i, 1] = gz / dist * speed
        else:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
    return out
