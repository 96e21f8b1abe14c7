"""From a steering velocity to locomotion: anim-tree parameters, a bounded heading turn, reconciliation.

A steering solver says "walk at this velocity"; root motion moves a character by its clips. This
module closes the loop in two batched kernels, with every speed measured from the clips
themselves (so any unit and any clip set work):

1. :func:`follow_velocity`, before the playheads advance. With ``e`` the heading error (the
   signed angle from the actor's heading to the velocity's direction):

   - the wanted yaw rate is ``clip(turn_gain * e, +-max_turn_rate)``; part of it comes from the
     turn clips (weight ``x`` on ``turn_left`` (x > 0) or ``turn_right``, their own measured yaw
     rate), the rest is added to the heading directly (a small procedural turn);
   - the forward speed is the velocity's component along the heading, ``|v| max(0, cos e)``
     (the closest velocity a character facing that way can walk at); the gait blend parameter is
     the piecewise-linear inverse of the gait clips' measured speeds, after taking out what the
     turn clips already contribute (velocity-based blending: speed = sum of weight x clip speed).

2. :func:`reconcile`, after root motion. The steering's intended position runs ahead or behind
   the character by ``lag`` (per actor, (x, z)): each frame ``lag += (v_steer - v_root) dt``. A
   fraction ``gain dt`` of it, at most ``max_correction_speed dt`` metres, moves the character
   (and leaves the lag); the rest waits, so the periodic part of a gait (pelvis twist and sway
   make the root wiggle a few mm per frame) is not flattened frame by frame. ``|lag|`` is
   capped at ``max_lag``: beyond it the intended position is dragged along (the solver always
   plans from where the characters are).

Yaw convention: heading is positive from +Z towards +X; forward is ``(sin h, cos h)``.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from numba import njit

from loci_ecs.errors import LociValueError

__all__ = ["LocomotionTable", "ReconcileParams", "locomotion_table", "follow_velocity", "reconcile",
           "measured_clip_motion"]


class LocomotionTable(NamedTuple):
    """What the locomotion kernel knows about one anim tree's clips (float64 arrays).

    gait_speed : ndarray, shape (g,) — measured root speed of each gait clip, m/s, ascending.
    gait_level : ndarray, shape (g,) — the gait blend parameter's value for each of them.
    turn : ndarray, shape (4,) — (left yaw rate rad/s > 0, left speed m/s, right yaw rate rad/s
        < 0, right speed m/s) of the turn clips; zeros when the tree has none.
    control : ndarray, shape (5,) — (turn_gain 1/s, max_turn_rate rad/s, max_turn_weight in
        [0, 1), min_speed m/s below which the heading is left alone, has_turn 0/1).
    """

    gait_speed: np.ndarray
    gait_level: np.ndarray
    turn: np.ndarray
    control: np.ndarray


class ReconcileParams(NamedTuple):
    """(gain 1/s, max_correction_speed m/s, max_lag m), shape (3,) float64 as ``values``."""

    values: np.ndarray


def measured_clip_motion(library, name: str) -> tuple[float, float]:
    """(speed m/s along the path, yaw rate rad/s) of clip ``name`` over one whole cycle.

    The speed is the arc length of the cycle's planar displacement (a turn moves on a circular
    arc: chord ``c`` and turn ``a`` give arc ``c (a/2) / sin(a/2)``) divided by its duration.
    """
    from loci_ecs.rootmotion import RootTracks

    tracks = RootTracks.from_library(library)
    k = library.clip_id(name)
    dur = float(tracks.duration[k])
    if not dur > 0.0:
        return 0.0, 0.0
    dx, dz, dyaw = (float(v) for v in tracks.cycle[k])
    chord = float(np.hypot(dx, dz))
    half = 0.5 * abs(dyaw)
    arc = chord * half / np.sin(half) if half > 1e-9 else chord
    return arc / dur, dyaw / dur


def locomotion_table(library, gait_clips: Sequence[str], gait_levels: Sequence[float],
                     turn_clips: Sequence[str] | None = None, *, turn_gain: float = 3.0,
                     max_turn_rate: float = 3.0, max_turn_weight: float = 0.8,
                     min_speed: float = 0.05) -> LocomotionTable:
    """Measure ``library``'s gait and turn clips into a :class:`LocomotionTable`.

    gait_clips, gait_levels : the gait blend space's clips (e.g. idle, walk, run) and the
        parameter value that selects each (its thresholds); their measured speeds must ascend.
    turn_clips : (left, right) clip names blended by the turn weights, or None.
    """
    if len(gait_clips) != len(gait_levels) or len(gait_clips) < 1:
        raise LociValueError(f"Expected one gait level per gait clip, got {len(gait_clips)} clips and "
                             f"{len(gait_levels)} levels.")
    speeds = np.array([measured_clip_motion(library, c)[0] for c in gait_clips])
    levels = np.asarray(gait_levels, dtype=np.float64)
    if np.any(np.diff(speeds) <= 0.0) or np.any(np.diff(levels) <= 0.0):
        raise LociValueError(f"Expected gait clips {list(gait_clips)} with ascending measured speeds and levels, "
                             f"got speeds {np.round(speeds, 3).tolist()} and levels {levels.tolist()}.")
    turn = np.zeros(4)
    if turn_clips is not None:
        left, right = turn_clips
        sl, wl = measured_clip_motion(library, left)
        sr, wr = measured_clip_motion(library, right)
        if not (wl > 0.0 > wr):
            raise LociValueError(f"Expected {left!r} to turn left (yaw rate > 0) and {right!r} right (< 0), got "
                                 f"{wl:.3f} and {wr:.3f} rad/s.")
        turn[:] = (wl, sl, wr, sr)
    if not (0.0 <= max_turn_weight < 1.0 and turn_gain > 0.0 and max_turn_rate > 0.0 and min_speed >= 0.0):
        raise LociValueError("Expected turn_gain > 0, max_turn_rate > 0, 0 <= max_turn_weight < 1, min_speed >= 0.")
    control = np.array([turn_gain, max_turn_rate, max_turn_weight, min_speed, 0.0 if turn_clips is None else 1.0])
    return LocomotionTable(speeds, levels, turn, control)


@njit(cache=True, error_model="numpy", inline="always")
def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True, error_model="numpy", inline="always")
def _gait_level(table, speed):
    s = table.gait_speed
    lv = table.gait_level
    g = s.shape[0]
    if g == 1 or speed <= s[0]:
        return lv[0]
    if speed >= s[g - 1]:
        return lv[g - 1]
    i = 0
    while s[i + 1] < speed:
        i += 1
    a = (speed - s[i]) / (s[i + 1] - s[i])
    return lv[i] + a * (lv[i + 1] - lv[i])


@njit(cache=True, error_model="numpy")
def follow_velocity(velocity, table, dt, n, heading, gait, turn):
    """Gait and turn parameters (and a heading turn) that make root motion follow ``velocity``.

    velocity : (>=n, 2) f64 wanted (x, z) m/s; table : LocomotionTable; dt : f64 s;
    heading : (>=n,) f64 radians, the part of the turn the clips do not make is added;
    gait : (>=n,) f32 gait blend parameter, written; turn : (>=n, 3) f32 (straight, left,
    right) weights, written (ignored when the table has no turn clips). Returns ``gait``.
    """
    gain = table.control[0]
    max_rate = table.control[1]
    max_w = table.control[2]
    min_speed = table.control[3]
    has_turn = table.control[4] > 0.0
    wl = table.turn[0]
    sl = table.turn[1]
    wr = table.turn[2]
    sr = table.turn[3]
    for i in range(n):
        vx = velocity[i, 0]
        vz = velocity[i, 1]
        s = np.sqrt(vx * vx + vz * vz)
        h = heading[i]
        if s < min_speed:
            rate = 0.0
            forward = s
        else:
            e = _wrap(np.arctan2(vx, vz) - h)
            rate = min(max(gain * e, -max_rate), max_rate)
            forward = s * max(0.0, np.cos(e))
        x = 0.0
        v_turn = 0.0
        if has_turn and rate != 0.0:
            if rate > 0.0:
                x = min(rate / wl, max_w)
                v_turn = sl
            else:
                x = min(rate / wr, max_w)
                v_turn = sr
            if v_turn > 0.0:
                x = min(x, forward / v_turn)  # the turn clips walk: no more of them than the speed allows
            else:
                x = 0.0
        loco = (forward - x * v_turn) / (1.0 - x)
        gait[i] = _gait_level(table, loco)
        if has_turn:
            turn[i, 0] = 1.0 - x
            if rate > 0.0:
                turn[i, 1] = x
                turn[i, 2] = 0.0
                clip_rate = x * wl
            else:
                turn[i, 1] = 0.0
                turn[i, 2] = x
                clip_rate = x * wr
        else:
            clip_rate = 0.0
        heading[i] = h + (rate - clip_rate) * dt
    return gait


@njit(cache=True, error_model="numpy")
def reconcile(velocity, root_velocity, dt, n, params, position, lag, correction):
    """Move characters toward the steering's intended position, by a bounded amount.

    velocity : (>=n, 2) f64 steering (x, z) m/s; root_velocity : (>=n, 3) f32 the root motion's
    world velocity this step (x, y, z); params : ReconcileParams; position : (>=n, 3) f64 world
    position, x and z moved; lag : (>=n, 2) f64 intended minus actual (x, z), updated;
    correction : (>=n,) f64, the distance each character was moved (m), written.
    Returns (sum, max) of ``correction`` over the n rows.
    """
    gain = params.values[0]
    max_step = params.values[1] * dt
    max_lag = params.values[2]
    f = min(1.0, gain * dt)
    total = 0.0
    biggest = 0.0
    for i in range(n):
        lx = lag[i, 0] + (velocity[i, 0] - root_velocity[i, 0]) * dt
        lz = lag[i, 1] + (velocity[i, 1] - root_velocity[i, 2]) * dt
        cx = lx * f
        cz = lz * f
        c = np.sqrt(cx * cx + cz * cz)
        if c > max_step:
            cx *= max_step / c
            cz *= max_step / c
            c = max_step
        position[i, 0] += cx
        position[i, 2] += cz
        lx -= cx
        lz -= cz
        ln = np.sqrt(lx * lx + lz * lz)
        if ln > max_lag:
            lx *= max_lag / ln
            lz *= max_lag / ln
        lag[i, 0] = lx
        lag[i, 1] = lz
        correction[i] = c
        total += c
        if c > biggest:
            biggest = c
    return total, biggest
