"""When the kernels spread rows over threads.

Every hot kernel that runs per actor has a serial and a ``*_parallel`` variant (numba ``prange``
over actor rows, bit-identical results). Systems pick the parallel one only when numba has more
than one thread (``numba.set_num_threads`` or ``NUMBA_NUM_THREADS``) and the batch is big enough
to pay for waking the workers.
"""

from __future__ import annotations

import numba

__all__ = ["PARALLEL_MIN_ROWS", "parallel_rows", "set_threads"]

PARALLEL_MIN_ROWS = 512


def parallel_rows(n: int) -> bool:
    """True when a batch of ``n`` rows should use the parallel kernel variants."""
    return n >= PARALLEL_MIN_ROWS and numba.get_num_threads() > 1


def set_threads(k: int) -> int:
    """Use ``k`` numba threads (clamped to what numba was started with); returns the count in force."""
    numba.set_num_threads(max(1, min(int(k), numba.config.NUMBA_NUM_THREADS)))
    return numba.get_num_threads()
