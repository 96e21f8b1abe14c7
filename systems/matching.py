"""Motion matching as an ECS stage: per-actor fields plus one :class:`MatchingSystem`.

    from loci_ecs.systems.matching import attach_motion_matching
    mm = attach_motion_matching(sim, database, skeleton, clips)
    ids = mm.spawn(100, positions=xz, headings=yaw)
    sim.field(ids[0], "desired_velocity")[:] = (0.0, 1.4)   # world units/s
    sim.step(1 / 60)

Everything goes through the public contract (systems/simulation.py's module docstring):

- per-actor state lives in user fields (``sim.add_field(..., templates=(its template,))``: only
  this stage's bank carries them, tree actors pay nothing), so it moves with its actor on
  swap-remove: the inputs ``desired_velocity (2,) f64``, ``desired_yaw () f64``, ``halflife ()
  f64`` (inertialization, s), ``tag_mask () u64``, and the ``mm_*`` state (playhead, frame, search
  timer, character root, trajectory spring, shown root channels, inertialization offsets);
- the system is a :class:`~loci_ecs.systems.base.BankSystem` placed ``before="blend"``; the shown
  local pose is written straight into ``bank.local_rotations`` / ``bank.root_positions``, the
  root motion into ``bank.position`` / ``bank.heading`` / ``bank.linear_velocity`` /
  ``bank.yaw_rate``, all from the database clips (so feet and travel agree);
- the banks it drives are claimed with ``bank.pose_source = system`` (the contract's pose-source
  claim, see components/bank.py): the built-in blend, root-motion and anim-event stages skip them.

Anim events: a matching actor fires the markers of the clip it plays -- ``foot_down`` /
``foot_up`` (authored or detected, as for tree actors) and any user marker -- in the same
:class:`~loci_ecs.systems.events.EventBatch` batches, by the same ``sim.on_event`` handlers, at the
same point of the step (the "events" slot): the anim-event stage asks the bank's pose source for
its crossings (:meth:`MatchingSystem.find_crossings`, the contract's hook for pose sources that
play clips). Each step's window runs from where the last one ended, or from the destination of
this step's jump (a marker on the landing frame included), to the new playhead
(:func:`~loci_ecs.matching.player.playhead_crossings`): every marker the playhead passes fires
once, none fires twice across a jump, and the clip a jump leaves fires nothing more. Footsteps
alternate per foot (:func:`loci_ecs.events.alternate_footsteps`, ``mm_step_state``): a jump back to just before
a foot_down the foot already made (searches every 0.1 s while turning do this) replays the
marker, and a foot_down of a foot that is down, or a foot_up of one that is up, is dropped. A batch's
``time`` is the marker's clip-local time. (The ``mm_foot_down`` / ``mm_foot_up`` events of the
database's contact flags are gone: one footstep vocabulary serves both kinds of actor.)

Actors of this stage are spawned by :meth:`MatchingSystem.spawn` with a one-clip placeholder tree
(its template is the bank key; its leaf playhead advances but nothing reads it).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from numba import njit

from loci_ecs.animtree import Clip, Tree
from loci_ecs.errors import LociValueError
from loci_ecs.events import alternate_footsteps, footstep_slots
from loci_ecs.matching.database import ALL_TAGS, MatchingDatabase
from loci_ecs.matching.inertialize import (DEFAULT_HALFLIFE, InertialState, PoseBuffers, inertialize_transition,
                                           pose_buffers)
from loci_ecs.matching.player import (DEFAULT_SYNC, ActorState, SyncParams, _dest_heads, _jump, _world_root_velocity,
                                      advance_playheads, mark_jumps, playhead_crossings, sample_frames,
                                      select_searchers, sync_character)
from loci_ecs.matching.sampling import sample_inertialized, shown_rates
from loci_ecs.matching.search import search_frames, switch_needed
from loci_ecs.matching.trajectory import (DEFAULT_POSITION_HALFLIFE, DEFAULT_ROTATION_HALFLIFE, HORIZON_SECONDS,
                                          QueryTables, TrajectoryState, build_queries, trajectory_update)
from loci_ecs.skeleton import Skeleton
from loci_ecs.systems.base import BankSystem

__all__ = ["attach_motion_matching", "MatchingSystem", "INPUT_FIELDS"]

INPUT_FIELDS = ("desired_velocity", "desired_yaw", "halflife", "tag_mask")


def _fields(n_bones: int, n_feet: int = 1) -> dict[str, tuple[tuple[int, ...], Any, Any]]:
    b = n_bones
    return {
        "desired_velocity": ((2,), np.float64, 0.0), "desired_yaw": ((), np.float64, 0.0),
        "halflife": ((), np.float64, DEFAULT_HALFLIFE), "tag_mask": ((), np.uint64, ALL_TAGS),
        "mm_position_halflife": ((), np.float64, DEFAULT_POSITION_HALFLIFE),
        "mm_rotation_halflife": ((), np.float64, DEFAULT_ROTATION_HALFLIFE),
        "mm_ready": ((), np.bool_, False), "mm_force": ((), np.bool_, False),
        "mm_playhead": ((), np.float64, 0.0), "mm_frame": ((), np.int32, 0), "mm_timer": ((), np.float64, 0.0),
        "mm_root_xz": ((2,), np.float64, 0.0), "mm_root_yaw": ((), np.float64, 0.0),
        "mm_last_velocity": ((2,), np.float64, 0.0), "mm_last_yaw": ((), np.float64, 0.0),
        "mm_traj_position": ((2,), np.float64, 0.0), "mm_traj_velocity": ((2,), np.float64, 0.0),
        "mm_traj_acceleration": ((2,), np.float64, 0.0), "mm_traj_yaw": ((), np.float64, 0.0),
        "mm_traj_yaw_rate": ((), np.float64, 0.0),
        "mm_angular_velocity": ((b, 3), np.float32, 0.0), "mm_root": ((4,), np.float32, 0.0),
        "mm_root_rate": ((4,), np.float32, 0.0),
        "mm_rot_offset": ((3, b), np.float32, 0.0), "mm_rot_offset_vel": ((3, b), np.float32, 0.0),
        "mm_root_offset": ((4,), np.float32, 0.0), "mm_root_offset_vel": ((4,), np.float32, 0.0),
        "mm_decay": ((4,), np.float64, 0.0), "mm_extent": ((2,), np.float32, 0.0),
        "mm_window_from": ((), np.float64, 0.0), "mm_window_jump": ((), np.bool_, False),
        "mm_step_state": ((max(n_feet, 1),), np.int8, 0),  # each foot's last footstep (1 down, 2 up, 0 none)
    }


class MatchingSystem(BankSystem):
    """Drives the local pose and root motion of the banks it claimed from a :class:`MatchingDatabase`.

    database : MatchingDatabase ; skeleton : the skeleton its clips belong to
    search_interval : s between periodic searches ; speed_threshold, yaw_threshold : sharp-change
        triggers (as :class:`~loci_ecs.matching.MatchingPlayer`) ; sync : how the character is kept
        near its simulation (:class:`~loci_ecs.matching.player.SyncParams`, default adjustment by
        velocity and no clamping; see :func:`~loci_ecs.matching.player.sync_character`).
    """

    def __init__(self, database: MatchingDatabase, skeleton: Skeleton, template: Any, *,
                 search_interval: float = 0.1, speed_threshold: float | None = None,
                 yaw_threshold: float = np.deg2rad(30.0), sync: SyncParams = DEFAULT_SYNC):
        self.database = database
        self.skeleton = skeleton
        self.template = template
        self.search_interval = float(search_interval)
        if speed_threshold is None:
            speed = np.linalg.norm(database.root_velocity[database.searchable, :2], axis=1)
            speed_threshold = max(0.25 * float(np.percentile(speed, 90)), 1e-6)
        self.speed_threshold = float(speed_threshold)
        self.yaw_threshold = float(yaw_threshold)
        if not isinstance(sync, SyncParams):
            raise LociValueError(f"Expected sync to be a SyncParams (see sync_params), got {type(sync).__name__}.")
        self.sync = sync
        self.start_frame = int(np.flatnonzero(database.searchable)[0])
        self.query_tables = QueryTables(database.features, database.mean, database.scale, HORIZON_SECONDS.copy())
        self._scratch: dict[int, dict[str, Any]] = {}
        self.n_searched = 0
        self.n_switched = 0
        self.dt = 0.0  # the step of the last process_bank (its event windows span it)
        lib = template.library   # markers are the library's; each database clip maps to its clip by name
        self.clip_map = np.array([lib.clip_id(name) if name in lib else -1 for name in database.clip_names],
                                 dtype=np.int64)

    # -- spawning --------------------------------------------------------------------------------
    def spawn(self, count: int, *, positions=None, headings=None, fields: Mapping[str, Any] | None = None,
              tints=None) -> np.ndarray:
        """Spawn ``count`` motion-matching actors (see :meth:`Simulation.spawn_actors`); returns entity ids.

        Their ``desired_yaw`` starts at their heading unless ``fields`` gives it."""
        ids = self.sim.spawn_actors(self.skeleton, self.template, count, positions=positions, headings=headings,
                                    fields=fields, tints=tints)
        for bank in self.sim.banks:
            if bank.template is self.template:
                bank.pose_source = self
                if not fields or "desired_yaw" not in fields:   # face where they were spawned facing
                    lo = bank.n - len(ids)   # a batch spawn appends contiguous rows
                    bank.fields["desired_yaw"][lo:bank.n] = bank.heading[lo:bank.n]
        return ids

    # -- per step --------------------------------------------------------------------------------
    def _buffers(self, bank) -> dict[str, Any]:
        s = self._scratch.get(id(bank))
        if s is None or s["cap"] < bank.capacity:
            cap, b, d = bank.capacity, self.database.n_bones, self.database.n_features
            s = {"cap": cap, "dest": pose_buffers(cap, b),
                 "queries": np.zeros((cap, d), np.float32), "best_frame": np.full(cap, -1, np.int32),
                 "best_cost": np.zeros(cap, np.float32), "switch": np.zeros(cap, np.bool_),
                 "rows": np.zeros(cap, np.int64), "dest_head": np.zeros(cap), "all": np.arange(cap, dtype=np.int64),
                 "root_velocity": np.zeros((cap, 3)), "fresh": np.zeros(cap, np.int64),
                 "work": np.zeros(cap, np.int64)}
            self._scratch[id(bank)] = s
        return s

    def _start(self, bank, rows: np.ndarray) -> None:
        """First step of newly spawned actors: character and simulation at the spawn transform."""
        f = bank.fields
        xz = bank.position[rows][:, [0, 2]]
        f["mm_root_xz"][rows] = xz
        f["mm_traj_position"][rows] = xz
        for name in ("mm_root_yaw", "mm_traj_yaw", "mm_last_yaw"):
            f[name][rows] = bank.heading[rows]
        f["mm_playhead"][rows] = self.start_frame
        f["mm_frame"][rows] = self.start_frame
        f["mm_timer"][rows] = 0.0
        for name in ("mm_traj_velocity", "mm_traj_acceleration", "mm_traj_yaw_rate", "mm_last_velocity",
                     "mm_rot_offset", "mm_rot_offset_vel", "mm_root_offset", "mm_root_offset_vel", "mm_decay",
                     "mm_extent", "mm_step_state"):
            f[name][rows] = 0
        f["mm_force"][rows] = True
        f["mm_window_from"][rows] = self.start_frame   # nothing played yet: the first window opens here
        f["mm_window_jump"][rows] = False
        f["mm_ready"][rows] = True

    def process_bank(self, bank, dt: float) -> None:
        if bank.pose_source is not self:
            return
        n = bank.n
        db = self.database
        v = bank.field
        s = self._buffers(bank)
        fresh = s["fresh"][:_not_ready(v("mm_ready"), s["fresh"])]
        if fresh.size:
            self._start(bank, fresh)
        traj = TrajectoryState(v("mm_traj_position"), v("mm_traj_velocity"), v("mm_traj_acceleration"),
                               v("mm_traj_yaw"), v("mm_traj_yaw_rate"))
        st = ActorState(v("mm_playhead"), v("mm_frame"), v("mm_timer"), v("mm_root_xz"), v("mm_root_yaw"),
                        v("mm_last_velocity"), v("mm_last_yaw"))
        shown = PoseBuffers(bank.local_rotations[:n], v("mm_angular_velocity"), v("mm_root"), v("mm_root_rate"))
        offsets = InertialState(v("mm_rot_offset"), v("mm_rot_offset_vel"), v("mm_root_offset"),
                                v("mm_root_offset_vel"), v("mm_decay"), v("mm_extent"))
        dest = PoseBuffers(*(a[:n] for a in s["dest"]))
        dvel, dyaw, ph, rh = v("desired_velocity"), v("desired_yaw"), v("mm_position_halflife"), v("mm_rotation_halflife")
        if fresh.size:  # a fresh actor shows its start frame before any switch blends from it
            sample_frames(db.playback, st.playhead, fresh, fresh.size, shown)
        trajectory_update(traj, dvel, dyaw, ph, rh, dt)
        rows = s["rows"]
        force = v("mm_force")
        k = select_searchers(st, db.frame_tags, dvel, dyaw, self.speed_threshold, self.yaw_threshold, dt, force, rows)
        force[:] = False
        self.n_searched = k
        self.n_switched = 0
        if k:
            build_queries(self.query_tables, traj, dvel, dyaw, ph, rh, st.root_xz, st.root_yaw, st.frame, rows, k,
                          s["queries"])
            search_frames(db.search, s["queries"], rows, k, st.frame, v("tag_mask"), s["best_frame"], s["best_cost"])
            switch_needed(db.playback, st.frame, s["best_frame"], rows, k, s["switch"])
            _dest_heads(s["best_frame"], rows, k, s["dest_head"])
            sample_frames(db.playback, s["dest_head"], rows, k, dest)
            shown_rates(db.playback, st.playhead, offsets, rows, k, s["switch"], shown)
            inertialize_transition(offsets, shown, dest, rows, k, s["switch"])
            mark_jumps(s["switch"], rows, k, n, v("mm_window_jump"))
            self.n_switched = _jump(st, s["best_frame"], s["switch"], rows, k, self.search_interval, s["dest_head"])
        else:
            v("mm_window_jump")[:] = False
        np.copyto(v("mm_window_from"), st.playhead)   # this step's event window opens here (find_crossings)
        self.dt = float(dt)
        advance_playheads(db.playback, st, shown.root, dt)
        sample_inertialized(db.playback, st.playhead, s["all"], n, offsets, v("halflife"), dt, shown, s["work"])
        rv = s["root_velocity"][:n]
        _world_root_velocity(shown.root, st.root_yaw, rv)
        sync_character(traj, st, shown.root, self.sync, dt)
        # the bank's root: world transform and in-place root height (x, z stay 0: the root is on its ground point)
        bank.position[:n, 0] = st.root_xz[:, 0]
        bank.position[:n, 2] = st.root_xz[:, 1]
        bank.heading[:n] = st.root_yaw
        bank.root_positions[:n, 0] = 0.0
        bank.root_positions[:n, 1] = shown.root[:, 0]
        bank.root_positions[:n, 2] = 0.0
        bank.linear_velocity[:n, 0] = rv[:, 0]
        bank.linear_velocity[:n, 1] = 0.0
        bank.linear_velocity[:n, 2] = rv[:, 1]
        bank.yaw_rate[:n] = rv[:, 2]

    # -- anim events (called by the anim-event stage, systems/events.py) ----------------------------
    def find_crossings(self, bank, out_row: np.ndarray, out_marker: np.ndarray, out_time: np.ndarray
                       ) -> tuple[int, int]:
        """The markers the playheads of ``bank`` passed this step (see the module docstring) into
        the caller's buffers: actor rows, library marker indices, clip-local times. Returns
        (found, dropped); when ``found`` exceeds the buffers nothing is consumed, so the caller grows
        them and calls again; otherwise the windows close (a second call finds nothing)."""
        n = bank.n
        v = bank.field
        m = bank.markers
        found, dropped = playhead_crossings(self.database.playback, self.clip_map, m.start, m.time, m.marker_id,
                                            v("mm_window_from"), v("mm_window_jump"), v("mm_playhead"), self.dt, n,
                                            out_row, out_marker, out_time)
        if found <= out_row.shape[0]:
            np.copyto(v("mm_window_from"), v("mm_playhead"))
            v("mm_window_jump")[:] = False
            found = alternate_footsteps(out_row, None, out_marker, out_time, found, None, bank.footstep_kind,
                                        bank.footstep_slot, v("mm_step_state"))
        return found, dropped


@njit(cache=True)
def _not_ready(ready, out):
    """Rows whose ``ready (n,) bool`` is False into ``out``; returns their count."""
    k = 0
    for a in range(ready.shape[0]):
        if not ready[a]:
            out[k] = a
            k += 1
    return k


def attach_motion_matching(sim: Any, database: MatchingDatabase, skeleton: Skeleton, clips: Mapping[str, Any],
                           **options: Any) -> MatchingSystem:
    """Register the motion-matching fields on ``sim`` and add a :class:`MatchingSystem` before "blend".

    skeleton, clips : what ``database`` was built from (the bones must match; the clips give the
        placeholder tree its library). options : passed to :class:`MatchingSystem`.
    Returns the system; spawn its actors with :meth:`MatchingSystem.spawn`.
    """
    if not isinstance(database, MatchingDatabase):
        raise LociValueError(f"Expected a MatchingDatabase, got {type(database).__name__}.")
    if tuple(skeleton.names) != tuple(database.bone_names):
        raise LociValueError("The skeleton's bones differ from the database's "
                             f"({skeleton.n_bones} vs {database.n_bones} bones).")
    first = next(iter(clips))
    template = sim.template(skeleton, Tree(Clip(first)), clips)
    for name, (shape, dtype, default) in _fields(database.n_bones, footstep_slots(template.library)[2]).items():
        sim.add_field(name, shape, dtype, default, templates=(template,))   # tree actors carry none of it
    system = MatchingSystem(database, skeleton, template, **options)
    sim.add_system(system, before="blend")
    return system
