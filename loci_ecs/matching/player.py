"""MatchingPlayer: the pure-core motion-matching loop for N actors (no ECS).

One :meth:`MatchingPlayer.step` (``dt`` seconds):

1. desired trajectories: every actor's simulation spring moves towards its desired velocity and
   facing (:func:`~loci_ecs.matching.trajectory.trajectory_update`);
2. who searches: actors whose timer ran out (every ``search_interval``, 0.1 s), whose desired
   velocity or facing changed sharply since their last search, or whose frame is no longer
   searchable (near a clip's end) -- gathered into an index list by a kernel, no Python loop;
3. one batched query build and one batched search for that list;
4. switches (unless the best frame is the current one or next to it) store inertialization
   offsets from the shown pose to the destination frame, and move the playhead there;
5. playheads advance (loops wrap over their seam, other clips clamp at their last frame); the
   database pose is sampled (nlerp between frames) with the decaying offsets applied in the same
   pass (:func:`~loci_ecs.matching.sampling.sample_inertialized`), and the
   character's root integrates the database root motion (heading-frame velocity and yaw rate);
6. the character is pulled towards its simulation, by at most half its own speed (Holden's
   adjustment by velocity), and optionally clamped to it (:class:`SyncParams`,
   :func:`sync_character`).

Outputs per actor: ``local_rotations (N, B, 4)`` (root heading removed, as the clip library
stores clips), ``root_height (N,)``, ``root_velocity (N, 3)`` (world vx, vz and yaw rate), and the
integrated ``root_xz (N, 2)`` / ``root_yaw (N,)``. A steady-state step allocates nothing that
scales with N.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from loci_ecs.errors import LociValueError
from loci_ecs.events import MAX_DROPPED, _last_le, _last_lt
from loci_ecs.kernels.events import _add_dropped
from loci_ecs.matching.database import ALL_TAGS, MatchingDatabase
from loci_ecs.matching.inertialize import DEFAULT_HALFLIFE, inertial_state, inertialize_transition, pose_buffers
from loci_ecs.matching.sampling import sample_frames, sample_inertialized, shown_rates
from loci_ecs.matching.search import search_frames, switch_needed
from loci_ecs.matching.trajectory import (DEFAULT_POSITION_HALFLIFE, DEFAULT_ROTATION_HALFLIFE, HORIZON_SECONDS,
                                          QueryTables, build_queries, trajectory_state, trajectory_update,
                                          wrap_angle)

__all__ = ["MatchingPlayer", "ActorState", "sample_frames", "advance_playheads", "select_searchers", "SyncParams",
           "DEFAULT_SYNC", "sync_params", "sync_character", "mark_jumps", "playhead_crossings", "MAX_CROSSINGS_PER_MARKER"]

MAX_CROSSINGS_PER_MARKER = 10_000  # firings of one marker for one actor in one step (a huge dt); more are dropped


class ActorState(NamedTuple):
    """Per-actor playback state (N actors).

    playhead : (N,) float64 — packed frame index plus fraction
    frame : (N,) int32 — ``floor(playhead)``, the current frame
    timer : (N,) float64 — seconds to the next search
    root_xz : (N, 2) float64 ; root_yaw : (N,) float64 — the character's root on the ground
    last_velocity : (N, 2) float64 ; last_yaw : (N,) float64 — desired values at the last search
    """

    playhead: np.ndarray
    frame: np.ndarray
    timer: np.ndarray
    root_xz: np.ndarray
    root_yaw: np.ndarray
    last_velocity: np.ndarray
    last_yaw: np.ndarray


@njit(cache=True)
def advance_playheads(playback, state, shown_root, dt):
    """Advance playheads by ``dt`` (loops wrap at their seam, others clamp) and integrate the root.

    state : ActorState (playhead, frame, root_xz, root_yaw updated)
    shown_root : (N, 4) float32 — the shown root channels (height, vx, vz heading frame, yaw rate)
    """
    for a in range(state.playhead.shape[0]):
        yaw = state.root_yaw[a]
        vx = shown_root[a, 1]
        vz = shown_root[a, 2]
        c_ = np.cos(yaw)
        s_ = np.sin(yaw)
        state.root_xz[a, 0] += (vx * c_ + vz * s_) * dt
        state.root_xz[a, 1] += (-vx * s_ + vz * c_) * dt
        state.root_yaw[a] = yaw + shown_root[a, 3] * dt
        p = state.playhead[a]
        c = playback.frame_clip[int(np.floor(p))]
        off = playback.clip_offset[c]
        n = playback.clip_n_frames[c]
        p += dt / playback.clip_frame_time[c]
        if playback.clip_loop[c]:
            period = n - 1
            while p >= off + period:
                p -= period
        elif p > off + n - 1:
            p = off + n - 1
        state.playhead[a] = p
        state.frame[a] = int(np.floor(p))
    return state


@njit(cache=True)
def select_searchers(state, frame_tags, desired_velocity, desired_yaw, speed_threshold, yaw_threshold, dt,
                     force, out_rows):
    """Tick timers and list the actors that search this frame into ``out_rows``; returns their count.

    An actor searches when its timer ran out, when ``force[a]``, when its current frame is not
    searchable (``frame_tags[frame] == 0``), or when its desired velocity moved by more than
    ``speed_threshold`` or its desired facing by more than ``yaw_threshold`` since its last search.
    """
    n = 0
    for a in range(state.timer.shape[0]):
        state.timer[a] -= dt
        dvx = desired_velocity[a, 0] - state.last_velocity[a, 0]
        dvz = desired_velocity[a, 1] - state.last_velocity[a, 1]
        sharp = dvx * dvx + dvz * dvz > speed_threshold * speed_threshold or \
            abs(wrap_angle(desired_yaw[a] - state.last_yaw[a])) > yaw_threshold
        if state.timer[a] <= 0.0 or force[a] or sharp or frame_tags[state.frame[a]] == 0:
            out_rows[n] = a
            n += 1
            state.last_velocity[a, 0] = desired_velocity[a, 0]
            state.last_velocity[a, 1] = desired_velocity[a, 1]
            state.last_yaw[a] = desired_yaw[a]
    return n


@njit(cache=True)
def _jump(state, best_frame, switch, rows, n_rows, timer_reset, dest_head):
    """Reset the searchers' timers, move switching playheads; clears ``switch``, returns the switch count."""
    n = 0
    for r_i in range(n_rows):
        a = rows[r_i]
        state.timer[a] = timer_reset
        if switch[a]:
            state.playhead[a] = best_frame[a]
            state.frame[a] = best_frame[a]
            n += 1
        switch[a] = False
        dest_head[a] = best_frame[a]
    return n


