"""Planted feet between frames: the run-time lerp must not sink a foot under its recorded height.

The sampling kernel nlerps joint rotations between neighbouring frames. For a planted foot the
hips move while the foot stays, so the foot's height is a non-linear function of the joint
angles and the lerped pose can put it *under* both frames' recorded heights (a procedural run
at 30 fps dips 3.5 mm at 1.7 m, ACCAD's C03 run 6.5 mm).

Measure (:func:`interpolation_dip`): for every frame interval whose two ends have a foot joint
near its lowest height in the clip (within ``CONTACT_HEIGHT`` of the skeleton size), the
deepest that joint goes under the lower of the two recorded heights along the nlerped path
(``sub`` samples per interval), in the clip's units.

Fix (:func:`upsample_for_contacts`), at packing time so the kernel is untouched: resample the
clip at 2x, 3x or 4x its rate along the C1 quaternion cubic through the frames (the cubic path,
which for a planted foot stays close to the recorded heights) until the dip of the new frames
is under ``tolerance`` (default ``DIP_TOLERANCE`` of the skeleton size). The cost is memory
(the clip's frames times the factor), never run time.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from loci_ecs.errors import LociValueError
from loci_ecs.fk import local_to_model
from loci_ecs.math import quat_normalize
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = ["CONTACT_HEIGHT", "DIP_TOLERANCE", "DipReport", "interpolation_dip", "upsample_for_contacts"]

CONTACT_HEIGHT = 0.012  # of the skeleton size: a joint this close to its lowest height is planted
DIP_TOLERANCE = 0.0003  # of the skeleton size (0.5 mm at 1.7 m)


@dataclass(frozen=True)
class DipReport:
    """Deepest planted-foot dip along the packed path, before and after (clip units), and the factor used."""

    before: float
    after: float
    factor: int = 1


def _foot_joints(skeleton: Skeleton) -> np.ndarray:
    from loci_ecs.contacts import find_feet

    return np.array([j for f in find_feet(skeleton) for j in f.joints], dtype=np.int64)


def interpolation_dip(skeleton: Skeleton, rotations: np.ndarray, root_positions: np.ndarray, sub: int = 8) -> float:
    """Deepest dip of a planted foot joint under its recorded height along the nlerped path (>= 0).

    rotations : (F, B, 4) local rotations (root first); root_positions : (F, 3). Clip units.
    """
    q = quat_normalize(np.asarray(rotations, dtype=np.float64))
    p = np.asarray(root_positions, dtype=np.float64)
    if q.shape[0] < 2:
        return 0.0
    from loci_ecs.contacts import skeleton_size

    joints = _foot_joints(skeleton)
    _, pos = local_to_model(skeleton, q, None, p)
    y = pos[:, joints, 1]
    near = y - y.min(axis=0) < CONTACT_HEIGHT * skeleton_size(skeleton)
    planted = near[:-1] & near[1:]
    if not planted.any():
        return 0.0
    a, b = q[:-1], q[1:]
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0.0, -b, b)
    low = np.minimum(y[:-1], y[1:])
    worst = 0.0
    for k in range(1, sub):
        u = k / sub
        qi = quat_normalize((1.0 - u) * a + u * b)
        pi = (1.0 - u) * p[:-1] + u * p[1:]
        _, posi = local_to_model(skeleton, qi, None, pi)
        d = (low - posi[:, joints, 1])[planted]
        worst = max(worst, float(d.max()))
    return max(worst, 0.0)


def _resample(clip: SampledClip, factor: int) -> SampledClip:
    n = (clip.n_frames - 1) * factor + 1
    ft = clip.frame_time / factor
    rot = np.empty((n, clip.n_bones, 4))
    root = np.empty((n, 3))
    for k in range(n):
        clip.sample(min(k * ft, clip.duration), rot[k], root[k], interpolation="cubic")
    tr = None
    if clip.translations is not None:
        x = np.arange(n) / factor
        i = np.minimum(np.floor(x).astype(np.int64), clip.n_frames - 2)
        u = (x - i)[:, None, None]
        tr = (1.0 - u) * clip.translations[i] + u * clip.translations[i + 1]
    return dataclasses.replace(clip, frame_time=ft, rotations=rot, root_positions=root, translations=tr)


def upsample_for_contacts(skeleton: Skeleton, clip: SampledClip, tolerance: float | None = None,
                          max_factor: int = 4) -> tuple[SampledClip, DipReport]:
    """``clip`` resampled along its cubic until planted feet dip under ``tolerance`` (module docstring).

    tolerance : clip units (None: ``DIP_TOLERANCE`` times the skeleton size). Returns the clip (the
    same object when it needs nothing) and a :class:`DipReport`.
    """
    from loci_ecs.contacts import skeleton_size

    if not isinstance(clip, SampledClip):
        raise LociValueError(f"Expected a SampledClip, got {type(clip).__name__}.")
    tol = DIP_TOLERANCE * skeleton_size(skeleton) if tolerance is None else float(tolerance)
    if not (np.isfinite(tol) and tol >= 0.0):
        raise LociValueError(f"Expected a dip tolerance >= 0, got {tolerance!r}.")
    before = interpolation_dip(skeleton, clip.rotations, clip.root_positions)
    if before <= tol or clip.n_frames < 4:
        return clip, DipReport(before, before, 1)
    best = (before, 1, clip)
    for factor in range(2, int(max_factor) + 1):
        up = _resample(clip, factor)
        dip = interpolation_dip(skeleton, up.rotations, up.root_positions)
        if dip < best[0]:
            best = (dip, factor, up)
        if dip <= tol:
            break
    return best[2], DipReport(before, best[0], best[1])
