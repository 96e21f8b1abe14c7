"""KeyedMotion: a motion given as (time, pose) keys at arbitrary, strictly increasing times.

Between keys it interpolates with nlerp (default), slerp or the C1 cubic of
:mod:`loci_ecs.motion.interpolate`; before the first key and after the last it holds the end keys.
Clip-local time runs from 0 to ``duration = times[-1]`` (the first key may sit after 0).
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np

from loci_ecs.math import quat_normalize
from loci_ecs.motion.interpolate import CubicTable, interpolate_keys, make_continuous
from loci_ecs.motion.markers import Marker
from loci_ecs.motion.protocol import check_interpolation, check_sample_buffers

if TYPE_CHECKING:
    from loci_ecs.motion.lookahead import LookAhead
    from loci_ecs.pose import Pose

__all__ = ["KeyedMotion"]


class KeyedMotion:
    """Keys at arbitrary times.

    times : ndarray, shape (K,), float64 — strictly increasing, ``times[0] >= 0``
    rotations : ndarray, shape (K, B, 4) — local rotations per key (normalised and made
        hemisphere-continuous here)
    root_positions : ndarray, shape (K, 3) — model-space root position per key
    interpolation : "nlerp" | "slerp" | "cubic"
    markers : sequence of :class:`Marker`
    """

    def __init__(self, times, rotations, root_positions, interpolation: str = "nlerp",
                 markers: Iterable[Marker] = (), name: str = ""):
        t = np.asarray(times, dtype=np.float64)
        if t.ndim != 1 or t.size < 1:
            raise LociValueError(f"Expected `times` to have shape (K >= 1,), got {t.shape}.")
        if not np.all(np.isfinite(t)) or t[0] < 0.0 or np.any(np.diff(t) <= 0.0):
            raise LociValueError(f"Expected finite, strictly increasing key times >= 0, got {t.tolist()[:8]}.")
        k = t.size
        q = np.asarray(rotations, dtype=np.float64)
        if q.ndim != 3 or q.shape[0] != k or q.shape[2] != 4:
            raise LociValueError(f"Expected `rotations` to have shape ({k}, n_bones, 4), got {q.shape}.")
        p = np.asarray(root_positions, dtype=np.float64)
        if p.shape != (k, 3):
            raise LociValueError(f"Expected `root_positions` to have shape ({k}, 3), got {p.shape}.")
        self.interpolation = check_interpolation(interpolation)
        self.times = t
        self.rotations = make_continuous(quat_normalize(q))
        self.root_positions = p.copy()
        self.name = str(name)
        self._markers = list(markers)
        for m in self._markers:
            if not isinstance(m, Marker):
                raise LociValueError(f"Expected Marker objects in `markers`, got {type(m).__name__}.")
        self._cubic: CubicTable | None = None

    @classmethod
    def from_poses(cls, keys: Sequence[tuple[float, "Pose"]], interpolation: str = "nlerp",
                   markers: Iterable[Marker] = (), name: str = "") -> "KeyedMotion":
        """Build from ``[(time, Pose), ...]`` (poses of one skeleton)."""
        if not keys:
            raise LociValueError("Expected at least one (time, pose) key, got none.")
        times = [float(t) for t, _ in keys]
        rot = np.stack([p.rotations for _, p in keys])
        root = np.stack([p.root_position for _, p in keys])
        return cls(times, rot, root, interpolation, markers, name)

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @property
    def n_bones(self) -> int:
        return int(self.rotations.shape[1])

    @property
    def n_keys(self) -> int:
        return int(self.times.shape[0])

    @property
    def markers(self) -> list[Marker]:
        return self._markers

    def cubic_table(self) -> CubicTable:
        if self._cubic is None:
            self._cubic = CubicTable(self.times, self.rotations, self.root_positions)
        return self._cubic

    def sample(self, time: float, out_rotations: np.ndarray, out_root: np.ndarray,
               interpolation: str | None = None) -> None:
        """Pose at ``time`` (clamped to [0, duration]) into ``out_rotations (B, 4)``, ``out_root (3,)``."""
        check_sample_buffers(self.n_bones, out_rotations, out_root)
        kind = self.interpolation if interpolation is None else check_interpolation(interpolation)
        t = min(max(float(time), 0.0), self.duration)
        interpolate_keys(self.times, self.rotations, self.root_positions, t, kind, out_rotations, out_root,
                         self.cubic_table() if kind == "cubic" else None)

    def look_ahead(self, time: float, k: int, interval: float, loop: bool = False) -> "LookAhead":
        from loci_ecs.motion.lookahead import look_ahead

        return look_ahead(self, time, k, interval, loop)
