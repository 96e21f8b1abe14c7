"""The IK frame: rig tables, per-actor state and inputs, and the per-actor reference kernel.

One call of :func:`solve_ik` runs, per actor (row) and in this order (:func:`ik_kernel_reference`
one actor at a time; :func:`ik_kernel`, the blocked kernel of :mod:`loci_ecs.ik.fast` that
:func:`solve_ik` runs, the same steps for blocks of actors side by side):

1. local-to-world of only the joints the rig needs (the legs, the aim chain, the reach chains
   and their ancestors) into a small scratch, from the bank's ``local_rotations``,
   ``root_positions``, ``world_pos32`` and ``world_yaw32`` — the same world transform as
   :func:`loci_ecs.kernels.local_to_model_kernel`;
2. foot planting for every leg (:mod:`loci_ecs.ik.footplant`): targets and foot rotations;
3. the pelvis drop (``root_positions[:, 1]`` lowered in place);
4. two-bone IK of every leg (:mod:`loci_ecs.ik.twobone`), foot rotations written in world terms;
5. look-at over the aim chain (:mod:`loci_ecs.ik.aim`);
6. two-bone reach of the other chains (arms) at their targets (scratch recomputed first when the
   aim moved their ancestors).

Results go back into ``local_rotations`` (and the root height), so the ordinary pose stage
(local-to-model) then gives the solved pose: the IK stage sits between root motion and pose.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import numpy as np
from numba import njit

from loci_ecs.errors import LociValueError
from loci_ecs.fk import local_to_model
from loci_ecs.ik._vec import _J, _JI, qconj, qmul, qnlerp, qrot
from loci_ecs.ik.aim import solve_aim
from loci_ecs.ik.footplant import SOLE_POINTS, foot_tangents, let_go, plant_foot, settle_drop
from loci_ecs.ik.twobone import solve_two_bone
from loci_ecs.skeleton import Skeleton

__all__ = [
    "IKRig", "IKState", "IKInputs", "IKPose", "build_rig", "humanoid_rig", "sole_points", "new_state",
    "new_inputs", "solve_ik", "ik_kernel", "ik_kernel_reference", "SETTINGS",
]

# indices into IKRig.settings
SETTINGS = ("unlock_time", "max_stretch", "hysteresis", "max_drop", "rise_time", "align", "drop_rate",
            "swing_ahead", "swing_rate", "lock_drop")


@njit(**_JI)
def kernel_settings(st):
    """The rig's settings in :data:`SETTINGS` order, as the kernels use them (the unlock and rise
    times at least 1 us: they divide)."""
    return (max(st[0], 1e-6), st[1], st[2], st[3], max(st[4], 1e-6), st[5], st[6], st[7], st[8], st[9])


class IKRig(NamedTuple):
    """Per-skeleton tables, built once by :func:`build_rig` (B bones, K scratch joints,
    C = F legs + R reach chains, M aim joints, P sole points).

    parents (B,) int32; rest_offsets (B, 3) f64; fk_joints (K,) int32 (ancestor-closed: the
    first ``n_fk_base`` ascending are the legs, the aim chain and their ancestors, the rest
    ascending the reach chains' other joints, computed only for actors with a reach on);
    fk_slot (B,) int32 (-1: not computed); n_fk_base : int; chains (C, 3) int32 (upper, middle,
    end; legs first); chain_length (C,) f64 (upper + lower bone length);
    chain_hinge (C, 3) f64 (fallback hinge, upper joint's frame); chain_soft (C,) f64;
    n_feet : int (F); sole (F, P, 3) f64 (heel, ball in the ankle frame); foot_limits (F, 2) f64
    (max pitch, roll, radians); aim_joints / aim_slots / aim_parent_slots (M,) int32;
    aim_fractions (M,) f64; aim_axis, aim_eye (3,) f64 (last aim joint's frame); aim_limit : float
    (radians); settings (len(SETTINGS),) f64.
    """

    parents: np.ndarray
    rest_offsets: np.ndarray
    fk_joints: np.ndarray
    fk_slot: np.ndarray
    n_fk_base: int
    chains: np.ndarray
    chain_length: np.ndarray
    chain_hinge: np.ndarray
    chain_soft: np.ndarray
    n_feet: int
    sole: np.ndarray
    foot_limits: np.ndarray
    aim_joints: np.ndarray
    aim_slots: np.ndarray
    aim_parent_slots: np.ndarray
    aim_fractions: np.ndarray
    aim_axis: np.ndarray
    aim_eye: np.ndarray
    aim_limit: float
    settings: np.ndarray


class IKState(NamedTuple):
    """Per-actor state carried between frames (n rows, F feet).

    locked (n, F) uint8 — 0 free, 1 locked, 2 let go until its contact ends
    (:data:`loci_ecs.ik.footplant.LET_GO`); lock (n, F, 3) f64 — world pivot the foot is held at; alpha (n, F) f32 —
    lock blend (1 locked, falls to 0 after unlock); pivot (n, F) int32 — sole point held;
    drop (n,) f32 — current pelvis drop, metres; lift (n, F) f32 — each ankle's height over
    its animation last frame; prev (n, F, 3) f32 — last frame's animated ankle (world).
    """

    locked: np.ndarray
    lock: np.ndarray
    alpha: np.ndarray
    pivot: np.ndarray
    drop: np.ndarray
    lift: np.ndarray
    prev: np.ndarray


class IKInputs(NamedTuple):
    """Per-actor inputs for one frame (n rows, F feet, R reach chains).

    contact (n, F) bool — caller's contact window per foot; plant_weight (n,) f32 (0 = off);
    look_target (n, 3) f32 (world); look_weight (n,) f32 (0 = off);
    reach_target (n, R, 3) f32 (world); reach_pole (n, R, 3) f32 (world direction, zero: keep
    the animated bend plane); reach_weight (n, R) f32 (0 = off).
    """

    contact: np.ndarray
    plant_weight: np.ndarray
    look_target: np.ndarray
    look_weight: np.ndarray
    reach_target: np.ndarray
    reach_pole: np.ndarray
    reach_weight: np.ndarray


class IKPose(NamedTuple):
    """The bank arrays the kernel reads and writes (n rows, B bones).

    local_rot (n, B, 4) f32 — written; root_pos (n, 3) f32 — height written (pelvis drop);
    world_pos (n, 3) f32, world_yaw (n,) f32 — read (``world_pos32`` / ``world_yaw32``).
    """

    local_rot: np.ndarray
    root_pos: np.ndarray
    world_pos: np.ndarray
    world_yaw: np.ndarray


@njit(**_JI)
def _fk(rig, pose, a, wr, wp, hi):
    """World rotations/positions of rig.fk_joints[:hi] for actor a into wr (K, 4), wp (K, 3)."""
    lr = pose.local_rot
    h = 0.5 * float(pose.world_yaw[a])
    sy = math.sin(h)
    cy = math.cos(h)
    yaw = (0.0, sy, 0.0, cy)
    for k in range(hi):
        j = rig.fk_joints[k]
        q = (float(lr[a, j, 0]), float(lr[a, j, 1]), float(lr[a, j, 2]), float(lr[a, j, 3]))
        if j == 0:
            w = qmul(yaw, q)
            p = qrot(yaw, (float(pose.root_pos[a, 0]), float(pose.root_pos[a, 1]), float(pose.root_pos[a, 2])))
            p = (p[0] + pose.world_pos[a, 0], p[1] + pose.world_pos[a, 1], p[2] + pose.world_pos[a, 2])
        else:
            ps = rig.fk_slot[rig.parents[j]]
            pw = (wr[ps, 0], wr[ps, 1], wr[ps, 2], wr[ps, 3])
            w = qmul(pw, q)
            o = qrot(pw, (rig.rest_offsets[j, 0], rig.rest_offsets[j, 1], rig.rest_offsets[j, 2]))
            p = (wp[ps, 0] + o[0], wp[ps, 1] + o[1], wp[ps, 2] + o[2])
        wr[k, 0] = w[0]
        wr[k, 1] = w[1]
        wr[k, 2] = w[2]
        wr[k, 3] = w[3]
        wp[k, 0] = p[0]
        wp[k, 1] = p[1]
        wp[k, 2] = p[2]


@njit(**_JI)
def _chain(rig, pose, a, wr, wp, ci, target, pole, weight, foot_rot, set_foot):
    """Two-bone solve of chain ci; writes the upper and middle locals (and the end's when set_foot)."""
    lr = pose.local_rot
    j0 = rig.chains[ci, 0]
    j1 = rig.chains[ci, 1]
    j2 = rig.chains[ci, 2]
    s0 = rig.fk_slot[j0]
    s1 = rig.fk_slot[j1]
    s2 = rig.fk_slot[j2]
    sp = rig.fk_slot[rig.parents[j0]]
    pa = (wp[s0, 0], wp[s0, 1], wp[s0, 2])
    pb = (wp[s1, 0], wp[s1, 1], wp[s1, 2])
    pc = (wp[s2, 0], wp[s2, 1], wp[s2, 2])
    wpar = (wr[sp, 0], wr[sp, 1], wr[sp, 2], wr[sp, 3])
    wu = (wr[s0, 0], wr[s0, 1], wr[s0, 2], wr[s0, 3])
    wm = (wr[s1, 0], wr[s1, 1], wr[s1, 2], wr[s1, 3])
    we = (wr[s2, 0], wr[s2, 1], wr[s2, 2], wr[s2, 3])
    lu = (float(lr[a, j0, 0]), float(lr[a, j0, 1]), float(lr[a, j0, 2]), float(lr[a, j0, 3]))
    lm = (float(lr[a, j1, 0]), float(lr[a, j1, 1]), float(lr[a, j1, 2]), float(lr[a, j1, 3]))
    om = (rig.rest_offsets[j1, 0], rig.rest_offsets[j1, 1], rig.rest_offsets[j1, 2])
    oe = (rig.rest_offsets[j2, 0], rig.rest_offsets[j2, 1], rig.rest_offsets[j2, 2])
    hinge = (rig.chain_hinge[ci, 0], rig.chain_hinge[ci, 1], rig.chain_hinge[ci, 2])
    nu, nm, nwm, _nb, _nc = solve_two_bone(pa, pb, pc, wpar, wu, wm, lu, lm, om, oe, target, pole, hinge,
                                           rig.chain_soft[ci], weight)
    lr[a, j0, 0] = nu[0]
    lr[a, j0, 1] = nu[1]
    lr[a, j0, 2] = nu[2]
    lr[a, j0, 3] = nu[3]
    lr[a, j1, 0] = nm[0]
    lr[a, j1, 1] = nm[1]
    lr[a, j1, 2] = nm[2]
    lr[a, j1, 3] = nm[3]
    if set_foot:
        le = qmul(qconj(nwm), qnlerp(we, foot_rot, weight))
        lr[a, j2, 0] = le[0]
        lr[a, j2, 1] = le[1]
        lr[a, j2, 2] = le[2]
        lr[a, j2, 3] = le[3]


@njit(**_J)
def _rows(lo, hi, rig, terrain, pose, inputs, state, dt):
    k = rig.fk_joints.shape[0]
    wr = np.empty((max(k, 1), 4))
    wp = np.empty((max(k, 1), 3))
    nf = rig.n_feet
    tgt = np.empty((max(nf, 1), 3))
    frot = np.empty((max(nf, 1), 4))
    tan_limits = foot_tangents(rig.foot_limits)
    unlock_time, stretch, hyst, max_drop, rise, align, drop_rate, ahead, swing_rate, lock_drop = \
        kernel_settings(rig.settings)
    n_reach = rig.chains.shape[0] - nf
    zero = (0.0, 0.0, 0.0)
    k_base = rig.n_fk_base
    for a in range(lo, hi):
        _fk(rig, pose, a, wr, wp, k_base)
        w = float(inputs.plant_weight[a])
        if nf > 0:
            base = float(pose.world_pos[a, 1])
            need = 0.0
            need_lock = 0.0  # what the feet in contact need: met at once, or they would slide
            for f in range(nf):
                s2 = rig.fk_slot[rig.chains[f, 2]]
                c = (wp[s2, 0], wp[s2, 1], wp[s2, 2])
                wf = (wr[s2, 0], wr[s2, 1], wr[s2, 2], wr[s2, 3])
                t, r = plant_foot(terrain, c, wf, base, rig.sole, f, rig.foot_limits, tan_limits, align,
                                  bool(inputs.contact[a, f]), dt, unlock_time, stretch, hyst, ahead,
                                  swing_rate, state.locked, state.lock, state.alpha, state.pivot, state.lift,
                                  state.prev, a)
                tgt[f, 0] = t[0]
                tgt[f, 1] = t[1]
                tgt[f, 2] = t[2]
                frot[f, 0] = r[0]
                frot[f, 1] = r[1]
                frot[f, 2] = r[2]
                frot[f, 3] = r[3]
                full = rig.chain_length[f]
                s0 = rig.fk_slot[rig.chains[f, 0]]
                hip = (wp[s0, 0], wp[s0, 1], wp[s0, 2])
                nd = let_go(hip, t, c, rig.chain_soft[f] * full * (1.0 - 1e-5), max_drop, lock_drop,
                        state.locked, a, f)
                need = max(need, nd)
                if inputs.contact[a, f]:
                    need_lock = max(need_lock, nd)
            d = settle_drop(need, need_lock, float(state.drop[a]), w, max_drop, drop_rate, rise, dt)
            state.drop[a] = d
            if d != 0.0:
                pose.root_pos[a, 1] -= d
                for s in range(k_base):
                    wp[s, 1] -= d
            if w > 0.0:
                for f in range(nf):
                    _chain(rig, pose, a, wr, wp, f, (tgt[f, 0], tgt[f, 1], tgt[f, 2]), zero, min(w, 1.0),
                           (frot[f, 0], frot[f, 1], frot[f, 2], frot[f, 3]), True)
        lw = float(inputs.look_weight[a])
        if lw > 0.0 and rig.aim_joints.shape[0] > 0:
            tg = (float(inputs.look_target[a, 0]), float(inputs.look_target[a, 1]), float(inputs.look_target[a, 2]))
            solve_aim(wr, wp, rig.aim_slots, rig.aim_parent_slots, rig.aim_fractions,
                      (rig.aim_axis[0], rig.aim_axis[1], rig.aim_axis[2]),
                      (rig.aim_eye[0], rig.aim_eye[1], rig.aim_eye[2]), rig.aim_limit, tg, min(lw, 1.0),
                      pose.local_rot, a, rig.aim_joints)
        if n_reach > 0 and reach_on(inputs.reach_weight, a):
            solve_reach(rig, pose, inputs, a, wr, wp)


@njit(**_JI)
def reach_on(reach_weight, a):
    """Whether actor ``a`` has a reach chain with a positive weight (``reach_weight (n, R)``)."""
    for r_ in range(reach_weight.shape[1]):
        if reach_weight[a, r_] > 0.0:
            return True
    return False


@njit(**_J)
def solve_reach(rig, pose, inputs, a, wr, wp):
    """Actor ``a``'s reach chains (arms) on its final legs and spine: FK of every scratch joint
    into ``wr`` / ``wp``, then a two-bone solve per chain with a positive weight (both kernels
    call it only where :func:`reach_on`: the call alone costs about 75 ns an actor)."""
    nf = rig.n_feet
    n_reach = rig.chains.shape[0] - nf
    _fk(rig, pose, a, wr, wp, rig.fk_joints.shape[0])
    for r_ in range(n_reach):
        rw = float(inputs.reach_weight[a, r_])
        if rw > 0.0:
            tg = (float(inputs.reach_target[a, r_, 0]), float(inputs.reach_target[a, r_, 1]),
                  float(inputs.reach_target[a, r_, 2]))
            pl = (float(inputs.reach_pole[a, r_, 0]), float(inputs.reach_pole[a, r_, 1]),
                  float(inputs.reach_pole[a, r_, 2]))
            _chain(rig, pose, a, wr, wp, nf + r_, tg, pl, min(rw, 1.0), (0.0, 0.0, 0.0, 1.0), False)


@njit(**_J)
def ik_kernel_reference(rig, terrain, pose, inputs, state, dt):
    """All rows of ``pose``, one actor at a time (see the module docstring); writes
    pose.local_rot / pose.root_pos and updates ``state`` in place. The reference for the blocked
    :func:`loci_ecs.ik.fast.ik_kernel` (same results), which :func:`solve_ik` runs."""
    _rows(0, pose.local_rot.shape[0], rig, terrain, pose, inputs, state, dt)


# -- building -------------------------------------------------------------------------------


def _index(skeleton: Skeleton, bone: Any) -> int:
    if isinstance(bone, (int, np.integer)):
        i = int(bone)
        if not 0 <= i < skeleton.n_bones:
            raise LociValueError(f"Expected a bone index in [0, {skeleton.n_bones}), got {i}.")
        return i
    return skeleton.index(bone)


def sole_points(skeleton: Skeleton, legs: Sequence[Sequence[Any]], reference: tuple[np.ndarray, np.ndarray] | None = None,
                ground: float | None = None, heel_back: float = 0.5) -> np.ndarray:
    """Heel and ball sole points of each leg's end joint, in that joint's frame: (F, 2, 3) f64.

    The ball lies under the end joint's first child (the toe), the heel under the end joint,
    ``heel_back`` x the ankle-to-ball horizontal distance behind it; both at height ``ground``.
    reference : (model_rotations (B, 4), model_positions (B, 3)) of a pose with the feet flat on
        the ground (None: the bind pose, root at its rest offset)
    ground : float or None — the ground height in that pose (None: the lowest of the end and toe
        joints, i.e. the lowest foot joint touches it)
    """
    if reference is None:
        rot, pos = local_to_model(skeleton, skeleton.bind_rotations)
    else:
        rot, pos = (np.asarray(x, dtype=np.float64) for x in reference)
        if rot.shape != (skeleton.n_bones, 4) or pos.shape != (skeleton.n_bones, 3):
            raise LociValueError(f"Expected `reference` shapes ({skeleton.n_bones}, 4) and ({skeleton.n_bones}, 3), "
                                 f"got {rot.shape} and {pos.shape}.")
    from loci_ecs.math import quat_conjugate, quat_rotate

    out = np.zeros((len(legs), SOLE_POINTS, 3))
    for f, leg in enumerate(legs):  # a handful of feet, build time
        e = _index(skeleton, leg[2])
        kids = np.flatnonzero(skeleton.parents == e)
        toe = int(kids[0]) if kids.size else e
        g = float(min(pos[e, 1], pos[toe, 1])) if ground is None else float(ground)
        fwd = pos[toe] - pos[e]
        fwd[1] = 0.0
        length = float(np.linalg.norm(fwd))
        fwd = fwd / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
        heel = pos[e] - fwd * heel_back * length
        ball = pos[toe].copy()
        heel[1] = ball[1] = g
        inv = quat_conjugate(rot[e])
        out[f, 0] = quat_rotate(inv, heel - pos[e])
        out[f, 1] = quat_rotate(inv, ball - pos[e])
    return out


def build_rig(
    skeleton: Skeleton,
    legs: Sequence[Sequence[Any]] = (),
    reach: Sequence[Sequence[Any]] = (),
    aim: Sequence[tuple[Any, float]] = (),
    aim_axis: Sequence[float] = (0.0, 0.0, 1.0),
    aim_eye: Sequence[float] = (0.0, 0.0, 0.0),
    aim_limit: float = math.radians(70.0),
    hinges: Sequence[Sequence[float]] | None = None,
    soft: float | Sequence[float] = 0.99,
    sole: np.ndarray | None = None,
    foot_limits: tuple[float, float] = (math.radians(30.0), math.radians(20.0)),
    unlock_time: float = 0.15,
    max_stretch: float = 0.25,
    hysteresis: float = 0.0001,
    max_drop: float = 0.3,
    rise_time: float = 0.1,
    align: float = 1.0,
    drop_rate: float = 0.6,
    swing_ahead: float = 0.12,
    swing_rate: float = 1.5,
    lock_drop: float = 0.03,
) -> IKRig:
    """An :class:`IKRig` for ``skeleton``.

    legs : (upper, middle, end) bone names/indices per planted leg (each joint the parent of the next)
    reach : (upper, middle, end) per reach chain (arms)
    aim : (bone, weight) from the top of the chain down to the joint carrying the eyes; each an
        ancestor of the next; weights are normalised to the turn fractions
    aim_axis, aim_eye : forward axis and eye offset in the last aim joint's frame
    hinges : per chain (legs then reach) the fallback hinge axis in the upper joint's frame
        (None: the bend axis of the bind pose where it bends, else +X)
    soft : soft-limit start, fraction of each chain's length (one value or one per chain)
    sole : (F, P, 3) sole points (None: :func:`sole_points` of the bind pose)
    foot_limits : max foot pitch and roll from surface alignment, radians
    unlock_time : seconds of the blend from lock to animation after a contact ends
    max_stretch : metres a lock may trail the animation before it lets go
    max_drop, rise_time : pelvis drop limit (metres) and its easing time constant going back up (s)
    align : 0..1 how much feet follow the surface normal
    drop_rate : m/s the pelvis may go down at for feet in swing (feet in contact get their need at once)
    swing_ahead, swing_rate : seconds a swing foot looks ahead along its path for the ground it will
        need, and the m/s its height over the animation may change at (0 ahead: no look-ahead)
    lock_drop : metres of pelvis drop a lock may need beyond what its animated foot needs before
        it lets go (a turning or speed-scaled walk slides its animated feet: held, the trailing
        lock would pull the pelvis down)
    """
    n = skeleton.n_bones
    parents = skeleton.parents
    chains = []
    for chain in list(legs) + list(reach):
        if len(chain) != 3:
            raise LociValueError(f"Expected (upper, middle, end) bones for a chain, got {chain!r}.")
        j = [_index(skeleton, b) for b in chain]
        if parents[j[1]] != j[0] or parents[j[2]] != j[1] or j[0] == 0:
            raise LociValueError(f"Expected a chain of parent -> child -> grandchild below the root, got {chain!r}.")
        chains.append(j)
    chains_a = np.array(chains, dtype=np.int32).reshape(-1, 3)
    aim_j = [_index(skeleton, b) for b, _ in aim]
    aim_w = np.array([float(w) for _, w in aim], dtype=np.float64)
    for lo, hi in zip(aim_j, aim_j[1:]):
        p = hi
        while p >= 0 and p != lo:
            p = int(parents[p])
        if p != lo:
            raise LociValueError(f"Expected each aim joint to be an ancestor of the next, got {aim!r}.")
    if aim_j and (np.any(aim_w < 0.0) or not aim_w.sum() > 0.0):
        raise LociValueError(f"Expected non-negative aim weights with a positive sum, got {aim_w.tolist()}.")
    if aim_j and 0 in aim_j:
        raise LociValueError("The root cannot be part of the aim chain.")
    def closure(joints, have):
        out = set()
        for j in joints:
            while j >= 0 and j not in have and j not in out:
                out.add(j)
                j = int(parents[j])
        return sorted(out)

    base = closure([*chains_a[: len(legs)].reshape(-1).tolist(), *aim_j], set())
    extra = closure(chains_a[len(legs):].reshape(-1).tolist(), set(base))
    fk_joints = np.array(base + extra, dtype=np.int32)  # a parent precedes its children in both parts
    fk_slot = np.full(n, -1, dtype=np.int32)
    fk_slot[fk_joints] = np.arange(fk_joints.size, dtype=np.int32)
    c = len(chains)
    soft_a = np.broadcast_to(np.asarray(soft, dtype=np.float64), (c,)).copy()
    if np.any(~(soft_a > 0.0) | (soft_a > 1.0)):
        raise LociValueError(f"Expected soft limits in (0, 1], got {soft!r}.")
    if hinges is None:
        rot, pos = local_to_model(skeleton, skeleton.bind_rotations)
        hinge = np.zeros((c, 3))
        for i, (j0, j1, j2) in enumerate(chains):
            cr = np.cross(pos[j1] - pos[j0], pos[j2] - pos[j1])
            from loci_ecs.math import quat_conjugate, quat_rotate

            hinge[i] = quat_rotate(quat_conjugate(rot[j0]), cr / np.linalg.norm(cr)) if np.linalg.norm(cr) > 1e-9 else (1.0, 0.0, 0.0)
    else:
        hinge = np.asarray(hinges, dtype=np.float64).reshape(c, 3)
        hinge = hinge / np.maximum(np.linalg.norm(hinge, axis=1, keepdims=True), 1e-12)
    nf = len(legs)
    if sole is None:
        sole_a = sole_points(skeleton, legs) if nf else np.zeros((0, SOLE_POINTS, 3))
    else:
        sole_a = np.asarray(sole, dtype=np.float64)
        if sole_a.ndim != 3 or sole_a.shape[0] != nf or sole_a.shape[2] != 3 or not 1 <= sole_a.shape[1] <= 4:
            raise LociValueError(f"Expected `sole` to have shape ({nf}, P, 3) with 1 <= P <= 4, got {sole_a.shape}.")
    limits = np.broadcast_to(np.asarray(foot_limits, dtype=np.float64), (nf, 2)).copy()
    axis = np.asarray(aim_axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    settings = np.array([unlock_time, max_stretch, hysteresis, max_drop, rise_time, align, drop_rate, swing_ahead,
                         swing_rate, lock_drop], dtype=np.float64)
    if not np.all(np.isfinite(settings)) or np.any(settings[:5] < 0.0) or np.any(settings[7:] < 0.0):
        raise LociValueError(f"Expected finite non-negative settings {SETTINGS}, got {settings.tolist()}.")
    offs = np.asarray(skeleton.rest_offsets, dtype=np.float64)
    lengths = np.array([math.sqrt(float(np.dot(offs[j1], offs[j1]))) + math.sqrt(float(np.dot(offs[j2], offs[j2])))
                        for _, j1, j2 in chains], dtype=np.float64).reshape(-1)
    aim_slots = fk_slot[np.array(aim_j, dtype=np.int64)].astype(np.int32) if aim_j else np.zeros(0, np.int32)
    aim_par = fk_slot[parents[np.array(aim_j, dtype=np.int64)]].astype(np.int32) if aim_j else np.zeros(0, np.int32)
    return IKRig(
        parents=np.ascontiguousarray(parents, dtype=np.int32),
        rest_offsets=np.ascontiguousarray(skeleton.rest_offsets, dtype=np.float64),
        fk_joints=fk_joints, fk_slot=fk_slot, n_fk_base=len(base), chains=chains_a, chain_length=lengths, chain_hinge=np.ascontiguousarray(hinge),
        chain_soft=soft_a, n_feet=nf, sole=np.ascontiguousarray(sole_a), foot_limits=limits,
        aim_joints=np.array(aim_j, dtype=np.int32), aim_slots=aim_slots, aim_parent_slots=aim_par,
        aim_fractions=(aim_w / aim_w.sum()) if aim_j else np.zeros(0), aim_axis=axis,
        aim_eye=np.asarray(aim_eye, dtype=np.float64).reshape(3), aim_limit=float(aim_limit), settings=settings,
    )


def humanoid_rig(skeleton: Skeleton, **kwargs: Any) -> IKRig:
    """The rig for :func:`loci_ecs.procedural.humanoid`: both legs planted (sole points at the
    height of the Toe joint, the pivot the procedural gait rolls about), knees hinged about +X and
    elbows about -Y / +Y (left / right), both arms as reach chains, look-at over Spine2 (0.2), Neck (0.3), Head (0.5),
    forward +Z, eyes 8% of the height above and ahead of the Head joint."""
    h = skeleton.rest_offsets[0, 1] / 0.555
    legs = [(s + "UpLeg", s + "Leg", s + "Foot") for s in ("Left", "Right")]
    defaults = dict(
        legs=legs,
        reach=[(s + "Arm", s + "ForeArm", s + "Hand") for s in ("Left", "Right")],
        aim=[("Spine2", 0.2), ("Neck", 0.3), ("Head", 0.5)],
        aim_eye=(0.0, 0.05 * h, 0.05 * h),
        hinges=[(1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 1.0, 0.0)],
    )
    defaults.update(kwargs)
    return build_rig(skeleton, **defaults)


def new_state(rig: IKRig, n: int) -> IKState:
    """Unlocked state for ``n`` actors."""
    f = rig.n_feet
    return IKState(locked=np.zeros((n, f), np.uint8), lock=np.zeros((n, f, 3)), alpha=np.zeros((n, f), np.float32),
                   pivot=np.zeros((n, f), np.int32), drop=np.zeros(n, np.float32),
                   lift=np.zeros((n, f), np.float32), prev=np.zeros((n, f, 3), np.float32))


def new_inputs(rig: IKRig, n: int) -> IKInputs:
    """All-off inputs for ``n`` actors (plant weight 1, no contact, no look-at, no reach)."""
    f = rig.n_feet
    r = rig.chains.shape[0] - f
    return IKInputs(contact=np.zeros((n, f), np.bool_), plant_weight=np.ones(n, np.float32),
                    look_target=np.zeros((n, 3), np.float32), look_weight=np.zeros(n, np.float32),
                    reach_target=np.zeros((n, r, 3), np.float32), reach_pole=np.zeros((n, r, 3), np.float32),
                    reach_weight=np.zeros((n, r), np.float32))


def solve_ik(rig: IKRig, terrain: Any, pose: IKPose, inputs: IKInputs, state: IKState, dt: float,
             reference: bool = False) -> None:
    """Validate shapes, then run :func:`ik_kernel` (the blocked kernel of :mod:`loci_ecs.ik.fast`)
    over every row of ``pose``.

    terrain : a :class:`loci_ecs.terrain.Terrain` or its ``table``.
    reference : run the per-actor :func:`ik_kernel_reference` instead (tests, benchmarks).
    """
    table = getattr(terrain, "table", terrain)
    n = pose.local_rot.shape[0]
    b = rig.parents.shape[0]
    f = rig.n_feet
    r = rig.chains.shape[0] - f
    expect = {
        "local_rot": (pose.local_rot, (n, b, 4)), "root_pos": (pose.root_pos, (n, 3)),
        "world_pos": (pose.world_pos, (n, 3)), "world_yaw": (pose.world_yaw, (n,)),
        "contact": (inputs.contact, (n, f)), "plant_weight": (inputs.plant_weight, (n,)),
        "look_target": (inputs.look_target, (n, 3)), "look_weight": (inputs.look_weight, (n,)),
        "reach_target": (inputs.reach_target, (n, r, 3)), "reach_pole": (inputs.reach_pole, (n, r, 3)),
        "reach_weight": (inputs.reach_weight, (n, r)),
        "locked": (state.locked, (n, f)), "lock": (state.lock, (n, f, 3)), "alpha": (state.alpha, (n, f)),
        "pivot": (state.pivot, (n, f)), "drop": (state.drop, (n,)), "lift": (state.lift, (n, f)),
        "prev": (state.prev, (n, f, 3)),
    }
    for name, (arr, shape) in expect.items():
        if arr.shape != shape:
            raise LociValueError(f"Expected `{name}` to have shape {shape}, got {arr.shape}.")
    if not (math.isfinite(dt) and dt >= 0.0):
        raise LociValueError(f"Expected a finite dt >= 0, got {dt!r}.")
    kernel = ik_kernel_reference if reference else ik_kernel
    kernel(rig, table, pose, inputs, state, float(dt))


# the frame kernel: the blocked one (the package imports this module first, so fast finds the
# helpers above defined when it imports them)
from loci_ecs.ik.fast import ik_kernel  # noqa: E402
