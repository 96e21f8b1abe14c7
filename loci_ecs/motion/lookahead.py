"""Look-ahead queries: k samples at a fixed interval ahead of a time, plus the root velocity.

A node that wants to react to upcoming motion (foot placement, braking) asks for the poses at
``time + interval * (1..k)``. Looping motions wrap, and the root track is unrolled across the seam
(each wrap adds the cycle's root displacement ``root(duration) - root(0)``), so the velocity
estimate stays correct across the loop point.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
from dataclasses import dataclass

import numpy as np

from loci_ecs.motion.protocol import Motion

__all__ = ["LookAhead", "look_ahead"]


@dataclass(frozen=True)
class LookAhead:
    """times : (k,) clip times queried (unwrapped); rotations : (k, B, 4); root_positions : (k, 3)
    root_velocity : (3,) mean root velocity from ``time`` to the last sample (units per second)."""

    times: np.ndarray
    rotations: np.ndarray
    root_positions: np.ndarray
    root_velocity: np.ndarray


def look_ahead(motion: Motion, time: float, k: int, interval: float, loop: bool = False) -> LookAhead:
    """Sample ``motion`` at ``time + interval * (1..k)``.

    Non-looping motions clamp to ``[0, duration]``. ``interval`` may be negative (look behind).
    """
    k = int(k)
    if k < 1:
        raise LociValueError(f"Expected k >= 1 look-ahead samples, got {k}.")
    interval = float(interval)
    if not np.isfinite(interval) or interval == 0.0:
        raise LociValueError(f"Expected a finite, non-zero look-ahead interval, got {interval!r}.")
    b = int(motion.n_bones)
    d = float(motion.duration)
    rot = np.empty((k + 1, b, 4))
    root = np.empty((k + 1, 3))
    times = float(time) + interval * np.arange(0, k + 1)
    cycle = np.zeros(3)
    if loop and d > 0.0:
        q = np.empty((b, 4))
        p0 = np.empty(3)
        p1 = np.empty(3)
        motion.sample(0.0, q, p0)
        motion.sample(d, q, p1)
        cycle = p1 - p0
    for j, t in enumerate(times):
        if loop and d > 0.0:
            wraps = np.floor(t / d)
            motion.sample(t - wraps * d, rot[j], root[j])
            root[j] += wraps * cycle
        else:
            motion.sample(min(max(t, 0.0), d), rot[j], root[j])
    span = times[-1] - times[0]
    vel = (root[-1] - root[0]) / span
    return LookAhead(times[1:], rot[1:], root[1:], vel)
