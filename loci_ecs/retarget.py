"""Retargeting: play a motion of one skeleton on another (different names, proportions, rest pose).

Joints are paired through *canonical* joints (``hips``, ``spine``, ``chest``, ``neck``, ``head``,
and per side ``l_``/``r_`` + ``shoulder``, ``upper_arm``, ``forearm``, ``hand``, ``thigh``,
``shin``, ``foot``, ``toe``) using built-in name tables (:data:`CONVENTIONS`: the procedural
humanoid, Mixamo with or without its ``mixamorig:`` prefix, ACCAD, CMU, and the Cesium rigs of the
glTF sample humanoids CesiumMan / RiggedFigure), plus an optional user mapping of source bone
names to target bone names that adds to or overrides them.

Method (world-space delta transfer with rest alignment). For each mapped pair (s, t):

    W_t(f) = C(f) * W_s(f) * inv(W_s0) * A * W_t0

where ``W`` are model-space rotations (``0``: rest), ``A`` rotates the target's rest bone direction
onto the source's (joint -> its mapped canonical child; the hips align a full frame from the
up and left-right directions), and ``C(f)`` is the small swing that makes the target bone point
exactly where the source joint -> mapped child segment points (it differs from identity only
where unmapped source joints sit in between, e.g. ACCAD's ``ToSpine``). Unmapped target joints
keep their rest local rotation. Root motion: both characters stand on y = 0; the target hips go
to the source hips' position times the leg-length ratio (target / source), with the height
measured above each character's standing ankle height; :meth:`Retargeter.clip` then shifts the
whole clip vertically so the target's planted ankles sit at its rest ankle height.

The batched entry :meth:`Retargeter.rotations` takes (n, n_source_bones, 4) local rotations,
where n is frames or actors, and loops only over the target's depth levels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from loci_ecs.errors import LociLookupError, LociValueError
from loci_ecs.fk import local_to_model
from loci_ecs.math import quat_conjugate, quat_from_matrix, quat_multiply, quat_normalize, quat_rotate
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = ["CANONICAL", "CONVENTIONS", "joint_map", "detect_convention", "Retargeter", "rotation_between"]

_SIDES = {"l": "Left", "r": "Right"}
_LIMBS = ("shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe")
CANONICAL: tuple[str, ...] = ("hips", "spine", "chest", "neck", "head") + tuple(
    f"{s}_{j}" for s in _SIDES for j in _LIMBS)
"""Canonical joint names, parents before children."""

# canonical -> child candidates for the bone direction (first one present with length > 0)
_CHILDREN = {"hips": ("spine", "chest", "neck"), "spine": ("chest", "neck"), "chest": ("neck", "head"),
             "neck": ("head",)}
for _s in _SIDES:
    _CHILDREN.update({f"{_s}_shoulder": (f"{_s}_upper_arm",), f"{_s}_upper_arm": (f"{_s}_forearm",),
                      f"{_s}_forearm": (f"{_s}_hand",), f"{_s}_thigh": (f"{_s}_shin",),
                      f"{_s}_shin": (f"{_s}_foot",), f"{_s}_foot": (f"{_s}_toe",)})


def _sided(table: dict[str, tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    """Expand ``{side}`` / ``{S}`` placeholders into l_/r_ entries."""
    out = {}
    for k, names in table.items():
        if k.startswith("*_"):
            for s, side in _SIDES.items():
                out[f"{s}_{k[2:]}"] = tuple(n.format(side=side, S=side[0], s=side[0].lower()) for n in names)
        else:
            out[k] = names
    return out


_MIXAMO_LIMBS = {"*_shoulder": ("{side}Shoulder",), "*_upper_arm": ("{side}Arm",), "*_forearm": ("{side}ForeArm",),
                 "*_hand": ("{side}Hand",), "*_thigh": ("{side}UpLeg",), "*_shin": ("{side}Leg",),
                 "*_foot": ("{side}Foot",)}
CONVENTIONS: dict[str, dict[str, tuple[str, ...]]] = {
    # loci_ecs.procedural.humanoid (Mixamo names without the prefix, 3 spine joints)
    "procedural": _sided({"hips": ("Hips",), "spine": ("Spine",), "chest": ("Spine2",), "neck": ("Neck",),
                          "head": ("Head",), **_MIXAMO_LIMBS, "*_toe": ("{side}Toe",)}),
    "mixamo": _sided({"hips": ("Hips",), "spine": ("Spine",), "chest": ("Spine2",), "neck": ("Neck",),
                      "head": ("Head",), **_MIXAMO_LIMBS, "*_toe": ("{side}ToeBase",)}),
    # ACCAD / MoBu style: Hips, ToSpine, Spine, Spine1, Neck, Head
    "accad": _sided({"hips": ("Hips",), "spine": ("Spine",), "chest": ("Spine1",), "neck": ("Neck",),
                     "head": ("Head",), **_MIXAMO_LIMBS, "*_toe": ("{side}ToeBase",)}),
    # CMU: Hips, LowerBack, Spine, Spine1, Neck, Neck1, Head, LHipJoint ...
    "cmu": _sided({"hips": ("Hips",), "spine": ("Spine",), "chest": ("Spine1",), "neck": ("Neck", "Neck1"),
                   "head": ("Head",), **_MIXAMO_LIMBS, "*_toe": ("{side}ToeBase",)}),
    # CesiumMan / RiggedFigure (COLLADA2GLTF exports; CesiumMan adds "Skeleton_" and odd arm suffixes)
    "cesium": _sided({"hips": ("torso_joint_1",), "spine": ("torso_joint_2",), "chest": ("torso_joint_3",),
                      "neck": ("neck_joint_1",), "head": ("neck_joint_2",),
                      "l_upper_arm": ("arm_joint_L_1", "arm_joint_L__4_"), "l_forearm": ("arm_joint_L_2", "arm_joint_L__3_"),
                      "l_hand": ("arm_joint_L_3", "arm_joint_L__2_"), "r_upper_arm": ("arm_joint_R_1", "arm_joint_R"),
                      "r_forearm": ("arm_joint_R_2", "arm_joint_R__2_"), "r_hand": ("arm_joint_R_3", "arm_joint_R__3_"),
                      "*_thigh": ("leg_joint_{S}_1",), "*_shin": ("leg_joint_{S}_2",), "*_foot": ("leg_joint_{S}_3",),
                      "*_toe": ("leg_joint_{S}_5",)}),
}
"""Built-in name tables: convention -> canonical joint -> accepted bone names (first match wins)."""


def _normalise(name: str) -> str:
    name = name.rsplit(":", 1)[-1]  # "mixamorig:Hips" -> "Hips"
    return name[len("Skeleton_"):] if name.startswith("Skeleton_") else name


def _match(skeleton: Skeleton, table: Mapping[str, tuple[str, ...]]) -> dict[str, int]:
    names = {}
    for i, n in enumerate(skeleton.names):
        names.setdefault(n, i)
        names.setdefault(_normalise(n), i)
    out = {}
    for canon, alts in table.items():
        for a in alts:
            if a in names:
                out[canon] = names[a]
                break
    return out


def detect_convention(skeleton: Skeleton) -> str:
    """The built-in table that names most of the skeleton's joints (ties: the first in CONVENTIONS)."""
    scores = {k: len(_match(skeleton, t)) for k, t in CONVENTIONS.items()}
    best = max(scores, key=lambda k: scores[k])
    if scores[best] < 6 or "hips" not in _match(skeleton, CONVENTIONS[best]):
        raise LociLookupError(f"No built-in naming convention fits {skeleton!r} (best {best!r} with {scores[best]} "
                          f"joints); pass a user mapping.")
    return best


