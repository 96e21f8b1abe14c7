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

A core taken by another process. PASSIVE keeps a parallel frame from stalling, but it still
waits for its slowest worker: at 10,000 B1 actors on this 2-core machine, with a busy loop on one
core, the two-thread frame measured 10.4 ms (p90 14.4) against 8.7 ms on one thread and 6.5 ms
on two with both cores free. :class:`ThreadGovernor` (``Simulation(adaptive_threads=True)``) runs
each frame on whichever of one thread and all threads was faster in its recent frames: it plays
a few frames in each, keeps the faster, and tries the other again every few seconds. Results do
not change (the serial and parallel kernels agree bit for bit); only the speed does.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before numba's OpenMP layer loads; see above

from collections import deque  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from loci_ecs.errors import LociValueError  # noqa: E402

__all__ = ["PARALLEL_MIN_ROWS", "LIGHT_PARALLEL_MIN_ROWS", "ThreadGovernor", "parallel_rows", "set_threads"]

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


class ThreadGovernor:
    """Runs each frame on the faster of one thread and ``threads`` threads, from measured frame times.

    Call :meth:`begin` before a frame (it sets numba's thread count) and :meth:`end` with the
    frame's wall time after it. The governor keeps the last ``probe`` frame times of each count.

    - At first, and again every ``recheck`` frames, it plays ``probe`` frames on the count it is
      not using, then keeps the count with the lower median. Several threads must beat one
      thread by ``margin`` (a median at most ``margin`` times one thread's) to be kept.
    - While on several threads, ``probe // 2`` frames in a row slower than ``spike`` times the
      one-thread median (a core was taken) switch to one thread at once.

    threads : the count to use when it pays (default: what numba was started with).
    """

    def __init__(self, threads: int | None = None, probe: int = 8, recheck: int = 300, margin: float = 0.95,
                 spike: float = 1.25):
        top = numba.config.NUMBA_NUM_THREADS if threads is None else int(threads)
        if top < 1 or probe < 2 or recheck < probe or not (0.0 < margin <= 1.0) or not spike >= 1.0:
            raise LociValueError(f"Expected threads >= 1, probe >= 2, recheck >= probe, 0 < margin <= 1 and "
                             f"spike >= 1; got {threads!r}, {probe!r}, {recheck!r}, {margin!r}, {spike!r}.")
        self.counts = (1, max(1, min(top, numba.config.NUMBA_NUM_THREADS)))
        self.probe, self.recheck, self.margin, self.spike = int(probe), int(recheck), float(margin), float(spike)
        self.times = {k: deque(maxlen=self.probe) for k in self.counts}
        self.current = self.counts[1]  # the count the next frame runs on
        self.keep = self.current       # the count chosen; ``current`` differs while probing the other
        self.since = 0                 # frames since the last decision
        self.slow = 0                  # consecutive spiking frames on several threads
        self.switches = 0

    def begin(self) -> int:
        """Set numba's thread count for the next frame; returns it."""
        numba.set_num_threads(self.current)
        return self.current

    def median(self, k: int) -> float:
        """Median of the recent frame times on ``k`` threads (inf before any)."""
        t = self.times[k]
        return float(np.median(t)) if t else float("inf")

    def end(self, seconds: float) -> None:
        """Record the frame that :meth:`begin` started (``seconds`` of wall time) and pick the next count."""
        if self.counts[0] == self.counts[1]:
            return
        one, many = self.counts
        self.times[self.current].append(float(seconds))
        self.since += 1
        if self.current != self.keep:  # probing the other count
            if self.since >= self.probe:
                self._decide()
            return
        if self.current == many and len(self.times[one]) and seconds > self.spike * self.median(one):
            self.slow += 1
            if self.slow >= max(1, self.probe // 2):
                self._choose(one)
                return
        else:
            self.slow = 0
        other = one if self.current == many else many
        unmeasured = len(self.times[other]) < self.probe and len(self.times[self.current]) >= self.probe
        if unmeasured or self.since >= self.recheck:
            self.times[other].clear()
            self.current = other
            self.since = 0

    def _decide(self) -> None:
        one, many = self.counts
        self._choose(many if self.median(many) <= self.margin * self.median(one) else one)

    def _choose(self, k: int) -> None:
        if k != self.keep:
            self.switches += 1
        self.keep = self.current = k
        self.since = 0
        self.slow = 0
