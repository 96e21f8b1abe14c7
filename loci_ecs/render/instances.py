"""Per-skeleton bone geometry and the per-frame instance-transform kernel.

Each drawn bone ``b`` (``b > 0`` with a non-zero rest offset) is a spheroid rigid in its PARENT
joint's frame, between joint ``parent[b]`` and the rest-length end point
``parent_pos + parent_rot * rest_offset[b]``. Its local 3x4 matrix (built once per skeleton,
no per-frame square roots) maps the unit sphere onto that spheroid:

- centre ``rest_offset[b] / 2``;
- semi-axis ``L / 2`` along ``rest_offset[b]`` (``L`` its length), so the tips touch both joints;
- semi-axes ``thickness * L / 2`` across (``thickness = 0.3``: the bone is 0.3 of its length wide).

Animated bones (``stretch``: bones whose local translation is animated, i.e. a clip library's
``translated_bones``) are not rigid: each frame their spheroid is rebuilt between the two joints'
actual world positions (same thickness ratio; the spheroid is symmetric about its axis, so any
perpendicular basis draws the same shape). Only those bones pay the per-frame square roots; a
3-channel skeleton has none.

Optional joint spheres are instances too (radius ``joint_radius`` per joint), so bones and joints
of every actor of every skeleton share ONE instance buffer and one draw call.

Instance record (16 float32, the GPU layout): three rows ``[A | c]`` of the world 3x4 matrix
``x = A @ u + c`` mapping unit-sphere points ``u`` to world space, then ``(r, g, b, 1)``.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from loci_ecs.skeleton import Skeleton

__all__ = ["FLOATS_PER_INSTANCE", "BoneGeometry", "build_bone_geometry", "write_instances", "SkinnedSelection",
           "frustum_planes", "select_skinned"]

FLOATS_PER_INSTANCE = 16
JOINT_DARKEN = 0.55  # joint spheres are drawn darker than the bones so the two read apart


@dataclass(frozen=True)
class BoneGeometry:
    """Drawable geometry of one skeleton, precomputed once.

    bones : ndarray, shape (K,), int32 — the drawn bones (child joint index)
    bone_parents : ndarray, shape (K,), int32 — the joint each drawn bone is rigid in
    local : ndarray, shape (K, 3, 4), float32 — unit sphere -> spheroid in the parent frame
    joints : ndarray, shape (J,), int32 — joints that get a sphere (empty when disabled)
    joint_radius : ndarray, shape (J,), float32
    extent : float — largest rest-pose distance of a joint from the root (scene scale)
    stretch : ndarray, shape (S,), int32 — rows of ``bones`` drawn at their animated length
    thickness : float — full width of a bone as a fraction of its length
    """

    bones: np.ndarray
    bone_parents: np.ndarray
    local: np.ndarray
    joints: np.ndarray
    joint_radius: np.ndarray
    extent: float
    stretch: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    thickness: float = 0.3

    @property
    def per_actor(self) -> int:
        """Instances written per actor (bones + joint spheres)."""
        return int(self.bones.size + self.joints.size)


def build_bone_geometry(skeleton: Skeleton, thickness: float = 0.3, joints: bool = False,
                        joint_scale: float = 0.7, stretch=(), hide=()) -> BoneGeometry:
    """Precompute the spheroid of every bone of ``skeleton`` (see the module docstring).

    thickness : full width of a bone as a fraction of its length.
    joints : also draw a sphere at every joint, of radius ``joint_scale * thickness * median_length / 2``.
    stretch : bone indices whose length is animated (drawn between their joints' actual positions,
        even when their rest offset is zero).
    hide : bone indices not drawn (e.g. the link from a static top joint down to the motion root,
        which would span the distance the figure has travelled).
    """
    if not (thickness > 0.0):
        raise LociValueError(f"Expected thickness > 0, got {thickness}.")
    offsets = np.asarray(skeleton.rest_offsets, dtype=np.float64)
    lengths = np.linalg.norm(offsets, axis=1)
    lengths[0] = 0.0
    scale = float(lengths.max()) if lengths.size else 0.0
    animated = np.zeros(skeleton.n_bones, dtype=bool)
    st = np.asarray(stretch, dtype=np.int64).reshape(-1)
    if st.size and (st.min() < 1 or st.max() >= skeleton.n_bones):
        raise LociValueError(f"Expected `stretch` bones in [1, {skeleton.n_bones}), got {st.tolist()[:8]}.")
    animated[st] = True
    drawn = np.nonzero((lengths > max(scale, 1e-12) * 1e-6) | animated)[0]
    drawn = drawn[drawn > 0]
    drawn = drawn[~np.isin(drawn, np.asarray(hide, dtype=np.int64).reshape(-1))].astype(np.int32)
    stretch_rows = np.nonzero(animated[drawn])[0].astype(np.int32)
    # zero-rest animated bones get a placeholder rigid frame (rebuilt every frame anyway)
    geo_len = np.where(lengths > 0.0, lengths, 1.0)
    geo_off = np.where(lengths[:, None] > 0.0, offsets, np.array([0.0, 1.0, 0.0]))
    local = np.zeros((drawn.size, 3, 4), dtype=np.float64)
    if drawn.size:
        o = geo_off[drawn]
        L = geo_len[drawn]
        e1 = o / L[:, None]
        # A stable perpendicular: cross with the world axis least aligned with the bone.
        helper = np.eye(3)[np.argmin(np.abs(e1), axis=1)]
        e2 = np.cross(e1, helper)
        e2 /= np.linalg.norm(e2, axis=1)[:, None]
        e3 = np.cross(e1, e2)
        local[:, :, 0] = e1 * (L / 2.0)[:, None]
        local[:, :, 1] = e2 * (thickness * L / 2.0)[:, None]
        local[:, :, 2] = e3 * (thickness * L / 2.0)[:, None]
        local[:, :, 3] = o / 2.0
    # Joint positions in the rest pose (ignoring bind rotations) give the scene scale.
    rest = np.zeros_like(offsets)
    for i in range(1, skeleton.n_bones):  # build time only, once per skeleton
        rest[i] = rest[skeleton.parents[i]] + offsets[i]
    extent = float(np.linalg.norm(rest - rest[0], axis=1).max()) if skeleton.n_bones else 0.0
    if joints:
        med = float(np.median(lengths[drawn])) if drawn.size else max(extent, 1.0) * 0.1
        jidx = np.arange(skeleton.n_bones, dtype=np.int32)
        jrad = np.full(jidx.size, joint_scale * thickness * med / 2.0, dtype=np.float32)
    else:
        jidx = np.zeros(0, dtype=np.int32)
        jrad = np.zeros(0, dtype=np.float32)
    return BoneGeometry(drawn, skeleton.parents[drawn].astype(np.int32), local.astype(np.float32),
                        jidx, jrad, extent, stretch_rows, float(thickness))


@njit(cache=True)
def _stretch_kernel(pos, bones, bone_parents, stretch, thickness, per, out):
    """Rebuild the rows of animated bones between their joints' world positions (see module docstring)."""
    n = pos.shape[0]
    half_t = 0.5 * thickness
    for a in range(n):
        for s in range(stretch.shape[0]):
            k = stretch[s]
            c = bones[k]
            p = bone_parents[k]
            dx = pos[a, c, 0] - pos[a, p, 0]
            dy = pos[a, c, 1] - pos[a, p, 1]
            dz = pos[a, c, 2] - pos[a, p, 2]
            L = np.sqrt(dx * dx + dy * dy + dz * dz)
            row = a * per + k
            if L <= 1e-30:
                for j in range(3):
                    out[row, j] = 0.0
                    out[row, 4 + j] = 0.0
                    out[row, 8 + j] = 0.0
            else:
                ex = dx / L
                ey = dy / L
                ez = dz / L
                # perpendicular: cross with the world axis least aligned with the bone
                ax = abs(ex)
                ay = abs(ey)
                az = abs(ez)
                if ax <= ay and ax <= az:
                    hx, hy, hz = 1.0, 0.0, 0.0
                elif ay <= az:
                    hx, hy, hz = 0.0, 1.0, 0.0
                else:
                    hx, hy, hz = 0.0, 0.0, 1.0
                fx = ey * hz - ez * hy
                fy = ez * hx - ex * hz
                fz = ex * hy - ey * hx
                fn = np.sqrt(fx * fx + fy * fy + fz * fz)
                fx /= fn
                fy /= fn
                fz /= fn
                gx = ey * fz - ez * fy
                gy = ez * fx - ex * fz
                gz = ex * fy - ey * fx
                h = 0.5 * L
                w = half_t * L
                out[row, 0] = ex * h
                out[row, 4] = ey * h
                out[row, 8] = ez * h
                out[row, 1] = fx * w
                out[row, 5] = fy * w
                out[row, 9] = fz * w
                out[row, 2] = gx * w
                out[row, 6] = gy * w
                out[row, 10] = gz * w
            out[row, 3] = pos[a, p, 0] + 0.5 * dx
            out[row, 7] = pos[a, p, 1] + 0.5 * dy
            out[row, 11] = pos[a, p, 2] + 0.5 * dz