def joint_map(skeleton: Skeleton, convention: str | None = None) -> dict[str, int]:
    """Canonical joint -> bone index for the skeleton, by a named or detected convention."""
    conv = convention or detect_convention(skeleton)
    if conv not in CONVENTIONS:
        raise LociLookupError(f"Unknown convention {conv!r}; known: {sorted(CONVENTIONS)}.")
    return _match(skeleton, CONVENTIONS[conv])


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc quaternions (..., 4) turning directions u (..., 3) onto v (..., 3)."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-300)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)
    c = np.cross(u, v)
    d = np.sum(u * v, axis=-1, keepdims=True)
    q = np.concatenate([c, 1.0 + d], axis=-1)
    # antiparallel: turn 180 degrees about any axis perpendicular to u
    anti = (1.0 + d[..., 0]) < 1e-12
    if np.any(anti):
        alt = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
        axis = np.cross(u, alt)
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        q = np.where(anti[..., None], np.concatenate([axis, np.zeros(d.shape)], axis=-1), q)
    return quat_normalize(q)


def _frame(up: np.ndarray, side: np.ndarray) -> np.ndarray:
    y = up / np.linalg.norm(up)
    x = side - y * np.dot(side, y)
    x /= np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)], axis=1)  # columns


@dataclass(frozen=True)
class _Pair:
    source: int
    target: int
    source_child: int  # -1: no direction
    target_child: int


