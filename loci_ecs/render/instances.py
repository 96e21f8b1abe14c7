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

__all__ = ["FLOATS_PER_INSTANCE", "BoneGeometry", "build_bone_geometry", "write_instances"]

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