@njit(cache=True)
def mark_jumps(switch, rows, n_rows, n, jumped):
    """``jumped[:n] = False``, then True for the searchers ``rows[:n_rows]`` that switch (call it
    before the jump, which clears ``switch``). switch, jumped : (N,) bool ; rows : (N,) int64"""
    for a in range(n):
        jumped[a] = False
    for r_i in range(n_rows):
        a = rows[r_i]
        if switch[a]:
            jumped[a] = True
    return jumped


@njit(cache=True)
def playhead_crossings(playback, clip_map, m_start, m_time, m_id, window_from, window_jump, playhead, dt, n,
                       out_row, out_marker, out_time):
    """Clip markers the motion-matching playheads passed this step, for rows ``[0, n)``.

    Row ``a`` played its clip from packed position ``window_from[a]`` to ``playhead[a]`` (one step
    of ``dt`` s, a loop wrapping at its seam as :func:`advance_playheads` does): a marker at clip
    time ``t`` fires once for every occurrence ``t + k D`` (``D`` the loop period; a clip that does
    not loop clamps, ``D`` unused) in ``(start, end]`` -- or ``[start, end]`` when
    ``window_jump[a]``: the step began with a motion-matching jump to ``window_from[a]``, whose
    frame the actor plays from, so a marker on the landing frame fires too. The window starts where
    the last one ended (or at the jump's destination), so a marker fires exactly once per pass,
    the clip left by a jump fires nothing more, and a jump back over a marker plays it again.

    playback : PlaybackTables ; clip_map : (C,) int64 library clip of each database clip (-1: none)
    m_start, m_time, m_id : a :class:`~loci_ecs.events.MarkerTable` of the library (CSR by clip)
    out_row, out_marker : (K,) int64 ; out_time : (K,) float64 -- actor row, library marker index,
    the marker's clip-local time. Returns (found, dropped); ``found > K``: only K written, grow and
    call again (nothing here is consumed). At most MAX_CROSSINGS_PER_MARKER per marker, row and step.
    """
    cap = out_row.shape[0]
    found = 0
    dropped = 0
    for a in range(n):
        p0 = window_from[a]
        p1 = playhead[a]
        if not (np.isfinite(p0) and np.isfinite(p1)) or p0 < 0.0:
            continue
        closed = window_jump[a]
        c = playback.frame_clip[int(np.floor(p0))]
        lc = clip_map[c]
        if lc < 0:
            continue
        ft = playback.clip_frame_time[c]
        off = playback.clip_offset[c]
        nf = playback.clip_n_frames[c]
        t0 = (p0 - off) * ft
        t1 = (p1 - off) * ft
        loop = playback.clip_loop[c] and nf > 1
        period = (nf - 1) * ft
        if loop:
            wraps = np.round((t0 + dt - t1) / period)  # the seam wraps the advance made
            t1 += max(wraps, 0.0) * period
        if t1 < t0 or (t1 == t0 and not closed):
            continue
        for j in range(m_start[lc], m_start[lc + 1]):
            t = m_time[j]
            if loop:
                t = t - np.floor(t / period) * period
                if t >= period:
                    t = 0.0
                # occurrences in (t0, t1], or [t0, t1] when closed: the event kernel's exact counts
                k0 = _last_lt(t, period, t0) if closed else _last_le(t, period, t0)
                cnt = _last_le(t, period, t1) - k0
                if not cnt > 0.0:
                    continue
                if cnt > MAX_CROSSINGS_PER_MARKER:
                    # float first: int() of a count past 2**63 is undefined
                    dropped = _add_dropped(dropped, int(min(cnt - MAX_CROSSINGS_PER_MARKER, float(MAX_DROPPED))))
                    cnt = MAX_CROSSINGS_PER_MARKER
                for q in range(int(cnt)):
                    if found < cap:
                        out_row[found] = a
                        out_marker[found] = m_id[j]
                        out_time[found] = t
                    found += 1
            elif ((t0 <= t) if closed else (t0 < t)) and t <= t1:
                if found < cap:
                    out_row[found] = a
                    out_marker[found] = m_id[j]
                    out_time[found] = t
                found += 1
    return found, dropped


