"""When the kernels spread rows over threads.

Every hot kernel that runs per actor has a serial and a ``*_parallel`` variant (numba ``prange``
over actor rows, bit-identical results). Systems pick the parallel one only when numba has more
than one thread (``numba.set_num_threads`` or ``NUMBA_NUM_THREADS``) and the batch is big enough
to pay for waking the workers.

Waiting workers sleep. numba's OpenMP layer (libgomp) by default lets idle workers spin; on a
machine whose cores are shared with other processes a spinning or descheduled worker turned
every parallel region of a 1,000-actor B1 frame into a ~16-20 ms stall (two threads: 48-57 ms
per frame against 1.1 ms on one). ``OMP_WAIT_POLICY=PASSIVE`` (workers block instead) removed the
stalls; this module sets it *unless the user already chose one*, at import, which is before numba
loads its threading layer (it does so at the first parallel call). The ``workqueue`` layer
(``NUMBA_THREADING_LAYER=workqueue``) behaved the same as PASSIVE in that measurement.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before numba's OpenMP layer loads; see above

import numba  # noqa: E402

__all__ = ["PARALLEL_MIN_ROWS", "LIGHT_PARALLEL_MIN_ROWS", "parallel_rows", "set_threads"]

PARALLEL_MIN_ROWS = 512         # heavy per-row kernels (blend, local-to-model) pay from here
LIGHT_PARALLEL_MIN_ROWS = 8192  # light ones (playheads, weights, root motion) only from here:
                                # at 1,000 actors x 2 threads they measured 3x slower than serial


def parallel_rows(n: int, min_rows: int = PARALLEL_MIN_ROWS) -> bool:
    """True when a batch of ``n`` rows should use the parallel kernel variants (``min_rows``:
    :data:`PARALLEL_MIN_ROWS` for heavy kernels, :data:`LIGHT_PARALLEL_MIN_ROWS` for light ones)."""
    return n >= min_rows and numba.get_num_threads() > 1


def set_threads(k: int) -> int:
    """Use ``k`` numba threads (clamped to what numba was started with); returns the count in force."""
    numba.set_num_threads(max(1, min(int(k), numba.config.NUMBA_NUM_THREADS)))
    return numba.get_num_threads()
