"""Terrain that is too steep to walk on, as ORCA obstacles.

``slope_obstacles(terrain, max_slope_deg, region, cell)`` samples the terrain's normals on a grid
over ``region``, groups the steep cells into connected regions, and returns each region's convex
hull as one counter-clockwise polygon. Convex, because ORCA slides agents smoothly round a convex
polygon, while a staircase of small boxes catches them at its inner corners; the hull may cover
some walkable ground inside a concave region (conservative). Feed the result to
:func:`~loci_ecs.steering.build_obstacles` / ``attach_steering(obstacles=...)`` with any wall
segments. A cell counts as steep when the slope at its centre exceeds the limit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from loci_ecs.errors import LociValueError

__all__ = ["steep_cells", "slope_obstacles"]


def steep_cells(terrain: Any, max_slope_deg: float, region: tuple[float, float, float, float],
                cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mask (nz, nx) bool, x edges (nx + 1,), z edges (nz + 1,)) of the cells whose slope (the angle
    of the surface normal from +Y) exceeds ``max_slope_deg``."""
    x0, z0, x1, z1 = (float(v) for v in region)
    cell = float(cell)
    if not (x1 > x0 and z1 > z0 and cell > 0.0 and math.isfinite(cell)):
        raise LociValueError(f"Expected region (x0, z0, x1, z1) with x1 > x0, z1 > z0 and cell > 0, got {region}, {cell}.")
    if not (0.0 < float(max_slope_deg) < 90.0):
        raise LociValueError(f"Expected max_slope_deg in (0, 90), got {max_slope_deg!r}.")
    nx = max(1, int(math.ceil((x1 - x0) / cell)))
    nz = max(1, int(math.ceil((z1 - z0) / cell)))
    if nx * nz > 4_000_000:
        raise LociValueError(f"{nx} x {nz} cells is too fine a sampling; give a larger `cell`.")
    xe = x0 + cell * np.arange(nx + 1)
    ze = z0 + cell * np.arange(nz + 1)
    cx, cz = np.meshgrid(0.5 * (xe[:-1] + xe[1:]), 0.5 * (ze[:-1] + ze[1:]))
    _, normals = terrain.query(np.stack([cx.ravel(), cz.ravel()], axis=1))
    steep = normals[:, 1] < math.cos(math.radians(float(max_slope_deg)))
    return steep.reshape(nz, nx), xe, ze


def slope_obstacles(terrain: Any, max_slope_deg: float, region: tuple[float, float, float, float],
                    cell: float = 0.5) -> list[np.ndarray]:
    """Counter-clockwise (v, 2) convex polygons, one per connected region of steep cells (see the
    module docstring)."""
    from scipy.ndimage import label
    from scipy.spatial import ConvexHull

    mask, xe, ze = steep_cells(terrain, max_slope_deg, region, cell)
    labels, count = label(mask, structure=np.ones((3, 3), dtype=int))
    polys: list[np.ndarray] = []
    for k in range(1, count + 1):
        rz, rx = np.nonzero(labels == k)
        corners = np.concatenate([np.stack([xe[rx + i], ze[rz + j]], axis=1) for i in (0, 1) for j in (0, 1)])
        hull = ConvexHull(corners)
        poly = corners[hull.vertices]  # counter-clockwise in (x, z) for a 2-D hull
        area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
        polys.append(np.ascontiguousarray(poly if area > 0 else poly[::-1], dtype=np.float64))
    return polys