@njit(cache=True)
def _instances_kernel(rot, pos, tints, bone_parents, local, joints, joint_radius, darken, out):
    n = rot.shape[0]
    K = bone_parents.shape[0]
    J = joints.shape[0]
    per = K + J
    for a in range(n):
        base = a * per
        tr = tints[a, 0]
        tg = tints[a, 1]
        tb = tints[a, 2]
        for k in range(K):
            p = bone_parents[k]
            x = rot[a, p, 0]
            y = rot[a, p, 1]
            z = rot[a, p, 2]
            w = rot[a, p, 3]
            # Rotation matrix of a unit quaternion (x, y, z, w); no normalisation (inputs are unit).
            r00 = 1.0 - 2.0 * (y * y + z * z)
            r01 = 2.0 * (x * y - z * w)
            r02 = 2.0 * (x * z + y * w)
            r10 = 2.0 * (x * y + z * w)
            r11 = 1.0 - 2.0 * (x * x + z * z)
            r12 = 2.0 * (y * z - x * w)
            r20 = 2.0 * (x * z - y * w)
            r21 = 2.0 * (y * z + x * w)
            r22 = 1.0 - 2.0 * (x * x + y * y)
            row = base + k
            for j in range(4):
                l0 = local[k, 0, j]
                l1 = local[k, 1, j]
                l2 = local[k, 2, j]
                out[row, j] = r00 * l0 + r01 * l1 + r02 * l2
                out[row, 4 + j] = r10 * l0 + r11 * l1 + r12 * l2
                out[row, 8 + j] = r20 * l0 + r21 * l1 + r22 * l2
            out[row, 3] += pos[a, p, 0]
            out[row, 7] += pos[a, p, 1]
            out[row, 11] += pos[a, p, 2]
            out[row, 12] = tr
            out[row, 13] = tg
            out[row, 14] = tb
            out[row, 15] = 1.0
        for jj in range(J):
            j = joints[jj]
            r = joint_radius[jj]
            row = base + K + jj
            for c in range(12):
                out[row, c] = 0.0
            out[row, 0] = r
            out[row, 5] = r
            out[row, 10] = r
            out[row, 3] = pos[a, j, 0]
            out[row, 7] = pos[a, j, 1]
            out[row, 11] = pos[a, j, 2]
            out[row, 12] = tr * darken
            out[row, 13] = tg * darken
            out[row, 14] = tb * darken
            out[row, 15] = 1.0
    return out


