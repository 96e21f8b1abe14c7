"""Named tables the anim-tree kernels take, instead of long positional argument lists.

A kernel call names what it passes (``weights_rows(rows, m, state, program, sequences, scratch)``),
so a swapped argument cannot silently corrupt a result: each table is a NamedTuple of arrays,
which numba passes by field. The template (``loci_ecs.animtree.template``) builds the read-only
tables once at compile time; ``AnimState`` owns the per-actor ones.

Shapes: N = nodes, L = leaves, T = terms, M = masked terms, G = groups, S = sequences,
P = stages of all sequences, B = bones, C = clips, F = frames of all clips, cap = actor rows,
T = bones with a translation track (0 for 3-channel skeletons: the translation loops run no
iterations and the translation arrays hold no data);
KT = knots of all synced leaves.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["ProgramTables", "SequenceTables", "StateTables", "WeightScratch", "ClipTables", "LeafTables",
           "GroupTerms", "RestPose", "LiftTables"]


class ProgramTables(NamedTuple):
    """A template's flat post-order node program (the root is the last node)."""
    kind: np.ndarray          # (N,) i32 node kind (KIND_*)
    child_start: np.ndarray   # (N,) i32 first index into ``children``
    child_count: np.ndarray   # (N,) i32
    children: np.ndarray      # (sum of counts,) i32 node indices
    pcol: np.ndarray          # (N,) i32 parameter column of the node's number (weight, speed, x), -1: constant
    pconst: np.ndarray        # (N,) f64 that constant
    scol: np.ndarray          # (N,) i32 parameter column of a clip's start offset, -1: constant
    sconst: np.ndarray        # (N,) f64
    vstart: np.ndarray        # (N,) i32 first index into ``values`` (constant weights, thresholds)
    values: np.ndarray        # (V,) f64
    leaf: np.ndarray          # (N,) i32 leaf index of a clip node, -1 else
    term: np.ndarray          # (N,) i32 term a node contributes as, -1 else
    slot: np.ndarray          # (N,) i32 per-bone weight slot under masks, -1 else
    mask: np.ndarray          # (N,) i32 row of ``masks`` for mask nodes, -1 else
    seq: np.ndarray           # (N,) i32 sequence index of a sequence node, -1 else
    add: np.ndarray           # (N,) i32 additive index of an additive node, -1 else
    group: np.ndarray         # (N,) i32 accumulation group the node belongs to
    encl_seq: np.ndarray      # (N,) i32 enclosing sequence, -1 for none
    encl_stage: np.ndarray    # (N,) i32 stage of the enclosing sequence
    term_mslot: np.ndarray    # (T,) i32 row of state ``term_bw`` for masked terms, -1 else
    masks: np.ndarray         # (n_masks, B) f64 per-bone mask weights
    add_base_group: np.ndarray   # (n_adds,) i32
    add_delta_group: np.ndarray  # (n_adds,) i32
    sync: np.ndarray          # (N,) i32 sync group a blend node drives, -1 else (see animtree.spec.SYNC_DOC)
    leaf_sync: np.ndarray     # (L,) i32 sync group of a leaf, -1: own clock
    leaf_duration: np.ndarray  # (L,) f64 clip duration of each leaf
    knot_start: np.ndarray    # (L,) i32 first index into ``knots`` of a synced leaf's phase warp
    knot_count: np.ndarray    # (L,) i32 K + 1 knots (times at phases 0, 1/K, ..., 1), 0 when not synced
    knots: np.ndarray         # (KT,) f64 clip-local times of the warps' knots
    sync_in: np.ndarray       # (N,) i32 group a synced blend joined (its parent's), -1 else (SYNC_DOC)


class SequenceTables(NamedTuple):
    """Sequences and their stages (crossfade timing)."""
    loop: np.ndarray          # (S,) bool
    period: np.ndarray        # (S,) f64 loop period
    total: np.ndarray         # (S,) f64 length when not looping
    stage_off: np.ndarray     # (S,) i32 first stage of each sequence
    n_stages: np.ndarray      # (S,) i32
    stage_start: np.ndarray   # (P,) f64
    stage_len: np.ndarray     # (P,) f64
    stage_overlap: np.ndarray  # (P,) f64 crossfade into the stage


