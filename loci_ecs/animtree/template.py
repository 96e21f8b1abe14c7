"""Compiled anim-tree templates: the run-time tables many actors share, and the stage calls.

``compile_tree(tree, library)`` runs the offline compiler (:mod:`loci_ecs.animtree.compiler`:
validation, :class:`TreeError` naming the node) and flattens its output into the named tables of
:mod:`loci_ecs.kernels.tables` that the kernels take. Per-actor data live in an :class:`AnimState` whose arrays have the
actor row as first axis; live actors are rows ``[0, n)``.

Evaluation model (the seed's single accumulator). Every clip leaf and every additive node is a
*term* of one *accumulation group*: the root group, or the base / delta group of an additive.
A term's weight is the product of the blend weights on its path inside its group; masks make it
per bone (``(1 - w m_b)`` for the base side, ``w m_b`` for the layer). Within a group the terms'
weights sum to 1 on every bone; each group accumulates ``w * s * q`` into one pose per actor
(smooth hemisphere sign, see :mod:`loci_ecs.kernels.blending`) and normalises it. An additive
node's output is ``base * (conj(ref) * delta) ^ alpha`` (ref = the reference clip's first frame),
which then enters its parent group as one term. Terms whose weight is ~0 for an actor are
skipped, and so are whole groups under them.

Playheads. ``time`` holds each leaf's clip-local playhead *unwrapped* (monotonic in the playback
direction); the loop wrap or clamp is applied only when sampling, using ``leaf_loop``. Leaves
inside a sequence stage derive their playhead from the sequence clock (see
:func:`loci_ecs.kernels.animtree.active_time`); leaves of a looping sequence are sampled looping.
Such a leaf restarts exactly at each stage start when the stage length equals its clip length /
speed (the default); otherwise it continues modulo its clip length. Looping clips that are
direct children of a ``sync=True`` blend share their group's phase instead of their own clock
(:data:`loci_ecs.animtree.spec.SYNC_DOC`).

``weight`` (cap, n_leaves) is each leaf's *global* scalar weight after the last update: the product
of the path weights, a masked stretch counted by its weight averaged over the bones, an additive
delta leaf scaled by the additive weight ``alpha``. It feeds root motion and event thresholds.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from loci_ecs.animtree.compiler import Compiler, TreeError
from loci_ecs.animtree.lift import build_lift
from loci_ecs.animtree.spec import Tree
from loci_ecs.animtree.state import AnimState
from loci_ecs.errors import LociKeyError, LociValueError
from loci_ecs.kernels.animtree import advance_rows, advance_weights_rows, floor_lift_rows, weights_rows
from loci_ecs.kernels.inertial import StageInertiaTables, inertialize_stages, inertialize_stages_parallel
from loci_ecs.kernels.parallel_tree import (
    advance_rows_parallel, advance_weights_rows_parallel, weights_rows_parallel,
)
from loci_ecs.kernels.blending import (
    HEMISPHERE_EPS, REST_FILL_WEIGHT, additive_combine, additive_translations, blend_group, blend_group_parallel,
)
from loci_ecs.kernels.tables import (
    ClipTables, GroupTerms, LeafTables, ProgramTables, RestPose, SequenceTables, WeightScratch,
)
from loci_ecs.threads import LIGHT_PARALLEL_MIN_ROWS, parallel_rows

__all__ = ["TreeError", "Template", "AnimState", "compile_tree", "evaluate"]

_SOA: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


SOA_LANES = 8  # the blend's bone loops run over B rounded up to this, so no scalar remainder is left


def padded_bones(n_bones: int) -> int:
    """``n_bones`` rounded up to a multiple of :data:`SOA_LANES`."""
    return -(-int(n_bones) // SOA_LANES) * SOA_LANES


def _component_major(library) -> np.ndarray:
    """``library.rotations`` as (F, 4, padded_bones(B)) float32 (pad bones: the identity), one copy
    per library (and rotations array) shared by its templates. It is made when a template is
    compiled: a library's packed frames are not meant to change afterwards."""
    rot = library.rotations
    f, b = rot.shape[0], rot.shape[1]
    cached = _SOA.get(library)
    if cached is not None and cached[0] is rot:
        return cached[1]
    soa = np.zeros((f, 4, padded_bones(b)), np.float32)
    soa[:, 3, b:] = 1.0
    soa[:, :, :b] = np.asarray(rot, dtype=np.float32).transpose(0, 2, 1)
    _SOA[library] = (rot, soa)
    return soa


