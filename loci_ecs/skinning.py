"""Linear blend skinning on the CPU: bone-matrix palettes and skinned vertices for N actors.

This is the reference the GPU path is checked against and the packer that feeds it. A *palette*
is one 4x4 matrix per bone per actor, ``model(bone) @ inverse_bind(bone)``: it carries a bind-pose
(mesh-space) vertex to where the posed bone puts it. A vertex is then

    v' = sum_k weights[k] * palette[joints[k]] @ [v, 1]

with 4 or 8 influences (glTF JOINTS_0/WEIGHTS_0 and JOINTS_1/WEIGHTS_1). Normals use the upper
3x3 of the same blend, renormalised (exact for rotations and uniform scales).

Both kernels are numba ``@njit(cache=True)``, write into caller-owned ``out`` buffers and loop
over actors inside the kernel. :func:`pack_palette` gives the GPU layout: for each actor, for
each bone, the top three rows of the matrix (12 float32, row-major; the last row is 0 0 0 1),
i.e. an (n_actors, n_bones, 3, 4) float32 array read as ``n_actors * n_bones * 3`` vec4 texels.
:func:`bone_palette` writes that layout straight from float32 world poses (the per-frame path of
the renderer: no float64 copies, nothing allocated).
"""

from __future__ import annotations

from loci_ecs.errors import LociTypeError, LociValueError
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["SkinMesh", "skin_mesh", "bone_matrices", "skin_vertices", "pack_palette", "bone_palette"]


class SkinMesh(NamedTuple):
    """The per-vertex skinning tables of one mesh.

    positions : ndarray, shape (n_vertices, 3), float32 — bind-pose (mesh-space) positions
    normals : ndarray, shape (n_vertices, 3), float32 — bind-pose normals (zeros when absent)
    joints : ndarray, shape (n_vertices, n_influences), int32 — bone indices (4 or 8 influences)
    weights : ndarray, shape (n_vertices, n_influences), float32 — each row sums to 1
    """

    positions: np.ndarray
    normals: np.ndarray
    joints: np.ndarray
    weights: np.ndarray