def write_instances(geometry: BoneGeometry, rotations: np.ndarray, positions: np.ndarray, tints: np.ndarray,
                    out: np.ndarray) -> np.ndarray:
    """World instance matrices of every bone (and joint sphere) of ``n`` actors, in one kernel call.

    rotations : ndarray, shape (n, B, 4), float32 — world joint rotations (x, y, z, w), unit
    positions : ndarray, shape (n, B, 3), float32 — world joint positions
    tints : ndarray, shape (n, 3), float32 — per-actor colour in [0, 1]
    out : ndarray, shape (n * geometry.per_actor, 16), float32, C-contiguous — written and returned;
        actor ``a``'s records are rows ``[a * per_actor, (a + 1) * per_actor)``, bones first.
    """
    rotations = np.asarray(rotations)
    positions = np.asarray(positions)
    tints = np.asarray(tints)
    if rotations.ndim != 3 or rotations.shape[2] != 4:
        raise LociValueError(f"Expected `rotations` to have shape (n, B, 4), got {rotations.shape}.")
    n, B = rotations.shape[:2]
    if positions.shape != (n, B, 3):
        raise LociValueError(f"Expected `positions` to have shape ({n}, {B}, 3), got {positions.shape}.")
    if tints.shape != (n, 3):
        raise LociValueError(f"Expected `tints` to have shape ({n}, 3), got {tints.shape}.")
    need_b = int(max(geometry.bones.max(initial=0), geometry.joints.max(initial=0))) + 1
    if B < need_b:
        raise LociValueError(f"Expected at least {need_b} bones per actor for this skeleton, got {B}.")
    rows = n * geometry.per_actor
    if out.shape != (rows, FLOATS_PER_INSTANCE) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise LociValueError(f"Expected `out` to be C-contiguous float32 of shape ({rows}, {FLOATS_PER_INSTANCE}), "
                         f"got {out.dtype} {out.shape}.")
    if n == 0:
        return out
    _instances_kernel(rotations.astype(np.float32, copy=False), positions.astype(np.float32, copy=False),
                      tints.astype(np.float32, copy=False), geometry.bone_parents, geometry.local,
                      geometry.joints, geometry.joint_radius, np.float32(JOINT_DARKEN), out)
    if geometry.stretch.size:
        _stretch_kernel(positions.astype(np.float32, copy=False), geometry.bones, geometry.bone_parents,
                        geometry.stretch, np.float32(geometry.thickness), geometry.per_actor, out)
    return out


