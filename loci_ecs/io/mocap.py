"""Mocap: what a loaded motion-capture file becomes (skeleton + sampled clip + file layout).

The skeleton and clip are the project's own types; the rest keeps what a writer needs to save
the motion back in its original shape (per-joint channel layout, the file's OFFSETs, End Sites).

Also the guards every mocap reader shares: :func:`read_file_bytes` (regular files only, with a size
limit, so a FIFO, a device or a runaway file gives a clear error instead of blocking or filling
memory) and :data:`FLOAT32_MAX` (the runtime stores poses in float32, so file values beyond it
would turn into inf/NaN after loading).
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import os
import stat
from dataclasses import dataclass, field

import numpy as np

from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = ["Mocap", "CHANNEL_NAMES", "FLOAT32_MAX", "default_channels", "read_file_bytes"]

FLOAT32_MAX = float(np.finfo(np.float32).max)  # 3.4028235e38: larger file values overflow the runtime


def read_file_bytes(path: str | os.PathLike, error: type, max_bytes: int) -> tuple[bytes, str]:
    """The bytes of the regular file ``path`` and the path as text.

    Raises ``error(reason, path=...)`` (a :class:`~loci_ecs.io.errors.MocapFileError` subclass)
    when the file cannot be read, is not a regular file (a FIFO or a device would block or never
    end), or is larger than ``max_bytes``. The type is checked with ``os.stat`` before opening and
    again on the opened descriptor (opened non-blocking), so a file swapped for a FIFO in between
    cannot block either.
    """
    p = os.fspath(path)
    name = os.fsdecode(p)
    try:
        st = os.stat(p)
        _check_regular(st, name, error, max_bytes)
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
        try:
            _check_regular(os.fstat(fd), name, error, max_bytes)
            with os.fdopen(fd, "rb", closefd=False) as fh:
                data = fh.read(max_bytes + 1)
        finally:
            os.close(fd)
    except OSError as exc:
        raise error(f"cannot read file: {exc.strerror or exc}", path=name) from None
    if len(data) > max_bytes:  # grew after the stat
        raise error(f"file larger than the limit of {max_bytes} bytes", path=name)
    return data, name


def _check_regular(st: os.stat_result, name: str, error: type, max_bytes: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a directory" if stat.S_ISDIR(st.st_mode)
                else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                else "a socket" if stat.S_ISSOCK(st.st_mode) else "some other kind of file")
        raise error(f"cannot read file: not a regular file ({kind})", path=name)
    if st.st_size > max_bytes:
        raise error(f"file of {st.st_size} bytes is larger than the limit of {max_bytes} bytes", path=name)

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
    unit : str or None
        The length unit the take is now in when a loader scaled it (``"m"`` after
        ``load_bvh(..., scale="auto")`` found a unit), else None (file units).
    scale : float
        Metres per file unit that were applied when loading (1.0: unscaled file units).
    detected_unit : str or None
        The file's unit as ``scale="auto"`` detected it (``"cm"``, ``"in"``, ``"unknown"``, ...).
    """

    skeleton: Skeleton
    clip: SampledClip
    channels: tuple[tuple[str, ...], ...] | None = None
    offsets: np.ndarray | None = None
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    source: str | None = None
    unit: str | None = None
    scale: float = 1.0
    detected_unit: str | None = None

    def __post_init__(self):
        n = self.skeleton.n_bones
        if self.clip.n_bones != n:
            raise LociValueError(f"Expected a clip with {n} bones to match the skeleton, got {self.clip.n_bones}.")
        if self.channels is None:
            self.channels = default_channels(n, self.clip.translations is not None)
        self.channels = tuple(tuple(c) for c in self.channels)
        if len(self.channels) != n:
            raise LociValueError(f"Expected `channels` for {n} bones, got {len(self.channels)}.")
        if self.offsets is None:
            self.offsets = np.array(self.skeleton.rest_offsets, dtype=np.float64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        if self.offsets.shape != (n, 3):
            raise LociValueError(f"Expected `offsets` to have shape ({n}, 3), got {self.offsets.shape}.")

    @property
    def n_frames(self) -> int:
        return self.clip.n_frames

    @property
    def frame_time(self) -> float:
        return self.clip.frame_time

    def scaled(self, factor: float) -> "Mocap":
        """A copy with every length (rest offsets, OFFSETs, End Sites, root positions, translations)
        multiplied by ``factor`` (> 0); rotations are unchanged. ``scale`` accumulates the factor."""
        import dataclasses

        f = float(factor)
        if not (np.isfinite(f) and f > 0.0):
            raise LociValueError(f"Expected a scale factor > 0, got {factor!r}.")
        sk = self.skeleton
        skel = Skeleton(sk.names, sk.parents, np.asarray(sk.rest_offsets) * f, sk.bind_rotations)
        c = self.clip
        clip = dataclasses.replace(c, root_positions=c.root_positions * f,
                                   translations=None if c.translations is None else c.translations * f,
                                   markers=list(c.markers))
        return dataclasses.replace(self, skeleton=skel, clip=clip, offsets=self.offsets * f,
                                   end_sites={k: np.asarray(v) * f for k, v in self.end_sites.items()},
                                   scale=self.scale * f, warnings=list(self.warnings))

    def rotation_orders(self) -> list[str]:
        """Per joint, the rotation channel axes in file order (``"ZXY"``, ``""`` when none)."""
        return ["".join(c[0].upper() for c in chans if c.lower().endswith("rotation")) for chans in self.channels]