@njit(cache=True)
def _dest_heads(best_frame, rows, n_rows, dest_head):
    for r_i in range(n_rows):
        a = rows[r_i]
        dest_head[a] = best_frame[a]
    return dest_head


class SyncParams(NamedTuple):
    """How the character is kept near its simulation (Holden's adjustment and clamping); floats.

    position_halflife, rotation_halflife : s -- the character's root moves towards the simulation's
        position / yaw with these half-lives ...
    max_position_ratio, max_rotation_ratio : ... but by at most this fraction of its own speed /
        yaw rate times dt (so a standing character is not dragged: no foot skate), 0 turns it off
    max_distance, max_angle : world units, rad -- the character is then clamped to within these of the
        simulation (inf: off; this one may skate)
    sim_max_distance : world units -- and the simulation to within this of the character (inf: off)
    dead_distance, dead_angle : world units, rad -- gaps up to these are left alone (the root's own sway
        and pelvis twist about the path are motion, not drift), only the excess is adjusted
    """

    position_halflife: float
    rotation_halflife: float
    max_position_ratio: float
    max_rotation_ratio: float
    max_distance: float
    max_angle: float
    sim_max_distance: float
    dead_distance: float
    dead_angle: float


DEFAULT_SYNC = SyncParams(0.1, 0.2, 0.5, 0.5, np.inf, np.inf, np.inf, 0.0, 0.0)
"""Adjustment by velocity on (Holden's defaults: 0.1 s, 0.2 s, ratio 0.5), both clamps off."""


