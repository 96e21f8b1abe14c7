"""ClipLibrary: every clip of one skeleton packed into flat float32 arrays for batched sampling.

One gather then serves actors that play different clips: clip ``c`` occupies frames
``offset[c] : offset[c] + n_frames[c]`` of ``rotations`` / ``root_positions``.

Root motion (``root_motion=True``, the default): clips are stored *in place*. The heading (twist
about +Y) is removed from the root rotation — with ``q = twist * s`` the library stores
``s = conj(twist) * q`` — and the root position keeps only its height (x = z = 0). The planar
motion lives in the root track kept per frame: ``root_xz`` (world x, z of the root) and ``root_yaw``
(the unwrapped heading, radians, +Z turning towards +X), from which the root-motion system
integrates each actor's world transform. With ``root_motion=False`` clips are stored as they are
(the root track is still filled).

Packing also makes every bone's track hemisphere-continuous (``dot(f_k, f_k+1) >= 0``), so the
sampling kernel lerps neighbouring frames without a sign test. Motions that are not
:class:`SampledClip` (e.g. :class:`KeyedMotion`, user motions) are resampled at ``resample_rate``
Hz with their own interpolation. Per-bone translations of sampled clips (6-channel joints) are
not packed: the run-time pose uses the skeleton's rest offsets.
"""

from __future__ import annotations

from loci_ecs.errors import LociKeyError, LociValueError
import difflib
from typing import Any, Mapping

import numpy as np

from loci_ecs.math import heading_angle, quat_conjugate, quat_multiply, quat_normalize, swing_twist
from loci_ecs.motion.interpolate import make_continuous
from loci_ecs.motion.markers import Marker
from loci_ecs.motion.protocol import Motion
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.motion.seams import SEAM_FACTOR, SEAM_WINDOW, SeamReport, close_seam, measure_seam, trim_to_cycles
from loci_ecs.skeleton import Skeleton

__all__ = ["ClipLibrary", "resample_motion", "root_track", "remove_root_heading"]


def resample_motion(motion: Motion, n_bones: int, rate: float) -> SampledClip:
    """Sample any Motion at ``rate`` Hz (the last frame lands exactly on its duration)."""
    d = float(motion.duration)
    if not (np.isfinite(d) and d >= 0.0):
        raise LociValueError(f"Expected a motion duration >= 0, got {d!r}.")
    n = max(int(np.ceil(d * rate - 1e-9)), 0) + 1
    ft = d / (n - 1) if n > 1 else 1.0 / rate
    rot = np.empty((n, n_bones, 4))
    root = np.empty((n, 3))
    for k in range(n):
        motion.sample(min(k * ft, d), rot[k], root[k])
    return SampledClip(ft, rot, root, name=str(getattr(motion, "name", "")), markers=list(motion.markers))


