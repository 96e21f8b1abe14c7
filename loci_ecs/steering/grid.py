"""Neighbour search for steering: a uniform grid over the XZ ground plane, rebuilt every frame.

:func:`build_grid` bins all agents by cell with one counting sort (count, exclusive prefix sum,
scatter) into the caller-owned buffers of a :class:`GridBuffers`; :func:`query_neighbours` then
gives every agent its ``k`` nearest other agents strictly within ``radius``, sorted by
``(distance, index)``. The query visits the agent's own cell and then rings of cells around it,
and stops as soon as a ring's nearest possible point is farther than the current k-th neighbour
(RVO2's kd-tree shrinks its search range the same way), so dense crowds cost about ``k``
candidates per agent rather than everyone within ``radius``.

The grid spans the bounding box of the positions of this frame; when that box would need more
cells than the buffers hold, the cell size is enlarged (the query stays exact, only slower).
:func:`brute_force_neighbours` is the O(n^2) reference the tests compare with.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from loci_ecs.errors import LociValueError

__all__ = [
    "GridBuffers", "Neighbours", "new_grid", "new_neighbours", "build_grid", "query_neighbours",
    "query_neighbours_parallel", "find_neighbours", "brute_force_neighbours",
]

PARALLEL_CHUNKS = 64  # row chunks of the *_parallel kernels (a constant keeps them cacheable)

# header slots of GridBuffers.header
_OX, _OZ, _CELL, _NX, _NZ = 0, 1, 2, 3, 4


class GridBuffers(NamedTuple):
    """Caller-owned buffers of the spatial grid (allocate once with :func:`new_grid`).

    header : ndarray, shape (5,), float64
        origin x, origin z, cell size, cells along x, cells along z (written by :func:`build_grid`).
    cell_start : ndarray, shape (max_cells + 1,), int64
        ``order[cell_start[c]:cell_start[c + 1]]`` are the agents in cell ``c`` (``c = ix * nz + iz``).
    order : ndarray, shape (capacity,), int64
        Agent indices sorted by cell (stable: by index inside a cell).
    cell_of : ndarray, shape (capacity,), int64
        The cell of each agent.
    sorted_position : ndarray, shape (capacity, 2), float64
        ``position[order]``, so the query streams through memory cell by cell.
    """

    header: np.ndarray
    cell_start: np.ndarray
    order: np.ndarray
    cell_of: np.ndarray
    sorted_position: np.ndarray


class Neighbours(NamedTuple):
    """Per-agent k-nearest neighbour lists (allocate once with :func:`new_neighbours`).

    index : ndarray, shape (capacity, k), int64
        Neighbour agent indices, nearest first (ties: lower index first); -1 past ``count``.
    dist_sq : ndarray, shape (capacity, k), float64
        Squared distances matching ``index``; +inf past ``count``.
    count : ndarray, shape (capacity,), int64
        How many neighbours each agent has (``<= k``).
    """

    index: np.ndarray
    dist_sq: np.ndarray
    count: np.ndarray


def new_grid(capacity: int, max_cells: int | None = None) -> GridBuffers:
    """Buffers for up to ``capacity`` agents and ``max_cells`` cells (default ``max(64, 4 * capacity)``)."""
    capacity = int(capacity)
    if capacity < 0:
        raise LociValueError(f"Expected `capacity` >= 0, got {capacity}.")
    cells = max(64, 4 * capacity) if max_cells is None else int(max_cells)
    if cells < 1:
        raise LociValueError(f"Expected `max_cells` >= 1, got {cells}.")
    return GridBuffers(np.zeros(5), np.zeros(cells + 1, np.int64), np.zeros(capacity, np.int64),
                       np.zeros(capacity, np.int64), np.zeros((capacity, 2)))


def new_neighbours(capacity: int, k: int) -> Neighbours:
    """Neighbour lists for up to ``capacity`` agents with ``k`` slots each."""
    if int(k) < 0:
        raise LociValueError(f"Expected `k` >= 0, got {k}.")
    return Neighbours(np.full((int(capacity), int(k)), -1, np.int64), np.full((int(capacity), int(k)), np.inf),
                      np.zeros(int(capacity), np.int64))


@njit(cache=True, error_model="numpy")
def build_grid(position, n, cell_size, grid):
    """Bin agents ``0..n-1`` into a uniform grid by counting sort.

    position : (>=n, 2) f64 agent (x, z); cell_size : f64 > 0 (the smallest cell used);
    grid : GridBuffers, written in place. Returns the cell size actually used.
    """
    header = grid.header
    cell_start = grid.cell_start
    order = grid.order
    cell_of = grid.cell_of
    max_cells = cell_start.shape[0] - 1
    if n == 0:
        header[_OX] = 0.0
        header[_OZ] = 0.0
        header[_CELL] = cell_size
        header[_NX] = 1.0
        header[_NZ] = 1.0
        cell_start[0] = 0
        cell_start[1] = 0
        return cell_size
    x0 = position[0, 0]
    x1 = x0
    z0 = position[0, 1]
    z1 = z0
    for i in range(1, n):
        x = position[i, 0]
        z = position[i, 1]
        if x < x0:
            x0 = x
        if x > x1:
            x1 = x
        if z < z0:
            z0 = z
        if z > z1:
            z1 = z
    cell = cell_size
    while True:
        nx = int((x1 - x0) / cell) + 1
        nz = int((z1 - z0) / cell) + 1
        if nx * nz <= max_cells:
            break
        # a sparse, wide scene: fewer, bigger cells (the query stays exact)
        cell *= max(1.05, np.sqrt(nx * nz / max_cells))
    header[_OX] = x0
    header[_OZ] = z0
    header[_CELL] = cell
    header[_NX] = nx
    header[_NZ] = nz
    n_cells = nx * nz
    for c in range(n_cells + 1):
        cell_start[c] = 0
    inv = 1.0 / cell
    for i in range(n):
        ix = min(int((position[i, 0] - x0) * inv), nx - 1)
        iz = min(int((position[i, 1] - z0) * inv), nz - 1)
        c = ix * nz + iz
        cell_of[i] = c
        cell_start[c + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    # scatter with cell_start[c] as the running cursor, then shift back
    for i in range(n):
        c = cell_of[i]
        order[cell_start[c]] = i
        cell_start[c] += 1
    for c in range(n_cells, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0
    sp = grid.sorted_position
    for s in range(n):
        j = order[s]
        sp[s, 0] = position[j, 0]
        sp[s, 1] = position[j, 1]
    return cell


@njit(cache=True, error_model="numpy", inline="always")
def _insert(idx, dist, cnt, k, j, d):
    """Insert (d, j) into the sorted list idx/dist of length cnt (capacity k); returns the new count."""
    if cnt == k:
        last = k - 1
        if d > dist[last] or (d == dist[last] and j > idx[last]):
            return cnt
        p = last
    else:
        p = cnt
        cnt += 1
    while p > 0 and (d < dist[p - 1] or (d == dist[p - 1] and j < idx[p - 1])):
        idx[p] = idx[p - 1]
        dist[p] = dist[p - 1]
        p -= 1
    idx[p] = j
    dist[p] = d
    return cnt


@njit(cache=True, error_model="numpy")
def _query_one(i, px, pz, grid, radius_sq, k, idx, dist):
    header = grid.header
    x0 = header[_OX]
    z0 = header[_OZ]
    cell = header[_CELL]
    nx = int(header[_NX])
    nz = int(header[_NZ])
    cell_start = grid.cell_start
    order = grid.order
    sp = grid.sorted_position
    cx = min(max(int((px - x0) / cell), 0), nx - 1)
    cz = min(max(int((pz - z0) / cell), 0), nz - 1)
    range_sq = radius_sq
    cnt = 0
    max_ring = max(nx, nz)
    ring = 0
    while ring <= max_ring:
        if ring >= 1:
            lb = (ring - 1) * cell
            if lb * lb > range_sq:
                break
        for ix in range(max(cx - ring, 0), min(cx + ring, nx - 1) + 1):
            edge_x = ix == cx - ring or ix == cx + ring
            # on the ring's left/right columns every row is on the ring; elsewhere only the two ends
            step = 1 if edge_x else 2 * ring
            if ring == 0:
                step = 1
            iz = cz - ring
            while iz <= cz + ring:
                if 0 <= iz < nz:
                    # squared distance from p to the cell's box
                    bx0 = x0 + ix * cell
                    bz0 = z0 + iz * cell
                    dx = max(bx0 - px, 0.0, px - (bx0 + cell))
                    dz = max(bz0 - pz, 0.0, pz - (bz0 + cell))
                    if dx * dx + dz * dz <= range_sq:
                        c = ix * nz + iz
                        for s in range(cell_start[c], cell_start[c + 1]):
                            j = order[s]
                            if j == i:
                                continue
                            ex = sp[s, 0] - px
                            ez = sp[s, 1] - pz
                            d = ex * ex + ez * ez
                            if d < radius_sq:
                                cnt = _insert(idx, dist, cnt, k, j, d)
                                if cnt == k:
                                    range_sq = dist[k - 1]
                iz += step
        ring += 1
    for s in range(cnt, k):
        idx[s] = -1
        dist[s] = np.inf
    return cnt


@njit(cache=True, error_model="numpy")
def query_neighbours(position, n, grid, radius, out):
    """k nearest neighbours (k = ``out.index.shape[1]``) strictly within ``radius`` of each agent.

    position : (>=n, 2) f64, the positions the grid was built from; grid : GridBuffers after
    :func:`build_grid`; out : Neighbours, rows ``0..n-1`` written. Returns ``out``.
    """
    index = out.index
    dist_sq = out.dist_sq
    count = out.count
    k = index.shape[1]
    r2 = radius * radius
    order = grid.order
    for s in range(n):
        # in cell order: consecutive agents read the same cells, which stay in cache
        i = order[s]
        count[i] = _query_one(i, position[i, 0], position[i, 1], grid, r2, k, index[i], dist_sq[i])
    return out


@njit(cache=True, error_model="numpy", parallel=True)
def query_neighbours_parallel(position, n, grid, radius, out):
    """:func:`query_neighbours` with agent rows spread over numba threads (identical results)."""
    index = out.index
    dist_sq = out.dist_sq
    count = out.count
    k = index.shape[1]
    r2 = radius * radius
    chunk = (n + PARALLEL_CHUNKS - 1) // PARALLEL_CHUNKS
    for c in prange(PARALLEL_CHUNKS):
        for i in range(c * chunk, min(n, (c + 1) * chunk)):
            count[i] = _query_one(i, position[i, 0], position[i, 1], grid, r2, k, index[i], dist_sq[i])
    return out


def find_neighbours(position: np.ndarray, radius: float, grid: GridBuffers, out: Neighbours,
                    cell_size: float | None = None, parallel: bool = False) -> Neighbours:
    """Validate, :func:`build_grid`, then :func:`query_neighbours` for all rows of ``position``.

    position : ndarray, shape (n, 2), float64 — agent (x, z).
    radius : float > 0 — neighbours must be strictly closer than this.
    cell_size : smallest grid cell (default ``radius / 2``).
    """
    position = np.asarray(position)
    if position.ndim != 2 or position.shape[1] != 2:
        raise LociValueError(f"Expected `position` to have shape (n, 2), got {position.shape}.")
    if position.dtype != np.float64 or not position.flags.c_contiguous:
        position = np.ascontiguousarray(position, dtype=np.float64)
    n = position.shape[0]
    if n > grid.order.shape[0] or n > out.count.shape[0]:
        raise LociValueError(f"{n} agents exceed the buffers' capacity "
                             f"(grid {grid.order.shape[0]}, neighbours {out.count.shape[0]}).")
    if not np.isfinite(position).all():
        raise LociValueError("Expected finite agent positions.")
    radius = float(radius)
    if not radius > 0.0:
        raise LociValueError(f"Expected `radius` > 0, got {radius}.")
    cell = radius / 2.0 if cell_size is None else float(cell_size)
    if not cell > 0.0:
        raise LociValueError(f"Expected `cell_size` > 0, got {cell}.")
    build_grid(position, n, cell, grid)
    (query_neighbours_parallel if parallel else query_neighbours)(position, n, grid, radius, out)
    return out


def brute_force_neighbours(position: np.ndarray, radius: float, k: int) -> Neighbours:
    """Reference: all pairwise distances, each row sorted by (distance, index), first ``k`` strictly within ``radius``."""
    p = np.asarray(position, dtype=np.float64)
    n = p.shape[0]
    d = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d, np.inf)
    out = new_neighbours(n, k)
    for i in range(n):
        js = np.lexsort((np.arange(n), d[i]))
        js = js[d[i, js] < radius * radius][:k]
        out.count[i] = js.size
        out.index[i, :js.size] = js
        out.dist_sq[i, :js.size] = d[i, js]
    return out
