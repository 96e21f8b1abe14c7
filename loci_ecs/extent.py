"""What a skeleton measures: its size (about a standing height) and the joint that carries the travel.

Both scale tolerances elsewhere (foot contacts, translation tracks, the motion root itself) and
both depend only on the skeleton and its clips, so they live here, below the modules that use
them (``loci_ecs.contacts``, ``loci_ecs.motion.library``), which keeps those free of import cycles.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from loci_ecs.errors import LociValueError
from loci_ecs.fk import local_to_model
from loci_ecs.skeleton import Skeleton

if TYPE_CHECKING:  # loci_ecs.motion imports this module
    from loci_ecs.motion.sampled import SampledClip

__all__ = ["MOTION_ROOT_TOL", "skeleton_size", "size_or_unit", "has_extent", "local_translations",
           "detect_motion_root"]

MOTION_ROOT_TOL = 1e-3  # x skeleton size: a joint "moves" when its translation spans more than this


def _bind_positions(skeleton: Skeleton) -> np.ndarray:
    _, pos = local_to_model(skeleton, skeleton.bind_rotations, None, np.zeros(3))
    return pos


def skeleton_size(skeleton: Skeleton, motion_root: int = 0) -> float:
    """The largest extent of the bind pose's joints, in the skeleton's units (about its height).

    motion_root : only the joints from this bone down count (a static top joint such as Bandai's
    ``joint_Root``, far from the body, must not inflate the figure's size)."""
    pos = _bind_positions(skeleton)
    if motion_root:
        below = np.zeros(skeleton.n_bones, dtype=bool)
        below[int(motion_root)] = True
        for b in range(int(motion_root) + 1, skeleton.n_bones):  # parents come first (depth-first order)
            below[b] = below[int(skeleton.parents[b])]
        pos = pos[below]
    size = float(np.max(pos.max(axis=0) - pos.min(axis=0)))
    if not size > 0.0:
        raise LociValueError("Expected a skeleton with some extent; all its joints coincide in the bind pose.")
    return size


def has_extent(skeleton: Skeleton) -> bool:
    """False for a skeleton whose joints all coincide in the bind pose (one bone, say)."""
    pos = _bind_positions(skeleton)
    return bool(np.max(pos.max(axis=0) - pos.min(axis=0)) > 0.0)


def size_or_unit(skeleton: Skeleton) -> float:
    """:func:`skeleton_size`, or 1 file unit for a skeleton with no extent (for relative tolerances)."""
    return skeleton_size(skeleton) if has_extent(skeleton) else 1.0


def local_translations(skeleton: Skeleton, clip: "SampledClip") -> np.ndarray:
    """(F, B, 3) local translations of every bone over the clip's frames (row 0 = root_positions)."""
    if clip.translations is None:
        t = np.repeat(np.asarray(skeleton.rest_offsets)[None], clip.n_frames, axis=0)
    else:
        t = np.array(clip.translations, dtype=np.float64)
    t[:, 0] = clip.root_positions
    return t


def detect_motion_root(skeleton: Skeleton, clips: Any) -> int:
    """The first bone (in index order, i.e. down the hierarchy) whose local translation moves.

    clips : a SampledClip or an iterable of them. A translation "moves" when its range over the
    frames of some clip exceeds ``MOTION_ROOT_TOL`` x the skeleton's size. Returns 0 when nothing
    moves (or only the root does).
    """
    from loci_ecs.motion.sampled import SampledClip

    items = [clips] if isinstance(clips, SampledClip) else [c for c in clips if isinstance(c, SampledClip)]
    tol = MOTION_ROOT_TOL * size_or_unit(skeleton)
    best = None
    for c in items:
        t = local_translations(skeleton, c)
        moving = np.nonzero(np.ptp(t, axis=0).max(axis=1) > tol)[0]
        if moving.size and (best is None or int(moving[0]) < best):
            best = int(moving[0])
    return 0 if best is None else best
