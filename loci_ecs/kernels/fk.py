"""Batched local-to-model with the actor's world transform, for the renderer.

Bones are processed in index order; ``parents[i] < i`` (depth-first skeletons) guarantees every
parent is finished first. Each actor's world transform is a yaw about +Y followed by a
translation (``world = T(world_pos) * R_y(world_yaw) * model``), applied at the root.

Translated bones (6-channel joints): :func:`local_to_model_translated_kernel` takes the actors'
local translations of the bones that have a translation track (``trans_slot[b] >= 0``) instead of
their rest offsets. It is a separate kernel so 3-channel skeletons keep the plain loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# fast-math without nnan/ninf: the NaN/zero guards below must stay real
_FAST = {"contract", "afn", "arcp", "reassoc", "nsz"}
PARALLEL_CHUNKS = 64  # row chunks of the *_parallel kernels (a constant keeps them cacheable)

__all__ = ["local_to_model_kernel", "local_to_model_kernel_parallel", "local_to_model_translated_kernel",
           "local_to_model_translated_kernel_parallel"]


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _root(a, local_rot, root_pos, world_pos, world_yaw, out_model_rot, out_model_pos):
    """Row ``a``'s root joint: yaw (0, sy, 0, cy) * local_rot[0] at world_pos + R_y(yaw) root_pos."""
    two = np.float32(2.0)  # float32 throughout: a float64 literal would promote every joint's maths
    h = 0.5 * np.float64(world_yaw[a])
    sy = np.float32(np.sin(h))
    cy = np.float32(np.cos(h))
    lx = local_rot[a, 0, 0]
    ly = local_rot[a, 0, 1]
    lz = local_rot[a, 0, 2]
    lw = local_rot[a, 0, 3]
    out_model_rot[a, 0, 0] = cy * lx + sy * lz
    out_model_rot[a, 0, 1] = cy * ly + sy * lw
    out_model_rot[a, 0, 2] = cy * lz - sy * lx
    out_model_rot[a, 0, 3] = cy * lw - sy * ly
    c = cy * cy - sy * sy
    s = two * sy * cy
    px = root_pos[a, 0]
    pz = root_pos[a, 2]
    out_model_pos[a, 0, 0] = world_pos[a, 0] + c * px + s * pz
    out_model_pos[a, 0, 1] = world_pos[a, 1] + root_pos[a, 1]
    out_model_pos[a, 0, 2] = world_pos[a, 2] - s * px + c * pz


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _joint(a, b, p, vx, vy, vz, local_rot, out_model_rot, out_model_pos):
    """Row ``a``'s joint ``b`` from its parent ``p`` and its local translation ``(vx, vy, vz)``."""
    two = np.float32(2.0)
    qx = out_model_rot[a, p, 0]
    qy = out_model_rot[a, p, 1]
    qz = out_model_rot[a, p, 2]
    qw = out_model_rot[a, p, 3]
    bx = local_rot[a, b, 0]
    by = local_rot[a, b, 1]
    bz = local_rot[a, b, 2]
    bw = local_rot[a, b, 3]
    out_model_rot[a, b, 0] = qw * bx + qx * bw + qy * bz - qz * by
    out_model_rot[a, b, 1] = qw * by - qx * bz + qy * bw + qz * bx
    out_model_rot[a, b, 2] = qw * bz + qx * by - qy * bx + qz * bw
    out_model_rot[a, b, 3] = qw * bw - qx * bx - qy * by - qz * bz
    # v + 2w (u x v) + 2 u x (u x v)
    tx = two * (qy * vz - qz * vy)
    ty = two * (qz * vx - qx * vz)
    tz = two * (qx * vy - qy * vx)
    out_model_pos[a, b, 0] = out_model_pos[a, p, 0] + vx + qw * tx + (qy * tz - qz * ty)
    out_model_pos[a, b, 1] = out_model_pos[a, p, 1] + vy + qw * ty + (qz * tx - qx * tz)
    out_model_pos[a, b, 2] = out_model_pos[a, p, 2] + vz + qw * tz + (qx * ty - qy * tx)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _l2m_rows(lo, hi, parents, rest_offsets, local_rot, root_pos, world_pos, world_yaw, out_model_rot, out_model_pos):
    """Rows [lo, hi) of :func:`local_to_model_kernel`, two actors side by side: each joint waits on
    its parent's result, and a second actor's independent chain fills the wait (2.42 -> 1.99 ms at
    10,000 x 31 joints, the same values; four side by side measured no better)."""
    nb = local_rot.shape[1]
    a = lo
    while a + 1 < hi:
        _root(a, local_rot, root_pos, world_pos, world_yaw, out_model_rot, out_model_pos)
        _root(a + 1, local_rot, root_pos, world_pos, world_yaw, out_model_rot, out_model_pos)
        for b in range(1, nb):
            p = parents[b]
            vx, vy, vz = rest_offsets[b, 0], rest_offsets[b, 1], rest_offsets[b, 2]
            _joint(a, b, p, vx, vy, vz, local_rot, out_model_rot, out_model_pos)
            _joint(a + 1, b, p, vx, vy, vz, local_rot, out_model_rot, out_model_pos)
        a += 2
    if a < hi:
        _root(a, local_rot, root_pos, world_pos, world_yaw, out_model_rot, out_model_pos)
        for b in range(1, nb):
            _joint(a, b, parents[b], rest_offsets[b, 0], rest_offsets[b, 1], rest_offsets[b, 2], local_rot,
                   out_model_rot, out_model_pos)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _l2m_translated_rows(lo, hi, parents, rest_offsets, trans_slot, local_trans, local_rot, root_pos, world_pos,
                         world_yaw, out_model_rot, out_model_pos):
    """Rows [lo, hi) of :func:`local_to_model_translated_kernel` (two actors side by side, as
    :func:`_l2m_rows`)."""
    nb = local_rot.shape[1]
    a = lo
    while a < hi:
        two = a + 1 < hi
        _root(a, local_rot, root_pos, world_pos, world_yaw, out_model_rot, out_model_pos)
        if two:
            _root(a + 1, local_rot, root_pos, world_pos, world_yaw, out_model_rot, out_model_pos)
        for b in range(1, nb):
            j = trans_slot[b]
            p = parents[b]
            if j >= 0:
                _joint(a, b, p, local_trans[a, j, 0], local_trans[a, j, 1], local_trans[a, j, 2], local_rot,
                       out_model_rot, out_model_pos)
                if two:
                    _joint(a + 1, b, p, local_trans[a + 1, j, 0], local_trans[a + 1, j, 1], local_trans[a + 1, j, 2],
                           local_rot, out_model_rot, out_model_pos)
            else:
                _joint(a, b, p, rest_offsets[b, 0], rest_offsets[b, 1], rest_offsets[b, 2], local_rot,
                       out_model_rot, out_model_pos)
                if two:
                    _joint(a + 1, b, p, rest_offsets[b, 0], rest_offsets[b, 1], rest_offsets[b, 2], local_rot,
                           out_model_rot, out_model_pos)
        a += 2


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def local_to_model_kernel(parents, rest_offsets, local_rot, root_pos, world_pos, world_yaw,
                          out_model_rot, out_model_pos):
    """World-space joint rotations and positions of n actors.

    parents : (B,) int32, parents[0] = -1, parents[i] < i
    rest_offsets : (B, 3) f32 — joint offsets from the parent, in the parent's frame
    local_rot : (n, B, 4) f32 — local rotations (x, y, z, w); bone 0 is the root's model rotation
    root_pos : (n, 3) f32 — model-space root joint position (in place: height only with root motion)
    world_pos : (n, 3) f32 — actor translation; world_yaw : (n,) f32 — actor heading (radians about +Y,
        +Z turns towards +X)
    out_model_rot : (n, B, 4) f32, out_model_pos : (n, B, 3) f32 — written and returned (rotations).
    """
    _l2m_rows(0, local_rot.shape[0], parents, rest_offsets, local_rot, root_pos, world_pos, world_yaw,
              out_model_rot, out_model_pos)
    return out_model_rot


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def local_to_model_kernel_parallel(parents, rest_offsets, local_rot, root_pos, world_pos, world_yaw,
                                   out_model_rot, out_model_pos):
    """:func:`local_to_model_kernel` with rows split into ``PARALLEL_CHUNKS`` chunks shared out over
    numba's threads (same result)."""
    n = local_rot.shape[0]
    chunks = min(PARALLEL_CHUNKS, max(n, 1))
    for c in prange(chunks):
        _l2m_rows(c * n // chunks, (c + 1) * n // chunks, parents, rest_offsets, local_rot, root_pos, world_pos,
                  world_yaw, out_model_rot, out_model_pos)
    return out_model_rot


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def local_to_model_translated_kernel(parents, rest_offsets, trans_slot, local_trans, local_rot, root_pos, world_pos,
                                     world_yaw, out_model_rot, out_model_pos):
    """:func:`local_to_model_kernel` where bones with ``trans_slot[b] >= 0`` use ``local_trans[:, trans_slot[b]]``.

    trans_slot : (B,) int32 — slot of each bone in ``local_trans``, -1: its rest offset
    local_trans : (n, T, 3) f32 — local translations of the translated bones, in the parent's frame
    (other arguments as :func:`local_to_model_kernel`).
    """
    _l2m_translated_rows(0, local_rot.shape[0], parents, rest_offsets, trans_slot, local_trans, local_rot, root_pos,
                         world_pos, world_yaw, out_model_rot, out_model_pos)
    return out_model_rot


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def local_to_model_translated_kernel_parallel(parents, rest_offsets, trans_slot, local_trans, local_rot, root_pos,
                                              world_pos, world_yaw, out_model_rot, out_model_pos):
    """:func:`local_to_model_translated_kernel` over numba's threads (same result)."""
    n = local_rot.shape[0]
    chunks = min(PARALLEL_CHUNKS, max(n, 1))
    for c in prange(chunks):
        _l2m_translated_rows(c * n // chunks, (c + 1) * n // chunks, parents, rest_offsets, trans_slot, local_trans,
                             local_rot, root_pos, world_pos, world_yaw, out_model_rot, out_model_pos)
    return out_model_rot
