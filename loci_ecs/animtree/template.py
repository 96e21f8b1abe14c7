"""Compiled anim-tree templates: a flat post-order program many actors share, and its state.

``compile_tree(tree, library)`` validates a :class:`~loci_ecs.animtree.spec.Tree` against a
:class:`~loci_ecs.motion.ClipLibrary` (unknown clips, bones and parameters, wrong weight counts,
unsorted thresholds, impossible sequence overlaps -> :class:`TreeError` naming the node) and
flattens it into node tables. Per-actor data live in an :class:`AnimState` whose arrays have the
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
speed (the default); otherwise it continues modulo its clip length.

``weight`` (cap, n_leaves) is each leaf's *global* scalar weight after the last update: the product
of the path weights, a masked stretch counted by its weight averaged over the bones, an additive
delta leaf scaled by the additive weight ``alpha``. It feeds root motion and event thresholds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from loci_ecs.animtree.spec import Additive, Blend, BlendSpace1D, Clip, Mask, Sequence, Stage, TimeScale, Tree
from loci_ecs.kernels.animtree import (
    KIND_ADD, KIND_BLEND, KIND_CLIP, KIND_MASK, KIND_SCALE, KIND_SEQ, KIND_SPACE, advance_rows, weights_rows,
)
from loci_ecs.kernels.blending import (
    HEMISPHERE_EPS, REST_FILL_WEIGHT, additive_combine, blend_group, blend_group_parallel,
)
from loci_ecs.errors import LociKeyError, LociValueError
from loci_ecs.threads import parallel_rows

__all__ = ["TreeError", "Template", "AnimState", "compile_tree", "evaluate"]

_KIND_NAMES = {Clip: "Clip", Blend: "Blend", BlendSpace1D: "BlendSpace1D", Mask: "Mask", Additive: "Additive",
               Sequence: "Sequence", TimeScale: "TimeScale"}


class TreeError(LociValueError):
    """An anim-tree that cannot be compiled.

    node_path : str or None
        Where the failing node sits in the tree, e.g. ``"root.children[1].children[0]"``
        (None for problems with the tree as a whole, such as its parameter table).
    node_kind : str or None
        The failing node's kind (``"Blend"``, ``"Clip"``, ...).
    """

    def __init__(self, message: str, node_path: str | None = None, node_kind: str | None = None):
        self.node_path = node_path
        self.node_kind = node_kind
        super().__init__(message)


def _label(node: Any, path: str) -> str:
    kind = _KIND_NAMES.get(type(node), type(node).__name__)
    name = getattr(node, "name", None)
    extra = f" {name!r}" if name else (f" {node.clip!r}" if isinstance(node, Clip) else "")
    return f"{kind}{extra} at {path}"


@dataclass
class _Node:
    kind: int
    children: list
    pcol: int = -1
    pconst: float = 0.0
    scol: int = -1
    sconst: float = 0.0
    vstart: int = 0
    leaf: int = -1
    term: int = -1
    slot: int = -1
    mask: int = -1
    seq: int = -1
    add: int = -1
    group: int = 0
    encl_seq: int = -1
    encl_stage: int = 0


class _Compiler:
    def __init__(self, tree: Tree, library: Any):
        if not isinstance(tree, Tree):
            raise TreeError(f"Expected a Tree, got {type(tree).__name__}.")
        self.tree = tree
        self.lib = library
        self.skel = library.skeleton
        self.param_cols: dict[str, slice] = {}
        defaults: list[float] = []
        for name, default in dict(tree.params).items():
            if not isinstance(name, str) or not name:
                raise TreeError(f"Expected non-empty string parameter names, got {name!r}.")
            vals = list(default) if isinstance(default, (tuple, list)) else [default]
            try:
                vals = [float(v) for v in vals]
            except (TypeError, ValueError):
                raise TreeError(f"Parameter {name!r}: expected a float or a tuple of floats, got {default!r}.") from None
            if not vals or not all(np.isfinite(vals)):
                raise TreeError(f"Parameter {name!r}: expected finite default value(s), got {default!r}.")
            self.param_cols[name] = slice(len(defaults), len(defaults) + len(vals))
            defaults.extend(vals)
        self.defaults = np.array(defaults, dtype=np.float32)
        self.nodes: list[_Node] = []
        self.values: list[float] = []
        self.leaves: list[tuple[int, int, bool, bool, str]] = []  # node, clip, loop, delta, label
        self.terms: list[tuple[int, int, int, int]] = []  # group, kind (0 leaf / 1 buffer), ref, node
        self.term_masked: list[bool] = []
        self.groups: list[tuple[int, bool]] = [(-1, False)]  # (parent term, is delta)
        self.steps: list[tuple[str, int]] = []
        self.masks: list[np.ndarray] = []
        self.seqs: list[dict] = []
        self.adds: list[dict] = []
        self.n_slots = 0

    # -- numbers ----------------------------------------------------------------------------
    def _param(self, name: str, where: str, width: int = 1) -> int:
        sl = self.param_cols.get(name)
        if sl is None:
            raise TreeError(f"{where}: unknown parameter {name!r}; declared parameters are {list(self.param_cols)}.")
        if sl.stop - sl.start != width:
            raise TreeError(f"{where}: parameter {name!r} must have {width} value(s), it has {sl.stop - sl.start}.")
        return sl.start

    def _num(self, v: Any, where: str, what: str) -> tuple[int, float]:
        if isinstance(v, str):
            col = self._param(v, f"{where} ({what})")
            return col, float(self.defaults[col])
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise TreeError(f"{where}: expected a number or a parameter name for {what}, got {v!r}.") from None
        if not np.isfinite(f):
            raise TreeError(f"{where}: {what} must be finite, got {v!r}.")
        return -1, f

    # -- nominal lengths (stage durations) ---------------------------------------------------
    def nominal(self, node: Any, path: str) -> float:
        where = _label(node, path)
        if isinstance(node, Clip):
            c = self._clip(node, where)
            _, sp = self._num(node.speed, where, "speed")
            if sp == 0.0:
                raise TreeError(f"{where}: a sequence stage needs a non-zero speed to have a length.")
            return float(self.lib.duration[c]) / abs(sp)
        if isinstance(node, (Blend, BlendSpace1D)):
            return max(self.nominal(ch, f"{path}.children[{i}]") for i, ch in enumerate(node.children))
        if isinstance(node, (Mask, Additive)):
            return self.nominal(node.base, f"{path}.base")
        if isinstance(node, TimeScale):
            _, sc = self._num(node.scale, where, "scale")
            if sc == 0.0:
                raise TreeError(f"{where}: a sequence stage needs a non-zero time scale to have a length.")
            return self.nominal(node.child, f"{path}.child") / abs(sc)
        if isinstance(node, Sequence):
            info = self._seq_timing(node, where, path)
            return info["period"] if node.loop else info["total"]
        raise TreeError(f"{path}: expected an anim-tree node, got {type(node).__name__}.")

    def _clip(self, node: Clip, where: str) -> int:
        try:
            return self.lib.clip_id(node.clip)
        except KeyError as e:
            raise TreeError(f"{where}: {e.args[0]}") from None

    def _seq_timing(self, node: Sequence, where: str, path: str) -> dict:
        stages = tuple(node.stages)
        if not stages:
            raise TreeError(f"{where}: a sequence needs at least one stage.")
        lengths, overlaps = [], []
        for i, st in enumerate(stages):
            if not isinstance(st, Stage):
                raise TreeError(f"{where}: stages[{i}] must be a Stage, got {type(st).__name__}.")
            o = float(st.overlap_ms) / 1000.0
            if not (np.isfinite(o) and o >= 0.0):
                raise TreeError(f"{where}: stages[{i}].overlap_ms must be >= 0, got {st.overlap_ms!r}.")
            if st.duration is not None:
                length = float(st.duration)
                if not (np.isfinite(length) and length > 0.0):
                    raise TreeError(f"{where}: stages[{i}].duration must be > 0 s, got {st.duration!r}.")
            else:
                length = self.nominal(st.node, f"{path}.stages[{i}].node")
                if not length > 0.0:
                    raise TreeError(f"{where}: stages[{i}] has zero length (give Stage.duration).")
            lengths.append(length)
            overlaps.append(o)
        s = len(stages)
        if not node.loop:
            overlaps[0] = 0.0  # nothing to blend from
        starts = [0.0]
        for i in range(1, s):
            starts.append(starts[-1] + lengths[i - 1] - overlaps[i])
        total = starts[-1] + lengths[-1]
        period = total - overlaps[0] if node.loop else total
        for i in range(s):
            o_in = overlaps[i] if (node.loop or i > 0) else 0.0
            o_out = overlaps[(i + 1) % s] if (node.loop or i < s - 1) else 0.0
            if o_in + o_out > lengths[i] + 1e-9:
                raise TreeError(f"{where}: stage {i} lasts {lengths[i]:.4g} s but its crossfades in and out take "
                                f"{o_in:.4g} + {o_out:.4g} s; shorten the overlaps.")
            if node.loop and lengths[i] > period + 1e-9:
                raise TreeError(f"{where}: stage {i} ({lengths[i]:.4g} s) is longer than the loop period "
                                f"({period:.4g} s); a looping stage cannot crossfade into itself.")
        if not period > 0.0:
            raise TreeError(f"{where}: the sequence has no length left after its overlaps.")
        return {"starts": starts, "lengths": lengths, "overlaps": overlaps, "total": total, "period": period}

    # -- visiting ---------------------------------------------------------------------------
    def _add_node(self, n: _Node) -> int:
        self.nodes.append(n)
        return len(self.nodes) - 1

    def _term(self, group: int, kind: int, ref: int, masked: bool) -> int:
        self.terms.append((group, kind, ref, -1))
        self.term_masked.append(masked)
        return len(self.terms) - 1

    def visit(self, node: Any, path: str, group: int, masked: bool, encl_seq: int, encl_stage: int,
              seq_loops: bool, delta: bool) -> int:
        where = _label(node, path)
        ctx = dict(group=group, encl_seq=encl_seq, encl_stage=encl_stage)
        slot = -1
        if masked:
            slot = self.n_slots
            self.n_slots += 1
        if isinstance(node, Clip):
            c = self._clip(node, where)
            pcol, pconst = self._num(node.speed, where, "speed")
            scol, sconst = self._num(node.start, where, "start")
            loop = bool(node.loop) or (encl_seq >= 0 and seq_loops)
            leaf = len(self.leaves)
            self.leaves.append((len(self.nodes), c, loop, delta, where))
            t = self._term(group, 0, leaf, masked)
            idx = self._add_node(_Node(KIND_CLIP, [], pcol, pconst, scol, sconst, leaf=leaf, term=t, slot=slot, **ctx))
            self.terms[t] = (group, 0, leaf, idx)
            return idx
        if isinstance(node, (Blend, BlendSpace1D)):
            children = tuple(node.children)
            if not children:
                raise TreeError(f"{where}: needs at least one child.")
            vstart = len(self.values)
            if isinstance(node, Blend):
                if isinstance(node.weights, str):
                    pcol, pconst = self._param(node.weights, f"{where} (weights)", len(children)), 0.0
                else:
                    try:
                        ws = [float(w) for w in node.weights]
                    except (TypeError, ValueError):
                        raise TreeError(f"{where}: weights must be a parameter name or numbers, got {node.weights!r}.") from None
                    if len(ws) != len(children):
                        raise TreeError(f"{where}: {len(children)} children but {len(ws)} weights.")
                    if not all(np.isfinite(ws)) or min(ws) < 0.0 or sum(ws) <= 0.0:
                        raise TreeError(f"{where}: constant weights must be finite, >= 0 and not all 0, got {ws}.")
                    self.values.extend(ws)
                    pcol, pconst = -1, 0.0
                kind = KIND_BLEND
            else:
                th = [float(t) for t in node.thresholds]
                if len(th) != len(children):
                    raise TreeError(f"{where}: {len(children)} children but {len(th)} thresholds.")
                if not all(np.isfinite(th)) or any(b <= a for a, b in zip(th, th[1:])):
                    raise TreeError(f"{where}: thresholds must be finite and strictly increasing, got {th}.")
                self.values.extend(th)
                pcol = self._param(node.param, f"{where} (param)")
                pconst = float(self.defaults[pcol])
                kind = KIND_SPACE
            kids = [self.visit(ch, f"{path}.children[{i}]", group, masked, encl_seq, encl_stage, seq_loops, delta)
                    for i, ch in enumerate(children)]
            return self._add_node(_Node(kind, kids, pcol, pconst, vstart=vstart, slot=slot, **ctx))
        if isinstance(node, Mask):
            if (node.bone_weights is None) == (node.subtree is None):
                raise TreeError(f"{where}: give exactly one of bone_weights or subtree.")
            m = np.zeros(self.skel.n_bones)
            try:
                if node.subtree is not None:
                    m[self.skel.subtree(node.subtree)] = 1.0
                else:
                    for bone, w in dict(node.bone_weights).items():
                        w = float(w)
                        if not (0.0 <= w <= 1.0):
                            raise TreeError(f"{where}: bone weight for {bone!r} must be in [0, 1], got {w}.")
                        m[self.skel.index(bone)] = w
            except KeyError as e:
                raise TreeError(f"{where}: {e.args[0]}") from None
            pcol, pconst = self._num(node.weight, where, "weight")
            mk = len(self.masks)
            self.masks.append(m)
            b = self.visit(node.base, f"{path}.base", group, True, encl_seq, encl_stage, seq_loops, delta)
            la = self.visit(node.layer, f"{path}.layer", group, True, encl_seq, encl_stage, seq_loops, delta)
            return self._add_node(_Node(KIND_MASK, [b, la], pcol, pconst, mask=mk, slot=slot, **ctx))
        if isinstance(node, Additive):
            try:
                ref = self.lib.clip_id(node.reference)
            except KeyError as e:
                raise TreeError(f"{where} (reference): {e.args[0]}") from None
            pcol, pconst = self._num(node.weight, where, "weight")
            ad = len(self.adds)
            t = self._term(group, 1, -1, masked)
            gb = len(self.groups)
            self.groups.append((t, False))
            gd = len(self.groups)
            self.groups.append((t, True))
            self.adds.append({"ref": ref, "base": gb, "delta": gd, "term": t})
            b = self.visit(node.base, f"{path}.base", gb, False, encl_seq, encl_stage, seq_loops, delta)
            d = self.visit(node.delta, f"{path}.delta", gd, False, encl_seq, encl_stage, seq_loops, True)
            self.steps += [("group", gb), ("group", gd), ("add", ad)]
            idx = self._add_node(_Node(KIND_ADD, [b, d], pcol, pconst, term=t, add=ad, slot=slot, **ctx))
            self.terms[t] = (group, 1, gb - 1, idx)  # buffer of the base group carries the result
            return idx
        if isinstance(node, Sequence):
            info = self._seq_timing(node, where, path)
            sq = len(self.seqs)
            info["loop"] = bool(node.loop)
            self.seqs.append(info)
            kids = [self.visit(st.node, f"{path}.stages[{i}].node", group, masked, sq, i, bool(node.loop), delta)
                    for i, st in enumerate(node.stages)]
            return self._add_node(_Node(KIND_SEQ, kids, seq=sq, slot=slot, **ctx))
        if isinstance(node, TimeScale):
            pcol, pconst = self._num(node.scale, where, "scale")
            ch = self.visit(node.child, f"{path}.child", group, masked, encl_seq, encl_stage, seq_loops, delta)
            return self._add_node(_Node(KIND_SCALE, [ch], pcol, pconst, slot=slot, **ctx))
        raise TreeError(f"{path}: expected an anim-tree node (Clip, Blend, ...), got {type(node).__name__}.")


class Template:
    """A compiled anim-tree shared by many actors (see the module docstring).

    library : the ClipLibrary it samples; n_leaves ; leaf_clip (n_leaves,) int32 clip ids ;
    leaf_loop (n_leaves,) bool ; leaf_is_delta (n_leaves,) bool (leaves of additive deltas) ;
    leaf_names : labels of the leaves ; param_names ; param_defaults (n_param_values,) float32.
    """

    def __init__(self, tree: Tree, library: Any):
        c = _Compiler(tree, library)
        root = c.visit(tree.root, "root", 0, False, -1, 0, False, False)
        c.steps.append(("group", 0))
        assert root == len(c.nodes) - 1
        self.tree = tree
        self.library = library
        self.skeleton = library.skeleton
        self._param_cols = dict(c.param_cols)
        self.param_names = tuple(c.param_cols)
        self.param_defaults = c.defaults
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
        self._kbuf = np.zeros(self.max_children)
        self._wsum = np.zeros(b)
        self._acc = np.zeros((b, 4))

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
        advance_rows(rows, m, float(dt), state.params, state.time, state.prev_time, state.seq_time,
                     self.node_kind, self.child_start, self.child_count, self.children, self.node_pcol,
                     self.node_pconst, self.node_scol, self.node_sconst, self.node_leaf, self.node_seq,
                     self.node_encl_seq, self.node_encl_stage, self.seq_loop, self.seq_period, self.seq_total,
                     self.seq_stage_off, self.stage_start, self.stage_len, self._rate)

    def _weights_rows(self, state: "AnimState", rows: np.ndarray, m: int) -> None:
        weights_rows(rows, m, state.params, state.seq_time, state.weight, state.term_w, state.term_on,
                     state.term_bw, state.group_on, state.add_alpha,
                     self.node_kind, self.child_start, self.child_count, self.children, self.node_pcol,
                     self.node_pconst, self.node_vstart, self.values, self.node_leaf, self.node_term,
                     self.node_slot, self.node_mask, self.node_seq, self.node_add, self.node_group,
                     self.term_mslot, self.masks, self.add_base_group, self.add_delta_group,
                     self.seq_loop, self.seq_period, self.seq_total, self.seq_stage_off, self.seq_n_stages,
                     self.stage_start, self.stage_len, self.stage_overlap,
                     self._wg, self._gw, self._fb, self._kbuf)

    def advance(self, state: "AnimState", n: int, dt: float) -> None:
        """``prev_time = time; time += dt * effective speed`` for rows [0, n) (negative speed: reverse)."""
        n = self._check(state, n)
        dt = float(dt)
        if not np.isfinite(dt):
            raise LociValueError(f"Expected a finite dt, got {dt!r}.")
        self._advance_rows(state, state._rows, n, dt)

    def update_weights(self, state: "AnimState", n: int) -> None:
        """Leaf/term weights, skip flags and group activity for rows [0, n) from params and clocks."""
        n = self._check(state, n)
        self._weights_rows(state, state._rows, n)

    def blend(self, state: "AnimState", n: int, out_rotations: np.ndarray, out_root_positions: np.ndarray) -> None:
        """Sample, accumulate and normalise into ``out_rotations (>=n, B, 4)`` and ``out_root_positions (>=n, 3)``, float32."""
        n = self._check(state, n)
        b = self.skeleton.n_bones
        for name, arr, tail in (("out_rotations", out_rotations, (b, 4)), ("out_root_positions", out_root_positions, (3,))):
            if not isinstance(arr, np.ndarray) or arr.dtype != np.float32 or arr.shape[1:] != tail \
                    or arr.shape[0] < n or not arr.flags.c_contiguous:
                raise LociValueError(f"Expected `{name}` to be a C-contiguous float32 array of shape (>={n}, "
                                 f"{', '.join(map(str, tail))}), got {getattr(arr, 'dtype', None)} "
                                 f"{getattr(arr, 'shape', type(arr).__name__)}.")
        lib = self.library
        group_kernel = blend_group_parallel if parallel_rows(n) else blend_group
        for kind, i in self._steps:
            if kind == "group":
                tk, tr, ti, tm = self._group_terms[i]
                if i == 0:
                    o_rot, o_root = out_rotations, out_root_positions
                else:
                    o_rot, o_root = state.bufs[i - 1], state.buf_root[i - 1]
                group_kernel(n, i, lib.rotations, lib.root_positions, lib.offset, lib.n_frames, lib.frame_time,
                            lib.duration, self.leaf_clip, self.leaf_loop, state.time, tk, tr, ti, tm,
                            state.term_w, state.term_on, state.term_bw, state.group_on, state.bufs, state.buf_root,
                            self.rest_rotations, self.rest_root, self.rest_fill_weight, self.hemisphere_eps,
                            self._wsum, self._acc, o_rot, o_root)
            else:
                gb = int(self.add_base_group[i])
                gd = int(self.add_delta_group[i])
                additive_combine(n, gb, gd, state.group_on, state.add_alpha[:, i], self.add_ref_rot[i],
                                 self.add_ref_root[i], state.bufs[gb - 1], state.buf_root[gb - 1],
                                 state.bufs[gd - 1], state.buf_root[gd - 1])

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


class AnimState:
    """Per-actor anim-tree state (structure of arrays, first axis = actor row).

    params (cap, n_param_values) f32 — initialised to the defaults; see ``template.param_slice``
    time, prev_time (cap, n_leaves) f64 — unwrapped clip-local playheads, before/after the last advance
    weight (cap, n_leaves) f32 — global scalar leaf weights after the last update (module docstring)
    seq_time (cap, n_seqs) f64 — sequence clocks
    term_w (cap, n_terms) f64, term_on (cap, n_terms) u1, term_bw (cap, n_masked_terms, B) f64 (float64:
    inside the smooth-sign zone a blend amplifies weight rounding, float32 weights cost up to 3e-5),
    group_on (cap, n_groups) u1, add_alpha (cap, n_adds) f64 — the weight stage's outputs
    bufs (n_groups - 1, cap, B, 4) f64, buf_root (n_groups - 1, cap, 3) f64 — additive-group scratch
    """

    _ROW_FIELDS = ("params", "time", "prev_time", "weight", "seq_time", "term_w", "term_on", "term_bw",
                   "group_on", "add_alpha")

    def __init__(self, template: Template, capacity: int):
        cap = int(capacity)
        if cap < 1:
            raise LociValueError(f"Expected capacity >= 1, got {capacity!r}.")
        self.template = template
        self.capacity = 0
        self._alloc(cap)
        self.reset_rows(np.arange(cap))

    def _alloc(self, cap: int) -> None:
        t = self.template
        b = t.skeleton.n_bones
        shapes = {
            "params": ((t.n_param_values,), np.float32), "time": ((t.n_leaves,), np.float64),
            "prev_time": ((t.n_leaves,), np.float64), "weight": ((t.n_leaves,), np.float32),
            "seq_time": ((t.n_seqs,), np.float64), "term_w": ((t.n_terms,), np.float64),
            "term_on": ((t.n_terms,), np.uint8), "term_bw": ((t.n_masked_terms, b), np.float64),
            "group_on": ((t.n_groups,), np.uint8), "add_alpha": ((t.n_adds,), np.float64),
        }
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
        self._rows = np.arange(cap, dtype=np.int64)
        self.capacity = cap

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
        t._advance_rows(self, r, r.size, 0.0)
        self.prev_time[r] = self.time[r]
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
        for leaf in lv:
            node = int(t.leaf_node[leaf])
            col = int(t.node_scol[node])
            self.time[r, leaf] = self.params[r, col] if col >= 0 else t.node_sconst[node]
        t._advance_rows(self, r, r.size, 0.0)  # sequence leaves take their time from the (reset) clocks
        self.prev_time[np.ix_(r, lv)] = self.time[np.ix_(r, lv)]
        t._weights_rows(self, r, r.size)

    def copy_row(self, src: int, dst: int) -> None:
        """Copy every per-actor field of row ``src`` into row ``dst`` (the bank's swap-remove)."""
        for name in self._ROW_FIELDS:
            arr = getattr(self, name)
            arr[dst] = arr[src]


def compile_tree(tree: Tree, library: Any) -> Template:
    """Validate and compile ``tree`` against ``library`` (raises :class:`TreeError`)."""
    return Template(tree, library)


def evaluate(template: Template, state: AnimState, n: int, dt: float, out_rotations: np.ndarray,
             out_root_positions: np.ndarray) -> None:
    """One frame of rows [0, n): advance, update weights, blend into the caller's float32 buffers."""
    template.advance(state, n, dt)
    template.update_weights(state, n)
    template.blend(state, n, out_rotations, out_root_positions)
