"""Documented bounds for values that enter the float32 run-time banks, checked at the boundary.

Run-time buffers are float32 (largest finite value ~3.4e38, 24-bit mantissa). A value that is
finite in float64 can still overflow them (1e39) or turn a pose into noise (a world coordinate of
1e12 m has a float32 spacing of 65 km), so spawning, parameters and stepping refuse values outside
these bounds with a :class:`~loci_ecs.errors.LociValueError` that names the value and the bound:

    WORLD_LIMIT   1e5 m    |x|, |y|, |z| of an actor's position (float32 spacing there: 8 mm)
    PARAM_LIMIT   1e6      |value| of an anim-tree parameter (speeds, weights, offsets, blend x)
    MAX_DT        3600 s   one step; also no negative dt
    MIN_DT        1e-9 s   the smallest non-zero step (a subnormal dt would overflow rates)
    HEADING_LIMIT 1e6 rad  |heading| at spawn (stored wrapped to (-pi, pi])
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from loci_ecs.errors import LociValueError

__all__ = ["WORLD_LIMIT", "PARAM_LIMIT", "MAX_DT", "MIN_DT", "HEADING_LIMIT", "check_bounded", "check_dt"]

WORLD_LIMIT = 1e5
PARAM_LIMIT = 1e6
MAX_DT = 3600.0
MIN_DT = 1e-9
HEADING_LIMIT = 1e6


def check_bounded(what: str, values: Any, limit: float) -> np.ndarray:
    """``values`` as float64, or LociValueError when any is non-finite or beyond ``±limit``."""
    v = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise LociValueError(f"{what} must be finite, got {_first_bad(v, limit)!r}.")
    if v.size and float(np.max(np.abs(v))) > limit:
        raise LociValueError(f"{what} must lie within ±{limit:g}, got {_first_bad(v, limit)!r}.")
    return v


def check_dt(dt: Any) -> float:
    """A step length in seconds: 0, or within [MIN_DT, MAX_DT]."""
    try:
        d = float(dt)
    except (TypeError, ValueError):
        raise LociValueError(f"Expected dt as a number of seconds, got {dt!r}.") from None
    if not math.isfinite(d) or d < 0.0 or d > MAX_DT or 0.0 < d < MIN_DT:
        raise LociValueError(f"Expected dt = 0 or within [{MIN_DT:g}, {MAX_DT:g}] seconds, got {dt!r}.")
    return d


def _first_bad(v: np.ndarray, limit: float) -> float:
    flat = v.reshape(-1)
    bad = ~np.isfinite(flat) | (np.abs(np.nan_to_num(flat, nan=np.inf)) > limit)
    return float(flat[np.argmax(bad)])
