"""Inertialization: batched offsets that hide a switch and decay with a critically damped spring.

At a switch (``transition``) each bone stores the rotation offset between the pose the actor was
showing (the *source*, offsets included) and the destination frame, ``off = src * conj(dst)`` as a
rotation vector, and the angular-velocity offset ``src_w - dst_w``. Four root channels (root
height, root (vx, vz) in the heading frame, yaw rate) store value and rate offsets the same way.
Every frame (``update``) the offsets decay as a critically damped spring with a per-actor
half-life (Holden's ``decay_spring_damper_exact``) and are applied to the playing animation:
``out = exp(off) * dst``, ``out_w = dst_w + off_w``. The shown pose therefore keeps its position
and velocity across the switch and then converges to the destination animation.

The spring and quaternion-offset maths is owned by :mod:`loci_ecs.kernels.spring` (shared with the
activity-switch inertializer, :mod:`loci_ecs.kernels.inertial`); ``decay_spring``, ``quat_exp_vec``
and ``quat_log_vec`` are re-exported here for existing callers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from loci_ecs.kernels.spring import (apply_rotation_offset, decay_rotation_offset, decay_spring, qmul, quat_exp_vec,
                                     quat_exp_vec_fast, quat_log_vec, spring_coefficients, store_rotation_offset)

__all__ = [
    "DEFAULT_HALFLIFE", "SETTLED", "N_ROOT_CHANNELS", "PoseBuffers", "InertialState", "pose_buffers", "inertial_state",
    "inertialize_transition", "inertialize_update", "decay_spring", "quat_exp_vec", "quat_log_vec",
]

DEFAULT_HALFLIFE = 0.1
SETTLED = 1e-7  # rad (and rad/s, units, units/s): offsets this small are dropped (float32 poses resolve ~6e-8)
N_ROOT_CHANNELS = 4  # root height, root vx, root vz (heading frame), yaw rate


class PoseBuffers(NamedTuple):
    """A pose and its rates for N actors (B bones).

    rotations : (N, B, 4) float32 — local rotations (x, y, z, w), root heading removed
    angular_velocity : (N, B, 3) float32 — rad/s, ``q' = exp(w dt) q``
    root : (N, 4) float32 — root height, root vx, vz (heading frame, units/s), yaw rate (rad/s)
    root_rate : (N, 4) float32 — time derivative of ``root`` (height velocity; the rest are kept 0)
    """

    rotations: np.ndarray
    angular_velocity: np.ndarray
    root: np.ndarray
    root_rate: np.ndarray


class InertialState(NamedTuple):
    """Per-actor offsets (N actors, B bones).

    rot_offset, rot_offset_vel : (N, B, 3) float32 — rotation-vector offset and its rate
    root_offset, root_offset_vel : (N, 4) float32
    """

    rot_offset: np.ndarray
    rot_offset_vel: np.ndarray
    root_offset: np.ndarray
    root_offset_vel: np.ndarray


def pose_buffers(n_actors: int, n_bones: int) -> PoseBuffers:
    """Zeroed :class:`PoseBuffers` (identity rotations)."""
    rot = np.zeros((n_actors, n_bones, 4), np.float32)
    rot[..., 3] = 1.0
    return PoseBuffers(rot, np.zeros((n_actors, n_bones, 3), np.float32),
                       np.zeros((n_actors, N_ROOT_CHANNELS), np.float32),
                       np.zeros((n_actors, N_ROOT_CHANNELS), np.float32))


def inertial_state(n_actors: int, n_bones: int) -> InertialState:
    """Zero offsets."""
    return InertialState(np.zeros((n_actors, n_bones, 3), np.float32), np.zeros((n_actors, n_bones, 3), np.float32),
                         np.zeros((n_actors, N_ROOT_CHANNELS), np.float32),
                         np.zeros((n_actors, N_ROOT_CHANNELS), np.float32))


@njit(cache=True)
def inertialize_transition(state, src, dst, actors, n_actors, switch):
    """Store offsets from ``src`` to ``dst`` for ``actors[:n_actors]`` whose ``switch`` is True.

    state : InertialState (written) ; src : PoseBuffers — what each actor shows now (offsets in)
    dst : PoseBuffers — the destination frame's pose and rates, same rows
    actors : (K,) int ; switch : (N,) bool
    """
    nb = src.rotations.shape[1]
    for a_i in range(n_actors):
        a = actors[a_i]
        if not switch[a]:
            continue
        for b in range(nb):
            store_rotation_offset(src.rotations[a, b], dst.rotations[a, b], state.rot_offset[a, b])
            for k in range(3):
                state.rot_offset_vel[a, b, k] = src.angular_velocity[a, b, k] - dst.angular_velocity[a, b, k]
        for k in range(src.root.shape[1]):
            state.root_offset[a, k] = src.root[a, k] - dst.root[a, k]
            state.root_offset_vel[a, k] = src.root_rate[a, k] - dst.root_rate[a, k]
    return state


@njit(cache=True)
def inertialize_update(state, halflife, dt, dst, out):
    """Decay every actor's offsets by ``dt`` and apply them to the playing pose ``dst`` into ``out``.

    state : InertialState (decayed in place) ; halflife : (N,) float — seconds, per actor
    dst : PoseBuffers — the animation each actor plays now (sampled this frame)
    out : PoseBuffers — what each actor shows (written); may not alias ``dst``

    Per actor the spring is one matrix (``spring_coefficients``: one ``exp``), per bone four
    multiply-adds a channel and a polynomial ``exp`` of the offset (``quat_exp_vec_fast``); the
    maths is :func:`decay_spring` / :func:`apply_rotation_offset`'s (within 1e-9 before the float32
    stores). Once every offset of an actor is under :data:`SETTLED` (and every rate under
    ``SETTLED`` per second) they are set to zero; an actor whose offsets are all zero (no switch
    yet, or settled) only copies ``dst``.
    """
    n, nb = dst.rotations.shape[0], dst.rotations.shape[1]
    nr = dst.root.shape[1]
    for a in range(n):
        idle = True
        for k in range(nr):
            if state.root_offset[a, k] != 0.0 or state.root_offset_vel[a, k] != 0.0:
                idle = False
        if idle:
            for b in range(nb):
                for k in range(3):
                    if state.rot_offset[a, b, k] != 0.0 or state.rot_offset_vel[a, b, k] != 0.0:
                        idle = False
                if not idle:
                    break
        if idle:  # nothing to decay or apply: the playing pose is the shown one
            for b in range(nb):
                for k in range(4):
                    out.rotations[a, b, k] = dst.rotations[a, b, k]
                for k in range(3):
                    out.angular_velocity[a, b, k] = dst.angular_velocity[a, b, k]
            for k in range(nr):
                out.root[a, k] = dst.root[a, k]
                out.root_rate[a, k] = dst.root_rate[a, k]
            continue
        cxx, cxv, cvx, cvv = spring_coefficients(halflife[a], dt)
        big = 0.0
        for b in range(nb):
            off = state.rot_offset[a, b]
            vel = state.rot_offset_vel[a, b]
            x0 = cxx * off[0] + cxv * vel[0]
            x1 = cxx * off[1] + cxv * vel[1]
            x2 = cxx * off[2] + cxv * vel[2]
            v0 = cvx * off[0] + cvv * vel[0]
            v1 = cvx * off[1] + cvv * vel[1]
            v2 = cvx * off[2] + cvv * vel[2]
            off[0], off[1], off[2] = x0, x1, x2
            vel[0], vel[1], vel[2] = v0, v1, v2
            big = max(big, abs(x0), abs(x1), abs(x2), abs(v0), abs(v1), abs(v2))
            ex, ey, ez, ew = quat_exp_vec_fast(x0, x1, x2)
            q = dst.rotations[a, b]
            rx, ry, rz, rw = qmul(ex, ey, ez, ew, q[0], q[1], q[2], q[3])
            out.rotations[a, b, 0] = rx
            out.rotations[a, b, 1] = ry
            out.rotations[a, b, 2] = rz
            out.rotations[a, b, 3] = rw
            out.angular_velocity[a, b, 0] = dst.angular_velocity[a, b, 0] + vel[0]
            out.angular_velocity[a, b, 1] = dst.angular_velocity[a, b, 1] + vel[1]
            out.angular_velocity[a, b, 2] = dst.angular_velocity[a, b, 2] + vel[2]
        for k in range(nr):  # fused decay-and-apply: the unrounded offset is added
            x = cxx * state.root_offset[a, k] + cxv * state.root_offset_vel[a, k]
            v = cvx * state.root_offset[a, k] + cvv * state.root_offset_vel[a, k]
            state.root_offset[a, k] = x
            state.root_offset_vel[a, k] = v
            out.root[a, k] = dst.root[a, k] + x
            out.root_rate[a, k] = dst.root_rate[a, k] + v
            big = max(big, abs(x), abs(v))
        if big < SETTLED:  # settled: below what a float32 pose can show; the next frames only copy
            for b in range(nb):
                for k in range(3):
                    state.rot_offset[a, b, k] = 0.0
                    state.rot_offset_vel[a, b, k] = 0.0
            for k in range(nr):
                state.root_offset[a, k] = 0.0
                state.root_offset_vel[a, k] = 0.0
    return out