class Retargeter:
    """A source -> target retargeting plan, built once, applied to any number of poses.

    source, target : Skeleton
    mapping : dict of source bone name -> target bone name, or None — added to (and overriding)
        the pairs found through the built-in conventions
    source_convention, target_convention : str or None — force a table (None: detect; a skeleton
        no table fits is only usable with a full ``mapping``)
    align_rest : bool — apply the rest-pose alignment ``A`` (False is only useful as a control)
    """

    def __init__(self, source: Skeleton, target: Skeleton, mapping: Mapping[str, str] | None = None,
                 source_convention: str | None = None, target_convention: str | None = None,
                 align_rest: bool = True):
        self.source = source
        self.target = target
        try:
            s_map = joint_map(source, source_convention)
            t_map = joint_map(target, target_convention)
        except LookupError:
            if not mapping:
                raise
            s_map, t_map = {}, {}
        canon_pairs = {c: (s_map[c], t_map[c]) for c in CANONICAL if c in s_map and c in t_map}
        by_target: dict[int, tuple[int, str | None]] = {t: (s, c) for c, (s, t) in canon_pairs.items()}
        for s_name, t_name in (mapping or {}).items():
            by_target = {t: v for t, v in by_target.items() if v[0] != source.index(s_name)}
            by_target[target.index(t_name)] = (source.index(s_name), None)
        if not by_target:
            raise LociLookupError("No joints could be paired between the two skeletons.")
        _, ps0 = local_to_model(source, source.bind_rotations)
        ws0, _ = local_to_model(source, source.bind_rotations)
        wt0, pt0 = local_to_model(target, target.bind_rotations)
        size = max(float(np.ptp(ps0, axis=0).max()), 1e-12)
        size_t = max(float(np.ptp(pt0, axis=0).max()), 1e-12)
        pairs: list[_Pair] = []
        for t, (s, canon) in sorted(by_target.items()):
            sc = tc = -1
            # the nearest paired canonical child; skipping a paired one would let it bend the
            # segment, so a zero-length nearest child (CMU's Spine1 -> Neck) means no direction
            child = next((c for c in _CHILDREN.get(canon or "", ()) if c in canon_pairs), None)
            if child is not None:
                cs, ct = canon_pairs[child]
                if np.linalg.norm(ps0[cs] - ps0[s]) > 1e-4 * size and np.linalg.norm(pt0[ct] - pt0[t]) > 1e-4 * size_t:
                    sc, tc = cs, ct
            pairs.append(_Pair(s, t, sc, tc))
        self.pairs = tuple(pairs)
        self.canonical = {c: st for c, st in canon_pairs.items()}
        # Rest alignment A per pair (target rest direction -> source rest direction).
        n = len(pairs)
        align = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        hips = canon_pairs.get("hips")
        have_side = all(k in canon_pairs for k in ("l_thigh", "r_thigh"))
        for k, p in enumerate(pairs):
            if not align_rest:
                continue
            if hips is not None and p.target == hips[1] and p.source_child >= 0 and have_side:
                (ls, lt), (rs, rt) = canon_pairs["l_thigh"], canon_pairs["r_thigh"]
                fs = _frame(ps0[p.source_child] - ps0[p.source], ps0[ls] - ps0[rs])
                ft = _frame(pt0[p.target_child] - pt0[p.target], pt0[lt] - pt0[rt])
                align[k] = quat_from_matrix(fs @ ft.T)
            elif p.source_child >= 0:
                align[k] = rotation_between(pt0[p.target_child] - pt0[p.target], ps0[p.source_child] - ps0[p.source])
        # Joints without a direction take the alignment of their nearest paired target ancestor.
        idx_of = {p.target: k for k, p in enumerate(pairs)}
        for k, p in enumerate(pairs):
            if p.source_child < 0 and align_rest:
                a = int(target.parents[p.target])
                while a >= 0 and a not in idx_of:
                    a = int(target.parents[a])
                if a >= 0:
                    align[k] = align[idx_of[a]]
        self._src = np.array([p.source for p in pairs], dtype=np.int64)
        self._tgt = np.array([p.target for p in pairs], dtype=np.int64)
        self._src_child = np.array([p.source_child for p in pairs], dtype=np.int64)
        self._has_dir = self._src_child >= 0
        # P = inv(W_s0) * A * W_t0, so W_t(f) = C(f) * W_s(f) * P
        self._pre = quat_multiply(quat_conjugate(ws0[self._src]), quat_multiply(align, wt0[self._tgt]))
        self._rest_dir = np.where(self._has_dir[:, None], ps0[np.maximum(self._src_child, 0)] - ps0[self._src], 0.0)
        self._rest_dir_local = quat_rotate(quat_conjugate(ws0[self._src]), self._rest_dir)
        mapped = np.zeros(target.n_bones, dtype=bool)
        mapped[self._tgt] = True
        self._mapped = mapped
        self._slot = np.full(target.n_bones, -1, dtype=np.int64)
        self._slot[self._tgt] = np.arange(n)
        self.leg_ratio = self._leg_length(pt0, canon_pairs, 1) / self._leg_length(ps0, canon_pairs, 0)
        self._tgt_hips = hips[1] if hips else 0
        feet = [canon_pairs[f"{s}_foot"] for s in _SIDES if f"{s}_foot" in canon_pairs]
        self._src_ankle_rest = float(np.mean([ps0[f[0], 1] for f in feet])) if feet else float(ps0[:, 1].min())
        self._tgt_ankle_rest = float(np.mean([pt0[f[1], 1] for f in feet])) if feet else float(pt0[:, 1].min())

    @staticmethod
    def _leg_length(pos: np.ndarray, pairs: dict, side: int) -> float:
        legs = []
        for s in _SIDES:
            chain = [f"{s}_thigh", f"{s}_shin", f"{s}_foot"]
            if all(c in pairs for c in chain):
                j = [pairs[c][side] for c in chain]
                legs.append(np.linalg.norm(pos[j[1]] - pos[j[0]]) + np.linalg.norm(pos[j[2]] - pos[j[1]]))
        if legs:
            return float(np.mean(legs))
        return float(max(np.ptp(pos[:, 1]), 1e-12)) * 0.5

    @property
    def mapped_target_bones(self) -> np.ndarray:
        """Target bone indices that follow the source, shape (n_pairs,)."""
        return self._tgt.copy()

    def target_world_rotations(self, source_world_rotations: np.ndarray, source_world_positions: np.ndarray) -> np.ndarray:
        """Model-space rotations of the paired target bones, shape (n, n_pairs, 4)."""
        ws = source_world_rotations[:, self._src]
        w = quat_multiply(ws, self._pre)
        if np.any(self._has_dir):
            # the swing C(f): from where the source joint's own rotation points the rest segment to
            # where the segment (through any unmapped source joints) really points
            now = source_world_positions[:, np.maximum(self._src_child, 0)] - source_world_positions[:, self._src]
            carried = quat_rotate(ws, self._rest_dir_local)
            c = rotation_between(carried, now)
            c[:, ~self._has_dir] = [0.0, 0.0, 0.0, 1.0]
            w = quat_multiply(c, w)
        return w

    def rotations(self, local_rotations: np.ndarray, translations: np.ndarray | None = None) -> np.ndarray:
        """Retarget local rotations, batched: (n, n_source_bones, 4) -> (n, n_target_bones, 4).

        n is frames or actors. ``translations`` (n, n_source_bones, 3) are per-bone source
        translation tracks (None: the source's rest offsets).
        """
        rot = np.asarray(local_rotations, dtype=np.float64)
        if rot.ndim != 3 or rot.shape[1:] != (self.source.n_bones, 4):
            raise LociValueError(f"Expected `local_rotations` to have shape (n, {self.source.n_bones}, 4), got {rot.shape}.")
        ws, ps = local_to_model(self.source, rot, translations, np.zeros((rot.shape[0], 3)))
        wt_pairs = self.target_world_rotations(ws, ps)
        tg = self.target
        n = rot.shape[0]
        world = np.empty((n, tg.n_bones, 4))
        local = np.empty((n, tg.n_bones, 4))
        rest = tg.bind_rotations
        for li, level in enumerate(tg.levels):
            m = self._mapped[level]
            lv_m, lv_u = level[m], level[~m]
            if li == 0:
                world[:, lv_u] = rest[lv_u]
                world[:, lv_m] = wt_pairs[:, self._slot[lv_m]]
                local[:, level] = world[:, level]
                continue
            par_u = tg.parents[lv_u]
            world[:, lv_u] = quat_multiply(world[:, par_u], rest[lv_u])
            world[:, lv_m] = wt_pairs[:, self._slot[lv_m]]
            local[:, level] = quat_multiply(quat_conjugate(world[:, tg.parents[level]]), world[:, level])
        return quat_normalize(local)

    def root_positions(self, target_local_rotations: np.ndarray, source_hips_positions: np.ndarray,
                       source_ankle_height: float | None = None) -> np.ndarray:
        """Target root positions (n, 3) that put the target hips where the scaled source hips are.

        Both characters stand on the plane y = 0. Horizontally the target hips are at the source
        hips' x, z times the leg ratio; vertically the height of the hips above the *standing
        ankle height* scales by the leg ratio, so planted feet land at the target's own rest ankle
        height (feet differ: ACCAD's ankle sits 2.4 cm up, CesiumMan's 8.6 cm).

        target_local_rotations : (n, n_target_bones, 4) — from :meth:`rotations`
        source_hips_positions : (n, 3) — model-space source hips positions
        source_ankle_height : float or None — source ankle height when standing (None: its rest pose's;
            :meth:`clip` measures it from the motion, as a capture's rest pose may float)
        """
        s = np.asarray(source_hips_positions, dtype=np.float64)
        s_ankle = self._src_ankle_rest if source_ankle_height is None else float(source_ankle_height)
        want = self.leg_ratio * s
        want[:, 1] = self._tgt_ankle_rest + self.leg_ratio * (s[:, 1] - s_ankle)
        rest_root = np.broadcast_to(self.target.rest_offsets[0], want.shape)
        _, pos = local_to_model(self.target, target_local_rotations, None, rest_root)
        return rest_root + (want - pos[:, self._tgt_hips])

    def standing_ankle_height(self, source_world_positions: np.ndarray) -> float | None:
        """The source's ankle height when planted: the 5th percentile over frames of the lower ankle.

        source_world_positions : (n_frames, n_source_bones, 3); None when the feet are not paired.
        """
        feet = [self.canonical[f"{s}_foot"][0] for s in _SIDES if f"{s}_foot" in self.canonical]
        if not feet:
            return None
        return float(np.percentile(source_world_positions[:, feet, 1].min(axis=1), 5))

    def clip(self, clip: SampledClip) -> SampledClip:
        """Retarget a whole SampledClip of the source onto the target (target rest offsets, no translation tracks)."""
        if clip.n_bones != self.source.n_bones:
            raise LociValueError(f"Expected a clip of {self.source.n_bones} bones, got {clip.n_bones}.")
        rot = self.rotations(clip.rotations, clip.translations)
        _, ps = local_to_model(self.source, clip.rotations, clip.translations, clip.root_positions)
        hips = self.canonical["hips"][0] if "hips" in self.canonical else 0
        root = self.root_positions(rot, ps[:, hips], self.standing_ankle_height(ps))
        # Proportions differ (hip width, thigh vs shin), so the scaled hips height leaves the planted
        # target feet a little off the ground: one constant vertical shift puts them back on it.
        feet = [self.canonical[f"{s}_foot"][1] for s in _SIDES if f"{s}_foot" in self.canonical]
        if feet:
            _, pt = local_to_model(self.target, rot, None, root)
            planted = float(np.percentile(pt[:, feet, 1].min(axis=1), 5))
            root[:, 1] += self._tgt_ankle_rest - planted
        return SampledClip(clip.frame_time, rot, root, None, name=clip.name, markers=list(clip.markers))
