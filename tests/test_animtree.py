"""Anim-tree templates: compile-time validation, batched evaluation vs a per-actor reference,
weights summing to 1 per bone, exact mask-0 bones, sequences, AnimState row operations.

The reference (``RefTree``) walks the *spec* recursively for one actor at a time in plain
numpy/scipy; it shares no code with the compiled program or the numba kernels.
"""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loci_ecs.animtree import (
    Additive, Blend, BlendSpace1D, Clip, Mask, Sequence, Stage, TimeScale, Tree, TreeError, compile_tree, evaluate,
)
from loci_ecs.motion import ClipLibrary, Marker, SampledClip
from loci_ecs.skeleton import Skeleton

HEMI_EPS = 0.1
FILL = 1e-3
W_EPS = 1e-6
BONES = ("hips", "spine", "chest", "neck", "arm_l", "hand_l", "arm_r")
PARENTS = (-1, 0, 1, 2, 2, 4, 2)


def random_quats(rng, shape):
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def make_library(seed=0, root_motion=True):
    rng = np.random.default_rng(seed)
    skel = Skeleton(BONES, PARENTS, rng.normal(size=(len(BONES), 3)))
    clips = {}
    # sync points: walk and run share the cyclic bone order (arm_l, arm_r); wave has one (a K = 1 fallback)
    # run repeats walk's (arm_l, arm_r) pattern twice; "hit" is no sync point
    marks = {"walk": [Marker("foot_down", 0.3, "arm_l"), Marker("foot_down", 0.85, "arm_r"), Marker("hit", 0.5)],
             "run": [Marker("foot_down", 0.1, "arm_r"), Marker("foot_down", 0.5, "arm_l"),
                     Marker("foot_down", 0.55, "arm_r"), Marker("foot_down", 0.7, "arm_l")],
             "wave": [Marker("foot_down", 0.4, "arm_r"), Marker("foot_up", 0.7, "arm_r")], "pose": []}
    for name, frames, fps in (("walk", 31, 30.0), ("run", 20, 24.0), ("wave", 12, 10.0), ("pose", 1, 30.0)):
        clips[name] = SampledClip(1.0 / fps, random_quats(rng, (frames, len(BONES))), rng.normal(size=(frames, 3)),
                                  markers=marks[name])
    return ClipLibrary(skel, clips, root_motion=root_motion)


LIB = make_library()
B = LIB.n_bones


# ---------------------------------------------------------------------------------------------
# the per-actor reference
# ---------------------------------------------------------------------------------------------
def ref_sample(lib, c, t, loop):
    d = float(lib.duration[c])
    if d <= 0.0:
        lt = 0.0
    elif loop:
        lt = t - math.floor(t / d) * d
        if lt >= d or lt < 0:
            lt = 0.0
    else:
        lt = min(max(t, 0.0), d)
    f = lt / float(lib.frame_time[c])
    nf = int(lib.n_frames[c])
    i0 = min(max(int(math.floor(f)), 0), nf - 1)
    i1 = min(i0 + 1, nf - 1)
    u = 0.0 if i1 == i0 else min(max(f - i0, 0.0), 1.0)
    o = int(lib.offset[c])
    q = (1 - u) * lib.rotations[o + i0].astype(np.float64) + u * lib.rotations[o + i1].astype(np.float64)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    p = (1 - u) * lib.root_positions[o + i0].astype(np.float64) + u * lib.root_positions[o + i1].astype(np.float64)
    return q, p


def ref_accumulate(terms, rest_rot, rest_root):
    """terms: [(weights (B,), q (B,4), root (3,))] in order; smooth sign, skip, rest fill, normalise."""
    acc = np.zeros((B, 4))
    wsum = np.zeros(B)
    racc = np.zeros(3)
    for w, q, p in terms:
        if w.max() <= W_EPS:
            continue
        use = w > 0
        n2 = np.sum(acc * acc, -1)
        d = np.sum(acc * q, -1)
        s = np.where(n2 <= 1e-30, 1.0, np.clip(d / (HEMI_EPS * np.sqrt(np.maximum(n2, 1e-300))), -1, 1))
        acc[use] += (w * s)[use, None] * q[use]
        wsum[use] += w[use]
        if w[0] > 0:
            racc += w[0] * p
    fill = np.maximum(FILL - wsum, 0.0)
    n2 = np.sum(acc * acc, -1)
    d = np.sum(acc * rest_rot, -1)
    s = np.where(n2 <= 1e-30, 1.0, np.clip(d / (HEMI_EPS * np.sqrt(np.maximum(n2, 1e-300))), -1, 1))
    acc += (fill * s)[:, None] * rest_rot
    out = acc / np.linalg.norm(acc, axis=-1, keepdims=True)
    w0 = wsum[0] + fill[0]
    return out, (racc + fill[0] * rest_root) / w0


def ref_active(tau, info, i):
    s, length = info["starts"][i], info["lengths"][i]
    if not info["loop"]:
        return min(max(tau - s, 0.0), length)
    c = math.floor((tau - s) / info["period"])
    return c * length + min(max(tau - c * info["period"] - s, 0.0), length)


def ref_stage_weights(tau, info):
    """Piecewise-linear envelopes of each stage activation (written from the spec, not the kernel)."""
    s_, l_, o_ = info["starts"], info["lengths"], info["overlaps"]
    n = len(s_)
    out = np.zeros(n)
    if not info["loop"]:
        t = min(max(tau, 0.0), info["total"])
        for i in range(n):
            a, e = s_[i], s_[i] + l_[i]
            if t < a or (t >= e and i < n - 1):
                continue
            up = 1.0 if (i == 0 or o_[i] == 0) else min(1.0, (t - a) / o_[i])
            down = 1.0 if (i == n - 1 or o_[i + 1] == 0) else min(1.0, (e - t) / o_[i + 1])
            out[i] = up * down
        return out
    per = info["period"]
    for i in range(n):
        for c in range(math.floor(tau / per) - 2, math.floor(tau / per) + 3):
            a = c * per + s_[i]
            e = a + l_[i]
            if not (a <= tau < e):
                continue
            if i == n - 1 and c == -1 and tau >= 0:
                continue
            o_in, o_out = o_[i], o_[(i + 1) % n]
            up = 1.0 if (o_in == 0 or (i == 0 and c == 0)) else min(1.0, (tau - a) / o_in)
            down = 1.0 if o_out == 0 else min(1.0, (e - tau) / o_out)
            out[i] += up * down
    return out


