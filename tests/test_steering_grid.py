"""Grid neighbour query vs the brute-force reference: the same k-nearest sets within the radius."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loci_ecs.errors import LociValueError
from loci_ecs.steering import brute_force_neighbours, build_grid, find_neighbours, new_grid, new_neighbours


def _same(a, b, n):
    np.testing.assert_array_equal(a.count[:n], b.count[:n])
    np.testing.assert_array_equal(a.index[:n], b.index[:n])
    np.testing.assert_allclose(a.dist_sq[:n], b.dist_sq[:n], rtol=0, atol=0)


@pytest.mark.parametrize("seed,n,box,radius,k", [
    (0, 500, 30.0, 3.0, 10), (1, 300, 5.0, 2.0, 10), (2, 800, 100.0, 4.0, 6), (3, 200, 10.0, 50.0, 12),
    (4, 50, 1000.0, 1.0, 4), (5, 400, 20.0, 1.5, 1),
])
def test_grid_matches_brute_force(seed, n, box, radius, k):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-box, box, (n, 2))
    ref = brute_force_neighbours(pos, radius, k)
    out = find_neighbours(pos, radius, new_grid(n), new_neighbours(n, k))
    _same(out, ref, n)
    par = find_neighbours(pos, radius, new_grid(n), new_neighbours(n, k), parallel=True)
    _same(par, ref, n)


def test_clustered_and_duplicate_positions():
    # clusters, exact duplicates and lattice ties: ties must resolve by index in both
    rng = np.random.default_rng(9)
    lattice = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0)), -1).reshape(-1, 2)
    pos = np.concatenate([lattice, lattice[:20], rng.normal(size=(100, 2)) * 0.3 + 5.0])
    for cell in (0.3, 1.0, 7.0):
        ref = brute_force_neighbours(pos, 2.5, 8)
        out = find_neighbours(pos, 2.5, new_grid(len(pos)), new_neighbours(len(pos), 8), cell_size=cell)
        _same(out, ref, len(pos))


def test_reused_buffers_with_stale_or_garbage_contents_stay_exact():
    # the query's first reach comes from the k-th distance already in `out` (last call's); whatever
    # is there — another scene's lists, zeros, negatives, NaN, huge values — must not change the sets
    rng = np.random.default_rng(11)
    grid, out = new_grid(600), new_neighbours(600, 8)
    scenes = [rng.uniform(0, 40, (600, 2)), rng.uniform(0, 8, (600, 2)), rng.normal(size=(600, 2)) * 3.0,
              np.round(rng.uniform(0, 10, (600, 2)))]  # sparse, dense, clustered, with many ties
    fills = [None, 0.0, -1.0, np.nan, 1e300, 1e-12]
    for pos in scenes:
        ref = brute_force_neighbours(pos, 2.5, 8)
        for fill in fills:
            if fill is not None:
                out.dist_sq[:] = fill
            find_neighbours(pos, 2.5, grid, out)
            _same(out, ref, 600)
        # and the steady state: the same scene moved a little, buffers kept from the last call
        moved = pos + rng.normal(size=pos.shape) * 0.05
        find_neighbours(moved, 2.5, grid, out)
        _same(out, brute_force_neighbours(moved, 2.5, 8), 600)


def test_tiny_cell_budget_enlarges_cells_and_stays_exact():
    rng = np.random.default_rng(4)
    pos = rng.uniform(-500, 500, (300, 2))
    grid = new_grid(300, max_cells=16)
    out = find_neighbours(pos, 60.0, grid, new_neighbours(300, 5), cell_size=0.5)
    assert grid.header[2] > 0.5 and grid.header[3] * grid.header[4] <= 16
    _same(out, brute_force_neighbours(pos, 60.0, 5), 300)


def test_counting_sort_is_a_stable_permutation_by_cell():
    rng = np.random.default_rng(2)
    pos = rng.uniform(0, 10, (1000, 2))
    grid = new_grid(1000)
    build_grid(pos, 1000, 1.0, grid)
    order = grid.order
    assert sorted(order) == list(range(1000))
    cells = grid.cell_of[order]
    assert np.all(np.diff(cells) >= 0)
    same_cell = np.diff(cells) == 0
    assert np.all(np.diff(order)[same_cell] > 0)  # stable: by index inside a cell
    np.testing.assert_array_equal(grid.sorted_position, pos[order])
    counts = np.bincount(grid.cell_of, minlength=int(grid.header[3] * grid.header[4]))
    np.testing.assert_array_equal(np.diff(grid.cell_start[:counts.size + 1]), counts)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 120), st.floats(0.1, 40.0), st.floats(0.05, 10.0), st.integers(0, 12), st.integers(0, 2**31))
def test_property_grid_equals_brute_force(n, box, radius, k, seed):
    pos = np.random.default_rng(seed).uniform(-box, box, (n, 2))
    ref = brute_force_neighbours(pos, radius, k)
    out = find_neighbours(pos, radius, new_grid(n), new_neighbours(n, k))
    _same(out, ref, n)


def test_reference_comparison_can_fail():
    # negative control: moving one agent changes someone's neighbour set
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 10, (200, 2))
    ref = brute_force_neighbours(pos, 2.0, 6)
    moved = pos.copy()
    moved[0] += 0.7
    out = find_neighbours(moved, 2.0, new_grid(200), new_neighbours(200, 6))
    assert not np.array_equal(out.index, ref.index)


def test_bad_inputs_raise():
    with pytest.raises(LociValueError, match="shape"):
        find_neighbours(np.zeros((3, 3)), 1.0, new_grid(3), new_neighbours(3, 2))
    with pytest.raises(LociValueError, match="capacity"):
        find_neighbours(np.zeros((5, 2)), 1.0, new_grid(3), new_neighbours(3, 2))
    with pytest.raises(LociValueError, match="finite"):
        find_neighbours(np.full((3, 2), np.nan), 1.0, new_grid(3), new_neighbours(3, 2))
    with pytest.raises(LociValueError, match="radius"):
        find_neighbours(np.zeros((3, 2)), 0.0, new_grid(3), new_neighbours(3, 2))