def skin_mesh(positions, joints=None, weights=None, normals=None, n_bones: int | None = None) -> SkinMesh:
    """Validate and pack skinning tables (weights renormalised to sum 1; all-zero rows go to bone 0).

    positions (V, 3); joints, weights (V, K) with K in {4, 8}; normals (V, 3) or None.
    Anything with ``.positions/.joints/.weights/.normals`` (a GltfMesh) can be passed as ``positions``.
    """
    if hasattr(positions, "positions"):
        m = positions
        positions, joints, weights, normals = m.positions, m.joints, m.weights, m.normals
    p = np.ascontiguousarray(positions, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise LociValueError(f"Expected `positions` to have shape (n_vertices, 3), got {p.shape}.")
    v = p.shape[0]
    j = np.ascontiguousarray(joints, dtype=np.int32)
    w = np.array(weights, dtype=np.float32)
    if j.ndim != 2 or j.shape[0] != v or j.shape[1] not in (4, 8) or w.shape != j.shape:
        raise LociValueError(f"Expected `joints` and `weights` of shape ({v}, 4 or 8), got {j.shape} and {w.shape}.")
    if j.size and (j.min() < 0 or (n_bones is not None and j.max() >= n_bones)):
        raise LociValueError(f"Expected joint indices in 0..{(n_bones or 0) - 1}, got {j.min()}..{j.max()}.")
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise LociValueError("Expected finite, non-negative weights.")
    s = w.sum(axis=1, keepdims=True)
    empty = s[:, 0] <= 0
    w = np.where(s > 0, w / np.where(s > 0, s, 1), 0).astype(np.float32)
    w[empty, 0] = 1.0
    j = j.copy()
    j[empty, 0] = 0
    if normals is None:
        nrm = np.zeros((v, 3), dtype=np.float32)
    else:
        nrm = np.ascontiguousarray(normals, dtype=np.float32)
        if nrm.shape != (v, 3):
            raise LociValueError(f"Expected `normals` to have shape ({v}, 3), got {nrm.shape}.")
    return SkinMesh(p, nrm, j, w)


@njit(cache=True)
def _bone_matrices(rot, pos, scale, ibm, out):
    a_n, b_n = rot.shape[0], rot.shape[1]
    m = np.empty((4, 4))
    for a in range(a_n):
        for b in range(b_n):
            x, y, z, w = rot[a, b, 0], rot[a, b, 1], rot[a, b, 2], rot[a, b, 3]
            s = scale[a, b]
            m[0, 0] = (1 - 2 * (y * y + z * z)) * s
            m[0, 1] = 2 * (x * y - z * w) * s
            m[0, 2] = 2 * (x * z + y * w) * s
            m[1, 0] = 2 * (x * y + z * w) * s
            m[1, 1] = (1 - 2 * (x * x + z * z)) * s
            m[1, 2] = 2 * (y * z - x * w) * s
            m[2, 0] = 2 * (x * z - y * w) * s
            m[2, 1] = 2 * (y * z + x * w) * s
            m[2, 2] = (1 - 2 * (x * x + y * y)) * s
            m[0, 3] = pos[a, b, 0]
            m[1, 3] = pos[a, b, 1]
            m[2, 3] = pos[a, b, 2]
            for r in range(3):
                for c in range(4):
                    acc = m[r, 0] * ibm[b, 0, c] + m[r, 1] * ibm[b, 1, c] + m[r, 2] * ibm[b, 2, c]
                    acc += m[r, 3] * ibm[b, 3, c]
                    out[a, b, r, c] = acc
            out[a, b, 3, 0] = 0.0
            out[a, b, 3, 1] = 0.0
            out[a, b, 3, 2] = 0.0
            out[a, b, 3, 3] = 1.0
    return out


def bone_matrices(model_rotations: np.ndarray, model_positions: np.ndarray, inverse_bind: np.ndarray,
                  out: np.ndarray | None = None, model_scales: np.ndarray | None = None) -> np.ndarray:
    """Skinning palette ``model(bone) @ inverse_bind(bone)`` for every actor and bone.

    model_rotations : ndarray, shape (n_actors, n_bones, 4) — model-space unit quaternions (x, y, z, w)
    model_positions : ndarray, shape (n_actors, n_bones, 3) — model-space joint positions
    inverse_bind : ndarray, shape (n_bones, 4, 4) — row-major inverse bind matrices
    model_scales : ndarray, shape (n_actors, n_bones), or None — accumulated uniform scale (None: 1)
    out : ndarray, shape (n_actors, n_bones, 4, 4), float32 or float64 — written and returned
    """
    rot = np.asarray(model_rotations, dtype=np.float64)
    pos = np.asarray(model_positions, dtype=np.float64)
    if rot.ndim != 3 or rot.shape[2] != 4:
        raise LociValueError(f"Expected `model_rotations` to have shape (n_actors, n_bones, 4), got {rot.shape}.")
    a, b = rot.shape[:2]
    if pos.shape != (a, b, 3):
        raise LociValueError(f"Expected `model_positions` to have shape ({a}, {b}, 3), got {pos.shape}.")
    ibm = np.ascontiguousarray(inverse_bind, dtype=np.float64)
    if ibm.shape != (b, 4, 4):
        raise LociValueError(f"Expected `inverse_bind` to have shape ({b}, 4, 4), got {ibm.shape}.")
    scale = np.ones((a, b)) if model_scales is None else np.asarray(model_scales, dtype=np.float64)
    if scale.shape != (a, b):
        raise LociValueError(f"Expected `model_scales` to have shape ({a}, {b}), got {scale.shape}.")
    if out is None:
        out = np.empty((a, b, 4, 4), dtype=np.float32)
    elif out.shape != (a, b, 4, 4):
        raise LociValueError(f"Expected `out` to have shape ({a}, {b}, 4, 4), got {out.shape}.")
    return _bone_matrices(rot, pos, scale, ibm, out)


@njit(cache=True)
def _skin(palette, positions, normals, joints, weights, out_pos, out_nrm, do_normals):
    a_n = palette.shape[0]
    v_n, k_n = joints.shape
    for a in range(a_n):
        for v in range(v_n):
            px, py, pz = positions[v, 0], positions[v, 1], positions[v, 2]
            nx, ny, nz = normals[v, 0], normals[v, 1], normals[v, 2]
            ox = oy = oz = 0.0
            mx = my = mz = 0.0
            for k in range(k_n):
                w = weights[v, k]
                if w == 0.0:
                    continue
                j = joints[v, k]
                ox += w * (palette[a, j, 0, 0] * px + palette[a, j, 0, 1] * py
                           + palette[a, j, 0, 2] * pz + palette[a, j, 0, 3])
                oy += w * (palette[a, j, 1, 0] * px + palette[a, j, 1, 1] * py
                           + palette[a, j, 1, 2] * pz + palette[a, j, 1, 3])
                oz += w * (palette[a, j, 2, 0] * px + palette[a, j, 2, 1] * py
                           + palette[a, j, 2, 2] * pz + palette[a, j, 2, 3])
                if do_normals:
                    mx += w * (palette[a, j, 0, 0] * nx + palette[a, j, 0, 1] * ny + palette[a, j, 0, 2] * nz)
                    my += w * (palette[a, j, 1, 0] * nx + palette[a, j, 1, 1] * ny + palette[a, j, 1, 2] * nz)
                    mz += w * (palette[a, j, 2, 0] * nx + palette[a, j, 2, 1] * ny + palette[a, j, 2, 2] * nz)
            out_pos[a, v, 0] = ox
            out_pos[a, v, 1] = oy
            out_pos[a, v, 2] = oz
            if do_normals:
                n = np.sqrt(mx * mx + my * my + mz * mz)
                if n > 0.0:
                    n = 1.0 / n
                out_nrm[a, v, 0] = mx * n
                out_nrm[a, v, 1] = my * n
                out_nrm[a, v, 2] = mz * n
    return out_pos


def skin_vertices(palette: np.ndarray, mesh: SkinMesh, out: np.ndarray | None = None,
                  out_normals: np.ndarray | None = None) -> np.ndarray:
    """Skinned positions (and normals when ``out_normals`` is given) for every actor.

    palette : ndarray, shape (n_actors, n_bones, 4, 4) — from :func:`bone_matrices`
    mesh : SkinMesh — from :func:`skin_mesh`
    out : ndarray, shape (n_actors, n_vertices, 3) — written and returned
    out_normals : ndarray, shape (n_actors, n_vertices, 3), or None
    """
    if not isinstance(mesh, SkinMesh):
        raise LociTypeError(f"Expected a SkinMesh (see skin_mesh), got {type(mesh).__name__}.")
    pal = np.asarray(palette)
    if pal.ndim != 4 or pal.shape[2:] != (4, 4):
        raise LociValueError(f"Expected `palette` to have shape (n_actors, n_bones, 4, 4), got {pal.shape}.")
    if mesh.joints.size and mesh.joints.max() >= pal.shape[1]:
        raise LociValueError(f"The mesh uses bone {mesh.joints.max()} but the palette has {pal.shape[1]} bones.")
    a, v = pal.shape[0], mesh.positions.shape[0]
    if out is None:
        out = np.empty((a, v, 3), dtype=pal.dtype)
    elif out.shape != (a, v, 3):
        raise LociValueError(f"Expected `out` to have shape ({a}, {v}, 3), got {out.shape}.")
    do_n = out_normals is not None
    if do_n and out_normals.shape != (a, v, 3):
        raise LociValueError(f"Expected `out_normals` to have shape ({a}, {v}, 3), got {out_normals.shape}.")
    nrm_out = out_normals if do_n else np.empty((1, 1, 3), dtype=out.dtype)
    _skin(pal, mesh.positions, mesh.normals, mesh.joints, mesh.weights, out, nrm_out, do_n)
    return out


def pack_palette(palette: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """GPU layout: top three rows of each matrix, shape (n_actors, n_bones, 3, 4), float32, C order.

    Upload as one buffer of ``n_actors * n_bones * 3`` vec4s; actor ``a``, bone ``b`` is at vec4
    ``(a * n_bones + b) * 3``, rows 0..2 (the implicit fourth row is 0 0 0 1).
    """
    pal = np.asarray(palette)
    if pal.ndim != 4 or pal.shape[2:] != (4, 4):
        raise LociValueError(f"Expected `palette` to have shape (n_actors, n_bones, 4, 4), got {pal.shape}.")
    if out is None:
        out = np.empty(pal.shape[:2] + (3, 4), dtype=np.float32)
    elif out.shape != pal.shape[:2] + (3, 4):
        raise LociValueError(f"Expected `out` to have shape {pal.shape[:2] + (3, 4)}, got {out.shape}.")
    out[...] = pal[:, :, :3, :]
    return out


@njit(cache=True)
def _bone_palette(rot, pos, scale, ibm, out):
    a_n, b_n = rot.shape[0], rot.shape[1]
    for a in range(a_n):
        for b in range(b_n):
            x, y, z, w = rot[a, b, 0], rot[a, b, 1], rot[a, b, 2], rot[a, b, 3]
            s = scale[b]
            m00 = (1 - 2 * (y * y + z * z)) * s
            m01 = 2 * (x * y - z * w) * s
            m02 = 2 * (x * z + y * w) * s
            m10 = 2 * (x * y + z * w) * s
            m11 = (1 - 2 * (x * x + z * z)) * s
            m12 = 2 * (y * z - x * w) * s
            m20 = 2 * (x * z - y * w) * s
            m21 = 2 * (y * z + x * w) * s
            m22 = (1 - 2 * (x * x + y * y)) * s
            px, py, pz = pos[a, b, 0], pos[a, b, 1], pos[a, b, 2]
            for c in range(4):
                i0, i1, i2, i3 = ibm[b, 0, c], ibm[b, 1, c], ibm[b, 2, c], ibm[b, 3, c]
                out[a, b, 0, c] = m00 * i0 + m01 * i1 + m02 * i2 + px * i3
                out[a, b, 1, c] = m10 * i0 + m11 * i1 + m12 * i2 + py * i3
                out[a, b, 2, c] = m20 * i0 + m21 * i1 + m22 * i2 + pz * i3
    return out


def bone_palette(model_rotations: np.ndarray, model_positions: np.ndarray, inverse_bind: np.ndarray,
                 out: np.ndarray, bone_scales: np.ndarray | None = None) -> np.ndarray:
    """The GPU palette (top three rows of ``model(bone) @ inverse_bind(bone)``), written into ``out``.

    model_rotations : ndarray, shape (n_actors, n_bones, 4), float32 — world unit quaternions (x, y, z, w)
    model_positions : ndarray, shape (n_actors, n_bones, 3), float32 — world joint positions
    inverse_bind : ndarray, shape (n_bones, 4, 4) — row-major inverse bind matrices
    out : ndarray, shape (n_actors, n_bones, 3, 4), float32 — written and returned
    bone_scales : ndarray, shape (n_bones,), or None — accumulated uniform scale per bone (None: 1)

    Same numbers as ``pack_palette(bone_matrices(...))``, without its float64 copies.
    """
    a, b = model_rotations.shape[:2]
    if model_rotations.shape != (a, b, 4) or model_positions.shape != (a, b, 3):
        raise ValueError(f"Expected rotations (n, B, 4) and positions (n, B, 3), got {model_rotations.shape} "
                         f"and {model_positions.shape}.")
    if inverse_bind.shape != (b, 4, 4):
        raise ValueError(f"Expected `inverse_bind` to have shape ({b}, 4, 4), got {inverse_bind.shape}.")
    if out.shape != (a, b, 3, 4):
        raise ValueError(f"Expected `out` to have shape ({a}, {b}, 3, 4), got {out.shape}.")
    scale = np.ones(b) if bone_scales is None else np.asarray(bone_scales, dtype=np.float64)
    if scale.shape != (b,):
        raise ValueError(f"Expected `bone_scales` to have shape ({b},), got {scale.shape}.")
    return _bone_palette(model_rotations, model_positions, scale, inverse_bind, out)