# ---------------------------------------------------------------------------------------------
# Skinned crowds: which actors each instanced draw covers (frustum culling + level of detail)


@njit(cache=True, error_model="numpy")
def _select_skinned_kernel(palettes, bones, bind_joints, reach, errors, n_levels, planes, depth_rows,
                           pass_on, focal, near, tolerance, lod_on, cull_on, level_of, counts):
    n = palettes.shape[0]
    n_parts = errors.shape[0]
    for a in range(n):
        # world joints of the bones the skin uses: palette @ bind joint (mesh space)
        lo0 = lo1 = lo2 = np.inf
        hi0 = hi1 = hi2 = -np.inf
        for i in range(bones.shape[0]):
            b = bones[i]
            x, y, z = bind_joints[i, 0], bind_joints[i, 1], bind_joints[i, 2]
            w0 = palettes[a, b, 0, 0] * x + palettes[a, b, 0, 1] * y + palettes[a, b, 0, 2] * z + palettes[a, b, 0, 3]
            w1 = palettes[a, b, 1, 0] * x + palettes[a, b, 1, 1] * y + palettes[a, b, 1, 2] * z + palettes[a, b, 1, 3]
            w2 = palettes[a, b, 2, 0] * x + palettes[a, b, 2, 1] * y + palettes[a, b, 2, 2] * z + palettes[a, b, 2, 3]
            lo0 = min(lo0, w0)
            lo1 = min(lo1, w1)
            lo2 = min(lo2, w2)
            hi0 = max(hi0, w0)
            hi1 = max(hi1, w1)
            hi2 = max(hi2, w2)
        c0, c1, c2 = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2)
        radius = 0.5 * np.sqrt((hi0 - lo0) ** 2 + (hi1 - lo1) ** 2 + (hi2 - lo2) ** 2) + reach
        b = bones[0]
        scale = np.sqrt(palettes[a, b, 0, 0] ** 2 + palettes[a, b, 0, 1] ** 2 + palettes[a, b, 0, 2] ** 2)
        for s in range(2):
            if not pass_on[s]:
                for p in range(n_parts):
                    level_of[s, p, a] = -1
                continue
            visible = True
            if cull_on:
                for k in range(6):
                    d = planes[s, k, 0] * c0 + planes[s, k, 1] * c1 + planes[s, k, 2] * c2 + planes[s, k, 3]
                    if d < -radius:
                        visible = False
                        break
            if not visible:
                for p in range(n_parts):
                    level_of[s, p, a] = -1
                continue
            depth = -(depth_rows[s, 0] * c0 + depth_rows[s, 1] * c1 + depth_rows[s, 2] * c2 + depth_rows[s, 3]) - radius
            px_per_unit = focal / max(depth, near)
            for p in range(n_parts):
                level = 0
                if lod_on:
                    for l in range(1, n_levels[p]):
                        if errors[p, l] * scale * px_per_unit <= tolerance[s]:
                            level = l
                        else:
                            break
                level_of[s, p, a] = level
                counts[s, p, level] += 1


@njit(cache=True, error_model="numpy")
def _scatter_ids_kernel(level_of, starts, fill, out):
    """Actor ids grouped by (pass, part, level): ``out[starts[s, p, l] + i]`` = i-th actor at that level."""
    S, P, n = level_of.shape
    for s in range(S):
        for p in range(P):
            for a in range(n):
                l = level_of[s, p, a]
                if l >= 0:
                    out[starts[s, p, l] + fill[s, p, l]] = a
                    fill[s, p, l] += 1


