"""SampledClip: a motion stored as regular frames (the output of BVH and ASF/AMC loading).

Frame ``k`` sits at time ``k * frame_time``; the clip lasts ``(n_frames - 1) * frame_time``.
Arrays are float64 as loaded; :class:`~loci_ecs.motion.library.ClipLibrary` packs them to float32
for run time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SampledClip"]


@dataclass
class SampledClip:
    """Regularly sampled joint rotations plus the root track.

    frame_time : float
        Seconds between frames (> 0).
    rotations : ndarray, shape (n_frames, n_bones, 4), float64
        Local joint rotations (x, y, z, w); bone 0 is the root rotation.
    root_positions : ndarray, shape (n_frames, 3), float64
        Model-space root joint position per frame (the root-motion track's source).
    translations : ndarray, shape (n_frames, n_bones, 3), float64, or None
        Per-bone local translations that replace the rest offsets (6-channel joints); row 0 of
        each frame is ignored (the root uses ``root_positions``). None: rest offsets.
    markers : list
        Clip markers (named events at times), see :mod:`loci_ecs.motion`.
    """

    frame_time: float
    rotations: np.ndarray
    root_positions: np.ndarray
    translations: np.ndarray | None = None
    name: str = ""
    markers: list[Any] = field(default_factory=list)

    def __post_init__(self):
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        if self.rotations.ndim != 3 or self.rotations.shape[-1] != 4 or self.rotations.shape[0] < 1:
            raise ValueError(f"Expected `rotations` to have shape (n_frames >= 1, n_bones, 4), got {self.rotations.shape}.")
        f, b, _ = self.rotations.shape
        self.root_positions = np.asarray(self.root_positions, dtype=np.float64)
        if self.root_positions.shape != (f, 3):
            raise ValueError(f"Expected `root_positions` to have shape ({f}, 3), got {self.root_positions.shape}.")
        if self.translations is not None:
            self.translations = np.asarray(self.translations, dtype=np.float64)
            if self.translations.shape != (f, b, 3):
                raise ValueError(f"Expected `translations` to have shape ({f}, {b}, 3), got {self.translations.shape}.")
        ft = float(self.frame_time)
        if not (np.isfinite(ft) and ft > 0.0):
            raise ValueError(f"Expected `frame_time` > 0 seconds, got {self.frame_time!r}.")
        self.frame_time = ft

    @property
    def n_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def n_bones(self) -> int:
        return int(self.rotations.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last, ``(n_frames - 1) * frame_time``."""
        return (self.n_frames - 1) * self.frame_time

    @property
    def frame_rate(self) -> float:
        return 1.0 / self.frame_time
