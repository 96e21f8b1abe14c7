"""Per-actor anim-tree state: structure-of-arrays rows that many actors of one template fill.

Rows are actors (first axis, capacity ``cap``; live actors are rows ``[0, n)``); the arrays are
allocated up front, grow by reallocation and are gathered into :class:`~loci_ecs.kernels.tables.StateTables`
for the kernels.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from loci_ecs.errors import LociValueError
from loci_ecs.events import footstep_slots
from loci_ecs.kernels.inertial import StageInertiaState
from loci_ecs.kernels.tables import StateTables

if TYPE_CHECKING:
    from loci_ecs.animtree.template import Template

__all__ = ["AnimState"]


class AnimState:
    """Per-actor anim-tree state (structure of arrays, first axis = actor row).

    params (cap, n_param_values) f32 — initialised to the defaults; see ``template.param_slice``
    time, prev_time (cap, n_leaves) f64 — unwrapped clip-local playheads, before/after the last advance
    weight (cap, n_leaves) f32 — global scalar leaf weights after the last update (module docstring)
    prev_weight (cap, n_leaves) f32 — the weights the anim-event stage saw at its last call (NaN: a
    row it has not seen; the sync-group footstep rule, :mod:`loci_ecs.events`; (cap, 0) for a
    template without sync groups)
    step_state (cap, S) i1 — each foot's last group footstep, 1 down, 2 up, 0 none (S: the bones with
    footstep markers, :func:`loci_ecs.events.footstep_slots`; (cap, 0) without sync groups)
    seq_time (cap, n_seqs) f64 — sequence clocks
    sync_phase (cap, n_sync) f64 — unwrapped phase (segments) of each sync group (``spec.SYNC_DOC``); a
    synced leaf's ``time`` is derived from it on every advance
    term_w (cap, n_terms) f64, term_on (cap, n_terms) u1, term_bw (cap, n_masked_terms, B) f64 (float64:
    inside the smooth-sign zone a blend amplifies weight rounding, float32 weights cost up to 3e-5),
    group_on (cap, n_groups) u1, add_alpha (cap, n_adds) f64 — the weight stage's outputs
    bufs (n_groups - 1, cap, B, 4) f64, buf_root (n_groups - 1, cap, 3) f64, buf_trans (n_groups - 1,
    cap, T, 3) f64 (T = the library's translated bones, usually 0) — additive-group scratch
    stage_* — the inertial stage changes' per-row state, :class:`~loci_ecs.kernels.inertial.StageInertiaState`
    (``stage`` holds it; its bone axis is empty, B = 0, for a template without inertial stages)
    dt — the step of the last :meth:`Template.advance` (the inertial stage changes decay by it)
    """

    _ROW_FIELDS = ("params", "time", "prev_time", "weight", "prev_weight", "step_state", "seq_time", "term_w",
                   "term_on", "term_bw", "group_on", "add_alpha", "sync_phase") + tuple(
        "stage_" + f for f in StageInertiaState._fields)

    def __init__(self, template: "Template", capacity: int):
        cap = int(capacity)
        if cap < 1:
            raise LociValueError(f"Expected capacity >= 1, got {capacity!r}.")
        self.template = template
        self.capacity = 0
        self.dt = 0.0
        self._alloc(cap)
        self.reset_rows(np.arange(cap))

    def _alloc(self, cap: int) -> None:
        t = self.template
        b = t.skeleton.n_bones
        shapes = {
            "params": ((t.n_param_values,), np.float32), "time": ((t.n_leaves,), np.float64),
            "prev_time": ((t.n_leaves,), np.float64), "weight": ((t.n_leaves,), np.float32),
            "prev_weight": ((t.n_leaves if t.n_sync else 0,), np.float32),  # only the group rule reads it
            "step_state": ((max(footstep_slots(t.library)[2], 1) if t.n_sync else 0,), np.int8),
            "seq_time": ((t.n_seqs,), np.float64), "term_w": ((t.n_terms,), np.float64),
            "term_on": ((t.n_terms,), np.uint8), "term_bw": ((t.n_masked_terms, b), np.float64),
            "group_on": ((t.n_groups,), np.uint8), "add_alpha": ((t.n_adds,), np.float64),
            "sync_phase": ((t.n_sync,), np.float64),
        }
        ki = t.n_inertial_seqs
        # no inertial stage: every stage_* field is empty per row (nothing per actor, per bone or not)
        bi, two, one = (b, 2, ()) if ki else (0, 0, (0,))
        shapes.update({
            "stage_seq_prev": ((ki,), np.float64), "stage_hist": ((2, bi, 4), np.float32),
            "stage_hist_y": ((two,), np.float32), "stage_hist_n": (one, np.int32), "stage_hist_dt": (one, np.float64),
            "stage_raw": ((bi, 4), np.float32), "stage_raw_y": (one, np.float32), "stage_g0": ((3, bi), np.float32),
            "stage_gv": ((3, bi), np.float32), "stage_y_off": ((two,), np.float32), "stage_clock": (one, np.float64),
            "stage_halflife": (one, np.float64), "stage_phase": (one, np.uint8),
        })
        old = self.capacity
        for name, (shape, dtype) in shapes.items():
            new = np.zeros((cap,) + shape, dtype=dtype)
            if old:
                new[:old] = getattr(self, name)
            setattr(self, name, new)
        nbuf = t.n_groups - 1  # one per additive group; none (zero-sized) for trees without additives
        # float64: a group output re-enters a smooth-sign blend, which can amplify float32 rounding ~1000x
        self.bufs = np.zeros((nbuf, cap, b, 4), dtype=np.float64)
        self.buf_root = np.zeros((nbuf, cap, 3), dtype=np.float64)
        self.buf_trans = np.zeros((nbuf, cap, t.library.n_translated, 3), dtype=np.float64)
        self._rows = np.arange(cap, dtype=np.int64)
        self.capacity = cap
        self.tables = StateTables(self.params, self.time, self.prev_time, self.seq_time, self.weight, self.term_w,
                                  self.term_on, self.term_bw, self.group_on, self.add_alpha, self.bufs, self.buf_root,
                                  self.buf_trans, self.sync_phase)
        self.plain_tables = tuple(self.tables)  # what the stage calls pass (see Template._plain)
        self.stage = StageInertiaState(*(getattr(self, "stage_" + f) for f in StageInertiaState._fields))

    def grow(self, new_capacity: int) -> None:
        """Enlarge to ``new_capacity`` rows, keeping rows [0, capacity); new rows start reset."""
        new = int(new_capacity)
        if new < self.capacity:
            raise LociValueError(f"Expected new capacity >= {self.capacity}, got {new}.")
        if new == self.capacity:
            return
        old = self.capacity
        self._alloc(new)
        self.reset_rows(np.arange(old, new))

    def _rows_arg(self, rows: Any) -> np.ndarray:
        r = np.atleast_1d(np.asarray(rows, dtype=np.int64))
        if r.ndim != 1 or (r.size and (r.min() < 0 or r.max() >= self.capacity)):
            raise LociValueError(f"Expected row indices in [0, {self.capacity}), got {r.tolist()[:8]}.")
        return np.ascontiguousarray(r)

    def reset_rows(self, rows: Any) -> None:
        """Rows back to the start: default params, playheads at their start offsets, clocks at 0."""
        r = self._rows_arg(rows)
        self.params[r] = self.template.param_defaults
        self.prev_weight[r] = np.nan  # the event stage has not seen the row yet
        self.step_state[r] = 0  # no footstep yet
        self.stage_phase[r] = 0  # a new actor has shown nothing yet: no change to hide, no history
        self.stage_hist_n[r] = 0
        self.restart_rows(r)

    def restart_rows(self, rows: Any) -> None:
        """Playheads of ``rows`` to their start offsets using each row's *current* params (no events:
        ``prev_time == time``); weights are refreshed."""
        r = self._rows_arg(rows)
        t = self.template
        if not r.size:
            return
        self.seq_time[r] = 0.0
        for leaf in range(t.n_leaves):
            node = int(t.leaf_node[leaf])
            col = int(t.node_scol[node])
            self.time[r, leaf] = self.params[r, col] if col >= 0 else t.node_sconst[node]
        self._start_groups(r, range(t.n_sync))
        t._advance_rows(self, r, r.size, 0.0)
        self.prev_time[r] = self.time[r]
        self._sync_stage_clocks(r)
        t._weights_rows(self, r, r.size)

    def restart_leaves(self, rows: Any, leaves: Any, seqs: Any = ()) -> None:
        """Like :meth:`restart_rows` for some leaves only (and the sequences ``seqs``, whose clocks go
        back to 0): the rest of the tree keeps playing. No events fire for the jump."""
        r = self._rows_arg(rows)
        lv = np.atleast_1d(np.asarray(leaves, dtype=np.int64))
        sq = np.atleast_1d(np.asarray(seqs, dtype=np.int64))
        t = self.template
        if not r.size or not lv.size:
            return
        if sq.size:
            self.seq_time[np.ix_(r, sq)] = 0.0
        groups = np.unique(t.leaf_sync[lv])
        groups = groups[groups >= 0]
        if groups.size:  # a synced leaf restarts its whole group (spec.SYNC_DOC)
            lv = np.union1d(lv, np.nonzero(np.isin(t.leaf_sync, groups))[0])
        for leaf in lv:
            node = int(t.leaf_node[leaf])
            col = int(t.node_scol[node])
            self.time[r, leaf] = self.params[r, col] if col >= 0 else t.node_sconst[node]
        self._start_groups(r, groups.tolist())
        t._advance_rows(self, r, r.size, 0.0)  # sequence leaves take their time from the (reset) clocks
        self.prev_time[np.ix_(r, lv)] = self.time[np.ix_(r, lv)]
        self._sync_stage_clocks(r)
        t._weights_rows(self, r, r.size)

    def _sync_stage_clocks(self, r: np.ndarray) -> None:
        """A restart is a jump, not a stage change: the inertial detection starts from the new clocks."""
        seqs = self.template.stage_inertia_seqs
        if seqs.size:
            self.stage_seq_prev[r] = self.seq_time[np.ix_(r, seqs)]

    def _start_groups(self, r: np.ndarray, groups: Any) -> None:
        """Group phases of rows ``r`` to ``K * start / duration`` of each group's first member (``time``
        holds the members' start offsets here)."""
        t = self.template
        for g in groups:
            first = int(t.sync_leaves[g][0])
            k = int(t.knot_count[first]) - 1
            self.sync_phase[r, g] = k * self.time[r, first] / t.leaf_duration[first]

    def copy_row(self, src: int, dst: int) -> None:
        """Copy every per-actor field of row ``src`` into row ``dst`` (the bank's swap-remove)."""
        for name in self._ROW_FIELDS:
            arr = getattr(self, name)
            arr[dst] = arr[src]