class Template:
    """A compiled anim-tree shared by many actors (see the module docstring).

    library : the ClipLibrary it samples; n_leaves ; leaf_clip (n_leaves,) int32 clip ids ;
    leaf_loop (n_leaves,) bool ; leaf_is_delta (n_leaves,) bool (leaves of additive deltas) ;
    leaf_names : labels of the leaves ; param_names ; param_defaults (n_param_values,) float32 ;
    n_sync : number of sync groups ; leaf_sync (n_leaves,) int32 group of each leaf (-1: own clock) ;
    sync_leaves : per group, its member leaves (see ``spec.SYNC_DOC``).
    param_roles : dict name -> frozenset of roles ("blend_weights", "blend_x", "speed", "start", "scale",
    "weight"; empty when no node reads it).
    """

    def __init__(self, tree: Tree, library: Any):
        c = Compiler(tree, library)
        root = c.visit(tree.root, "root", 0, False, -1, 0, False, False)
        c.steps.append(("group", 0))
        assert root == len(c.nodes) - 1
        self.tree = tree
        self.library = library
        self.skeleton = library.skeleton
        self._param_cols = dict(c.param_cols)
        self.param_names = tuple(c.param_cols)
        self.param_defaults = c.defaults
        # what each parameter feeds (see compiler.ROLE_BLEND_WEIGHTS); writers validate by role
        self.param_roles = {name: frozenset(c.param_roles.get(name, ())) for name in c.param_cols}
        self.n_param_values = int(c.defaults.shape[0])
        nodes = c.nodes
        i32 = np.int32
        self.n_nodes = len(nodes)
        self.node_kind = np.array([n.kind for n in nodes], dtype=i32)
        counts = [len(n.children) for n in nodes]
        self.child_count = np.array(counts, dtype=i32)
        self.child_start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(i32)
        self.children = np.array([ch for n in nodes for ch in n.children] or [0], dtype=i32)
        for f in ("pcol", "scol", "vstart", "leaf", "term", "slot", "mask", "seq", "add", "group", "encl_seq",
                  "encl_stage"):
            setattr(self, "node_" + f, np.array([getattr(n, f) for n in nodes], dtype=i32))
        self.node_pconst = np.array([n.pconst for n in nodes], dtype=np.float64)
        self.node_sconst = np.array([n.sconst for n in nodes], dtype=np.float64)
        self.values = np.array(c.values or [0.0], dtype=np.float64)
        # leaves
        self.n_leaves = len(c.leaves)
        self.leaf_node = np.array([lf[0] for lf in c.leaves], dtype=i32)
        self.leaf_clip = np.array([lf[1] for lf in c.leaves], dtype=i32)
        self.leaf_loop = np.array([lf[2] for lf in c.leaves], dtype=np.bool_)
        self.leaf_is_delta = np.array([lf[3] for lf in c.leaves], dtype=np.bool_)
        self.leaf_names = tuple(lf[4] for lf in c.leaves)
        # terms and groups
        self.n_terms = len(c.terms)
        self.term_group = np.array([t[0] for t in c.terms], dtype=i32)
        self.term_kind = np.array([t[1] for t in c.terms], dtype=i32)
        self.term_ref = np.array([t[2] for t in c.terms], dtype=i32)
        self.term_node = np.array([t[3] for t in c.terms], dtype=i32)
        masked = np.array(c.term_masked, dtype=bool)
        self.term_mslot = np.where(masked, np.cumsum(masked) - 1, -1).astype(i32)
        self.n_masked_terms = int(masked.sum())
        self.n_groups = len(c.groups)
        self.group_parent_term = np.array([g[0] for g in c.groups], dtype=i32)
        self.group_is_delta = np.array([g[1] for g in c.groups], dtype=bool)
        self._group_terms = []
        for g in range(self.n_groups):
            ids = np.nonzero(self.term_group == g)[0].astype(i32)
            self._group_terms.append((self.term_kind[ids].copy(), self.term_ref[ids].copy(), ids,
                                      self.term_mslot[ids].copy()))
        self._steps = tuple(c.steps)
        self.n_slots = c.n_slots
        b = self.skeleton.n_bones
        self.masks = np.array(c.masks, dtype=np.float64).reshape(len(c.masks), b) if c.masks else np.zeros((1, b))
        # sequences
        self.n_seqs = len(c.seqs)
        self.seq_loop = np.array([s["loop"] for s in c.seqs], dtype=np.bool_)
        self.seq_period = np.array([s["period"] for s in c.seqs], dtype=np.float64)
        self.seq_total = np.array([s["total"] for s in c.seqs], dtype=np.float64)
        ns = [len(s["starts"]) for s in c.seqs]
        self.seq_n_stages = np.array(ns, dtype=i32)
        self.seq_stage_off = np.concatenate([[0], np.cumsum(ns)[:-1]]).astype(i32) if ns else np.zeros(0, i32)
        self.stage_start = np.array([x for s in c.seqs for x in s["starts"]], dtype=np.float64)
        self.stage_len = np.array([x for s in c.seqs for x in s["lengths"]], dtype=np.float64)
        self.stage_overlap = np.array([x for s in c.seqs for x in s["overlaps"]], dtype=np.float64)
        self._stage_inertia(c.seqs)
        # additives
        self.n_adds = len(c.adds)
        self.add_ref_clip = np.array([a["ref"] for a in c.adds], dtype=i32)
        self.add_base_group = np.array([a["base"] for a in c.adds], dtype=i32)
        self.add_delta_group = np.array([a["delta"] for a in c.adds], dtype=i32)
        lib = library
        self.add_ref_rot = np.ascontiguousarray(lib.rotations[lib.offset[self.add_ref_clip]], dtype=np.float32) \
            if self.n_adds else np.zeros((0, b, 4), np.float32)
        self.add_ref_root = np.ascontiguousarray(lib.root_positions[lib.offset[self.add_ref_clip]], dtype=np.float32) \
            if self.n_adds else np.zeros((0, 3), np.float32)
        self.add_ref_trans = np.ascontiguousarray(lib.translations[lib.offset[self.add_ref_clip]], dtype=np.float32) \
            if self.n_adds else np.zeros((0, lib.n_translated, 3), np.float32)
        # sync groups (spec.SYNC_DOC)
        self.n_sync = len(c.syncs)
        self.node_sync = np.array([n.sync for n in nodes], dtype=i32)
        self.node_sync_in = np.array([n.sync_in for n in nodes], dtype=i32)
        self.leaf_sync = np.full(self.n_leaves, -1, dtype=i32)
        self.leaf_duration = np.ascontiguousarray(library.duration[self.leaf_clip], dtype=np.float64) \
            if self.n_leaves else np.zeros(0)
        self.knot_start = np.zeros(self.n_leaves, dtype=i32)
        self.knot_count = np.zeros(self.n_leaves, dtype=i32)
        knots: list[float] = []
        for g, sg in enumerate(c.syncs):
            for leaf, ks in zip(sg["leaves"], sg["knots"]):
                self.leaf_sync[leaf] = g
                self.knot_start[leaf] = len(knots)
                self.knot_count[leaf] = len(ks)
                knots.extend(ks)
        self.knots = np.array(knots or [0.0], dtype=np.float64)
        self.sync_leaves = tuple(np.array(sg["leaves"], dtype=i32) for sg in c.syncs)
        self._sync_lift = tuple(bool(sg["lift"]) for sg in c.syncs)
        self.max_children = max([len(n.children) for n in nodes] + [1])
        self.rest_rotations = np.ascontiguousarray(lib.rest_rotations, dtype=np.float32)
        self.rest_root = np.ascontiguousarray(lib.rest_root, dtype=np.float32)
        self.hemisphere_eps = HEMISPHERE_EPS
        self.rest_fill_weight = REST_FILL_WEIGHT
        # scratch shared by the stage calls (sized by the template, never by the actor count)
        self._wg = np.zeros(self.n_nodes)
        self._gw = np.zeros(self.n_nodes)
        self._rate = np.zeros(self.n_nodes)
        self._fb = np.zeros((max(self.n_slots, 1), b))
        self._kbuf = np.zeros(2 * self.max_children)
        self._wsum = np.zeros(padded_bones(b))
        self._acc = np.zeros((5, padded_bones(b)))  # component-major as ClipTables.rotations_soa, + a row of flags
        self.n_translated = int(lib.n_translated)
        self._tacc = np.zeros((self.n_translated, 3))
        self._no_trans = np.zeros((1, 0, 3), np.float32)  # out_translations of a library without tracks
        self.rest_translations = np.ascontiguousarray(lib.rest_translations, dtype=np.float32).reshape(-1, 3)
        # the named tables the kernels take (views of the arrays above, built once)
        self.program = ProgramTables(
            self.node_kind, self.child_start, self.child_count, self.children, self.node_pcol, self.node_pconst,
            self.node_scol, self.node_sconst, self.node_vstart, self.values, self.node_leaf, self.node_term,
            self.node_slot, self.node_mask, self.node_seq, self.node_add, self.node_group, self.node_encl_seq,
            self.node_encl_stage, self.term_mslot, self.masks, self.add_base_group, self.add_delta_group,
            self.node_sync, self.leaf_sync, self.leaf_duration, self.knot_start, self.knot_count, self.knots,
            self.node_sync_in)
        self.sequences = SequenceTables(self.seq_loop, self.seq_period, self.seq_total, self.seq_stage_off,
                                        self.seq_n_stages, self.stage_start, self.stage_len, self.stage_overlap)
        self.scratch = WeightScratch(self._rate, self._wg, self._gw, self._fb, self._kbuf)
        self.clip_tables = ClipTables(lib.rotations, lib.root_positions, lib.offset, lib.n_frames, lib.frame_time,
                                      lib.duration, lib.translations, lib.translated_bones,
                                      _component_major(lib))
        self.leaves = LeafTables(self.leaf_clip, self.leaf_loop)
        self.group_terms = tuple(GroupTerms(*terms) for terms in self._group_terms)
        # the same tables as plain tuples: what the stage calls pass (numba types a NamedTuple
        # argument field by field on every call; the kernels name them again inside)
        self._plain = {"program": tuple(self.program), "sequences": tuple(self.sequences),
                       "scratch": tuple(self.scratch), "clips": tuple(self.clip_tables),
                       "leaves": tuple(self.leaves), "terms": tuple(tuple(t) for t in self.group_terms)}
        self.lift = build_lift(self)  # floor_lift=True on the root sync blend (spec.SYNC_DOC), else None

    def _stage_inertia(self, seqs: list[dict]) -> None:
        """Tables of the inertial stage changes (spec.Stage.transition; kernels.inertial): each change
        at its stage's start on the sequence clock, and the leaves under each such sequence."""
        i32 = np.int32
        ks = [k for k, sq in enumerate(seqs) if sq["inertial"]]
        bound_start, times, halflives, first, leaf_start, leaves = [0], [], [], [], [0], []
        for k in ks:
            for stage, h in seqs[k]["inertial"]:
                times.append(seqs[k]["starts"][stage])
                halflives.append(h)
                first.append(stage == 0)
            bound_start.append(len(times))
            node = int(np.nonzero(self.node_seq == k)[0][0])
            leaves += sorted(int(self.node_leaf[i]) for i in self.subtree_nodes(node) if self.node_leaf[i] >= 0)
            leaf_start.append(len(leaves))
        self.n_inertial_seqs = len(ks)
        self.stage_inertia_seqs = np.array(ks, dtype=np.int64)
        self.stage_inertia = StageInertiaTables(
            np.array(ks, dtype=i32), self.seq_loop[ks].copy(), self.seq_period[ks].copy(),
            np.array(bound_start, dtype=i32), np.array(times, dtype=np.float64), np.array(halflives, dtype=np.float64),
            np.array(first, dtype=np.bool_), np.array(leaf_start, dtype=i32), np.array(leaves, dtype=i32))

    @property
    def rest(self) -> RestPose:
        """The rest pose and blend constants as the blend kernel takes them (``hemisphere_eps`` and
        ``rest_fill_weight`` may be changed on a template, e.g. to study the smooth sign)."""
        return RestPose(self.rest_rotations, self.rest_root, float(self.rest_fill_weight), float(self.hemisphere_eps),
                        self.rest_translations)

    def __repr__(self) -> str:
        return (f"Template({self.n_nodes} nodes, {self.n_leaves} leaves, {self.n_groups} groups, "
                f"params {list(self.param_names)})")

    # -- parameters -------------------------------------------------------------------------
    def param_slice(self, name: str) -> slice:
        """Columns of ``state.params`` holding parameter ``name``."""
        try:
            return self._param_cols[name]
        except KeyError:
            raise LociKeyError(f"No parameter {name!r}; this tree declares {list(self.param_names)}.") from None

    def subtree_nodes(self, node: int) -> list[int]:
        """Indices of ``node`` and every node below it in the program."""
        out, todo = [], [int(node)]
        while todo:
            i = todo.pop()
            out.append(i)
            start = int(self.child_start[i])
            todo.extend(int(c) for c in self.children[start:start + int(self.child_count[i])])
        return out

    def new_state(self, capacity: int) -> "AnimState":
        return AnimState(self, capacity)

    # -- stages -----------------------------------------------------------------------------
    def _check(self, state: "AnimState", n: int) -> int:
        if state.template is not self:
            raise LociValueError("This AnimState belongs to another template.")
        n = int(n)
        if not (0 <= n <= state.capacity):
            raise LociValueError(f"Expected 0 <= n <= capacity ({state.capacity}), got {n}.")
        return n

    def _advance_rows(self, state: "AnimState", rows: np.ndarray, m: int, dt: float) -> None:
        kernel = advance_rows_parallel if parallel_rows(m, LIGHT_PARALLEL_MIN_ROWS) else advance_rows
        kernel(rows, m, float(dt), state.plain_tables, self._plain["program"], self._plain["sequences"],
               self._plain["scratch"])

    def _weights_rows(self, state: "AnimState", rows: np.ndarray, m: int) -> None:
        kernel = weights_rows_parallel if parallel_rows(m, LIGHT_PARALLEL_MIN_ROWS) else weights_rows
        kernel(rows, m, state.plain_tables, self._plain["program"], self._plain["sequences"], self._plain["scratch"])

    @staticmethod
    def _step(dt: float) -> float:
        dt = float(dt)
        if not np.isfinite(dt):
            raise LociValueError(f"Expected a finite dt, got {dt!r}.")
        return dt

    def advance(self, state: "AnimState", n: int, dt: float) -> None:
        """``prev_time = time; time += dt * effective speed`` for rows [0, n) (negative speed: reverse)."""
        n, dt = self._check(state, n), self._step(dt)
        self._advance_rows(state, state._rows, n, dt)
        state.dt = dt  # the step the inertial stage kernel decays by (Template.blend)

    def advance_and_update_weights(self, state: "AnimState", n: int, dt: float) -> None:
        """:meth:`advance` then :meth:`update_weights` for rows [0, n), in one kernel call (the same result)."""
        n, dt = self._check(state, n), self._step(dt)
        kernel = advance_weights_rows_parallel if parallel_rows(n, LIGHT_PARALLEL_MIN_ROWS) else advance_weights_rows
        kernel(state._rows, n, dt, state.plain_tables, self._plain["program"], self._plain["sequences"],
               self._plain["scratch"])
        state.dt = dt

    def update_weights(self, state: "AnimState", n: int) -> None:
        """Leaf/term weights, skip flags and group activity for rows [0, n) from params and clocks."""
        n = self._check(state, n)
        self._weights_rows(state, state._rows, n)

    def blend(self, state: "AnimState", n: int, out_rotations: np.ndarray, out_root_positions: np.ndarray,
              out_translations: np.ndarray | None = None) -> None:
        """Sample, accumulate and normalise into ``out_rotations (>=n, B, 4)``, ``out_root_positions (>=n, 3)``
        and, when the library has translation tracks, ``out_translations (>=n, T, 3)`` (float32; T =
        ``library.n_translated``, the bones ``library.translated_bones``). ``out_translations`` may be
        None only when T == 0."""
        n = self._check(state, n)
        b = self.skeleton.n_bones
        t = self.n_translated
        if out_translations is None:
            if t:
                raise LociValueError(f"This library has {t} translated bones: pass `out_translations` of shape "
                                     f"(>={n}, {t}, 3).")
            out_translations = self._no_trans
            checks = ()
        else:
            checks = (("out_translations", out_translations, (t, 3)),)
        for name, arr, tail in (("out_rotations", out_rotations, (b, 4)), ("out_root_positions", out_root_positions, (3,))) \
                + checks:
            if not isinstance(arr, np.ndarray) or arr.dtype != np.float32 or arr.shape[1:] != tail \
                    or arr.shape[0] < n or not arr.flags.c_contiguous:
                raise LociValueError(f"Expected `{name}` to be a C-contiguous float32 array of shape (>={n}, "
                                 f"{', '.join(map(str, tail))}), got {getattr(arr, 'dtype', None)} "
                                 f"{getattr(arr, 'shape', type(arr).__name__)}.")
        group_kernel = blend_group_parallel if parallel_rows(n) else blend_group
        for kind, i in self._steps:
            if kind == "group":
                if i == 0:
                    o_rot, o_root, o_trans = out_rotations, out_root_positions, out_translations
                else:
                    o_rot, o_root, o_trans = state.bufs[i - 1], state.buf_root[i - 1], state.buf_trans[i - 1]
                group_kernel(n, i, self._plain["clips"], self._plain["leaves"], self._plain["terms"][i],
                             state.plain_tables, tuple(self.rest),
                             self._wsum, self._acc, self._tacc, o_rot, o_root, o_trans)
            else:
                gb = int(self.add_base_group[i])
                gd = int(self.add_delta_group[i])
                additive_combine(n, gb, gd, state.group_on, state.add_alpha[:, i], self.add_ref_rot[i],
                                 self.add_ref_root[i], state.bufs[gb - 1], state.buf_root[gb - 1],
                                 state.bufs[gd - 1], state.buf_root[gd - 1])
                if self.n_translated:
                    additive_translations(n, gb, gd, state.group_on, state.add_alpha[:, i], self.add_ref_trans[i],
                                          state.buf_trans[gb - 1], state.buf_trans[gd - 1])
        if self.lift is not None:
            floor_lift_rows(n, state.weight, state.sync_phase, self.lift, out_root_positions)
        if self.n_inertial_seqs:  # hide this frame's inertial stage changes (spec.Stage, kernels.inertial)
            kernel = inertialize_stages_parallel if parallel_rows(n) else inertialize_stages
            kernel(n, float(state.dt), self.stage_inertia, state.stage, state.seq_time, state.weight, out_rotations,
                   out_root_positions)

    # -- inspection (tests, tools; allocates) ---------------------------------------------------
    def leaf_bone_weights(self, state: "AnimState", n: int) -> np.ndarray:
        """Global per-bone weight of every leaf, shape (n, n_leaves, B), float64.

        A leaf's weight inside its group times the (per-bone) weight of the additive term that
        owns the group, recursively; delta leaves also carry ``alpha``. Non-delta leaves sum to 1
        on every bone.
        """
        n = self._check(state, n)
        b = self.skeleton.n_bones
        term_bone = np.empty((n, self.n_terms, b))
        for t in range(self.n_terms):
            ms = int(self.term_mslot[t])
            term_bone[:, t] = state.term_bw[:n, ms] if ms >= 0 else state.term_w[:n, t, None]
            term_bone[:, t] *= state.term_on[:n, t, None]
        group_scale = np.ones((n, self.n_groups, b))
        for g in range(1, self.n_groups):  # parents are created before children
            pt = int(self.group_parent_term[g])
            parent = int(self.term_group[pt])
            group_scale[:, g] = group_scale[:, parent] * term_bone[:, pt]
            if self.group_is_delta[g]:
                ad = int(np.nonzero(self.add_delta_group == g)[0][0])
                group_scale[:, g] *= state.add_alpha[:n, ad, None]
        out = np.empty((n, self.n_leaves, b))
        for leaf in range(self.n_leaves):
            t = int(self.node_term[self.leaf_node[leaf]])
            out[:, leaf] = term_bone[:, t] * group_scale[:, int(self.term_group[t])]
        return out


def compile_tree(tree: Tree, library: Any) -> Template:
    """Validate and compile ``tree`` against ``library`` (raises :class:`TreeError`)."""
    return Template(tree, library)


def evaluate(template: Template, state: AnimState, n: int, dt: float, out_rotations: np.ndarray,
             out_root_positions: np.ndarray, out_translations: np.ndarray | None = None) -> None:
    """One frame of rows [0, n): advance, update weights, blend into the caller's float32 buffers."""
    template.advance_and_update_weights(state, n, dt)
    template.blend(state, n, out_rotations, out_root_positions, out_translations)