def root_track(root_rotations: np.ndarray, root_positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The planar root track of one clip.

    root_rotations : (F, 4) root rotation per frame; root_positions : (F, 3).
    Returns (root_xz (F, 2) float64, root_yaw (F,) float64 unwrapped heading about +Y).
    """
    yaw = np.unwrap(heading_angle(np.asarray(root_rotations, dtype=np.float64)))
    xz = np.asarray(root_positions, dtype=np.float64)[:, [0, 2]].copy()
    return xz, yaw


def remove_root_heading(root_rotations: np.ndarray) -> np.ndarray:
    """``conj(twist) * q`` with ``q = twist * s`` (twist about +Y): the root rotation without heading."""
    q = np.asarray(root_rotations, dtype=np.float64)
    _, twist = swing_twist(q)
    return quat_normalize(quat_multiply(quat_conjugate(twist), q))


class ClipLibrary:
    """Packed clips of one skeleton.

    rotations : (total_frames, B, 4) float32 — local rotations (in place when ``root_motion``)
    root_positions : (total_frames, 3) float32 — model-space root (height only when ``root_motion``)
    offset : (C,) int64 ; n_frames : (C,) int64 ; frame_time, duration : (C,) float64
    root_xz : (total_frames, 2) float64 ; root_yaw : (total_frames,) float64
    marker_clip : (M,) int32 ; marker_time : (M,) float64 ; marker_name_id : (M,) int32 ;
    marker_bone : (M,) int32 (-1 = none) ; marker_names : list[str] ; marker_payload : list
    (markers sorted by clip, then time)
    rest_rotations : (B, 4) float32 (bind pose) ; rest_root : (3,) float32 (rest root; x = z = 0 in place)
    seams : tuple of :class:`~loci_ecs.motion.seams.SeamReport`, one per clip (measured on every clip)

    loop_seams : False, True (every clip) or clip names — clips that will be played looped; those
    are first cut to whole footfall cycles (:func:`~loci_ecs.motion.seams.trim_to_cycles`; the kept
    window, in the source clip's seconds, is in ``loop_windows``), then those whose seam is bad get
    it closed over ``seam_window`` seconds (:func:`~loci_ecs.motion.seams.close_seam`).
    floor_contact : resample clips whose planted feet dip under their recorded height between
    frames (:func:`~loci_ecs.motion.plant.upsample_for_contacts`); ``dips`` then holds one
    :class:`~loci_ecs.motion.plant.DipReport` per clip (None per clip when off).
    """

    def __init__(self, skeleton: Skeleton, clips: Mapping[str, Any], root_motion: bool = True,
                 resample_rate: float = 60.0, loop_seams: Any = False, seam_window: float = SEAM_WINDOW,
                 floor_contact: bool = False):
        if not isinstance(skeleton, Skeleton):
            raise LociValueError(f"Expected a Skeleton, got {type(skeleton).__name__}.")
        if not isinstance(clips, Mapping) or not clips:
            raise LociValueError("Expected a non-empty mapping of clip name -> SampledClip or Motion.")
        rate = float(resample_rate)
        if not (np.isfinite(rate) and rate > 0):
            raise LociValueError(f"Expected `resample_rate` > 0 Hz, got {resample_rate!r}.")
        self.skeleton = skeleton
        self.root_motion = bool(root_motion)
        self.resample_rate = rate
        b = skeleton.n_bones
        if isinstance(loop_seams, (bool, np.bool_)):
            seam_names = set(clips) if loop_seams else set()
        else:
            seam_names = {str(x) for x in loop_seams}
            unknown = seam_names - set(clips)
            if unknown:
                raise LociValueError(f"loop_seams names unknown clips {sorted(unknown)}; clips: {list(clips)}.")
        names: list[str] = []
        sampled: list[SampledClip] = []
        dips: list[Any] = []
        windows: list[tuple[float, float]] = []
        for name, clip in clips.items():
            if not isinstance(name, str) or not name:
                raise LociValueError(f"Expected non-empty string clip names, got {name!r}.")
            if isinstance(clip, SampledClip):
                sc = clip
            elif isinstance(clip, Motion):
                if int(clip.n_bones) != b:
                    raise LociValueError(f"Clip {name!r} has {clip.n_bones} bones, the skeleton has {b}.")
                sc = resample_motion(clip, b, rate)
            else:
                raise LociValueError(f"Clip {name!r}: expected a SampledClip or a Motion, got {type(clip).__name__}.")
            if sc.n_bones != b:
                raise LociValueError(f"Clip {name!r} has {sc.n_bones} bones, the skeleton has {b}.")
            window = (0.0, sc.duration)
            if name in seam_names:  # a looped take: whole footfall cycles first (motion.seams)
                sc, window = trim_to_cycles(sc)
            windows.append(window)
            dip = None
            if floor_contact:
                from loci_ecs.motion.plant import upsample_for_contacts

                sc, dip = upsample_for_contacts(skeleton, sc)
            dips.append(dip)
            names.append(name)
            sampled.append(sc)
        self.clip_names: tuple[str, ...] = tuple(names)
        self._ids = {s: i for i, s in enumerate(names)}
        c = len(names)
        self.n_frames = np.array([s.n_frames for s in sampled], dtype=np.int64)
        self.offset = np.zeros(c, dtype=np.int64)
        np.cumsum(self.n_frames[:-1], out=self.offset[1:])
        self.frame_time = np.array([s.frame_time for s in sampled], dtype=np.float64)
        self.duration = np.array([s.duration for s in sampled], dtype=np.float64)
        seams: list[SeamReport] = []
        total = int(self.n_frames.sum())
        rot = np.empty((total, b, 4))
        root = np.empty((total, 3))
        self.root_xz = np.empty((total, 2))
        self.root_yaw = np.empty(total)
        for k, s in enumerate(sampled):
            sl = slice(int(self.offset[k]), int(self.offset[k] + self.n_frames[k]))
            q = quat_normalize(s.rotations)
            xz, yaw = root_track(q[:, 0], s.root_positions)
            self.root_xz[sl] = xz
            self.root_yaw[sl] = yaw
            p = s.root_positions.copy()
            if self.root_motion:
                q = q.copy()
                q[:, 0] = remove_root_heading(q[:, 0])
                p[:, [0, 2]] = 0.0
            seam = measure_seam(q, p)
            if names[k] in seam_names and seam.bad(SEAM_FACTOR):
                q, p = close_seam(q, p, s.frame_time, seam_window)
                seam = SeamReport(seam.pose_error, seam.height_error, seam.max_step_angle, seam.max_step_height, True)
            seams.append(seam)
            rot[sl] = make_continuous(q)
            root[sl] = p
        self.seams: tuple[SeamReport, ...] = tuple(seams)
        self.dips: tuple[Any, ...] = tuple(dips)
        self.loop_windows: tuple[tuple[float, float], ...] = tuple(windows)
        self.rotations = np.ascontiguousarray(rot, dtype=np.float32)
        self.root_positions = np.ascontiguousarray(root, dtype=np.float32)
        self.rest_rotations = np.ascontiguousarray(skeleton.bind_rotations, dtype=np.float32)
        rr = np.array(skeleton.rest_offsets[0], dtype=np.float64)
        if self.root_motion:
            rr[[0, 2]] = 0.0
        self.rest_root = rr.astype(np.float32)
        self._pack_markers(sampled)

    def _pack_markers(self, sampled: list[SampledClip]) -> None:
        rows = []
        for k, s in enumerate(sampled):
            for m in s.markers:
                if not isinstance(m, Marker):
                    raise LociValueError(f"Clip {self.clip_names[k]!r}: expected Marker objects, got {type(m).__name__}.")
                if not (-1e-9 <= m.time <= s.duration + 1e-9):
                    raise LociValueError(f"Clip {self.clip_names[k]!r}: marker {m.name!r} at {m.time} s is outside "
                                     f"[0, {s.duration}] s.")
                bone = -1
                if m.bone is not None:
                    try:
                        bone = self.skeleton.index(m.bone)
                    except KeyError:
                        raise LociValueError(f"Clip {self.clip_names[k]!r}: marker {m.name!r} names unknown bone "
                                         f"{m.bone!r}.") from None
                rows.append((k, min(max(m.time, 0.0), s.duration), m.name, bone, m.payload))
        rows.sort(key=lambda r: (r[0], r[1]))
        self.marker_names: list[str] = sorted({r[2] for r in rows})
        nid = {s: i for i, s in enumerate(self.marker_names)}
        self.marker_clip = np.array([r[0] for r in rows], dtype=np.int32)
        self.marker_time = np.array([r[1] for r in rows], dtype=np.float64)
        self.marker_name_id = np.array([nid[r[2]] for r in rows], dtype=np.int32)
        self.marker_bone = np.array([r[3] for r in rows], dtype=np.int32)
        self.marker_payload: list[Any] = [r[4] for r in rows]

    # -- lookup ---------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        return self.clip_names

    @property
    def marker_payloads(self) -> list[Any]:
        return self.marker_payload

    @property
    def n_clips(self) -> int:
        return len(self.clip_names)

    @property
    def n_bones(self) -> int:
        return self.skeleton.n_bones

    @property
    def n_markers(self) -> int:
        return int(self.marker_clip.shape[0])

    def __len__(self) -> int:
        return self.n_clips

    def __contains__(self, name: object) -> bool:
        return name in self._ids

    def clip_id(self, name: str) -> int:
        """Clip id by name; the KeyError lists the closest names."""
        try:
            return self._ids[name]
        except (KeyError, TypeError):
            close = difflib.get_close_matches(str(name), self.clip_names, n=3)
            hint = f" Did you mean {close}?" if close else ""
            raise LociKeyError(f"No clip named {name!r} in this library.{hint} Clips: {list(self.clip_names)}.") from None

    def seam(self, clip: int | str) -> SeamReport:
        """How well ``clip`` loops, as measured when it was packed (before any closing)."""
        return self.seams[self.clip_id(clip) if isinstance(clip, str) else int(clip)]

    def frames(self, clip: int | str) -> slice:
        """Slice of the packed frame axis that belongs to ``clip``."""
        c = self.clip_id(clip) if isinstance(clip, str) else int(clip)
        return slice(int(self.offset[c]), int(self.offset[c] + self.n_frames[c]))

    def __repr__(self) -> str:
        return (f"ClipLibrary({self.n_clips} clips, {self.rotations.shape[0]} frames, {self.n_bones} bones, "
                f"root_motion={self.root_motion})")