class RefTree:
    """One actor's tree, evaluated recursively from the spec."""

    def __init__(self, tree, lib):
        self.tree = tree
        self.lib = lib
        self.leaves = []  # paths in post-order
        self.seqs = []  # paths in pre-order
        self.syncs = []  # paths of blends that drive a sync group, post-order
        self.members = {}  # sync blend path -> [((child index, index in a joined blend or None), knots)]
        self.member_of = {}  # leaf path -> (sync blend path, knots)
        self._collect(tree.root, "r", False, False)
        self.info = {}

    @staticmethod
    def _synced(node):
        return isinstance(node, (Blend, BlendSpace1D)) and node.sync

    def _own(self, node, in_seq):
        return [i for i, ch in enumerate(node.children) if isinstance(ch, Clip) and ch.loop and not in_seq
                and self.lib.duration[self.lib.clip_id(ch.clip)] > 0]

    def _sync_group(self, path, node, mem):
        """A sync group at ``path`` of members ``mem`` ((i, j): child i, or child j of joined child i)."""
        self.syncs.append(path)
        clip = lambda i, j: (node.children[i] if j is None else node.children[i].children[j]).clip  # noqa: E731
        knots = self.ref_knots([clip(i, j) for i, j in mem])
        self.members[path] = list(zip(mem, knots))
        for (i, j), k in zip(mem, knots):
            self.member_of[f"{path}/{i}" + ("" if j is None else f"/{j}")] = (path, k)

    def _collect(self, node, path, in_seq, joining):
        """Post-order; ``joining``: this synced blend's members join its parent's group (SYNC_DOC)."""
        if isinstance(node, Sequence):
            self.seqs.append(path)
        kids = self._kids(node)
        for i, ch in enumerate(kids):
            self._collect(ch, f"{path}/{i}", in_seq or isinstance(node, Sequence),
                          self._synced(node) and not joining and self._synced(ch))
        if isinstance(node, Clip):
            self.leaves.append(path)
        if self._synced(node) and not joining:
            own = set(self._own(node, in_seq))
            mem = []
            for i, ch in enumerate(node.children):
                if i in own:
                    mem.append((i, None))
                elif self._synced(ch):
                    mem += [(i, j) for j in self._own(ch, in_seq)]
            if len(mem) >= 2:
                self._sync_group(path, node, mem)
            else:  # a joined blend with a group's worth of members of its own keeps its group
                for i, ch in enumerate(node.children):
                    sub = self._own(ch, in_seq) if self._synced(ch) else []
                    if len(sub) >= 2:
                        self._sync_group(f"{path}/{i}", ch, [(j, None) for j in sub])

    def ref_knots(self, clips):
        """Sync points per member, straight from the spec's rule (spec.SYNC_DOC)."""
        return self._ref_knots(clips, ("foot_down", "foot_up"), True) or self._ref_knots(clips, ("foot_down",), False)

    def _ref_knots(self, clips, names, strict):
        lib = self.lib
        pts = []
        for name in clips:
            c = lib.clip_id(name)
            d = float(lib.duration[c])
            p = sorted((float(lib.marker_time[m]) % d, lib.marker_names[lib.marker_name_id[m]], int(lib.marker_bone[m]))
                       for m in range(lib.n_markers) if lib.marker_clip[m] == c
                       and lib.marker_names[lib.marker_name_id[m]] in names)
            pts.append((d, p))
        marked = [p for _, p in pts if p]
        lead = marked[0][0][1:] if marked else None

        def rot(p, key):
            i = next((j for j, x in enumerate(p) if key(x)), 0)
            return p[i:] + p[:i]

        pattern = []
        if marked:
            seq = [x[1:] for x in marked[0]]
            n = len(seq)
            per = next(q for q in range(1, n + 1) if n % q == 0 and seq == seq[:q] * (n // q))
            pattern = seq[:per]
        seqs = [[x[1:] for x in rot(p, lambda x: x[1:] == lead)] for _, p in pts if p]
        full = bool(pattern) and all(len(q) % len(pattern) == 0 and q == pattern * (len(q) // len(pattern))
                                     for q in seqs)
        if strict and not full:
            return None
        out = []
        for d, p in pts:
            if full and p:
                r = rot(p, lambda x: x[1:] == lead)
                ts = [r[0][0]] + [x[0] if x[0] > r[0][0] else x[0] + d for x in r[1:]]
            elif full:
                ts = [d * i / len(pattern) for i in range(len(pattern))]
            else:
                r = rot(p, lambda x: x[2] == lead[1]) if p else []
                ts = [r[0][0] if r else 0.0]
            out.append(ts + [ts[0] + d])
        return out

    @staticmethod
    def warp(phase, knots):
        k = len(knots) - 1
        cyc = math.floor(phase / k)
        u = phase - cyc * k
        i = min(max(int(math.floor(u)), 0), k - 1)
        return cyc * (knots[-1] - knots[0]) + knots[i] + (u - i) * (knots[i + 1] - knots[i])

    @staticmethod
    def _kids(node):
        if isinstance(node, (Blend, BlendSpace1D)):
            return list(node.children)
        if isinstance(node, Mask):
            return [node.base, node.layer]
        if isinstance(node, Additive):
            return [node.base, node.delta]
        if isinstance(node, Sequence):
            return [s.node for s in node.stages]
        if isinstance(node, TimeScale):
            return [node.child]
        return []

    def seq_info(self, node):
        lengths = [float(s.duration) for s in node.stages]
        overlaps = [s.overlap_ms / 1000.0 for s in node.stages]
        if not node.loop:
            overlaps[0] = 0.0
        starts = [0.0]
        for i in range(1, len(lengths)):
            starts.append(starts[-1] + lengths[i - 1] - overlaps[i])
        total = starts[-1] + lengths[-1]
        return {"starts": starts, "lengths": lengths, "overlaps": overlaps, "total": total,
                "period": total - overlaps[0] if node.loop else total, "loop": node.loop}

    @staticmethod
    def num(v, P):
        return float(P[v][0]) if isinstance(v, str) else float(v)

    # playheads --------------------------------------------------------------------------------
    def advance(self, P, time, tau, dt):
        """time: {leaf path: t}, tau: {seq path: clock}; returns (new time, prev time, new tau)."""
        new_t, prev, new_tau = dict(time), dict(time), dict(tau)
        self._adv(self.tree.root, "r", 1.0, None, P, new_t, new_tau, dt)
        return new_t, prev, new_tau

    def _adv(self, node, path, rate, encl, P, time, tau, dt):
        if path in self.members:  # sync group: weight-mean frequency of the members
            cw = self.child_weights(node, path, P, tau)
            mem = self.members[path]
            clip = lambda i, j: node.children[i] if j is None else node.children[i].children[j]  # noqa: E731
            fr = [self.num(clip(i, j).speed, P) * (len(k) - 1) / self.lib.duration[self.lib.clip_id(clip(i, j).clip)]
                  for (i, j), k in mem]
            ws = [cw[i] * (1.0 if j is None else self.child_weights(node.children[i], f"{path}/{i}", P, tau)[j])
                  for (i, j), _ in mem]
            f = sum(w * x for w, x in zip(ws, fr)) / sum(ws) if sum(ws) > 1e-12 else sum(fr) / len(fr)
            tau[path + "#phase"] = tau.get(path + "#phase", 0.0) + dt * rate * f
        if isinstance(node, Clip):
            lr = rate * self.num(node.speed, P)
            if path in self.member_of:
                blend, knots = self.member_of[path]
                time[path] = self.warp(tau[blend + "#phase"], knots)
            elif encl is None:
                time[path] = time[path] + dt * lr
            else:
                time[path] = self.num(node.start, P) + lr * ref_active(tau[encl[0]], encl[1], encl[2])
            return
        if isinstance(node, Sequence):
            info = self.seq_info(node)
            t = tau[path] + dt * rate if encl is None else rate * ref_active(tau[encl[0]], encl[1], encl[2])
            if not node.loop:
                t = min(max(t, 0.0), info["total"])
            tau[path] = t
            for i, s in enumerate(node.stages):
                self._adv(s.node, f"{path}/{i}", 1.0, (path, info, i), P, time, tau, dt)
            return
        r = rate * self.num(node.scale, P) if isinstance(node, TimeScale) else rate
        for i, ch in enumerate(self._kids(node)):
            self._adv(ch, f"{path}/{i}", r, encl, P, time, tau, dt)

    # pose -------------------------------------------------------------------------------------
    def child_weights(self, node, path, P, tau):
        k = len(self._kids(node))
        if isinstance(node, Blend):
            raw = np.array(P[node.weights] if isinstance(node.weights, str) else node.weights, dtype=np.float64)
            raw = np.maximum(raw, 0.0)
            return raw / raw.sum() if raw.sum() > 1e-12 else np.full(k, 1.0 / k)
        if isinstance(node, BlendSpace1D):
            x = self.num(node.param, P)
            th = np.array(node.thresholds, dtype=np.float64)
            w = np.zeros(k)
            if k == 1 or x <= th[0]:
                w[0] = 1
            elif x >= th[-1]:
                w[-1] = 1
            else:
                j = int(np.searchsorted(th, x, side="right")) - 1
                u = (x - th[j]) / (th[j + 1] - th[j])
                w[j], w[j + 1] = 1 - u, u
            return w
        if isinstance(node, Sequence):
            return ref_stage_weights(tau[path], self.seq_info(node))
        return np.ones(k)

    def pose(self, P, time, tau):
        weights = {}
        rot, root = self._group(self.tree.root, "r", P, time, tau, 1.0, weights)
        return rot, root, np.array([weights.get(p, 0.0) for p in self.leaves])

    def _group(self, node, path, P, time, tau, gscale, weights):
        terms = []
        self._terms(node, path, 1.0, np.ones(B), P, time, tau, terms, gscale, weights)
        return ref_accumulate(terms, self.lib.rest_rotations.astype(np.float64), self.lib.rest_root.astype(np.float64))

    def _terms(self, node, path, w, f, P, time, tau, terms, gscale, weights):
        if isinstance(node, Clip):
            c = self.lib.clip_id(node.clip)
            loop = node.loop or self._in_loop_seq(path)
            q, p = ref_sample(self.lib, c, time[path], loop)
            terms.append((w * f, q, p))
            weights[path] = gscale * w * f.mean()
            return
        if isinstance(node, Additive):
            bw = w * f
            alpha = self.num(node.weight, P)
            g = gscale * w * f.mean()
            if bw.max() > W_EPS:
                base, broot = self._group(node.base, f"{path}/0", P, time, tau, g, weights)
                if abs(alpha) > W_EPS:
                    delta, droot = self._group(node.delta, f"{path}/1", P, time, tau, g * alpha, weights)
                    c = self.lib.clip_id(node.reference)
                    o = int(self.lib.offset[c])
                    ref = Rotation.from_quat(self.lib.rotations[o].astype(np.float64))
                    dl = (ref.inv() * Rotation.from_quat(delta)).as_rotvec()
                    base = (Rotation.from_quat(base) * Rotation.from_rotvec(alpha * dl)).as_quat()
                    broot = broot + alpha * (droot - self.lib.root_positions[o].astype(np.float64))
                terms.append((bw, base, broot))
            else:
                self._zero_weights(node, f"{path}", weights)
            return
        if isinstance(node, Mask):
            m = min(max(self.num(node.weight, P), 0.0), 1.0)
            mask = np.zeros(B)
            if node.subtree is not None:
                mask[LIB.skeleton.subtree(node.subtree)] = 1.0
            else:
                for bone, bw in node.bone_weights.items():
                    mask[LIB.skeleton.index(bone)] = bw
            self._terms(node.base, f"{path}/0", w, f * (1 - m * mask), P, time, tau, terms, gscale, weights)
            self._terms(node.layer, f"{path}/1", w, f * (m * mask), P, time, tau, terms, gscale, weights)
            return
        cw = self.child_weights(node, path, P, tau)
        for i, ch in enumerate(self._kids(node)):
            self._terms(ch, f"{path}/{i}", w * cw[i], f, P, time, tau, terms, gscale, weights)

    def _zero_weights(self, node, path, weights):
        if isinstance(node, Clip):
            weights[path] = 0.0
        for i, ch in enumerate(self._kids(node)):
            self._zero_weights(ch, f"{path}/{i}", weights)

    def _in_loop_seq(self, path):
        # nearest enclosing sequence decides
        parts = path.split("/")
        node = self.tree.root
        nearest = None
        for p in parts[1:]:
            if isinstance(node, Sequence):
                nearest = node
            node = self._kids(node)[int(p)]
        return bool(nearest is not None and nearest.loop)


# ---------------------------------------------------------------------------------------------
# random trees
# ---------------------------------------------------------------------------------------------
@st.composite
def random_trees(draw, max_depth=3):
    params: dict = {}
    ranges: dict = {}
    counter = [0]
    fl = lambda lo, hi: draw(st.floats(lo, hi, allow_nan=False, allow_infinity=False))  # noqa: E731

    def number(lo, hi):
        if draw(st.booleans()):
            name = f"p{counter[0]}"
            counter[0] += 1
            params[name] = fl(lo, hi)
            ranges[name] = (lo, hi, 1)
            return name
        return fl(lo, hi)

    def node(depth):
        kinds = ["clip"] if depth >= max_depth else ["clip", "clip", "blend", "space", "mask", "add", "scale", "seq"]
        if depth == 0:
            kinds = kinds[2:]  # the root is always an inner node, so every example blends something
        k = draw(st.sampled_from(kinds))
        if k == "clip":
            start = number(-1.0, 3.0) if draw(st.booleans()) else 0.0
            return Clip(draw(st.sampled_from(LIB.clip_names)), speed=number(-1.5, 2.0), loop=draw(st.booleans()),
                        start=start)
        if k in ("blend", "space"):
            n = draw(st.integers(1, 3))
            kids = tuple(node(depth + 1) for _ in range(n))
            if k == "blend":
                if draw(st.booleans()):
                    name = f"p{counter[0]}"
                    counter[0] += 1
                    # a blend-weight default must have a positive sum (the compiler refuses all-zero ones)
                    params[name] = (fl(0.05, 1.0),) + tuple(fl(0.0, 1.0) for _ in range(n - 1))
                    ranges[name] = (0.0, 1.0, n)
                    return Blend(kids, name, sync=draw(st.booleans()))
                return Blend(kids, tuple(fl(0.05, 1.0) for _ in range(n)), sync=draw(st.booleans()))
            gaps = [fl(0.1, 1.0) for _ in range(n)]
            th = tuple(float(x) for x in np.cumsum(gaps) - 1.0)
            name = f"p{counter[0]}"
            counter[0] += 1
            params[name] = th[0]
            ranges[name] = (th[0] - 0.5, th[-1] + 0.5, 1)
            return BlendSpace1D(name, kids, th, sync=draw(st.booleans()))
        if k == "mask":
            if draw(st.booleans()):
                return Mask(node(depth + 1), node(depth + 1), subtree=draw(st.sampled_from(BONES)),
                            weight=number(-0.2, 1.2))
            bones = draw(st.lists(st.sampled_from(BONES), min_size=1, max_size=4, unique=True))
            return Mask(node(depth + 1), node(depth + 1), bone_weights={b: fl(0.0, 1.0) for b in bones},
                        weight=number(-0.2, 1.2))
        if k == "add":
            return Additive(node(depth + 1), node(depth + 1), draw(st.sampled_from(LIB.clip_names)),
                            weight=number(0.0, 1.0))
        if k == "scale":
            return TimeScale(node(depth + 1), scale=number(-1.0, 2.0))
        n = draw(st.integers(1, 3))
        loop = draw(st.booleans())
        durs = [fl(0.3, 1.0) for _ in range(n)]
        omax = 0.25 * min(durs) * 1000.0
        ovs = [0.0 if (n == 1 and loop) else round(fl(0.0, omax), 3) for _ in range(n)]  # whole microseconds
        return Sequence(tuple(Stage(node(depth + 1), o, d) for o, d in zip(ovs, durs)), loop=loop)

    root = node(0)
    return Tree(root, params), ranges


def randomise_state(tpl, state, n, ranges, rng):
    for name, (lo, hi, width) in ranges.items():
        state.params[:n, tpl.param_slice(name)] = rng.uniform(lo, hi, size=(n, width))
    state.time[:n] = rng.uniform(-2.0, 5.0, size=(n, tpl.n_leaves))
    state.seq_time[:n] = rng.uniform(-0.5, 3.0, size=(n, tpl.n_seqs))
    state.sync_phase[:n] = rng.uniform(-2.0, 4.0, size=(n, tpl.n_sync))


def check_against_reference(tree, ranges, n, steps, seed):
    tpl = compile_tree(tree, LIB)
    state = tpl.new_state(n + 3)
    rng = np.random.default_rng(seed)
    randomise_state(tpl, state, n, ranges, rng)
    ref = RefTree(tree, LIB)
    assert len(ref.leaves) == tpl.n_leaves and len(ref.seqs) == tpl.n_seqs and len(ref.syncs) == tpl.n_sync
    names = list(tree.params)
    # snapshot the reference's starting state per actor
    actors = []
    for a in range(n):
        P = {nm: state.params[a, tpl.param_slice(nm)].astype(np.float64) for nm in names}
        tau = dict(zip(ref.seqs, state.seq_time[a].tolist()))
        tau.update({p + "#phase": v for p, v in zip(ref.syncs, state.sync_phase[a].tolist())})
        actors.append((P, dict(zip(ref.leaves, state.time[a].tolist())), tau))
    out = np.zeros((n + 3, B, 4), np.float32)
    root = np.zeros((n + 3, 3), np.float32)
    dts = rng.uniform(0.0, 0.1, size=steps)
    for dt in dts:
        evaluate(tpl, state, n, dt, out, root)
    for a in range(n):
        P, time, tau = actors[a]
        for dt in dts:
            time, prev, tau = ref.advance(P, time, tau, dt)
        rot, rroot, weights = ref.pose(P, time, tau)
        np.testing.assert_allclose(state.time[a], [time[p] for p in ref.leaves], atol=1e-9)
        np.testing.assert_allclose(state.prev_time[a], [prev[p] for p in ref.leaves], atol=1e-9)
        err = np.minimum(np.abs(out[a] - rot).max(-1), np.abs(out[a] + rot).max(-1))
        assert err.max() < 1e-5, (a, err.max(), tree)
        np.testing.assert_allclose(root[a], rroot, atol=1e-5, rtol=1e-5)
        np.testing.assert_allclose(state.weight[a], weights, atol=1e-5)
    return tpl, state


# ---------------------------------------------------------------------------------------------
# validation first
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("tree,needle", [
    (Tree(Clip("nope")), "Clip 'nope' at root"),
    (Tree(Clip("walk", speed="fast")), "unknown parameter 'fast'"),
    (Tree(Blend((Clip("walk"), Clip("run")), (1.0,))), "2 children but 1 weights"),
    (Tree(Blend((Clip("walk"), Clip("run")), "w"), {"w": (1.0, 0.0, 0.0)}), "must have 2 value(s)"),
    (Tree(Blend((Clip("walk"),), (0.0,))), "not all 0"),
    (Tree(BlendSpace1D("x", (Clip("walk"), Clip("run")), (1.0, 0.5)), {"x": 0.0}), "strictly increasing"),
    (Tree(BlendSpace1D("x", (Clip("walk"), Clip("run")), (0.0,)), {"x": 0.0}), "2 children but 1 thresholds"),
    (Tree(Mask(Clip("walk"), Clip("run"), subtree="tail")), "No bone named 'tail'"),
    (Tree(Mask(Clip("walk"), Clip("run"), bone_weights={"arm_l": 2.0})), "must be in [0, 1]"),
    (Tree(Mask(Clip("walk"), Clip("run"))), "exactly one of bone_weights or subtree"),
    (Tree(Additive(Clip("walk"), Clip("run"), "missing")), "reference"),
    (Tree(Sequence(())), "at least one stage"),
    (Tree(Sequence((Stage(Clip("walk"), 200.0),), loop=True)), "cannot crossfade into itself"),
    (Tree(Sequence((Stage(Clip("wave"), 0.0), Stage(Clip("run"), 900.0)))), "crossfades"),
    (Tree(Sequence((Stage(Clip("walk"), -5.0),))), "overlap_ms must be >= 0"),
    (Tree(Blend((), ())), "at least one child"),
    (Tree(TimeScale(Clip("walk"), scale=float("nan"))), "must be finite"),
    (Tree(Clip("walk"), {"x": "abc"}), "Parameter 'x'"),
    (Tree(Blend((Clip("walk"), Clip("rn", name="runner")), (1, 1), name="top")), "Clip 'runner' at root.children[1]"),
])
def test_invalid_trees_raise_tree_error_naming_the_node(tree, needle):
    with pytest.raises(TreeError) as e:
        compile_tree(tree, LIB)
    assert needle in str(e.value)
    assert isinstance(e.value, ValueError)


def test_unknown_clip_error_suggests_close_names():
    with pytest.raises(TreeError, match="Did you mean"):
        compile_tree(Tree(Clip("wlk")), LIB)


def test_stage_calls_validate_their_arguments():
    tpl = compile_tree(Tree(Clip("walk")), LIB)
    st_ = tpl.new_state(4)
    with pytest.raises(ValueError, match="n <= capacity"):
        tpl.advance(st_, 5, 0.1)
    with pytest.raises(ValueError, match="float32"):
        tpl.blend(st_, 2, np.zeros((4, B, 4)), np.zeros((4, 3), np.float32))
    with pytest.raises(ValueError, match="shape"):
        tpl.blend(st_, 4, np.zeros((2, B, 4), np.float32), np.zeros((4, 3), np.float32))
    with pytest.raises(ValueError, match="another template"):
        compile_tree(Tree(Clip("run")), LIB).advance(st_, 1, 0.1)
    with pytest.raises(KeyError, match="No parameter"):
        tpl.param_slice("zzz")


# ---------------------------------------------------------------------------------------------
# batched == per-actor reference
# ---------------------------------------------------------------------------------------------
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(random_trees(), st.integers(0, 2**31 - 1))
def test_batched_equals_per_actor_reference_1000_actors(tree_ranges, seed):
    tree, ranges = tree_ranges
    check_against_reference(tree, ranges, 1000, 1, seed)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(random_trees(), st.integers(0, 2**31 - 1))
def test_batched_equals_reference_over_several_frames(tree_ranges, seed):
    tree, ranges = tree_ranges
    check_against_reference(tree, ranges, 24, 4, seed)


def test_reference_check_can_fail():
    """Guard: the comparison notices a wrong blend (weights swapped in the spec handed to the reference)."""
    tree = Tree(Blend((Clip("walk"), Clip("run")), (0.2, 0.8)))
    tpl = compile_tree(tree, LIB)
    state = tpl.new_state(4)
    out = np.zeros((4, B, 4), np.float32)
    root = np.zeros((4, 3), np.float32)
    evaluate(tpl, state, 4, 0.05, out, root)
    ref = RefTree(Tree(Blend((Clip("walk"), Clip("run")), (0.8, 0.2))), LIB)
    t, _, tau = ref.advance({}, {p: 0.0 for p in ref.leaves}, {}, 0.05)
    rot, _, _ = ref.pose({}, t, tau)
    assert np.minimum(np.abs(out[0] - rot).max(-1), np.abs(out[0] + rot).max(-1)).max() > 1e-3


# ---------------------------------------------------------------------------------------------
# weights
# ---------------------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_trees(), st.integers(0, 2**31 - 1))
def test_effective_leaf_weights_sum_to_one_per_bone(tree_ranges, seed):
    tree, ranges = tree_ranges
    tpl = compile_tree(tree, LIB)
    n = 200
    state = tpl.new_state(n)
    randomise_state(tpl, state, n, ranges, np.random.default_rng(seed))
    tpl.advance(state, n, 0.03)
    tpl.update_weights(state, n)
    bw = tpl.leaf_bone_weights(state, n)
    total = bw[:, ~tpl.leaf_is_delta].sum(axis=1)
    np.testing.assert_allclose(total, 1.0, atol=1e-5 * max(tpl.n_terms, 1))
    assert np.all(bw[:, ~tpl.leaf_is_delta] >= 0)


def test_mask_weight_zero_bones_keep_the_other_branch_exactly():
    base = Blend((Clip("walk"), Clip("run", speed=0.7)), "w")
    masked = Tree(Mask(base, Clip("wave"), subtree="arm_l", weight="m"), {"w": (0.4, 0.6), "m": 1.0})
    plain = Tree(base, {"w": (0.4, 0.6)})
    rng = np.random.default_rng(3)
    n = 64
    outs = []
    w = rng.random((n, 2)).astype(np.float32)  # the same blend weights for both trees
    for tree in (masked, plain):
        tpl = compile_tree(tree, LIB)
        state = tpl.new_state(n)
        state.params[:n, tpl.param_slice("w")] = w
        if tree is masked:
            state.params[:n, tpl.param_slice("m")] = rng.random((n, 1))
        out = np.zeros((n, B, 4), np.float32)
        root = np.zeros((n, 3), np.float32)
        for _ in range(5):
            evaluate(tpl, state, n, 0.037, out, root)
        outs.append((out, root))
    outside = np.setdiff1d(np.arange(B), LIB.skeleton.subtree("arm_l"))
    assert np.array_equal(outs[0][0][:, outside], outs[1][0][:, outside])
    assert np.array_equal(outs[0][1], outs[1][1])  # the root (outside the mask) too
    inside = LIB.skeleton.subtree("arm_l")
    assert np.abs(outs[0][0][:, inside] - outs[1][0][:, inside]).max() > 1e-3  # the layer does act


def test_zero_weight_leaves_are_skipped_and_report_zero_weight():
    tree = Tree(Blend((Clip("walk"), Clip("run")), "w"), {"w": (1.0, 0.0)})
    tpl = compile_tree(tree, LIB)
    state = tpl.new_state(3)
    tpl.advance(state, 3, 0.1)
    tpl.update_weights(state, 3)
    assert np.array_equal(state.weight[:3], [[1, 0]] * 3)
    assert np.array_equal(state.term_on[:3], [[1, 0]] * 3)


# ---------------------------------------------------------------------------------------------
# sequences
# ---------------------------------------------------------------------------------------------
def _run_sequence(tree, seconds, dt):
    tpl = compile_tree(tree, LIB)
    state = tpl.new_state(1)
    out = np.zeros((1, B, 4), np.float32)
    root = np.zeros((1, 3), np.float32)
    rows, weights, times = [], [], []
    for _ in range(int(round(seconds / dt))):
        evaluate(tpl, state, 1, dt, out, root)
        rows.append(out[0].copy())
        weights.append(state.weight[0].copy())
        times.append(state.seq_time[0, 0])
    return tpl, np.array(times), np.array(weights), np.array(rows)


def test_sequence_plays_stages_in_turn_with_crossfades_of_the_overlap():
    d_walk, d_run = LIB.duration[LIB.clip_id("walk")], LIB.duration[LIB.clip_id("run")]
    tree = Tree(Sequence((Stage(Clip("walk"), 0.0), Stage(Clip("run"), 250.0))))
    tpl, t, w, _ = _run_sequence(tree, d_walk + d_run, 1 / 200)
    start_run = d_walk - 0.25
    before = t < start_run - 1e-9
    after = t > d_walk + 1e-9
    assert np.allclose(w[before], [1, 0]) and np.allclose(w[after], [0, 1])
    mid = ~before & ~after
    np.testing.assert_allclose(w[mid, 1], (t[mid] - start_run) / 0.25, atol=1e-6)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-6)
    # each stage's leaf plays from its start when the stage starts, for the clip's length
    state = tpl.new_state(1)
    for _ in range(int((start_run + 0.1) / 0.01)):
        tpl.advance(state, 1, 0.01)
    np.testing.assert_allclose(state.time[0, 1], state.seq_time[0, 0] - start_run, atol=1e-9)
    # and it holds the last stage at the end (not looping)
    assert t[-1] == pytest.approx(tpl.seq_total[0])


def test_looping_sequence_is_continuous_at_the_loop_point():
    tree = Tree(Sequence((Stage(Clip("walk"), 200.0), Stage(Clip("run"), 150.0)), loop=True))
    tpl, t, w, rows = _run_sequence(tree, 4.0, 1 / 240)
    period = tpl.seq_period[0]
    assert period == pytest.approx(LIB.duration[LIB.clip_id("walk")] + LIB.duration[LIB.clip_id("run")] - 0.35)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-6)
    # angular steps: the loop point must not be a jump (compare with the largest step elsewhere)
    d = np.abs(np.sum(rows[1:] * rows[:-1], -1)).clip(0, 1)
    steps = 2 * np.arccos(d).max(-1)
    cyc = np.floor(t / period)
    seam = np.nonzero(np.diff(cyc) > 0)[0]
    assert seam.size >= 2
    assert steps[seam].max() <= 1.5 * np.median(np.sort(steps)[-50:]) + 1e-6
    # during the loop-back crossfade the first stage fades in over stage 0's overlap
    later = (t > period) & ((t - period * cyc) < 0.19)
    assert np.all(w[later, 0] < 1.0) and np.all(w[later, 1] > 0.0)
    # the very first cycle starts cleanly on stage 0
    assert np.allclose(w[t < 0.2], [1, 0])
    # leaves of a looping sequence keep monotonic playheads
    tpl2 = compile_tree(tree, LIB)
    s2 = tpl2.new_state(1)
    for _ in range(600):
        tpl2.advance(s2, 1, 1 / 120)
        assert np.all(s2.time[0] >= s2.prev_time[0] - 1e-12)
    assert tpl2.leaf_loop.all()


def test_a_hard_cut_sequence_has_a_jump_so_the_seam_check_can_fail():
    tree = Tree(Sequence((Stage(Clip("walk"), 0.0), Stage(Clip("run"), 0.0)), loop=True))
    tpl, t, w, rows = _run_sequence(tree, 4.0, 1 / 240)
    d = np.abs(np.sum(rows[1:] * rows[:-1], -1)).clip(0, 1)
    steps = 2 * np.arccos(d).max(-1)
    seam = np.nonzero(np.diff(np.floor(t / tpl.seq_period[0])) > 0)[0]
    assert steps[seam].max() > 1.5 * np.median(np.sort(steps)[-50:])


# ---------------------------------------------------------------------------------------------
# playheads and state rows
# ---------------------------------------------------------------------------------------------
def test_playheads_are_unwrapped_and_reverse_with_negative_speed():
    tree = Tree(Blend((Clip("walk", speed="s"), TimeScale(Clip("run", loop=False), 2.0)), (1, 1)), {"s": -1.0})
    tpl = compile_tree(tree, LIB)
    state = tpl.new_state(2)
    state.params[1, tpl.param_slice("s")] = 0.5
    for _ in range(100):
        tpl.advance(state, 2, 0.05)
    np.testing.assert_allclose(state.time[0], [-5.0, 10.0])
    np.testing.assert_allclose(state.time[1], [2.5, 10.0])
    np.testing.assert_allclose(state.prev_time[0], [-4.95, 9.9])
    assert list(tpl.leaf_loop) == [True, False]
    assert list(tpl.leaf_clip) == [LIB.clip_id("walk"), LIB.clip_id("run")]


def test_state_rows_copy_reset_grow():
    # sync=False: start offsets are per-leaf clocks (a synced group ignores them)
    tree = Tree(Blend((Clip("walk", start="phase"), Clip("run")), "w", sync=False), {"w": (0.3, 0.7), "phase": 0.25})
    tpl = compile_tree(tree, LIB)
    state = tpl.new_state(2)
    assert state.params.shape == (2, 3) and state.params.dtype == np.float32
    np.testing.assert_allclose(state.params[:, tpl.param_slice("w")], [[0.3, 0.7]] * 2, rtol=1e-6)
    np.testing.assert_allclose(state.time[:, 0], 0.25)
    state.params[1] = [0.9, 0.1, 1.0]
    for _ in range(3):
        tpl.advance(state, 2, 0.1)
        tpl.update_weights(state, 2)
    snapshot = {k: getattr(state, k)[1].copy() for k in state._ROW_FIELDS}
    state.copy_row(1, 0)
    for k, v in snapshot.items():
        assert np.array_equal(getattr(state, k)[0], v, equal_nan=True), k
    state.grow(5)
    assert state.capacity == 5 and state.time.shape == (5, 2)
    for k, v in snapshot.items():
        assert np.array_equal(getattr(state, k)[1], v, equal_nan=True), k
    np.testing.assert_allclose(state.time[2:, 0], 0.25)
    state.reset_rows([1])
    np.testing.assert_allclose(state.params[1], [0.3, 0.7, 0.25], rtol=1e-6)
    np.testing.assert_allclose(state.time[1], [0.25, 0.0])
    assert np.array_equal(state.prev_time[1], state.time[1])
    state.params[3, tpl.param_slice("phase")] = 1.5
    state.restart_rows([3])
    assert state.time[3, 0] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="new capacity"):
        state.grow(2)
    with pytest.raises(ValueError, match="row indices"):
        state.reset_rows([7])


