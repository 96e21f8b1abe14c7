"""Floor lift of a synced blend: the compile-time table behind ``floor_lift=True``.

A synced blend's pose is a function of the group phase and the members' weights only (their
playheads follow the phase), so how far its feet go under the floor can be tabulated once. For
each neighbouring pair of members (i, i + 1) (a BlendSpace1D blends neighbours; a 2-way Blend
has one pair), ``U`` blend weights ``u`` in [0, 1] and ``S`` phases per segment over the pose's
period (the least common multiple of the members' segment counts), the table holds
``max(0, max_j(floor_j - y_j))``: ``y_j`` the height of foot joint j in the blended pose (numpy
nlerp of the two members' packed frames, FK), ``floor_j`` that joint's lowest height in the
member clips. The blend stage adds the bilinear lookup to the root height
(:func:`loci_ecs.kernels.animtree.floor_lift_rows`). See ``spec.SYNC_DOC``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from loci_ecs.fk import local_to_model
from loci_ecs.kernels.animtree import KIND_SCALE
from loci_ecs.kernels.tables import LiftTables

__all__ = ["LIFT_WEIGHTS", "LIFT_SAMPLES", "build_lift"]

LIFT_WEIGHTS = 11  # blend weights per pair (u = 0, 0.1, ..., 1)
LIFT_SAMPLES = 48  # phases per segment


def _sample(lib: Any, c: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = float(lib.duration[c])
    lt = np.mod(t, d)
    f = lt / float(lib.frame_time[c])
    nf = int(lib.n_frames[c])
    i0 = np.clip(np.floor(f).astype(np.int64), 0, nf - 1)
    i1 = np.minimum(i0 + 1, nf - 1)
    u = np.clip(f - i0, 0.0, 1.0)
    o = int(lib.offset[c])
    a = lib.rotations[o + i0].astype(np.float64)
    b = lib.rotations[o + i1].astype(np.float64)
    q = (1.0 - u)[:, None, None] * a + u[:, None, None] * b
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    p = (1.0 - u)[:, None] * lib.root_positions[o + i0] + u[:, None] * lib.root_positions[o + i1]
    return q, p


def _synced(phase: np.ndarray, knots: np.ndarray) -> np.ndarray:
    k = len(knots) - 1
    cyc = np.floor(phase / k)
    u = phase - cyc * k
    i = np.clip(np.floor(u).astype(np.int64), 0, k - 1)
    return cyc * (knots[-1] - knots[0]) + knots[i] + (u - i) * (knots[i + 1] - knots[i])


def build_lift(template: Any) -> LiftTables | None:
    """The lift table of ``template``'s root sync group, or None when it has none (module docstring)."""
    from loci_ecs.contacts import find_feet

    node = template.n_nodes - 1
    while template.node_kind[node] == KIND_SCALE:
        node = int(template.children[template.child_start[node]])
    g = int(template.node_sync[node])
    if g < 0 or not template._sync_lift[g]:
        return None
    lib = template.library
    skel = template.skeleton
    leaves = template.sync_leaves[g]
    joints = np.array([j for f in find_feet(skel) for j in f.joints], dtype=np.int64)
    if joints.size == 0:
        return None
    knots = [template.knots[template.knot_start[lf]:template.knot_start[lf] + template.knot_count[lf]]
             for lf in leaves]
    ks = [len(k) - 1 for k in knots]
    period = 1
    for k in ks:
        period = period * k // math.gcd(period, k)
    floor = np.full(joints.size, np.inf)
    for lf in leaves:
        c = int(template.leaf_clip[lf])
        sl = slice(int(lib.offset[c]), int(lib.offset[c] + lib.n_frames[c]))
        _, pos = local_to_model(skel, lib.rotations[sl].astype(np.float64), None,
                                lib.root_positions[sl].astype(np.float64))
        floor = np.minimum(floor, pos[:, joints, 1].min(axis=0))
    n_s = LIFT_SAMPLES * period
    phase = np.arange(n_s) * (period / n_s)
    us = np.linspace(0.0, 1.0, LIFT_WEIGHTS)
    table = np.zeros((len(leaves) - 1, LIFT_WEIGHTS, n_s + 1))
    for i in range(len(leaves) - 1):
        ca, cb = int(template.leaf_clip[leaves[i]]), int(template.leaf_clip[leaves[i + 1]])
        qa, pa = _sample(lib, ca, _synced(phase, knots[i]))
        qb, pb = _sample(lib, cb, _synced(phase, knots[i + 1]))
        qb = np.where(np.sum(qa * qb, axis=-1, keepdims=True) < 0.0, -qb, qb)
        for k, u in enumerate(us):
            q = (1.0 - u) * qa + u * qb
            q /= np.linalg.norm(q, axis=-1, keepdims=True)
            _, pos = local_to_model(skel, q, None, (1.0 - u) * pa + u * pb)
            table[i, k, :n_s] = np.maximum(0.0, (floor[None] - pos[:, joints, 1]).max(axis=1))
        table[i, :, n_s] = table[i, :, 0]  # wraps
    return LiftTables(np.int32(g), np.ascontiguousarray(leaves, dtype=np.int32), float(period), table)
