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
    MAX_FADE_MS   3.6e6 ms fades, stage overlaps and stage durations (one hour, as MAX_DT)

Actor scripts (:mod:`loci_ecs.script`) are also bounded in size, so that no file can make
parsing slow (libxml2's RelaxNG validation is quadratic in the number of siblings, so the
children of one element are capped and the total cost stays linear), deep (the compilers
recurse over the tree) or large once ``<use>`` references are expanded:

    SCRIPT_MAX_BYTES     4 MiB   the script file
    SCRIPT_MAX_ELEMENTS  20000   XML elements in one script
    SCRIPT_MAX_CHILDREN  1024    child elements of one element (stages of a sequence, children of
                                 a blend, params, activities, defines)
    SCRIPT_MAX_DEPTH     64      anim-tree nodes from an activity's root to its deepest leaf,
                                 counted through ``<use>`` references
    SCRIPT_MAX_NODES     20000   anim-tree nodes of all activities together once ``<use>`` references are
                                 expanded (spawning compiles every activity into one template)

Script numbers obey the same bounds at parse time (speeds, scales, weights, thresholds and
parameter defaults within ±PARAM_LIMIT; fades, overlaps and durations within [0, MAX_FADE_MS]).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from loci_ecs.errors import LociValueError

__all__ = ["WORLD_LIMIT", "PARAM_LIMIT", "MAX_DT", "MIN_DT", "HEADING_LIMIT", "MAX_FADE_MS", "SCRIPT_MAX_BYTES",
           "SCRIPT_MAX_ELEMENTS", "SCRIPT_MAX_CHILDREN", "SCRIPT_MAX_DEPTH", "SCRIPT_MAX_NODES", "check_bounded",
           "check_dt", "check_blend_weights"]

WORLD_LIMIT = 1e5
PARAM_LIMIT = 1e6
MAX_DT = 3600.0
MIN_DT = 1e-9
HEADING_LIMIT = 1e6
MAX_FADE_MS = 3.6e6
SCRIPT_MAX_BYTES = 4 * 1024 * 1024
SCRIPT_MAX_ELEMENTS = 20_000
SCRIPT_MAX_CHILDREN = 1024
SCRIPT_MAX_DEPTH = 64
SCRIPT_MAX_NODES = 20_000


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


def check_blend_weights(what: str, weights: Any) -> np.ndarray:
    """Blend-weight vectors, shape (..., n_children): each >= 0 with a positive sum, else LociValueError.

    (A negative weight flips a child's contribution; an all-zero vector has no direction to
    normalise, and the blend would fall back to the rest pose.) Returns the weights as float64.
    """
    w = np.asarray(weights, dtype=np.float64)
    rows = w.reshape(-1, w.shape[-1] if w.ndim else 1)
    neg = rows < 0.0
    if np.any(neg):
        bad = rows[np.argmax(np.any(neg, axis=1))]
        raise LociValueError(f"{what} is a blend-weight vector: expected weights >= 0, got {bad.tolist()}.")
    zero = ~(rows.sum(axis=1) > 0.0)
    if np.any(zero):
        bad = rows[np.argmax(zero)]
        raise LociValueError(f"{what} is a blend-weight vector: expected at least one positive weight, got "
                             f"{bad.tolist()}.")
    return w


def _first_bad(v: np.ndarray, limit: float) -> float:
    flat = v.reshape(-1)
    bad = ~np.isfinite(flat) | (np.abs(np.nan_to_num(flat, nan=np.inf)) > limit)
    return float(flat[np.argmax(bad)])