def test_steady_state_frame_allocates_nothing_that_scales_with_actors():
    tree = Tree(Additive(Mask(Blend((Clip("walk"), Clip("run")), "w"), Clip("wave"), subtree="chest"),
                         Clip("pose"), "pose", 0.5), {"w": (0.5, 0.5)})
    tpl = compile_tree(tree, LIB)
    n = 4000
    state = tpl.new_state(n)
    out = np.zeros((n, B, 4), np.float32)
    root = np.zeros((n, 3), np.float32)
    evaluate(tpl, state, n, 0.01, out, root)  # warm-up (compilation)
    tracemalloc.start()
    for _ in range(3):
        evaluate(tpl, state, n, 0.01, out, root)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 64 * 1024, peak  # one (n, B, 4) float32 buffer alone would be 448 KiB


# ---------------------------------------------------------------------------------------------
# sync groups (spec.SYNC_DOC)
# ---------------------------------------------------------------------------------------------
def test_sync_group_aligns_members_on_their_sync_points():
    tree = Tree(BlendSpace1D("x", (Clip("walk"), Clip("run", speed=1.3), Clip("wave", loop=False)), (0.0, 1.0, 2.0)),
                {"x": 0.25})
    tpl = compile_tree(tree, LIB)
    assert tpl.n_sync == 1 and list(tpl.leaf_sync) == [0, 0, -1]  # the clamped clip keeps its own clock
    state = tpl.new_state(3)
    d_walk, d_run = float(LIB.duration[0]), float(LIB.duration[1])
    # phase 0: each member on its first arm_l foot_down (walk 0.3 s, run 0.5 s); walk has K = 2
    # segments, run K = 4 (two patterns of its (arm_l, arm_r) points)
    np.testing.assert_allclose(state.time[0, :2], [0.3, 0.5])
    np.testing.assert_allclose(tpl.knot_count[:2], [3, 5])
    f = 0.75 * 2 / d_walk + 0.25 * 1.3 * 4 / d_run  # segments per second
    tpl.advance(state, 3, 1.5 / f)
    np.testing.assert_allclose(state.sync_phase[0], 1.5, atol=1e-12)
    np.testing.assert_allclose(state.time[0, :2], [0.85 + 0.5 * 0.45, 0.55 + 0.5 * 0.15])  # halfway to the 3rd
    np.testing.assert_allclose(state.time[0, 2], 1.5 / f)
    tpl.advance(state, 3, 0.5 / f)
    np.testing.assert_allclose(state.time[0, :2], [0.3 + d_walk, 0.7])  # walk wrapped, run on its 2nd arm_l
    # reverse through a time scale, and the per-actor reference over random steps
    for seed in range(3):
        check_against_reference(Tree(TimeScale(tree.root, "s"), {"x": 0.25, "s": -0.7}), {"x": (-0.5, 2.5, 1)},
                                40, 5, seed)


