"""The offline half of anim-trees: node specs -> a validated flat post-order node program.

``Compiler(tree, library)`` walks a :class:`~loci_ecs.animtree.spec.Tree` once, checks it against
the clip library (unknown clips, bones and parameters, wrong weight counts, unsorted thresholds,
impossible sequence overlaps -> :class:`TreeError`, which names the failing node as data:
``node_path``, ``node_kind`` and the spec object ``node``), and records nodes, leaves, terms,
groups, masks, sequences and additives as plain lists. :class:`~loci_ecs.animtree.template.Template`
turns them into the run-time tables the kernels take. A new node kind is a spec class, a branch
of ``Compiler.visit`` (and ``nominal`` if it has a length), a kernel branch and a schema element.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from loci_ecs.animtree.spec import (DEFAULT_STAGE_HALFLIFE_MS, MAX_STAGE_HALFLIFE_MS, STAGE_TRANSITIONS, SYNC_MARKERS, Additive, Blend,
                                   BlendSpace1D, Clip, Mask, Sequence, Stage, TimeScale, Tree)
from loci_ecs.errors import LociValueError
from loci_ecs.limits import PARAM_LIMIT, check_blend_weights
from loci_ecs.kernels.animtree import KIND_ADD, KIND_BLEND, KIND_CLIP, KIND_MASK, KIND_SCALE, KIND_SEQ, KIND_SPACE

__all__ = ["TreeError", "Compiler", "ROLE_BLEND_WEIGHTS", "sync_knots"]

# What a parameter feeds, recorded per parameter while compiling (Compiler.param_roles): a Blend's
# weight vector ("blend_weights"), a BlendSpace1D's x ("blend_x"), or a number of a node, named as
# the field it fills ("speed", "start", "scale", "weight"). Writers check values by role: a
# blend-weight vector must be >= 0 with a positive sum (loci_ecs.limits.check_blend_weights).
ROLE_BLEND_WEIGHTS = "blend_weights"

_KIND_NAMES = {Clip: "Clip", Blend: "Blend", BlendSpace1D: "BlendSpace1D", Mask: "Mask", Additive: "Additive",
               Sequence: "Sequence", TimeScale: "TimeScale"}


class TreeError(LociValueError):
    """An anim-tree that cannot be compiled.

    node_path : str or None
        Where the failing node sits in the tree, e.g. ``"root.children[1].children[0]"``
        (None for problems with the tree as a whole, such as its parameter table).
    node_kind : str or None
        The failing node's kind (``"Blend"``, ``"Clip"``, ...).
    node : the failing node spec object itself (None with ``node_path``), so tools that built
        the tree (the script parser) can map it back to its source without reading the message.
    """

    def __init__(self, message: str, node_path: str | None = None, node_kind: str | None = None,
                 node: Any = None):
        self.node_path = node_path
        self.node_kind = node_kind
        self.node = node
        super().__init__(message)


@contextmanager
def _locate(node: Any, path: str):
    """Errors raised while compiling ``node`` (and not yet placed deeper) name it as data."""
    try:
        yield
    except TreeError as err:
        if err.node_path is None:
            err.node_path = path
            err.node_kind = _KIND_NAMES.get(type(node), type(node).__name__)
            err.node = node
        raise


def _label(node: Any, path: str) -> str:
    kind = _KIND_NAMES.get(type(node), type(node).__name__)
    name = getattr(node, "name", None)
    extra = f" {name!r}" if name else (f" {node.clip!r}" if isinstance(node, Clip) else "")
    return f"{kind}{extra} at {path}"


def _period(seq: list) -> int:
    """Length of the shortest unit that ``seq`` repeats (``len(seq)`` if none)."""
    n = len(seq)
    for p in range(1, n):
        if n % p == 0 and seq == seq[:p] * (n // p):
            return p
    return n


def sync_knots(library: Any, clips: list[int]) -> list[list[float]]:
    """Phase-warp knots of the members of one sync group (see ``spec.SYNC_DOC``).

    clips : clip ids of the members, in order. Returns, per member, the clip-local times
    ``[s_0, ..., s_{K-1}, s_0 + D]`` of its sync points at phases ``0, 1, ..., K`` (segments).
    Tries :data:`SYNC_MARKERS` (down and up), then ``foot_down`` alone; then one segment each.
    """
    out = _knots(library, clips, SYNC_MARKERS, True)
    return out if out is not None else _knots(library, clips, SYNC_MARKERS[:1], False)


def _knots(library: Any, clips: list[int], names: tuple[str, ...], strict: bool) -> list[list[float]] | None:
    ids = [list(library.marker_names).index(n) for n in names if n in library.marker_names]
    mclip = np.asarray(library.marker_clip)
    mname = np.asarray(library.marker_name_id)
    points = []  # per member: [(time mod D, (name, bone))] in time order
    for c in clips:
        d = float(library.duration[c])
        sel = (mclip == c) & np.isin(mname, ids)
        ts = np.mod(np.asarray(library.marker_time, dtype=np.float64)[sel], d)
        ts = np.where(ts >= d, 0.0, ts)
        keys = list(zip(mname[sel].tolist(), np.asarray(library.marker_bone)[sel].tolist()))
        order = np.argsort(ts, kind="stable")
        points.append([(float(ts[i]), keys[i]) for i in order])
    marked = [p for p in points if p]
    lead = marked[0][0][1] if marked else None
    lead_bone = lead[1] if lead else None

    def rotated(pts, match):
        for i, (_, key) in enumerate(pts):
            if match(key):
                return pts[i:] + pts[:i]
        return list(pts)

    rot = [rotated(p, lambda key: key == lead) for p in points]
    pattern: list = []
    if marked:
        first = [key for _, key in next(p for p in rot if p)]
        pattern = first[:_period(first)]
    full = bool(pattern) and all(len(p) % len(pattern) == 0 and [k for _, k in p] == pattern * (len(p) // len(pattern))
                                 for p in rot if p)
    if strict and not full:
        return None
    out = []
    for c, p in zip(clips, points):
        d = float(library.duration[c])
        if full and p:
            r = rotated(p, lambda key: key == lead)
            ts = [r[0][0]] + [t if t > r[0][0] else t + d for t, _ in r[1:]]
        elif full:  # no sync points (an idle): one pattern of even segments
            ts = [d * i / len(pattern) for i in range(len(pattern))]
        else:
            r = rotated(p, lambda key: key[1] == lead_bone)
            ts = [r[0][0] if r else 0.0]
        out.append(ts + [ts[0] + d])
    return out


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
    sync: int = -1
    sync_in: int = -1  # a synced blend that joined its parent's group: that group (spec.SYNC_DOC)
    members: tuple = ()  # such a blend's own member leaves, before its parent takes them


class Compiler:
    def __init__(self, tree: Tree, library: Any):
        if not isinstance(tree, Tree):
            raise TreeError(f"Expected a Tree, got {type(tree).__name__}.")
        self.tree = tree
        self.lib = library
        self.skel = library.skeleton
        self.param_cols: dict[str, slice] = {}
        self.param_roles: dict[str, set[str]] = {}  # parameter -> roles it plays (see ROLE_BLEND_WEIGHTS)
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
            if max(abs(v) for v in vals) > PARAM_LIMIT:  # would overflow (or lose) the float32 parameter table
                raise TreeError(f"Parameter {name!r}: expected default value(s) within ±{PARAM_LIMIT:g} "
                                f"(loci_ecs.limits.PARAM_LIMIT), got {default!r}.")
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
        self.syncs: list[dict] = []  # node, leaves, knots (one list per member)
        self._joining: set[str] = set()  # paths of synced blends that join their parent's group
        self.n_slots = 0

    # -- numbers ----------------------------------------------------------------------------
    def _param(self, name: str, where: str, width: int = 1, role: str = "") -> int:
        sl = self.param_cols.get(name)
        if sl is None:
            raise TreeError(f"{where}: unknown parameter {name!r}; declared parameters are {list(self.param_cols)}.")
        if sl.stop - sl.start != width:
            raise TreeError(f"{where}: parameter {name!r} must have {width} value(s), it has {sl.stop - sl.start}.")
        if role == ROLE_BLEND_WEIGHTS:
            try:
                check_blend_weights(f"Parameter {name!r}", self.defaults[sl])
            except LociValueError as exc:
                raise TreeError(f"{where}: its default value(s): {exc}") from None
        if role:
            self.param_roles.setdefault(name, set()).add(role)
        return sl.start

    def _num(self, v: Any, where: str, what: str) -> tuple[int, float]:
        if isinstance(v, str):
            col = self._param(v, f"{where} ({what})", role=what)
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
        with _locate(node, path):
            return self._nominal(node, path)

    def _nominal(self, node: Any, path: str) -> float:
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
        inertial: list[tuple[int, float]] = []  # (stage, half-life s) of the inertial stage changes
        for i, st in enumerate(stages):
            if not isinstance(st, Stage):
                raise TreeError(f"{where}: stages[{i}] must be a Stage, got {type(st).__name__}.")
            o = float(st.overlap_ms) / 1000.0
            if not (np.isfinite(o) and o >= 0.0):
                raise TreeError(f"{where}: stages[{i}].overlap_ms must be >= 0, got {st.overlap_ms!r}.")
            h = self._stage_transition(st, i, o, where)
            if h is not None and (i > 0 or node.loop):  # a first stage that does not loop has nothing before it
                inertial.append((i, h))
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
        return {"starts": starts, "lengths": lengths, "overlaps": overlaps, "total": total, "period": period,
                "inertial": inertial}

    @staticmethod
    def _stage_transition(st: Stage, i: int, overlap: float, where: str) -> float | None:
        """The half-life (s) of an inertial stage, None for a crossfade (spec.Stage); checks both fields."""
        kind = st.transition
        if kind not in STAGE_TRANSITIONS:
            raise TreeError(f"{where}: stages[{i}].transition must be one of {list(STAGE_TRANSITIONS)}, got {kind!r}.")
        if kind != "inertial":
            if st.halflife_ms is not None:
                raise TreeError(f"{where}: stages[{i}].halflife_ms is for transition='inertial' only; this stage "
                                f"crossfades over its overlap.")
            return None
        if overlap > 0.0:
            raise TreeError(f"{where}: stages[{i}] has transition='inertial' and an overlap of {st.overlap_ms!r} ms; "
                            f"an inertial stage change is instant (its decay is halflife_ms), give no overlap.")
        h = DEFAULT_STAGE_HALFLIFE_MS if st.halflife_ms is None else st.halflife_ms
        try:
            h = float(h)
        except (TypeError, ValueError):
            h = float("nan")
        if not (np.isfinite(h) and 0.0 < h <= MAX_STAGE_HALFLIFE_MS):
            raise TreeError(f"{where}: stages[{i}].halflife_ms must be in (0, {MAX_STAGE_HALFLIFE_MS:g}] ms, got "
                            f"{st.halflife_ms!r}.")
        return h / 1000.0

    # -- visiting ---------------------------------------------------------------------------
    def _add_node(self, n: _Node) -> int:
        self.nodes.append(n)
        return len(self.nodes) - 1

    def _term(self, group: int, kind: int, ref: int, masked: bool) -> int:
        self.terms.append((group, kind, ref, -1))
        self.term_masked.append(masked)
        return len(self.terms) - 1

    def _sync_group(self, members: list[int], node: int, lift: bool) -> int:
        """A new sync group of leaves ``members`` driven by blend node ``node``; returns its index."""
        knots = sync_knots(self.lib, [self.leaves[lf][1] for lf in members])
        self.syncs.append({"node": node, "leaves": members, "knots": knots, "lift": lift})
        return len(self.syncs) - 1

    def visit(self, node: Any, path: str, group: int, masked: bool, encl_seq: int, encl_stage: int,
              seq_loops: bool, delta: bool) -> int:
        with _locate(node, path):
            return self._visit(node, path, group, masked, encl_seq, encl_stage, seq_loops, delta)

    def _visit(self, node: Any, path: str, group: int, masked: bool, encl_seq: int, encl_stage: int,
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
                    pcol = self._param(node.weights, f"{where} (weights)", len(children), ROLE_BLEND_WEIGHTS)
                    pconst = 0.0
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
                pcol = self._param(node.param, f"{where} (param)", role="blend_x")
                pconst = float(self.defaults[pcol])
                kind = KIND_SPACE
            sync = getattr(node, "sync", True)
            if not isinstance(sync, (bool, np.bool_)):
                raise TreeError(f"{where}: sync must be True or False, got {sync!r}.")
            lift = getattr(node, "floor_lift", False)
            if not isinstance(lift, (bool, np.bool_)):
                raise TreeError(f"{where}: floor_lift must be True or False, got {lift!r}.")
            joining = path in self._joining
            if sync and not joining:  # synced blend children join this group (one level: spec.SYNC_DOC)
                self._joining.update(f"{path}.children[{i}]" for i, ch in enumerate(children)
                                     if isinstance(ch, (Blend, BlendSpace1D)) and getattr(ch, "sync", True) is True)
            kids = [self.visit(ch, f"{path}.children[{i}]", group, masked, encl_seq, encl_stage, seq_loops, delta)
                    for i, ch in enumerate(children)]
            sg = -1
            own: list[int] = []     # member leaves that are this blend's own clip children
            joined: list[int] = []  # child nodes that are synced blends joining this group
            members: list[int] = []  # own and joined members, in the children's order
            if sync:
                own = [self.nodes[k].leaf for k in kids if self.nodes[k].kind == KIND_CLIP
                       and self.nodes[k].encl_seq < 0 and self.leaves[self.nodes[k].leaf][2]
                       and float(self.lib.duration[self.leaves[self.nodes[k].leaf][1]]) > 0.0]
                joined = [k for k in kids if self.nodes[k].members]
                for k in kids:
                    if self.nodes[k].leaf in own:
                        members.append(self.nodes[k].leaf)
                    elif k in joined:
                        members.extend(self.nodes[k].members)
            if sync and joining:  # the parent forms the group (or gives this blend its own, below)
                idx = self._add_node(_Node(kind, kids, pcol, pconst, vstart=vstart, slot=slot, **ctx))
                self.nodes[idx].members = tuple(members)
                return idx
            if len(members) >= 2:
                sg = self._sync_group(members, len(self.nodes), bool(lift) and len(own) == len(children))
                for k in joined:
                    self.nodes[k].sync_in = sg
            else:  # too few to share a phase: a joining child with a group's worth of its own keeps it
                for k in joined:
                    if len(self.nodes[k].members) >= 2:
                        self.nodes[k].sync = self._sync_group(list(self.nodes[k].members), k, False)
            return self._add_node(_Node(kind, kids, pcol, pconst, vstart=vstart, slot=slot, sync=sg, **ctx))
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
