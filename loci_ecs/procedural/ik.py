"""Analytic two-bone IK for straight-hanging limbs (the procedural legs), batched over frames.

Content generation, not a per-frame hot path: it runs once per cycle over all frames at once.
Convention: in the rest pose both bones point along the parent's -Y axis (as
:func:`~loci_ecs.procedural.humanoid.humanoid` builds its legs) and the joint between them
(the knee) bends about the upper bone's local +X axis, towards the pole side.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import numpy as np

from loci_ecs.math import quat_from_axis_angle, quat_from_matrix

__all__ = ["two_bone_ik"]

_X = np.array([1.0, 0.0, 0.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def two_bone_ik(
    root: np.ndarray,
    target: np.ndarray,
    pole: np.ndarray,
    upper_length: float,
    lower_length: float,
    max_reach: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotations that put the end of a two-bone chain on ``target``, bending towards ``pole``.

    root : ndarray, shape (3,) or (n_frames, 3)
        The chain's first joint (the hip), in the parent bone's frame.
    target : ndarray, shape (n_frames, 3)
        Where the chain's end joint (the ankle) should be, in the parent bone's frame.
    pole : ndarray, shape (n_frames, 3)
        Direction the middle joint (the knee) should point to; need not be unit or orthogonal.
    upper_length, lower_length : float
        Rest lengths of the two bones (both rest along -Y).
    max_reach : float or None
        Targets further than this are pulled in to it (default: 0.9999 of the full length).

    Returns (upper_rotation (n_frames, 4), lower_rotation (n_frames, 4), reached (n_frames,) bool):
    the upper bone's local rotation in the parent frame, the lower bone's in the upper frame, and
    whether the target was within reach (unreached targets are approached along the same line).
    """
    target = np.asarray(target, dtype=np.float64)
    if target.ndim != 2 or target.shape[1] != 3:
        raise LociValueError(f"Expected `target` to have shape (n_frames, 3), got {target.shape}.")
    n = target.shape[0]
    pole = np.broadcast_to(np.asarray(pole, dtype=np.float64), (n, 3))
    root = np.broadcast_to(np.asarray(root, dtype=np.float64), (n, 3))
    l1, l2 = float(upper_length), float(lower_length)
    if not (l1 > 0.0 and l2 > 0.0):
        raise LociValueError(f"Expected positive bone lengths, got {upper_length!r} and {lower_length!r}.")
    reach = (l1 + l2) * 0.9999 if max_reach is None else float(max_reach)
    d = target - root
    dist = np.linalg.norm(d, axis=-1)
    reached = dist <= reach + 1e-12
    dist_c = np.clip(dist, abs(l1 - l2) + 1e-9, reach)
    d_hat = d / np.maximum(dist, 1e-12)[:, None]
    bend = pole - np.sum(pole * d_hat, axis=-1, keepdims=True) * d_hat
    bend = _unit(bend)
    cos_a = np.clip((l1 * l1 + dist_c * dist_c - l2 * l2) / (2.0 * l1 * dist_c), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    knee = root + l1 * (cos_a[:, None] * d_hat + sin_a[:, None] * bend)
    end = root + dist_c[:, None] * d_hat
    # Upper bone frame: local -Y along the thigh, local +Z towards the pole (in the bend plane).
    col_y = -(knee - root) / l1
    col_z = _unit(pole - np.sum(pole * col_y, axis=-1, keepdims=True) * col_y)
    col_x = np.cross(col_y, col_z)
    upper = quat_from_matrix(np.stack([col_x, col_y, col_z], axis=-1))
    # Lower bone: a hinge about the upper bone's local X; in the upper frame the shin is
    # (0, -cos b, -sin b), so b > 0 folds it backwards (away from the pole).
    m = np.stack([col_x, col_y, col_z], axis=-1)
    v = np.einsum("fji,fj->fi", m, (end - knee) / l2)
    angle = np.arctan2(-v[:, 2], -v[:, 1])
    lower = quat_from_axis_angle(_X, angle)
    return upper, lower, reached
