"""The Motion protocol: anything that can be sampled into caller-owned pose buffers.

Users implement it for procedural or streamed motions; :class:`~loci_ecs.motion.SampledClip` and
:class:`~loci_ecs.motion.KeyedMotion` implement it; :class:`~loci_ecs.motion.ClipLibrary`
resamples any Motion onto regular frames when packing.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from loci_ecs.motion.markers import Marker

__all__ = ["Motion", "INTERPOLATIONS", "check_interpolation", "check_sample_buffers"]

INTERPOLATIONS = ("nlerp", "slerp", "cubic")


@runtime_checkable
class Motion(Protocol):
    """A motion of one skeleton, sampled at clip-local times in ``[0, duration]``.

    duration : float — seconds; times outside ``[0, duration]`` are clamped.
    n_bones : int
    markers : sequence of :class:`Marker`
    sample(time, out_rotations, out_root) writes the local rotations ``(n_bones, 4)`` (x, y, z, w;
    bone 0 is the root rotation) and the model-space root position ``(3,)`` at ``time``.
    """

    @property
    def duration(self) -> float: ...

    @property
    def n_bones(self) -> int: ...

    @property
    def markers(self) -> Sequence[Marker]: ...

    def sample(self, time: float, out_rotations: np.ndarray, out_root: np.ndarray) -> None: ...


def check_interpolation(kind: str) -> str:
    if kind not in INTERPOLATIONS:
        raise LociValueError(f"Expected an interpolation in {INTERPOLATIONS}, got {kind!r}.")
    return kind


def check_sample_buffers(n_bones: int, out_rotations: np.ndarray, out_root: np.ndarray) -> None:
    if not isinstance(out_rotations, np.ndarray) or out_rotations.shape != (n_bones, 4):
        raise LociValueError(f"Expected `out_rotations` to be an ndarray of shape ({n_bones}, 4), "
                         f"got {getattr(out_rotations, 'shape', type(out_rotations).__name__)}.")
    if not isinstance(out_root, np.ndarray) or out_root.shape != (3,):
        raise LociValueError(f"Expected `out_root` to be an ndarray of shape (3,), "
                         f"got {getattr(out_root, 'shape', type(out_root).__name__)}.")
