"""Inertialized switches of a blended pose (Bollo's inertialization, batched over actors).

A switch that jumps the animation (an activity change with no crossfade) is hidden by offsets:
at the switch, each bone stores the rotation offset from the new pose to the pose the actor was
showing, ``off = log(shown_prev * conj(new))`` (a rotation vector), with the shown pose's own
angular velocity as the offset's rate (the new animation's velocity is taken as 0 at that
instant, as Bollo does), and the root height likewise. Every frame the offsets decay as a
critically damped spring (half-life ``h`` s, :func:`loci_ecs.kernels.spring.decay_spring`)
and are applied on top of the pose the blend made: ``shown = exp(off) * blended``. Nothing
allocates; rows without a pending switch only decay and apply their (soon zero) offsets. The
spring and offset maths is :mod:`loci_ecs.kernels.spring`'s, shared with motion matching's
:mod:`loci_ecs.matching.inertialize`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from loci_ecs.kernels.spring import (apply_rotation_offset, decay_rotation_offset, decay_spring, qmul, quat_log_vec,
                                     store_rotation_offset)

__all__ = ["SwitchState", "inertialize_blended"]


class SwitchState(NamedTuple):
    """Per-actor inertialization state (N actors, B bones).

    shown : (N, B, 4) float32 -- the pose shown last frame ; shown_w : (N, B, 3) float32 -- its
    angular velocity (rad/s) ; offset, offset_v : (N, B, 3) float32 -- rotation offsets and rates ;
    height : (N, 4) float32 -- shown root height, its rate, height offset, its rate ;
    pending : (N,) bool -- a switch happened: store offsets this frame ; halflife : (N,) float32 s ;
    ready : (N,) bool -- False until the row's first frame (which only records what it shows)
    """

    shown: np.ndarray
    shown_w: np.ndarray
    offset: np.ndarray
    offset_v: np.ndarray
    height: np.ndarray
    pending: np.ndarray
    halflife: np.ndarray
    ready: np.ndarray


@njit(cache=True)
def inertialize_blended(state, local_rotations, root_positions, n, dt):
    """Apply switch offsets to the blended pose of rows ``[0, n)`` in place.

    local_rotations : (cap, B, 4) float32 -- the blend's output, overwritten with the shown pose
    root_positions : (cap, 3) float32 -- in-place root (height in [:, 1]), likewise
    state : SwitchState (updated) ; dt : s
    """
    nb = local_rotations.shape[1]
    for a in range(n):
        h = state.halflife[a]
        if not state.ready[a]:  # a new row: nothing shown before, so nothing to hide
            for b in range(nb):
                for k in range(4):
                    state.shown[a, b, k] = local_rotations[a, b, k]
                for k in range(3):
                    state.shown_w[a, b, k] = 0.0
                    state.offset[a, b, k] = 0.0
                    state.offset_v[a, b, k] = 0.0
            state.height[a, 0] = root_positions[a, 1]
            state.height[a, 1] = 0.0
            state.height[a, 2] = 0.0
            state.height[a, 3] = 0.0
            state.pending[a] = False
            state.ready[a] = True
            continue
        if state.pending[a]:
            for b in range(nb):
                store_rotation_offset(state.shown[a, b], local_rotations[a, b], state.offset[a, b])
                for k in range(3):
                    state.offset_v[a, b, k] = state.shown_w[a, b, k]
            state.height[a, 2] = state.height[a, 0] - root_positions[a, 1]
            state.height[a, 3] = state.height[a, 1]
            state.pending[a] = False
        for b in range(nb):
            decay_rotation_offset(state.offset[a, b], state.offset_v[a, b], h, dt)
            x, y, z, w = apply_rotation_offset(state.offset[a, b], local_rotations[a, b])
            inv = 1.0 / np.sqrt(x * x + y * y + z * z + w * w)
            x *= inv
            y *= inv
            z *= inv
            w *= inv
            s = state.shown[a, b]
            if dt > 0.0:  # the shown pose's angular velocity, for a later switch
                dx, dy, dz, dw = qmul(x, y, z, w, -s[0], -s[1], -s[2], s[3])
                wx, wy, wz = quat_log_vec(dx, dy, dz, dw)
                state.shown_w[a, b, 0] = wx / dt
                state.shown_w[a, b, 1] = wy / dt
                state.shown_w[a, b, 2] = wz / dt
            s[0] = x
            s[1] = y
            s[2] = z
            s[3] = w
            local_rotations[a, b, 0] = x
            local_rotations[a, b, 1] = y
            local_rotations[a, b, 2] = z
            local_rotations[a, b, 3] = w
        x_, v_ = decay_spring(state.height[a, 2], state.height[a, 3], h, dt)
        state.height[a, 2] = x_
        state.height[a, 3] = v_
        y_new = root_positions[a, 1] + x_
        if dt > 0.0:
            state.height[a, 1] = (y_new - state.height[a, 0]) / dt
        state.height[a, 0] = y_new
        root_positions[a, 1] = y_new
    return state
