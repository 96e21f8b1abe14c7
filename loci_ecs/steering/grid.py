"""Neighbour search for steering: a uniform grid over the XZ ground plane, rebuilt every frame.

:func:`build_grid` bins all agents by cell with one counting sort (count, exclusive prefix sum,
scatter) into the caller-owned buffers of a :class:`GridBuffers`; :func:`query_neighbours` then
gives every agent its ``k`` nearest other agents strictly within ``radius``, sorted by
``(distance, index)``. Agents are queried in cell order. Each query first guesses how far its
k-th neighbour is (its own k-th distance of the last call, else the previous agent's, with some
slack), gathers everyone nearer than that from the square of cells around it without
data-dependent branches (a column of cells is one contiguous run of the sorted positions), and
ranks the candidates by counting; when fewer than ``k`` fall inside the guess it looks again out
to ``radius``. The guess only sets how much is read: the sets are exactly the brute-force ones.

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
_GUESS_SLACK = 1.15  # first reach of a query: this times the previous agent's k-th distance
_OWN_SLACK = 1.1  # squared-distance slack on an agent's own k-th distance of the last call
_GATHER_CAP = 64  # candidate buffer of a query
_RANK_MAX = 24  # most candidates ranked by counting (quadratic); more go to insertion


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
def _scan(s, reach, radius_sq, k, geo, cell_start, order, sp, lj, ld):
    """Candidates of sorted slot ``s`` within ``reach`` (or nearer than the k-th found so far).

    Visits the columns of cells (``ix`` fixed: one contiguous run of ``sp``) from the agent's
    own column outwards, each over the z-range where the disk still reaches it; the disk shrinks
    to the k-th distance once ``k`` candidates are held. ``lj``/``ld``: (k,) the kept original
    indices / squared distances sorted by (distance, index). Returns the count kept.
    """
    x0 = geo[0]
    z0 = geo[1]
    cell = geo[2]
    inv = geo[3]
    margin = geo[4]
    nx = int(geo[5])
    nz = int(geo[6])
    px = sp[s, 0]
    pz = sp[s, 1]
    cx = min(int((px - x0) * inv), nx - 1)
    reach_sq = reach * reach
    cnt = 0
    thr = radius_sq  # strict bound until k are held, then the k-th (distance, index), inclusive
    left_done = False
    right_done = False
    o = 0
    while not (left_done and right_done):
        # columns in the order cx, cx + 1, cx - 1, cx + 2, cx - 2, ...
        if o == 0:
            ix = cx
        elif o > 0:
            if right_done:
                o = -o
                continue
            ix = cx + o
        else:
            if left_done:
                o = -o + 1
                continue
            ix = cx + o
        bound = reach_sq if (cnt < k or thr > reach_sq) else thr
        r = np.sqrt(bound) + margin
        if o > 0:
            dx = x0 + ix * cell - px
            if ix >= nx or dx - margin > r:
                right_done = True
                o = -o
                continue
        elif o < 0:
            dx = px - (x0 + (ix + 1) * cell)
            if ix < 0 or dx - margin > r:
                left_done = True
                o = -o + 1
                continue
        else:
            dx = 0.0
        dx = max(dx - margin, 0.0)
        half = np.sqrt(max(r * r - dx * dx, 0.0)) + margin
        lo = int((pz - half - z0) * inv)
        hi = int((pz + half - z0) * inv)
        if lo < 0:
            lo = 0
        if hi > nz - 1:
            hi = nz - 1
        if lo <= hi:
            base = ix * nz
            for t in range(cell_start[base + lo], cell_start[base + hi + 1]):
                if t == s:
                    continue
                ex = sp[t, 0] - px
                ez = sp[t, 1] - pz
                d = ex * ex + ez * ez
                if cnt < k:
                    if d < radius_sq:
                        j = order[t]
                        p = cnt
                        while p > 0 and (d < ld[p - 1] or (d == ld[p - 1] and j < lj[p - 1])):
                            lj[p] = lj[p - 1]
                            ld[p] = ld[p - 1]
                            p -= 1
                        lj[p] = j
                        ld[p] = d
                        cnt += 1
                        if cnt == k:
                            thr = ld[k - 1]
                elif d <= thr:
                    j = order[t]
                    if d < thr or j < lj[k - 1]:
                        p = k - 1
                        while p > 0 and (d < ld[p - 1] or (d == ld[p - 1] and j < lj[p - 1])):
                            lj[p] = lj[p - 1]
                            ld[p] = ld[p - 1]
                            p -= 1
                        lj[p] = j
                        ld[p] = d
                        thr = ld[k - 1]
        if o == 0:
            o = 1
        elif o > 0:
            o = -o
        else:
            o = -o + 1
    return cnt


@njit(cache=True, error_model="numpy")
def _geometry(grid, radius):
    """(origin x, origin z, cell, 1 / cell, rounding margin, nx, nz) of a built grid."""
    header = grid.header
    geo = np.empty(7)
    geo[0] = header[_OX]
    geo[1] = header[_OZ]
    geo[2] = header[_CELL]
    geo[3] = 1.0 / header[_CELL]
    # widen every reach by far more than the rounding of the coordinates, so no cell is missed
    geo[4] = 1e-9 * (1.0 + abs(header[_OX]) + abs(header[_OZ]) + (header[_NX] + header[_NZ]) * header[_CELL]
                     + radius)
    geo[5] = header[_NX]
    geo[6] = header[_NZ]
    return geo


@njit(cache=True, error_model="numpy", inline="always")
def _gather(s, tau, geo, cell_start, order, sp, bd, bj):
    """Every other agent strictly nearer than ``sqrt(tau)`` to sorted slot ``s``, unsorted.

    Walks the square of cells around the disk (each column of cells is one contiguous run of
    ``sp``) without data-dependent branches: every distance is written, and the write cursor
    only advances for a candidate. Writes ``bd``/``bj`` (squared distance / original index);
    returns the candidate count, which may exceed ``bd.shape[0]`` (then the buffers are invalid).
    """
    x0 = geo[0]
    z0 = geo[1]
    inv = geo[3]
    margin = geo[4]
    nx = int(geo[5])
    nz = int(geo[6])
    cap = bd.shape[0] - 1
    px = sp[s, 0]
    pz = sp[s, 1]
    reach = np.sqrt(tau) + margin
    lo_x = max(int((px - reach - x0) * inv), 0)
    hi_x = min(int((px + reach - x0) * inv), nx - 1)
    lo_z = max(int((pz - reach - z0) * inv), 0)
    hi_z = min(int((pz + reach - z0) * inv), nz - 1)
    c = 0
    if lo_z > hi_z:
        return c
    for ix in range(lo_x, hi_x + 1):
        base = ix * nz
        for t in range(cell_start[base + lo_z], cell_start[base + hi_z + 1]):
            ex = sp[t, 0] - px
            ez = sp[t, 1] - pz
            d = ex * ex + ez * ez
            w = min(c, cap)
            bd[w] = d
            bj[w] = order[t]
            c += (d < tau) & (t != s)
    return c


@njit(cache=True, error_model="numpy", inline="always")
def _select(c, k, bd, bj, lj, ld):
    """The min(c, k) smallest of ``bd[:c]`` by (distance, index) into ``lj``/``ld`` (length k + 1), sorted.

    Each candidate's rank is the number of candidates before it, a branch-free count of nearer
    ones (plus, only where a distance repeats, the equal ones of lower index); ranks are distinct
    because indices are, so every rank below ``k`` lands in its own slot (slot ``k`` takes the rest).
    """
    for a in range(c):
        da = bd[a]
        r = 0
        e = 0
        for b in range(c):
            db = bd[b]
            r += db < da
            e += db == da
        if e > 1:
            ja = bj[a]
            for b in range(c):
                r += (bd[b] == da) & (bj[b] < ja)
        w = min(r, k)
        lj[w] = bj[a]
        ld[w] = da
    return min(c, k)


@njit(cache=True, error_model="numpy")
def _query_rows(lo, hi, grid, geo, radius, index, dist_sq, count, lj, ld, bd, bj):
    """k nearest of the agents in sorted slots ``lo..hi-1`` into rows ``order[s]`` of the outputs."""
    k = index.shape[1]
    radius_sq = radius * radius
    cell_start = grid.cell_start
    order = grid.order
    sp = grid.sorted_position
    cap = bd.shape[0]
    # the previous slot's k-th distance predicts this one's (cell order keeps them close)
    guess = radius_sq
    for s in range(lo, hi):
        i = order[s]
        cnt = 0
        if k > 0:
            last = dist_sq[i, k - 1]
            # this row's k-th distance of the last call (agents move little per frame), else the
            # previous slot's; either only decides how far to look first, never the result
            tau = min(radius_sq, last * _OWN_SLACK if last < np.inf else guess)
            c = _gather(s, tau, geo, cell_start, order, sp, bd, bj)
            if c < k and tau < radius_sq:
                # fewer than k nearer than the guess: the k-th lies beyond it
                tau = radius_sq
                c = _gather(s, tau, geo, cell_start, order, sp, bd, bj)
            if c <= cap and c <= _RANK_MAX:
                cnt = _select(c, k, bd, bj, lj, ld)
            else:
                # many candidates (a wide guess in a dense crowd): keep-sorted insertion instead
                cnt = _scan(s, np.sqrt(tau), tau, k, geo, cell_start, order, sp, lj, ld)
            if cnt == k:
                g = np.sqrt(ld[k - 1]) * _GUESS_SLACK
                guess = g * g
            else:
                guess = radius_sq
        for q in range(cnt):
            index[i, q] = lj[q]
            dist_sq[i, q] = ld[q]
        for q in range(cnt, k):
            index[i, q] = -1
            dist_sq[i, q] = np.inf
        count[i] = cnt


@njit(cache=True, error_model="numpy")
def query_neighbours(position, n, grid, radius, out):
    """k nearest neighbours (k = ``out.index.shape[1]``) strictly within ``radius`` of each agent.

    position : (>=n, 2) f64, the positions the grid was built from (the query reads the grid's
    ``sorted_position`` copy); grid : GridBuffers after :func:`build_grid`; out : Neighbours,
    rows ``0..n-1`` written. Returns ``out``.
    """
    k = out.index.shape[1]
    geo = _geometry(grid, radius)
    _query_rows(0, n, grid, geo, radius, out.index, out.dist_sq, out.count, np.empty(k + 1, np.int64),
                np.empty(k + 1), np.empty(_GATHER_CAP), np.empty(_GATHER_CAP, np.int64))
    return out


@njit(cache=True, error_model="numpy", parallel=True)
def query_neighbours_parallel(position, n, grid, radius, out):
    """:func:`query_neighbours` with sorted slots spread over numba threads (identical results)."""
    index = out.index
    dist_sq = out.dist_sq
    count = out.count
    k = index.shape[1]
    geo = _geometry(grid, radius)
    chunk = (n + PARALLEL_CHUNKS - 1) // PARALLEL_CHUNKS
    for c in prange(PARALLEL_CHUNKS):
        lo = c * chunk
        hi = min(n, lo + chunk)
        if lo < hi:
            _query_rows(lo, hi, grid, geo, radius, index, dist_sq, count, np.empty(k + 1, np.int64), np.empty(k + 1),
                        np.empty(_GATHER_CAP), np.empty(_GATHER_CAP, np.int64))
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