class StateTables(NamedTuple):
    """Per-actor anim-tree state (rows = actors); see ``AnimState``."""
    params: np.ndarray        # (cap, n_param_values) f32
    time: np.ndarray          # (cap, L) f64 unwrapped playheads
    prev_time: np.ndarray     # (cap, L) f64
    seq_time: np.ndarray      # (cap, S) f64 sequence clocks
    weight: np.ndarray        # (cap, L) f32 global scalar leaf weights
    term_w: np.ndarray        # (cap, T) f64
    term_on: np.ndarray       # (cap, T) u1
    term_bw: np.ndarray       # (cap, M, B) f64
    group_on: np.ndarray      # (cap, G) u1
    add_alpha: np.ndarray     # (cap, n_adds) f64
    bufs: np.ndarray          # (G - 1, cap, B, 4) f64 additive-group outputs
    buf_root: np.ndarray      # (G - 1, cap, 3) f64
    buf_trans: np.ndarray     # (G - 1, cap, T, 3) f64 additive-group translations
    sync_phase: np.ndarray    # (cap, n_sync) f64 unwrapped phase (sync segments) of each sync group


class WeightScratch(NamedTuple):
    """Scratch sized by the template, never by the actor count."""
    rate: np.ndarray          # (N,) f64
    wg: np.ndarray            # (N,) f64
    gw: np.ndarray            # (N,) f64
    fb: np.ndarray            # (max(n_slots, 1), B) f64
    kbuf: np.ndarray          # (2 x max children,) f64 (a group's weights, then a joined blend's)


class ClipTables(NamedTuple):
    """A packed clip library (see ``loci_ecs.motion.ClipLibrary``)."""
    rotations: np.ndarray     # (F, B, 4) f32 local rotations, in-place root
    root_positions: np.ndarray  # (F, 3) f32
    offset: np.ndarray        # (C,) first frame of each clip
    n_frames: np.ndarray      # (C,)
    frame_time: np.ndarray    # (C,) f64
    duration: np.ndarray      # (C,) f64
    translations: np.ndarray  # (F, T, 3) f32 local translations of the translated bones
    trans_bones: np.ndarray   # (T,) i32 bone index of each translation slot
    rotations_soa: np.ndarray  # (F, 4, Bp) f32 ``rotations`` component-major, bones padded to Bp (a multiple of 8)
                               # with the identity (the blend's loops over bones vectorise, no remainder)


class LeafTables(NamedTuple):
    clip: np.ndarray          # (L,) i32 clip id of each leaf
    loop: np.ndarray          # (L,) bool


class GroupTerms(NamedTuple):
    """The terms of one accumulation group, in post-order."""
    kind: np.ndarray          # (K,) i32 0: clip leaf, 1: additive sub-group output
    ref: np.ndarray           # (K,) i32 leaf index, or buffer index into ``bufs``
    index: np.ndarray         # (K,) i32 global term ids
    mslot: np.ndarray         # (K,) i32 row of ``term_bw`` for masked terms, -1 else


class RestPose(NamedTuple):
    """What a pose fades into where its weights vanish (see ``REST_FILL_WEIGHT``)."""
    rotations: np.ndarray     # (B, 4) f32
    root: np.ndarray          # (3,) f32
    fill: float               # REST_FILL_WEIGHT
    eps: float                # HEMISPHERE_EPS
    translations: np.ndarray  # (T, 3) f32 rest offsets of the translated bones


class LiftTables(NamedTuple):
    """Floor lift of a root sync group (``floor_lift=True``; see ``loci_ecs.animtree.lift``)."""
    group: np.int32           # the sync group
    leaves: np.ndarray        # (M,) i32 member leaves in blend order
    period: float             # phase period of the blended pose (segments)
    table: np.ndarray         # (M - 1, U, S + 1) f64 root lift per pair, blend weight and phase (last = first)
    plant: np.ndarray         # (M - 1, U, S + 1, 2) f64 root x, z offsets that keep the touching feet planted