def sync_params(position_halflife: float = 0.1, rotation_halflife: float = 0.2, max_position_ratio: float = 0.5,
                max_rotation_ratio: float = 0.5, max_distance: float | None = None, max_angle: float | None = None,
                sim_max_distance: float | None = None, dead_distance: float = 0.0,
                dead_angle: float = 0.0) -> SyncParams:
    """A validated :class:`SyncParams` (None: that clamp off)."""
    vals = [position_halflife, rotation_halflife, max_position_ratio, max_rotation_ratio]
    vals += [np.inf if v is None else v for v in (max_distance, max_angle, sim_max_distance)]
    vals += [dead_distance, dead_angle]
    out = []
    for name, v in zip(SyncParams._fields, vals):
        try:
            f = float(v)
        except (TypeError, ValueError):
            f = float("nan")
        if not f >= 0.0:  # NaN fails too
            raise LociValueError(f"Expected {name} >= 0, got {v!r}.")
        out.append(f)
    return SyncParams(*out)


@njit(cache=True)
def sync_character(trajectory, state, shown_root, params, dt):
    """Pull each character towards its simulation, then clamp (Holden's ``adjust_character_*_by_velocity``,
    ``clamp_character_*``, and optionally the simulation to the character).

    Without this the simulation runs ahead of a character that started late (a start from idle
    takes a few tenths of a second in the data) and nothing brings the two back together: the
    query then asks for a future the character never reaches. The adjustment moves the root
    (``state.root_xz``, ``state.root_yaw``) by ``1 - exp(-ln2 dt / halflife)`` of the gap, capped
    at ``ratio * speed * dt`` (``ratio * |yaw rate| * dt``), so it hides in the motion.

    trajectory : TrajectoryState (position, yaw read; position written by the simulation clamp)
    state : ActorState (root_xz, root_yaw updated) ; shown_root : (N, 4) float32 -- the shown
    root channels (height, vx, vz heading frame, yaw rate) ; params : SyncParams ; dt : s
    """
    kp = 1.0 - np.exp(-0.69314718056 * dt / (params.position_halflife + 1e-8))
    kr = 1.0 - np.exp(-0.69314718056 * dt / (params.rotation_halflife + 1e-8))
    for a in range(state.root_yaw.shape[0]):
        # position
        dx = trajectory.position[a, 0] - state.root_xz[a, 0]
        dz = trajectory.position[a, 1] - state.root_xz[a, 1]
        g = np.sqrt(dx * dx + dz * dz)
        excess = max(g - params.dead_distance, 0.0) / max(g, 1e-12)
        ax = dx * excess * kp
        az = dz * excess * kp
        speed = np.sqrt(shown_root[a, 1] * shown_root[a, 1] + shown_root[a, 2] * shown_root[a, 2])
        cap = params.max_position_ratio * speed * dt
        m = np.sqrt(ax * ax + az * az)
        if m > cap:
            ax *= cap / m
            az *= cap / m
        state.root_xz[a, 0] += ax
        state.root_xz[a, 1] += az
        # yaw
        dr = wrap_angle(trajectory.yaw[a] - state.root_yaw[a])
        if dr > params.dead_angle:
            ar = (dr - params.dead_angle) * kr
        elif dr < -params.dead_angle:
            ar = (dr + params.dead_angle) * kr
        else:
            ar = 0.0
        cap = params.max_rotation_ratio * abs(shown_root[a, 3]) * dt
        if abs(ar) > cap:
            ar = cap if ar > 0.0 else -cap
        state.root_yaw[a] += ar
        # clamp the character to the simulation
        dx = state.root_xz[a, 0] - trajectory.position[a, 0]
        dz = state.root_xz[a, 1] - trajectory.position[a, 1]
        d = np.sqrt(dx * dx + dz * dz)
        if d > params.max_distance:
            k = params.max_distance / d
            state.root_xz[a, 0] = trajectory.position[a, 0] + dx * k
            state.root_xz[a, 1] = trajectory.position[a, 1] + dz * k
            d = params.max_distance
        dr = wrap_angle(state.root_yaw[a] - trajectory.yaw[a])
        if abs(dr) > params.max_angle:
            state.root_yaw[a] = trajectory.yaw[a] + (params.max_angle if dr > 0.0 else -params.max_angle)
        # clamp the simulation to the character
        if d > params.sim_max_distance:
            k = params.sim_max_distance / d
            trajectory.position[a, 0] = state.root_xz[a, 0] - dx * k
            trajectory.position[a, 1] = state.root_xz[a, 1] - dz * k
    return state


