"""Mocap: what a loaded motion-capture file becomes (skeleton + sampled clip + file layout).

The skeleton and clip are the project's own types; the rest keeps what a writer needs to save
the motion back in its original shape (per-joint channel layout, the file's OFFSETs, End Sites).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = ["Mocap", "CHANNEL_NAMES", "default_channels"]

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


def default_channels(n_bones: int, with_translations: bool = False) -> tuple[tuple[str, ...], ...]:
    """The layout used when a Mocap has none (e.g. from ASF/AMC): root 6 channels, others ZXY rotations
    (plus positions on every joint when ``with_translations``)."""
    pos = ("Xposition", "Yposition", "Zposition")
    rot = ("Zrotation", "Xrotation", "Yrotation")
    root = pos + rot
    other = (pos + rot) if with_translations else rot
    return (root,) + (other,) * (n_bones - 1)


@dataclass
class Mocap:
    """A loaded take: skeleton, quaternion clip and the file layout to write it back.

    skeleton : Skeleton
        Bones are the file's joints in hierarchy (depth-first) order; End Sites are not bones.
    clip : SampledClip
        ``rotations`` (n_frames, n_bones, 4) local rotations, ``root_positions`` (n_frames, 3),
        ``translations`` (n_frames, n_bones, 3) when some non-root joint has position channels, else None.
    channels : tuple of tuple of str, length n_bones
        Channel names per joint in file order (e.g. ``("Xposition", ..., "Zrotation", "Xrotation", "Yrotation")``).
    offsets : ndarray, shape (n_bones, 3), float64
        The OFFSETs as written in the file (equal to ``skeleton.rest_offsets`` unless the bind pose
        was taken from frame 0); the writer saves these.
    end_sites : dict of int -> ndarray (3,)
        End Site offset by the index of the bone that carries it.
    warnings : list of str
        What was tolerated while loading (frame-count mismatches, dropped trailing text, ...).
    source : str or None
        The path the take was loaded from.
    """

    skeleton: Skeleton
    clip: SampledClip
    channels: tuple[tuple[str, ...], ...] | None = None
    offsets: np.ndarray | None = None
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    source: str | None = None

    def __post_init__(self):
        n = self.skeleton.n_bones
        if self.clip.n_bones != n:
            raise ValueError(f"Expected a clip with {n} bones to match the skeleton, got {self.clip.n_bones}.")
        if self.channels is None:
            self.channels = default_channels(n, self.clip.translations is not None)
        self.channels = tuple(tuple(c) for c in self.channels)
        if len(self.channels) != n:
            raise ValueError(f"Expected `channels` for {n} bones, got {len(self.channels)}.")
        if self.offsets is None:
            self.offsets = np.array(self.skeleton.rest_offsets, dtype=np.float64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        if self.offsets.shape != (n, 3):
            raise ValueError(f"Expected `offsets` to have shape ({n}, 3), got {self.offsets.shape}.")

    @property
    def n_frames(self) -> int:
        return self.clip.n_frames

    @property
    def frame_time(self) -> float:
        return self.clip.frame_time

    def rotation_orders(self) -> list[str]:
        """Per joint, the rotation channel axes in file order (``"ZXY"``, ``""`` when none)."""
        return ["".join(c[0].upper() for c in chans if c.lower().endswith("rotation")) for chans in self.channels]
