"""Thread-parallel variants of the anim-tree program kernels (playhead advance, weights).

:func:`~loci_ecs.kernels.animtree.advance_rows` and :func:`~loci_ecs.kernels.animtree.weights_rows`
walk the template program per actor with scratch sized by the template. The variants here split
the rows into ``PARALLEL_CHUNKS`` chunks over numba's threads and give every chunk its own copy of
that scratch (five template-sized arrays per chunk per call, never per actor); each row's result
is the serial one, bit for bit (rows are independent).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from loci_ecs.kernels.animtree import advance_rows, advance_weights_rows, weights_rows
from loci_ecs.kernels.tables import WeightScratch

__all__ = ["advance_rows_parallel", "weights_rows_parallel", "advance_weights_rows_parallel"]

PARALLEL_CHUNKS = 64  # a constant keeps the kernels cacheable


@njit(cache=True)
def _chunk_scratch(scratch):
    scratch = WeightScratch(*scratch)  # a NamedTuple or a plain tuple in its field order
    return WeightScratch(np.empty_like(scratch.rate), np.empty_like(scratch.wg), np.empty_like(scratch.gw),
                         np.empty_like(scratch.fb), np.empty_like(scratch.kbuf))


@njit(cache=True, parallel=True)
def advance_rows_parallel(rows, m, dt, state, program, sequences, scratch):
    """:func:`~loci_ecs.kernels.animtree.advance_rows` over numba's threads (same arguments, same result)."""
    chunks = min(PARALLEL_CHUNKS, max(m, 1))
    for c in prange(chunks):
        lo = c * m // chunks
        hi = (c + 1) * m // chunks
        advance_rows(rows[lo:hi], hi - lo, dt, state, program, sequences, _chunk_scratch(scratch))


@njit(cache=True, parallel=True)
def weights_rows_parallel(rows, m, state, program, sequences, scratch):
    """:func:`~loci_ecs.kernels.animtree.weights_rows` over numba's threads (same arguments, same result)."""
    chunks = min(PARALLEL_CHUNKS, max(m, 1))
    for c in prange(chunks):
        lo = c * m // chunks
        hi = (c + 1) * m // chunks
        weights_rows(rows[lo:hi], hi - lo, state, program, sequences, _chunk_scratch(scratch))


@njit(cache=True, parallel=True)
def advance_weights_rows_parallel(rows, m, dt, state, program, sequences, scratch):
    """:func:`~loci_ecs.kernels.animtree.advance_weights_rows` over numba's threads (each chunk
    advances its rows, then weighs them: a row's weights read only its own state)."""
    chunks = min(PARALLEL_CHUNKS, max(m, 1))
    for c in prange(chunks):
        lo = c * m // chunks
        hi = (c + 1) * m // chunks
        advance_weights_rows(rows[lo:hi], hi - lo, dt, state, program, sequences, _chunk_scratch(scratch))
