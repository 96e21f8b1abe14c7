"""AnimEventSystem: detect crossed clip markers for every bank and dispatch them in batches.

Detection is one kernel call per bank (:func:`loci_ecs.events.find_crossings_grouped`; the
module docstring of :mod:`loci_ecs.events` states the exact firing rules, including one footstep
per step from a sync group's leading leaf). Delivery is one :class:`EventBatch` per event name per bank per step,
through esper's own event registry (``esper.set_handler(name, fn)`` works, and so does
``sim.on_event``). Batches carry entity ids, not rows, so a handler may despawn actors freely.

A bank whose pose another system claimed (``bank.pose_source``) is not read from its tree (its
leaves are not what it shows): when the pose source plays clips itself it reports their markers
through ``pose_source.find_crossings(bank, out_row, out_marker, out_time) -> (found, dropped)``
(the tree kernels' buffer protocol: rows, library marker indices, times; ``found`` larger than the
buffers means grow them and call again), and those go out in the same batches; a pose source
without the method fires nothing (motion matching has it: systems/matching.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterator

import esper
import numpy as np

from loci_ecs.events import alternate_footsteps, find_crossings, find_crossings_grouped
from loci_ecs.kernels.events import find_crossings_parallel
from loci_ecs.systems.base import BankSystem
from loci_ecs.threads import LIGHT_PARALLEL_MIN_ROWS, parallel_rows

__all__ = ["AnimEventSystem", "Event", "EventBatch"]


@dataclass(frozen=True)
class Event:
    """One fired marker, for per-actor handling."""

    entity: int
    name: str
    time: float
    bone: str | None
    payload: Any
    clip: str


class EventBatch:
    """All firings of one event name in one step.

    entity : ndarray (m,) int64; marker : ndarray (m,) int64 (library marker index);
    time : ndarray (m,) float64 (unwrapped playhead time of the crossing; for a bank whose pose
    source reports its own crossings, what it says: motion matching gives the clip-local time);
    bank : the actor bank.
    Iterating yields :class:`Event` records; ``for_entity(e)`` filters one actor.
    """

    def __init__(self, name: str, bank, entity: np.ndarray, marker: np.ndarray, time: np.ndarray):
        self.name = name
        self.bank = bank
        self.entity = entity
        self.marker = marker
        self.time = time

    def __len__(self) -> int:
        return int(self.entity.size)

    def _event(self, k: int) -> Event:
        lib = self.bank.library
        m = int(self.marker[k])
        bone = int(lib.marker_bone[m])
        return Event(int(self.entity[k]), self.name, float(self.time[k]),
                     None if bone < 0 else self.bank.skeleton.names[bone],
                     lib.marker_payload[m], lib.clip_names[int(lib.marker_clip[m])])

    def __iter__(self) -> Iterator[Event]:
        return (self._event(k) for k in range(len(self)))

    def for_entity(self, entity: int) -> list[Event]:
        return [self._event(int(k)) for k in np.nonzero(self.entity == entity)[0]]

    def counts(self) -> dict[int, int]:
        """Firings per entity."""
        ids, c = np.unique(self.entity, return_counts=True)
        return dict(zip(ids.tolist(), c.tolist()))


class AnimEventSystem(BankSystem):
    """Finds markers crossed in each leaf's (previous, current] window and dispatches them."""

    def __init__(self, capacity: int = 1024):
        self._alloc(capacity)
        self.dropped = 0
        self.fired = 0

    def _alloc(self, capacity: int) -> None:
        self._grow_to = 0
        self.out_row = np.empty(capacity, np.int64)
        self.out_leaf = np.empty(capacity, np.int64)
        self.out_marker = np.empty(capacity, np.int64)
        self.out_time = np.empty(capacity, np.float64)

    def _detect(self, bank):
        source = bank.pose_source
        if source is not None:  # a pose source that plays clips reports its own crossings
            return self._fill(lambda: source.find_crossings(bank, self.out_row, self.out_marker, self.out_time))
        t, s, m = bank.template, bank.state, bank.markers
        threshold = float(self.sim.event_weight_threshold)
        if parallel_rows(bank.n, LIGHT_PARALLEL_MIN_ROWS):  # both rules (leaf_sync all -1: the per-leaf one)
            kernel = find_crossings_parallel
            args = (m.start, m.time, m.marker_id, m.step, bank.step_shifts, m.duration, t.leaf_clip, t.leaf_loop,
                    t.leaf_sync, s.prev_time, s.time, s.weight, s.prev_weight if t.n_sync else None, threshold, bank.n)
        elif t.n_sync:  # the sync-group footstep rule
            kernel = find_crossings_grouped
            args = (m.start, m.time, m.marker_id, m.step, bank.step_shifts, m.duration, t.leaf_clip, t.leaf_loop,
                    t.leaf_sync, s.prev_time, s.time, s.weight, s.prev_weight, threshold, bank.n)
        else:  # no sync group: every marker by the per-leaf rule (the same result, without the group checks)
            kernel = find_crossings
            args = (m.start, m.time, m.marker_id, m.duration, t.leaf_clip, t.leaf_loop, s.prev_time, s.time, s.weight,
                    threshold, bank.n)
        found = self._fill(lambda: kernel(*args, self.out_row, self.out_leaf, self.out_marker, self.out_time))
        if kernel is find_crossings_parallel and 4 * found > self.out_row.size:
            self._grow_to = max(self._grow_to, 8 * found)  # slack for the per-chunk shares (after this bank)
        if t.n_sync:  # the weights this call saw (where the step table had moved each footstep), and
            # each foot's footsteps in turn (loci_ecs.events, "Footsteps alternate")
            np.copyto(s.prev_weight[:bank.n], s.weight[:bank.n])
            found = alternate_footsteps(self.out_row, self.out_leaf, self.out_marker, self.out_time, found,
                                        bank.footstep_synced, bank.footstep_kind, bank.footstep_slot, s.step_state)
        return found

    def _fill(self, call) -> int:
        """``call()`` -> (found, dropped) into the output buffers; grown and called again when they
        were too small (the buffer protocol of the kernels and of ``pose_source.find_crossings``)."""
        found, dropped = call()
        if found > self.out_row.size:
            self._alloc(max(found, 2 * self.out_row.size))
            found, dropped = call()
        self.dropped += dropped
        return found

    def process(self, dt: float) -> None:
        batches: list[EventBatch] = []
        for bank in self.sim.banks:
            if not bank.n or bank.markers.time.size == 0:
                continue
            if bank.pose_source is not None and not hasattr(bank.pose_source, "find_crossings"):
                continue
            found = self._detect(bank)
            if not found:
                continue
            self.fired += found
            rows = self.out_row[:found]
            marker = self.out_marker[:found]  # views: the per-name selections below copy
            entity = bank.entity[rows]
            time = self.out_time[:found]
            name_id = bank.library.marker_name_id[marker]
            for nid in np.unique(name_id):
                sel = name_id == nid
                batches.append(EventBatch(bank.library.marker_names[int(nid)], bank, entity[sel], marker[sel], time[sel]))
            if self._grow_to > self.out_row.size:  # the batches above hold copies: the buffers may be replaced
                self._alloc(self._grow_to)
        # Deliver after detection for every bank, so handlers that spawn/despawn cannot disturb it.
        # A handler registered straight with esper that raises stops esper's loop over that event's
        # handlers; the error is kept so the rest of the step still runs (see Simulation.step).
        for batch in batches:
            for name in (batch.name, "anim_event"):
                try:
                    esper.dispatch_event(name, batch)
                except Exception as exc:
                    self.sim.handler_errors.append(exc)
