"""Forward kinematics: local joint transforms -> model-space joint transforms.

Batched over any leading axes (actors, frames, ...) and done one depth level at a time, so the
Python loop is over depth (about 10), never over bones or actors. The numba kernel used by the
frame loop lives in :mod:`loci_ecs.kernels`; this is the general numpy entry point.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
from typing import Any

import numpy as np

from loci_ecs.math import quat_multiply, quat_rotate
from loci_ecs.skeleton import Skeleton

__all__ = ["local_to_model", "forward_kinematics"]


def local_to_model(
    skeleton: Skeleton,
    local_rotations: np.ndarray,
    local_translations: np.ndarray | None = None,
    root_positions: np.ndarray | None = None,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Model-space rotations and positions of every joint.

    local_rotations : ndarray, shape (..., n_bones, 4)
        Local rotations (x, y, z, w); index 0 is the root's model rotation.
    local_translations : ndarray, shape (..., n_bones, 3), or None
        Per-bone translations from the parent joint (None: ``skeleton.rest_offsets``). Row 0 is used
        for the root unless ``root_positions`` is given.
    root_positions : ndarray, shape (..., 3), or None
        Model-space root joint positions (None: row 0 of the translations).
    out : (model_rotations (..., n_bones, 4), model_positions (..., n_bones, 3)), optional
        Caller-owned buffers, written in place and returned.
    """
    n = skeleton.n_bones
    rot = np.asarray(local_rotations)
    if rot.shape[-2:] != (n, 4):
        raise LociValueError(f"Expected `local_rotations` to have shape (..., {n}, 4), got {rot.shape}.")
    lead = rot.shape[:-2]
    if local_translations is None:
        trans = np.broadcast_to(skeleton.rest_offsets, lead + (n, 3))
    else:
        trans = np.asarray(local_translations)
        if trans.shape[-2:] != (n, 3):
            raise LociValueError(f"Expected `local_translations` to have shape (..., {n}, 3), got {trans.shape}.")
        trans = np.broadcast_to(trans, lead + (n, 3))
    dtype = np.result_type(rot.dtype, np.float32)
    if out is None:
        model_rot = np.empty(lead + (n, 4), dtype=dtype)
        model_pos = np.empty(lead + (n, 3), dtype=dtype)
    else:
        model_rot, model_pos = out
        if model_rot.shape != lead + (n, 4) or model_pos.shape != lead + (n, 3):
            raise LociValueError(
                f"Expected `out` shapes {lead + (n, 4)} and {lead + (n, 3)}, got {model_rot.shape} and {model_pos.shape}."
            )
    model_rot[..., 0, :] = rot[..., 0, :]
    if root_positions is None:
        model_pos[..., 0, :] = trans[..., 0, :]
    else:
        rp = np.asarray(root_positions)
        if rp.shape[-1:] != (3,):
            raise LociValueError(f"Expected `root_positions` to have shape (..., 3), got {rp.shape}.")
        model_pos[..., 0, :] = rp
    parents = skeleton.parents
    for level in skeleton.levels[1:]:
        par = parents[level]
        prot = model_rot[..., par, :]
        model_rot[..., level, :] = quat_multiply(prot, rot[..., level, :])
        model_pos[..., level, :] = model_pos[..., par, :] + quat_rotate(prot, trans[..., level, :])
    return model_rot, model_pos


def forward_kinematics(mocap: Any, frames: np.ndarray | slice | None = None) -> np.ndarray:
    """World joint positions of a loaded ``Mocap`` (skeleton + sampled clip).

    frames : index array, slice or None (all frames)
    Returns ndarray, shape (n_selected_frames, n_bones, 3), float64.
    """
    clip = mocap.clip
    sel = slice(None) if frames is None else frames
    rot = clip.rotations[sel]
    trans = None if clip.translations is None else clip.translations[sel]
    _, pos = local_to_model(mocap.skeleton, rot, trans, clip.root_positions[sel])
    return pos