@njit(cache=True)
def _world_root_velocity(shown_root, root_yaw, out):
    for a in range(out.shape[0]):
        c = np.cos(root_yaw[a])
        s = np.sin(root_yaw[a])
        out[a, 0] = shown_root[a, 1] * c + shown_root[a, 2] * s
        out[a, 1] = -shown_root[a, 1] * s + shown_root[a, 2] * c
        out[a, 2] = shown_root[a, 3]
    return out


class MatchingPlayer:
    """N actors playing one :class:`MatchingDatabase` by motion matching.

    Per-actor inputs (arrays, set in place by the caller between steps):
    ``desired_velocity (N, 2)`` world units/s, ``desired_yaw (N,)`` radians, ``halflife (N,)``
    inertialization half-life in s (default 0.1), ``tag_mask (N,) uint64`` (default all tags).
    sync : how the character is kept near its simulation (:class:`SyncParams`; default
    :data:`DEFAULT_SYNC`, adjustment by velocity, no clamping).
    """

    def __init__(self, database: MatchingDatabase, n_actors: int, positions: np.ndarray | None = None,
                 yaws: np.ndarray | None = None, start_frame: int | np.ndarray | None = None,
                 search_interval: float = 0.1, halflife: float = DEFAULT_HALFLIFE,
                 position_halflife: float = DEFAULT_POSITION_HALFLIFE,
                 rotation_halflife: float = DEFAULT_ROTATION_HALFLIFE,
                 speed_threshold: float | None = None, yaw_threshold: float = np.deg2rad(30.0),
                 sync: SyncParams = DEFAULT_SYNC):
        n = int(n_actors)
        if n < 1:
            raise LociValueError(f"Expected n_actors >= 1, got {n_actors!r}.")
        db = database
        self.database = db
        self.n_actors = n
        self.search_interval = float(search_interval)
        searchable = np.flatnonzero(db.searchable)
        if searchable.size == 0:
            raise LociValueError("The database has no searchable frame.")
        if start_frame is None:
            start = np.full(n, searchable[0], dtype=np.int64)
        else:
            start = np.broadcast_to(np.asarray(start_frame, dtype=np.int64), (n,)).copy()
            if np.any((start < 0) | (start >= db.n_frames)):
                raise LociValueError(f"Expected start frames in [0, {db.n_frames}), got {start_frame!r}.")
        traj = trajectory_state(n, positions, yaws)
        self.trajectory = traj
        self.state = ActorState(start.astype(np.float64), start.astype(np.int32),
                                # staggered timers: a tenth of a second spreads the searches evenly
                                np.arange(n) / n * self.search_interval, traj.position.copy(), traj.yaw.copy(), np.zeros((n, 2)), traj.yaw.copy())
        self.desired_velocity = np.zeros((n, 2))
        self.desired_yaw = traj.yaw.copy()
        self.halflife = np.full(n, float(halflife))
        self.position_halflife = np.full(n, float(position_halflife))
        self.rotation_halflife = np.full(n, float(rotation_halflife))
        self.tag_mask = np.full(n, ALL_TAGS, dtype=np.uint64)
        self.force_search = np.zeros(n, dtype=bool)
        # a sharp change: a quarter of the database's typical root speed, unless given
        if speed_threshold is None:
            speed = np.linalg.norm(db.root_velocity[db.searchable, :2], axis=1)
            speed_threshold = max(0.25 * float(np.percentile(speed, 90)), 1e-6)
        if not isinstance(sync, SyncParams):
            raise LociValueError(f"Expected sync to be a SyncParams (see sync_params), got {type(sync).__name__}.")
        self.sync = sync
        self.speed_threshold = float(speed_threshold)
        self.yaw_threshold = float(yaw_threshold)
        self.query_tables = QueryTables(db.features, db.mean, db.scale, HORIZON_SECONDS.copy())
        b = db.n_bones
        self.shown = pose_buffers(n, b)      # what each actor shows (the output)
        self._dest = pose_buffers(n, b)      # destination frames of this step's switches
        self.offsets = inertial_state(n, b)
        self.queries = np.zeros((n, db.n_features), np.float32)
        self.best_frame = np.full(n, -1, np.int32)
        self.best_cost = np.full(n, np.inf, np.float32)
        self._switch = np.zeros(n, dtype=bool)
        self._rows = np.zeros(n, np.int64)
        self._dest_head = np.zeros(n, np.float64)
        self._all = np.arange(n, dtype=np.int64)
        self.n_searched = 0
        self.n_switched = 0
        self.root_velocity = np.zeros((n, 3))
        self._work = np.zeros(n, np.int64)   # sample_inertialized's row split
        sample_inertialized(db.playback, self.state.playhead, self._all, n, self.offsets, self.halflife, 0.0,
                            self.shown, self._work)

    # -- outputs ----------------------------------------------------------------------------
    @property
    def local_rotations(self) -> np.ndarray:
        """(N, B, 4) float32 — shown local rotations (root heading removed)."""
        return self.shown.rotations

    @property
    def root_height(self) -> np.ndarray:
        """(N,) float32 — shown root height."""
        return self.shown.root[:, 0]

    @property
    def frame(self) -> np.ndarray:
        """(N,) int32 — each actor's current database frame."""
        return self.state.frame

    def step(self, dt: float) -> None:
        """Advance every actor by ``dt`` seconds (see the module docstring)."""
        dt = float(dt)
        if not (np.isfinite(dt) and dt >= 0.0):
            raise LociValueError(f"Expected dt >= 0 seconds, got {dt!r}.")
        db, st = self.database, self.state
        trajectory_update(self.trajectory, self.desired_velocity, self.desired_yaw, self.position_halflife,
                          self.rotation_halflife, dt)
        k = select_searchers(st, db.frame_tags, self.desired_velocity, self.desired_yaw, self.speed_threshold,
                             self.yaw_threshold, dt, self.force_search, self._rows)
        self.force_search[:] = False
        self.n_searched = k
        if k:
            rows = self._rows
            build_queries(self.query_tables, self.trajectory, self.desired_velocity, self.desired_yaw,
                          self.position_halflife, self.rotation_halflife, st.root_xz, st.root_yaw, st.frame,
                          rows, k, self.queries)
            search_frames(db.search, self.queries, rows, k, st.frame, self.tag_mask, self.best_frame, self.best_cost)
            switch_needed(db.playback, st.frame, self.best_frame, rows, k, self._switch)
            _dest_heads(self.best_frame, rows, k, self._dest_head)
            sample_frames(db.playback, self._dest_head, rows, k, self._dest)
            shown_rates(db.playback, st.playhead, self.offsets, rows, k, self._switch, self.shown)
            inertialize_transition(self.offsets, self.shown, self._dest, rows, k, self._switch)
            self.n_switched = _jump(st, self.best_frame, self._switch, rows, k, self.search_interval,
                                    self._dest_head)
        else:
            self.n_switched = 0
        advance_playheads(db.playback, st, self.shown.root, dt)
        sample_inertialized(db.playback, st.playhead, self._all, self.n_actors, self.offsets, self.halflife, dt,
                            self.shown, self._work)
        _world_root_velocity(self.shown.root, st.root_yaw, self.root_velocity)
        sync_character(self.trajectory, st, self.shown.root, self.sync, dt)
