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

__all__ = ["wrap_time", "frame_pair", "sample_clips"]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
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


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def frame_pair(t, duration, loop, n_frames, frame_time):
    """(i0, i1, u): the two frames around playhead ``t`` and the lerp fraction, as in :func:`wrap_time`."""
    lt = wrap_time(t, duration, loop)
    f = lt / frame_time
    i0 = int(np.floor(f))
    if i0 > n_frames - 1:
        i0 = n_frames - 1
    if i0 < 0:
        i0 = 0
    u = f - i0
    i1 = i0 + 1
    if i1 > n_frames - 1:
        i1 = n_frames - 1
        u = 0.0
    if u < 0.0:
        u = 0.0
    if u > 1.0:
        u = 1.0
    return i0, i1, u


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def sample_clips(lib_rotations, lib_root, clip_offset, clip_n_frames, clip_frame_time, clip_duration,
                 clip, time, loop, n, out_rotations, out_root):
    """Sample one clip per actor.

    lib_rotations : (total_frames, B, 4) f32; lib_root : (total_frames, 3) f32 (a ClipLibrary's)
    clip_offset, clip_n_frames : (C,) int; clip_frame_time, clip_duration : (C,) f64
    clip : (>=n,) int32 clip id per actor; time : (>=n,) f64 unwrapped playhead; loop : (>=n,) bool
    out_rotations : (>=n, B, 4) f32 — normalised nlerp of the two frames; out_root : (>=n, 3) f32
    Returns out_rotations.
    """
    nb = lib_rotations.shape[1]
    for a in range(n):
        c = clip[a]
        i0, i1, u = frame_pair(time[a], clip_duration[c], loop[a], clip_n_frames[c], clip_frame_time[c])
        r0 = clip_offset[c] + i0
        r1 = clip_offset[c] + i1
        v = 1.0 - u
        for b in range(nb):
            x = v * lib_rotations[r0, b, 0] + u * lib_rotations[r1, b, 0]
            y = v * lib_rotations[r0, b, 1] + u * lib_rotations[r1, b, 1]
            z = v * lib_rotations[r0, b, 2] + u * lib_rotations[r1, b, 2]
            w = v * lib_rotations[r0, b, 3] + u * lib_rotations[r1, b, 3]
            inv = 1.0 / np.sqrt(x * x + y * y + z * z + w * w)
            out_rotations[a, b, 0] = x * inv
            out_rotations[a, b, 1] = y * inv
            out_rotations[a, b, 2] = z * inv
            out_rotations[a, b, 3] = w * inv
        for k in range(3):
            out_root[a, k] = v * lib_root[r0, k] + u * lib_root[r1, k]
    return out_rotations
