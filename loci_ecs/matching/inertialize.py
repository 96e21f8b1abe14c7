"""Inertialization: batched offsets that hide a switch and decay with a critically damped spring.

At a switch (``transition``) each bone stores the rotation offset between the pose the actor was
showing (the *source*, offsets included) and the destination frame, ``q = src * conj(dst)``, as a
doubled Gibbs vector ``x0 = 2 q_xyz / q_w`` (``2 tan(angle / 2) * axis``: the rotation vector to
first order, and exactly linear in the quaternion's vector part, so applying it needs no ``exp``),
and the angular-velocity offset ``v0 = src_w - dst_w``. Four root channels (root height, root
(vx, vz) in the heading frame, yaw rate) store value and rate offsets the same way.

The offsets decay as a critically damped spring with a per-actor half-life (Holden's
``decay_spring_damper_exact``). The stored values stay those of the switch; each actor instead
carries the 2x2 spring matrix accumulated since (``decay``: one product with
:func:`~loci_ecs.kernels.spring.spring_coefficients` per frame, so a half-life that changes
mid-decay is followed exactly), and the offset now is ``x = m00 x0 + m01 v0``, its rate ``v = m10 x0
+ m11 v0``, for every channel of the actor. Applied to the playing animation: ``out = normalise((x /
2, 1) * dst)``, ``out_w = dst_w + v``. The shown pose therefore starts at the source, keeps its
velocity across the switch (to first order in the offset: the spring's rate is taken as the angular
velocity, as the rotation-vector form before this one did) and converges to the destination
animation.

Two ways to apply: :func:`inertialize_update` on a sampled pose (two passes), and
:func:`~loci_ecs.matching.sampling.sample_inertialized`, which samples the database and applies the
offsets in the same per-bone loop (what the player and the ECS system run). The spring maths is
:mod:`loci_ecs.kernels.spring`'s (shared with the activity-switch inertializer,
:mod:`loci_ecs.kernels.inertial`); ``decay_spring``, ``quat_exp_vec`` and ``quat_log_vec`` are
re-exported here for existing callers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from loci_ecs.kernels.spring import decay_spring, qmul, quat_exp_vec, quat_log_vec, spring_coefficients

__all__ = [
    "DEFAULT_HALFLIFE", "SETTLED", "N_ROOT_CHANNELS", "PoseBuffers", "InertialState", "pose_buffers", "inertial_state",
    "inertialize_transition", "inertialize_update", "step_decay", "decay_spring", "quat_exp_vec", "quat_log_vec",
]

DEFAULT_HALFLIFE = 0.1
SETTLED = 1e-7  # rad (and rad/s, units, units/s): offsets this small are dropped (float32 poses resolve ~6e-8)
MIN_W = 1e-6  # a half-turn offset has no finite Gibbs vector: its w is clamped here (2e6, a 1e-6 rad error)
N_ROOT_CHANNELS = 4  # root height, root vx, root vz (heading frame), yaw rate


class PoseBuffers(NamedTuple):
    """A pose and its rates for N actors (B bones).

    rotations : (N, B, 4) float32 — local rotations (x, y, z, w), root heading removed
    angular_velocity : (N, B, 3) float32 — rad/s, ``q' = exp(w dt) q`` (of a shown pose: filled
        for the rows about to switch, by :func:`~loci_ecs.matching.sampling.shown_rates`; the
        per-frame sampling leaves it as it is)
    root : (N, 4) float32 — root height, root vx, vz (heading frame, units/s), yaw rate (rad/s)
    root_rate : (N, 4) float32 — time derivative of ``root`` (height velocity; the rest are kept 0)
    """

    rotations: np.ndarray
    angular_velocity: np.ndarray
    root: np.ndarray
    root_rate: np.ndarray


class InertialState(NamedTuple):
    """Per-actor offsets as stored at the last switch, and the spring since (N actors, B bones).

    rot_offset : (N, 3, B) float32 -- doubled Gibbs vectors ``2 tan(angle / 2) * axis``, components
        then bones (each component a contiguous run of B: the fused kernel's SIMD loop reads them)
    rot_offset_vel : (N, 3, B) float32 -- their rates (rad/s), same layout
    root_offset, root_offset_vel : (N, 4) float32 -- root channels and their rates
    decay : (N, 4) float64 -- (m00, m01, m10, m11), the spring matrix accumulated since the switch;
        all zero: no offset (none yet, or settled)
    extent : (N, 2) float32 -- the largest ``|x0|`` and ``|v0|`` over the actor's channels (the
        settling bound)
    """

    rot_offset: np.ndarray
    rot_offset_vel: np.ndarray
    root_offset: np.ndarray
    root_offset_vel: np.ndarray
    decay: np.ndarray
    extent: np.ndarray


def pose_buffers(n_actors: int, n_bones: int) -> PoseBuffers:
    """Zeroed :class:`PoseBuffers` (identity rotations)."""
    rot = np.zeros((n_actors, n_bones, 4), np.float32)
    rot[..., 3] = 1.0
    return PoseBuffers(rot, np.zeros((n_actors, n_bones, 3), np.float32),
                       np.zeros((n_actors, N_ROOT_CHANNELS), np.float32),
                       np.zeros((n_actors, N_ROOT_CHANNELS), np.float32))


def inertial_state(n_actors: int, n_bones: int) -> InertialState:
    """Zero offsets."""
    return InertialState(np.zeros((n_actors, 3, n_bones), np.float32), np.zeros((n_actors, 3, n_bones), np.float32),
                         np.zeros((n_actors, N_ROOT_CHANNELS), np.float32),
                         np.zeros((n_actors, N_ROOT_CHANNELS), np.float32),
                         np.zeros((n_actors, 4)), np.zeros((n_actors, 2), np.float32))


@njit(cache=True)
def inertialize_transition(state, src, dst, actors, n_actors, switch):
    """Store offsets from ``src`` to ``dst`` for ``actors[:n_actors]`` whose ``switch`` is True.

    state : InertialState (written; the actor's spring restarts at the identity)
    src : PoseBuffers -- what each actor shows now (offsets in)
    dst : PoseBuffers -- the destination frame's pose and rates, same rows
    actors : (K,) int ; switch : (N,) bool
    """
    nb = src.rotations.shape[1]
    for a_i in range(n_actors):
        a = actors[a_i]
        if not switch[a]:
            continue
        big_x = 0.0
        big_v = 0.0
        for b in range(nb):
            s = src.rotations[a, b]
            d = dst.rotations[a, b]
            x, y, z, w = qmul(s[0], s[1], s[2], s[3], -d[0], -d[1], -d[2], d[3])
            if w < 0.0:
                x, y, z, w = -x, -y, -z, -w
            k = 2.0 / max(w, MIN_W)
            state.rot_offset[a, 0, b] = k * x
            state.rot_offset[a, 1, b] = k * y
            state.rot_offset[a, 2, b] = k * z
            for c in range(3):
                v = src.angular_velocity[a, b, c] - dst.angular_velocity[a, b, c]
                state.rot_offset_vel[a, c, b] = v
                big_x = max(big_x, abs(state.rot_offset[a, c, b]))
                big_v = max(big_v, abs(v))
        for k in range(src.root.shape[1]):
            state.root_offset[a, k] = src.root[a, k] - dst.root[a, k]
            state.root_offset_vel[a, k] = src.root_rate[a, k] - dst.root_rate[a, k]
            big_x = max(big_x, abs(state.root_offset[a, k]))
            big_v = max(big_v, abs(state.root_offset_vel[a, k]))
        state.decay[a, 0] = 1.0
        state.decay[a, 1] = 0.0
        state.decay[a, 2] = 0.0
        state.decay[a, 3] = 1.0
        state.extent[a, 0] = big_x
        state.extent[a, 1] = big_v
    return state


@njit(cache=True, inline="always")
def step_decay(m00, m01, m10, m11, ex, ev, cxx, cxv, cvx, cvv):
    """One step of an actor's spring matrix ``m`` (an InertialState's ``decay`` row), the step's matrix
    given (``spring_coefficients(halflife, dt)``); returns the new (m00, m01, m10, m11). All 0 stays
    0 (no offset); once the offsets are bounded under :data:`SETTLED` (values and rates, from the
    ``extent`` ``ex``, ``ev``) it becomes 0: from then on the actor shows its animation unchanged.
    Scalars in and out: an inline helper taking the arrays cost reference counts per row."""
    if m00 == 0.0 and m01 == 0.0 and m10 == 0.0 and m11 == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    n00 = cxx * m00 + cxv * m10
    n01 = cxx * m01 + cxv * m11
    n10 = cvx * m00 + cvv * m10
    n11 = cvx * m01 + cvv * m11
    if abs(n00) * ex + abs(n01) * ev < SETTLED and abs(n10) * ex + abs(n11) * ev < SETTLED:
        return 0.0, 0.0, 0.0, 0.0
    return n00, n01, n10, n11


@njit(cache=True, error_model="numpy")
def inertialize_update(state, halflife, dt, dst, out):
    """Decay every actor's offsets by ``dt`` and apply them to the playing pose ``dst`` into ``out``.

    state : InertialState (its spring matrices advance) ; halflife : (N,) float -- s, per actor
    dst : PoseBuffers -- the animation each actor plays now (sampled this frame)
    out : PoseBuffers -- what each actor shows (written); may not alias ``dst``

    The two-pass form of :func:`~loci_ecs.matching.sampling.sample_inertialized` (same maths); an
    actor without offsets (none yet, or settled) only copies ``dst``.
    """
    n, nb = dst.rotations.shape[0], dst.rotations.shape[1]
    nr = dst.root.shape[1]
    h_last = np.nan
    cxx, cxv, cvx, cvv = 1.0, 0.0, 0.0, 1.0
    for a in range(n):
        if not halflife[a] == h_last:  # actors mostly share a half-life: one exp for a run of them
            cxx, cxv, cvx, cvv = spring_coefficients(halflife[a], dt)
            h_last = halflife[a]
        d = state.decay
        m00, m01, m10, m11 = step_decay(d[a, 0], d[a, 1], d[a, 2], d[a, 3], state.extent[a, 0], state.extent[a, 1],
                                        cxx, cxv, cvx, cvv)
        d[a, 0], d[a, 1], d[a, 2], d[a, 3] = m00, m01, m10, m11
        if m00 == 0.0 and m01 == 0.0 and m10 == 0.0 and m11 == 0.0:
            for b in range(nb):
                for k in range(4):
                    out.rotations[a, b, k] = dst.rotations[a, b, k]
                for k in range(3):
                    out.angular_velocity[a, b, k] = dst.angular_velocity[a, b, k]
            for k in range(nr):
                out.root[a, k] = dst.root[a, k]
                out.root_rate[a, k] = dst.root_rate[a, k]
            continue
        for b in range(nb):
            x0 = state.rot_offset[a, 0, b]
            x1 = state.rot_offset[a, 1, b]
            x2 = state.rot_offset[a, 2, b]
            v0 = state.rot_offset_vel[a, 0, b]
            v1 = state.rot_offset_vel[a, 1, b]
            v2 = state.rot_offset_vel[a, 2, b]
            ox = 0.5 * (m00 * x0 + m01 * v0)
            oy = 0.5 * (m00 * x1 + m01 * v1)
            oz = 0.5 * (m00 * x2 + m01 * v2)
            q = dst.rotations[a, b]
            rx, ry, rz, rw = qmul(ox, oy, oz, 1.0, q[0], q[1], q[2], q[3])
            inv = 1.0 / np.sqrt(rx * rx + ry * ry + rz * rz + rw * rw)
            out.rotations[a, b, 0] = rx * inv
            out.rotations[a, b, 1] = ry * inv
            out.rotations[a, b, 2] = rz * inv
            out.rotations[a, b, 3] = rw * inv
            out.angular_velocity[a, b, 0] = dst.angular_velocity[a, b, 0] + (m10 * x0 + m11 * v0)
            out.angular_velocity[a, b, 1] = dst.angular_velocity[a, b, 1] + (m10 * x1 + m11 * v1)
            out.angular_velocity[a, b, 2] = dst.angular_velocity[a, b, 2] + (m10 * x2 + m11 * v2)
        for k in range(nr):
            x0 = state.root_offset[a, k]
            v0 = state.root_offset_vel[a, k]
            out.root[a, k] = dst.root[a, k] + (m00 * x0 + m01 * v0)
            out.root_rate[a, k] = dst.root_rate[a, k] + (m10 * x0 + m11 * v0)
    return out
