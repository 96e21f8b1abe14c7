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
   - clips that share a sync group (``LocomotionTable.sync_rate``) do not play at their own
     rate: the group's phase runs at the members' weight-mean step rate ``f``, so member ``i``
     plays at ``f / f_i`` of its own and moves and turns that much faster or slower (a walking
     turn blended with an idle steps, and turns, more slowly). The kernel then solves for the
     weights with each clip's speed and yaw rate scaled so, by a few fixed-point rounds from the
     unsynced answer.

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

__all__ = ["LocomotionTable", "ReconcileParams", "locomotion_table", "sync_rates", "follow_velocity", "reconcile",
           "measured_clip_motion"]


class LocomotionTable(NamedTuple):
    """What the locomotion kernel knows about one anim tree's clips (float64 arrays).

    gait_speed : ndarray, shape (g,) — measured root speed of each gait clip, m/s, ascending.
    gait_level : ndarray, shape (g,) — the gait blend parameter's value for each of them.
    turn : ndarray, shape (4,) — (left yaw rate rad/s > 0, left speed m/s, right yaw rate rad/s
        < 0, right speed m/s) of the turn clips; zeros when the tree has none.
    control : ndarray, shape (5,) — (turn_gain 1/s, max_turn_rate rad/s, max_turn_weight in
        [0, 1), min_speed m/s below which the heading is left alone, has_turn 0/1).
    sync_rate : ndarray, shape (g + 2,) — step rate (sync segments per second, ``K / D``) of each
        gait clip and of the (left, right) turn clips in the tree's sync group, 0 for a clip on
        its own clock (spec.SYNC_DOC); all 0: the clips play at their own rates.
    """

    gait_speed: np.ndarray
    gait_level: np.ndarray
    turn: np.ndarray
    control: np.ndarray
    sync_rate: np.ndarray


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
                     min_speed: float = 0.05, sync_rates: Sequence[float] | None = None) -> LocomotionTable:
    """Measure ``library``'s gait and turn clips into a :class:`LocomotionTable`.

    gait_clips, gait_levels : the gait blend space's clips (e.g. idle, walk, run) and the
        parameter value that selects each (its thresholds); their measured speeds must ascend.
    turn_clips : (left, right) clip names blended by the turn weights, or None.
    sync_rates : (len(gait_clips) + 2,) step rates of the clips in the tree's sync group
        (:func:`sync_rates` reads them from a template), or None: every clip on its own clock.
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
    rates = np.zeros(len(gait_clips) + 2)
    if sync_rates is not None:
        got = np.asarray(sync_rates, dtype=np.float64)
        if got.shape != rates.shape or not np.all(np.isfinite(got)) or np.any(got < 0.0):
            raise LociValueError(f"Expected sync_rates of shape {rates.shape} (one per gait clip, then left and right "
                                 f"turn), finite and >= 0, got {np.round(got, 3).tolist()}.")
        rates[:] = got
        if turn_clips is None:
            rates[-2:] = 0.0
    return LocomotionTable(speeds, levels, turn, control, rates)


def sync_rates(template, gait_clips: Sequence[str], turn_clips: Sequence[str] | None) -> np.ndarray:
    """(len(gait_clips) + 2,) step rates ``K / D`` (segments per second, at speed 1) of the gait
    clips and the (left, right) turn clips in the sync group of the first of them that has one in
    ``template`` (spec.SYNC_DOC); 0 for clips outside that group, missing, or without turns."""
    lib = template.library
    names = list(gait_clips) + (list(turn_clips) if turn_clips is not None else [])
    out = np.zeros(len(gait_clips) + 2)
    group = -1
    for k, name in enumerate(names):
        if name not in lib.names:
            continue
        leaves = np.flatnonzero((template.leaf_clip == lib.clip_id(name)) & (template.leaf_sync >= 0))
        if leaves.size == 0:
            continue
        lf = int(leaves[0])
        g = int(template.leaf_sync[lf])
        group = g if group < 0 else group
        if g == group and template.leaf_duration[lf] > 0.0:
            out[k] = (template.knot_count[lf] - 1) / template.leaf_duration[lf]
    return out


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
    synced = False
    for k in range(table.sync_rate.shape[0]):
        synced = synced or table.sync_rate[k] > 0.0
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
        w_turn = wl if rate > 0.0 else wr
        phi = 1.0  # the turn clip's playback rate against its own (sync groups)
        if synced:
            x, phi, gait[i] = _synced_weights(table, forward, rate, x, loco)
        else:
            gait[i] = _gait_level(table, loco)
        if has_turn:
            turn[i, 0] = 1.0 - x
            if rate > 0.0:
                turn[i, 1] = x
                turn[i, 2] = 0.0
            else:
                turn[i, 1] = 0.0
                turn[i, 2] = x
            clip_rate = x * w_turn * phi
        else:
            clip_rate = 0.0
        heading[i] = h + (rate - clip_rate) * dt
    return gait


SYNC_ROUNDS = 4  # fixed-point rounds of :func:`_synced_weights` (the change per round shrinks ~10x)


@njit(cache=True, error_model="numpy", inline="always")
def _playback(r_i, f):
    """A clip's playback rate against its own when its group's phase runs at ``f`` segments/s
    and its own step rate is ``r_i`` (1 for a clip on its own clock, ``r_i`` = 0)."""
    return f / r_i if r_i > 0.0 and f > 0.0 else 1.0


@njit(cache=True, error_model="numpy", inline="always")
def _cell(table, loco, f):
    """(i, a): the gait segment and fraction whose blend moves at ``loco`` m/s when the group's
    phase runs at ``f`` segments/s (each gait clip's speed scaled by its playback rate)."""
    s, r = table.gait_speed, table.sync_rate
    g = s.shape[0]
    if g == 1:
        return 0, 0.0
    lo = s[0] * _playback(r[0], f)
    if loco <= lo:
        return 0, 0.0
    for j in range(g - 1):
        hi = s[j + 1] * _playback(r[j + 1], f)
        if loco <= hi and hi > lo:
            return j, (loco - lo) / (hi - lo)
        lo = hi
    return g - 2, 1.0


@njit(cache=True, error_model="numpy", inline="always")
def _group_rate(table, i, a, x, t):
    """The group's phase rate (segments/s) with weight ``(1 - x)(1 - a)`` on gait ``i``, ``(1 - x) a``
    on gait ``i + 1`` and ``x`` on turn clip ``t`` (their members' weight-mean rate, spec.SYNC_DOC;
    a weight of 0 is skipped, so gait ``i + 1`` is read only when there is one)."""
    r = table.sync_rate
    ws = 0.0
    fs = 0.0
    for idx, w in ((i, (1.0 - x) * (1.0 - a)), (i + 1, (1.0 - x) * a), (t, x)):
        if w > 0.0 and r[idx] > 0.0:
            ws += w
            fs += w * r[idx]
    return fs / ws if ws > 0.0 else 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _synced_weights(table, forward, rate, x, loco):
    """(turn weight, the turn clip's playback rate, gait parameter) when the clips share a sync
    group (module docstring, 1): from the unsynced weights, each round scales every clip's speed
    and yaw rate by its playback rate ``f / f_i`` at the current weights and solves again."""
    g = table.gait_speed.shape[0]
    r = table.sync_rate
    t = g if rate > 0.0 else g + 1
    w_turn = table.turn[0] if rate > 0.0 else table.turn[2]
    v_turn = table.turn[1] if rate > 0.0 else table.turn[3]
    max_w = table.control[2]
    i, a = _cell(table, loco, 0.0)
    for _ in range(SYNC_ROUNDS):
        f = _group_rate(table, i, a, x, t)
        phi = _playback(r[t], f)
        if x > 0.0:  # as the unsynced rule, with the turn clip's yaw rate and speed at its playback rate
            x = min(rate / (w_turn * phi), max_w)
            x = min(x, forward / (v_turn * phi)) if v_turn > 0.0 else 0.0
        loco = (forward - x * v_turn * phi) / (1.0 - x)
        i, a = _cell(table, loco, f)
    phi = _playback(r[t], _group_rate(table, i, a, x, t))
    lv = table.gait_level
    level = lv[0] if g == 1 else lv[i] + a * (lv[i + 1] - lv[i])
    return x, phi, level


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