def test_sync_false_and_reference_without_sync_differ():
    """Negative control: a synced blend is not what per-leaf clocks give, and sync=False is exactly that."""
    synced = Tree(Blend((Clip("walk"), Clip("run")), (0.4, 0.6)))
    free = Tree(Blend((Clip("walk"), Clip("run")), (0.4, 0.6), sync=False))
    a, b = compile_tree(synced, LIB), compile_tree(free, LIB)
    assert a.n_sync == 1 and b.n_sync == 0
    sa, sb = a.new_state(1), b.new_state(1)
    for _ in range(7):
        a.advance(sa, 1, 0.05)
        b.advance(sb, 1, 0.05)
    np.testing.assert_allclose(sb.time[0], 0.35)
    assert np.abs(sa.time[0] - 0.35).max() > 0.1
    check_against_reference(free, {}, 5, 3, 0)


def test_restarting_a_synced_leaf_restarts_its_group():
    tree = Tree(Blend((Clip("walk"), Clip("run"), Clip("wave", loop=False)), (1, 1, 1)))
    tpl = compile_tree(tree, LIB)
    state = tpl.new_state(2)
    tpl.advance(state, 2, 0.4)
    # an unmarked member gets even knots and keeps the full match of the others
    marked = compile_tree(Tree(Blend((Clip("walk"), Clip("wave"), Clip("run")), (1, 1, 1))), LIB)
    assert marked.knots.size == 3 * 2 and marked.knots[2] == 0.4  # walk: K = 1 as wave's one point mismatches
    even = compile_tree(Tree(Blend((Clip("walk"), Clip("run"), Clip("pose")), (1, 1, 1))), LIB)
    assert even.n_sync == 1  # pose has duration 0: not a member
    state.restart_leaves([1], [1])
    np.testing.assert_allclose(state.sync_phase[:, 0], [state.sync_phase[0, 0], 0.0])
    np.testing.assert_allclose(state.time[1], [0.3, 0.5, 0.4])
    assert np.array_equal(state.prev_time[1, :2], state.time[1, :2])


