"""SampledClip: a motion stored as regular frames (the output of BVH and ASF/AMC loading).

Frame ``k`` sits at time ``k * frame_time``; the clip lasts ``(n_frames - 1) * frame_time``.
Arrays are float64 as loaded; :class:`~loci_ecs.motion.library.ClipLibrary` packs them to float32
for run time.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from loci_ecs.math import quat_normalize
from loci_ecs.motion.interpolate import CubicTable, make_continuous
from loci_ecs.motion.protocol import check_interpolation, check_sample_buffers

if TYPE_CHECKING:
    from loci_ecs.motion.lookahead import LookAhead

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
            raise LociValueError(f"Expected `rotations` to have shape (n_frames >= 1, n_bones, 4), got {self.rotations.shape}.")
        f, b, _ = self.rotations.shape
        self.root_positions = np.asarray(self.root_positions, dtype=np.float64)
        if self.root_positions.shape != (f, 3):
            raise LociValueError(f"Expected `root_positions` to have shape ({f}, 3), got {self.root_positions.shape}.")
        if self.translations is not None:
            self.translations = np.asarray(self.translations, dtype=np.float64)
            if self.translations.shape != (f, b, 3):
                raise LociValueError(f"Expected `translations` to have shape ({f}, {b}, 3), got {self.translations.shape}.")
        ft = float(self.frame_time)
        if not (np.isfinite(ft) and ft > 0.0):
            raise LociValueError(f"Expected `frame_time` > 0 seconds, got {self.frame_time!r}.")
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

    @property
    def key_times(self) -> np.ndarray:
        """Frame times, shape (n_frames,): ``k * frame_time``."""
        return np.arange(self.n_frames) * self.frame_time

    def sample(self, time: float, out_rotations: np.ndarray, out_root: np.ndarray,
               interpolation: str = "nlerp") -> None:
        """Pose at ``time`` (clamped to [0, duration]) into ``out_rotations (B, 4)``, ``out_root (3,)``.

        interpolation : "nlerp" (shortest path between the two frames), "slerp" or "cubic" (the C1
        quaternion cubic through the frames, see :mod:`loci_ecs.motion.interpolate`).
        """
        check_sample_buffers(self.n_bones, out_rotations, out_root)
        kind = check_interpolation(interpolation)
        f = self.n_frames
        t = min(max(float(time), 0.0), self.duration)
        if f == 1:
            out_rotations[...] = self.rotations[0]
            out_root[...] = self.root_positions[0]
            return
        x = t / self.frame_time
        i = min(int(np.floor(x)), f - 2)
        u = min(max(x - i, 0.0), 1.0)
        if kind == "cubic":
            q, p = self._cubic_table().evaluate(i, u)
            out_rotations[...] = q
            out_root[...] = p
            return
        a = self.rotations[i]
        b = self.rotations[i + 1]
        b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0.0, -b, b)
        if kind == "slerp":
            from loci_ecs.math import quat_slerp

            out_rotations[...] = quat_slerp(a, b, np.full(a.shape[:-1], u))
        else:
            out_rotations[...] = quat_normalize((1.0 - u) * a + u * b)
        out_root[...] = (1.0 - u) * self.root_positions[i] + u * self.root_positions[i + 1]

    def _cubic_table(self) -> CubicTable:
        cache = self.__dict__.get("_cubic_cache")
        if cache is None or cache[0] is not self.rotations or cache[1] is not self.root_positions:
            table = CubicTable(self.key_times, make_continuous(quat_normalize(self.rotations)), self.root_positions)
            cache = (self.rotations, self.root_positions, table)
            self.__dict__["_cubic_cache"] = cache
        return cache[2]

    def look_ahead(self, time: float, k: int, interval: float, loop: bool = False) -> "LookAhead":
        """k samples at ``time + interval * (1..k)`` and the root velocity, see :func:`look_ahead`."""
        from loci_ecs.motion.lookahead import look_ahead

        return look_ahead(self, time, k, interval, loop)
