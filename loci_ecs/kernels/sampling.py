"""Batched clip sampling: gather two packed frames per (actor, bone) and nlerp between them.

A playhead is clip-local and unwrapped; :func:`wrap_time` applies the loop (``t mod duration``)
or the clamp (``[0, duration]``) only here, when sampling. The clip library makes every bone's
track hemisphere-continuous (``dot(f_k, f_k+1) >= 0``) when packing, so the lerp between two
neighbouring frames needs no sign test.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# fast-math without nnan/ninf: the NaN/zero guards below must stay real
_FAST = {"contract", "afn", "arcp", "reassoc", "nsz"}

__all__ = ["wrap_time", "frame_pair", "clamped_cell"]


@njit(cache=True, error_model="numpy", inline="always")
def clamped_cell(x, last):
    """(i, f): the cell ``i = floor(x)`` clamped to ``[0, last]`` and the fraction ``x - i`` within
    it (outside the clamp the fraction runs past [0, 1), which callers of edge cells rely on)."""
    i = int(np.floor(x))
    if i > last:
        i = last
    if i < 0:
        i = 0
    return i, x - i


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def wrap_time(t, duration, loop):
    """Clip-local time actually sampled: ``t mod duration`` (loop) or ``clip(t, 0, duration)``."""
    if duration <= 0.0:
        return 0.0
    if loop:
        r = t - np.floor(t / duration) * duration
        if r >= duration or r < 0.0:  # rounding at exact multiples
            r = 0.0
        return r
    if t < 0.0:
        return 0.0
    if t > duration:
        return duration
    return t


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def frame_pair(t, duration, loop, n_frames, frame_time):
    """(i0, i1, u): the two frames around playhead ``t`` and the lerp fraction, as in :func:`wrap_time`."""
    lt = wrap_time(t, duration, loop)
    i0, u = clamped_cell(lt / frame_time, n_frames - 1)
    i1 = i0 + 1
    if i1 > n_frames - 1:
        i1 = n_frames - 1
        u = 0.0
    if u < 0.0:
        u = 0.0
    if u > 1.0:
        u = 1.0
    return i0, i1, u