def test_a_synced_child_blend_joins_its_parents_group():
    """The crowd's shape: a synced blend of (a synced blend space, more clips) is ONE group whose
    phase rate weighs the space's members by their weight in it times the space's own."""
    space = BlendSpace1D("x", (Clip("walk"), Clip("run", speed=1.3)), (0.0, 1.0))
    tree = Tree(Blend((space, Clip("wave")), "w"), {"x": 0.25, "w": (0.6, 0.4)})
    tpl = compile_tree(tree, LIB)
    assert tpl.n_sync == 1 and list(tpl.leaf_sync) == [0, 0, 0]
    assert [list(map(int, g)) for g in tpl.sync_leaves] == [[0, 1, 2]]  # in the children's order
    state = tpl.new_state(1)
    d_walk, d_run, d_wave = (float(LIB.duration[c]) for c in range(3))
    k = (tpl.knot_count[:3] - 1).astype(float)
    f = 0.6 * 0.75 * k[0] / d_walk + 0.6 * 0.25 * 1.3 * k[1] / d_run + 0.4 * k[2] / d_wave
    phase0 = float(state.sync_phase[0, 0])
    tpl.advance(state, 1, 0.1)
    np.testing.assert_allclose(state.sync_phase[0, 0], phase0 + 0.1 * f, rtol=1e-6)  # float32 params
    flat = 0.75 * k[0] / d_walk + 0.25 * 1.3 * k[1] / d_run  # what the space alone would step at
    assert abs(f - flat) > 0.05 * flat
    # sync=False on the child: its clips keep their own clocks, and the parent has too few members
    alone = compile_tree(Tree(Blend((BlendSpace1D("x", space.children, (0.0, 1.0), sync=False), Clip("wave")), "w"),
                              {"x": 0.25, "w": (0.6, 0.4)}), LIB)
    assert alone.n_sync == 0
    # one level: a synced blend under a joined one keeps a group of its own
    deep = Tree(Blend((Blend((Blend((Clip("walk"), Clip("run")), (1, 1)), Clip("wave")), (1, 1)), Clip("run")),
                      (1, 1)))
    dt = compile_tree(deep, LIB)
    assert dt.n_sync == 2 and list(dt.leaf_sync) == [0, 0, 1, 1]
    # a joined blend is kept as a group of its own when its parent has nothing else to share with
    solo = compile_tree(Tree(Blend((space, Clip("wave", loop=False)), "w"), {"x": 0.25, "w": (0.6, 0.4)}), LIB)
    assert solo.n_sync == 1 and list(solo.leaf_sync) == [0, 0, -1]
    for seed in range(3):
        check_against_reference(tree, {"x": (-0.5, 1.5, 1), "w": (0.0, 1.0, 2)}, 40, 5, seed)
        check_against_reference(deep, {}, 20, 4, seed)


def test_a_group_starts_at_its_first_members_start_offset():
    d = float(LIB.duration[0])
    tree = Tree(Blend((Clip("walk", start="s"), Clip("run", start=9.0)), (1, 1)), {"s": 0.5 * d})
    tpl = compile_tree(tree, LIB)
    state = tpl.new_state(1)
    np.testing.assert_allclose(state.sync_phase[0], 1.0)
    np.testing.assert_allclose(state.time[0], [0.85, 0.55])