class SkinnedSelection:
    """Caller-owned buffers of :func:`select_skinned`, grown (doubling) when the actor count grows:
    a steady frame allocates nothing. After a call, ``ids[starts[s, p, l]:starts[s, p, l] +
    counts[s, p, l]]`` are the actors (rows of the batch) drawn in pass ``s`` (0 main, 1 mirrored),
    part ``p``, level ``l``."""

    def __init__(self) -> None:
        self.level_of = np.zeros((2, 0, 0), dtype=np.int8)
        self.counts = np.zeros((2, 0, 0), dtype=np.int32)
        self.starts = np.zeros((2, 0, 0), dtype=np.int64)
        self.fill = np.zeros((2, 0, 0), dtype=np.int32)
        self.ids = np.zeros(0, dtype=np.int32)

    def reserve(self, n: int, n_parts: int, n_levels: int) -> None:
        if self.level_of.shape[1] != n_parts or self.level_of.shape[2] < n:
            cap = max(n, 2 * self.level_of.shape[2]) if self.level_of.shape[1] == n_parts else n
            self.level_of = np.zeros((2, n_parts, cap), dtype=np.int8)
            self.ids = np.zeros(2 * n_parts * cap, dtype=np.int32)
        if self.counts.shape[1:] != (n_parts, n_levels):
            self.counts = np.zeros((2, n_parts, n_levels), dtype=np.int32)
            self.starts = np.zeros((2, n_parts, n_levels), dtype=np.int64)
            self.fill = np.zeros((2, n_parts, n_levels), dtype=np.int32)


def frustum_planes(view_projection: np.ndarray) -> np.ndarray:
    """The 6 planes (a, b, c, d), unit normals pointing inwards, of clip matrix ``view_projection``
    (4, 4): a world point x is inside when ``a x + b y + c z + d >= 0`` for all six. Shape (6, 4)."""
    m = np.asarray(view_projection, dtype=np.float64)
    planes = np.stack([m[3] + m[0], m[3] - m[0], m[3] + m[1], m[3] - m[1], m[3] + m[2], m[3] - m[2]])
    return planes / np.linalg.norm(planes[:, :3], axis=1, keepdims=True)


def select_skinned(palettes: np.ndarray, tables, planes: np.ndarray, depth_rows: np.ndarray, passes,
                   focal: float, near: float, tolerance, lod: bool, cull: bool, out: SkinnedSelection) -> int:
    """Frustum-cull the actors of one skinned batch and give each the level of detail of each part
    it is drawn at, in both passes, in one kernel call; returns the instances to draw in all.

    palettes : ndarray, shape (n, B, 3, 4), float32 — the batch's GPU palettes
    tables : the character's culling tables (attributes ``bones`` (K,) int32, ``bind_joints``
        (K, 3) float64 mesh-space bind positions of those joints, ``reach`` world distance no skin
        vertex is farther than from the box of those joints, ``errors`` (P, L) float64 level errors
        in mesh units (inf past a part's last level), ``n_levels`` (P,) int64)
    planes : ndarray, shape (2, 6, 4) — frustum planes (world) of the main and the mirrored pass
    depth_rows : ndarray, shape (2, 4) — world point -> minus its view depth, per pass
    passes : two bools — which passes draw
    focal : pixels per unit of lateral size at depth 1 (``proj[1, 1] * height / 2``)
    near : the nearest depth used for the size (the near plane)
    tolerance : two floats — largest screen error (px) of a level, per pass
    lod : False: every part at level 0; cull : False: every actor drawn
    out : SkinnedSelection — written
    """
    n = palettes.shape[0]
    n_parts, n_levels = tables.errors.shape
    out.reserve(n, n_parts, n_levels)
    out.counts[:] = 0
    level_of = out.level_of[:, :, :n]
    _select_skinned_kernel(palettes, tables.bones, tables.bind_joints, float(tables.reach), tables.errors,
                           tables.n_levels, np.ascontiguousarray(planes, dtype=np.float64),
                           np.ascontiguousarray(depth_rows, dtype=np.float64), np.asarray(passes, dtype=np.bool_),
                           float(focal), float(near), np.asarray(tolerance, dtype=np.float64), bool(lod), bool(cull),
                           level_of, out.counts)
    flat = out.counts.reshape(-1)
    np.cumsum(flat, out=out.starts.reshape(-1))
    out.starts.reshape(-1)[:] -= flat
    out.fill[:] = 0
    _scatter_ids_kernel(level_of, out.starts, out.fill, out.ids)
    return int(flat.sum())
