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
Hz with their own interpolation.

Per-bone translations (6-channel joints). A non-root bone whose ``SampledClip.translations``
differ from its rest offset in any clip (by more than ``TRANSLATION_TOL`` x the skeleton's size)
gets a translation track: ``translated_bones (T,)`` lists those bones and ``translations
(total_frames, T, 3)`` holds their local translations (clips without a track for such a bone
repeat its rest offset). Every other bone uses the rest offset, so a 3-channel skeleton has
``T == 0`` and pays nothing.

Motion root. Some rigs carry the travelling motion on a joint below a static top joint (the
Bandai files: a fixed ``joint_Root`` above the moving ``Hips``). ``motion_root`` (a bone name or
index, default: detected, see :func:`detect_motion_root`) is the joint whose model-space path is
the root track and whose heading/planar position is removed for in-place storage; when it is not
bone 0 it must have a translation track (its local translation is what moves).
"""

from __future__ import annotations

from loci_ecs.errors import LociKeyError, LociValueError
import difflib
from typing import Any, Mapping

import numpy as np

from loci_ecs.extent import MOTION_ROOT_TOL, detect_motion_root, local_translations, size_or_unit
from loci_ecs.math import heading_angle, quat_conjugate, quat_multiply, quat_normalize, quat_rotate, swing_twist
from loci_ecs.motion.interpolate import make_continuous
from loci_ecs.motion.markers import Marker
from loci_ecs.motion.protocol import Motion
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.motion.seams import SEAM_FACTOR, SEAM_WINDOW, SeamReport, close_seam, measure_seam, trim_to_cycles
from loci_ecs.skeleton import Skeleton

__all__ = ["ClipLibrary", "resample_motion", "root_track", "remove_root_heading", "detect_motion_root",
           "TRANSLATION_TOL", "MOTION_ROOT_TOL"]

TRANSLATION_TOL = 1e-5  # x skeleton size: a translation closer than this to the rest offset is the offset
# (text rounding: the swat and elephant files repeat their OFFSETs in the channels to ~1e-6 x size)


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


def _cyclic(clip: SampledClip, window: tuple[float, float], full: float) -> bool:
    """Whether a clip to be looped really is one cycle: cut to whole footfall cycles (``window`` is
    not the whole ``full`` seconds), or already ending as it starts (its seam not bad, measured as
    packed: heading removed)."""
    if window != (0.0, full):
        return True
    q = quat_normalize(np.asarray(clip.rotations, dtype=np.float64))
    q[:, 0] = remove_root_heading(q[:, 0])
    return not measure_seam(q, clip.root_positions).bad(SEAM_FACTOR)


def _chain_above(skeleton: Skeleton, m: int, rot: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Model rotation (F, 4) and position (F, 3) of the parent of bone ``m`` (> 0) per frame."""
    chain = []
    b = int(skeleton.parents[m])
    while b >= 0:
        chain.append(b)
        b = int(skeleton.parents[b])
    q = rot[:, chain[-1]].copy()
    p = trans[:, chain[-1]].copy()
    for b in reversed(chain[:-1]):
        p = p + quat_rotate(q, trans[:, b])
        q = quat_multiply(q, rot[:, b])
    return q, p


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
    translated_bones : (T,) int32 non-root bones with a translation track (T = 0: none) ;
    translations : (total_frames, T, 3) float32 their local translations ; rest_translations : (T, 3)
    float32 their rest offsets ; translation_slot : (B,) int32 slot in ``translated_bones``, -1 = rest
    offset ; motion_root : int, the bone that carries the travelling motion (module docstring) ;
    seams : tuple of :class:`~loci_ecs.motion.seams.SeamReport`, one per clip (measured on every clip)

    loop_seams : False, True (every clip) or clip names — clips that will be played looped; those
    are first cut to whole footfall cycles (:func:`~loci_ecs.motion.seams.trim_to_cycles`; the kept
    window, in the source clip's seconds, is in ``loop_windows``), then those whose seam is bad get
    it closed over ``seam_window`` seconds (:func:`~loci_ecs.motion.seams.close_seam`).
    pin_feet : hold planted foot joints still (:func:`~loci_ecs.motion.footskate.clean_foot_skate`,
    looped clips across their seam); ``skates`` then holds one
    :class:`~loci_ecs.motion.footskate.SkateReport` per clip (None per clip when off).
    floor_contact : resample clips whose planted feet dip under their recorded height between
    frames (:func:`~loci_ecs.motion.plant.upsample_for_contacts`); ``dips`` then holds one
    :class:`~loci_ecs.motion.plant.DipReport` per clip (None per clip when off).
    """

    def __init__(self, skeleton: Skeleton, clips: Mapping[str, Any], root_motion: bool = True,
                 resample_rate: float = 60.0, motion_root: int | str | None = None, loop_seams: Any = False,
                 seam_window: float = SEAM_WINDOW, floor_contact: bool = False, pin_feet: bool = False):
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
        skates: list[Any] = []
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
            full = sc.duration
            window = (0.0, full)
            if name in seam_names:  # a looped take: whole footfall cycles first (motion.seams)
                sc, window = trim_to_cycles(sc)
            windows.append(window)
            dip = None
            if floor_contact:
                from loci_ecs.motion.plant import upsample_for_contacts

                sc, dip = upsample_for_contacts(skeleton, sc)
            dips.append(dip)
            skate = None
            if pin_feet:  # planted joints held still (motion.footskate), after resampling: at 30 fps a
                # landing falls between frames, at the packed rate it is pinned too
                from loci_ecs.motion.footskate import clean_foot_skate

                sc, skate = clean_foot_skate(skeleton, sc, loop=name in seam_names and _cyclic(sc, window, full))
            skates.append(skate)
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
        self._pick_translated(sampled)
        self.motion_root = self._pick_motion_root(sampled, motion_root)
        m = self.motion_root
        tb = self.translated_bones
        rot = np.empty((total, b, 4))
        root = np.empty((total, 3))
        tr = np.empty((total, tb.size, 3))
        self.root_xz = np.empty((total, 2))
        self.root_yaw = np.empty(total)
        for k, s in enumerate(sampled):
            sl = slice(int(self.offset[k]), int(self.offset[k] + self.n_frames[k]))
            q = quat_normalize(s.rotations)
            t = local_translations(skeleton, s)
            if m == 0:
                mq, mp = q[:, 0], t[:, 0]
            else:  # the motion root's model transform: parent chain (static by detection) x local
                pq, pp = _chain_above(skeleton, m, q, t)
                mq = quat_multiply(pq, q[:, m])
                mp = pp + quat_rotate(pq, t[:, m])
            xz, yaw = root_track(mq, mp)
            self.root_xz[sl] = xz
            self.root_yaw[sl] = yaw
            if self.root_motion:
                q = q.copy()
                t = t.copy()
                if m == 0:
                    q[:, 0] = remove_root_heading(q[:, 0])
                    t[:, 0, [0, 2]] = 0.0
                else:  # model' = (heading and planar position removed); local' = parent^-1 model'
                    mp = mp.copy()
                    mp[:, [0, 2]] = 0.0
                    pinv = quat_conjugate(pq)
                    q[:, m] = quat_normalize(quat_multiply(pinv, remove_root_heading(mq)))
                    t[:, m] = quat_rotate(pinv, mp - pp)
            p = t[:, 0].copy()
            seam = measure_seam(q, p)
            if names[k] in seam_names and seam.bad(SEAM_FACTOR):
                q, p = close_seam(q, p, s.frame_time, seam_window)  # translation tracks are not cross-faded
                seam = SeamReport(seam.pose_error, seam.height_error, seam.max_step_angle, seam.max_step_height, True)
            seams.append(seam)
            rot[sl] = make_continuous(q)
            root[sl] = p
            tr[sl] = t[:, tb]
        self.seams: tuple[SeamReport, ...] = tuple(seams)
        self.dips: tuple[Any, ...] = tuple(dips)
        self.skates: tuple[Any, ...] = tuple(skates)
        self.loop_windows: tuple[tuple[float, float], ...] = tuple(windows)
        self.rotations = np.ascontiguousarray(rot, dtype=np.float32)
        self.root_positions = np.ascontiguousarray(root, dtype=np.float32)
        self.translations = np.ascontiguousarray(tr, dtype=np.float32)
        self.rest_rotations = np.ascontiguousarray(skeleton.bind_rotations, dtype=np.float32)
        rr = np.array(skeleton.rest_offsets[0], dtype=np.float64)
        if self.root_motion:
            rr[[0, 2]] = 0.0
        self.rest_root = rr.astype(np.float32)
        self._pack_markers(sampled)

    def _pick_translated(self, sampled: list[SampledClip]) -> None:
        """``translated_bones``: non-root bones whose translation leaves the rest offset in some clip."""
        sk = self.skeleton
        rest = np.asarray(sk.rest_offsets, dtype=np.float64)
        tol = TRANSLATION_TOL * size_or_unit(sk)
        moved = np.zeros(sk.n_bones, dtype=bool)
        for s in sampled:
            if s.translations is not None:
                moved |= np.abs(s.translations - rest[None]).max(axis=(0, 2)) > tol
        moved[0] = False  # the root has root_positions
        self.translated_bones = np.nonzero(moved)[0].astype(np.int32)
        self.translation_slot = np.full(sk.n_bones, -1, dtype=np.int32)
        self.translation_slot[self.translated_bones] = np.arange(self.translated_bones.size, dtype=np.int32)
        self.rest_translations = np.ascontiguousarray(rest[self.translated_bones], dtype=np.float32).reshape(-1, 3)

    def _pick_motion_root(self, sampled: list[SampledClip], motion_root: int | str | None) -> int:
        sk = self.skeleton
        if motion_root is None:
            m = detect_motion_root(sk, sampled)
        elif isinstance(motion_root, str):
            try:
                m = sk.index(motion_root)
            except KeyError:
                close = difflib.get_close_matches(motion_root, sk.names, n=3)
                raise LociKeyError(f"No bone named {motion_root!r} for `motion_root`"
                                   f"{'; did you mean ' + str(close) + '?' if close else '.'}") from None
        elif isinstance(motion_root, (int, np.integer)) and not isinstance(motion_root, bool):
            m = int(motion_root)
            if not (0 <= m < sk.n_bones):
                raise LociValueError(f"Expected `motion_root` in [0, {sk.n_bones}), got {m}.")
        else:
            raise LociValueError(f"Expected `motion_root` as a bone name, index or None, got {motion_root!r}.")
        if m != 0 and self.translation_slot[m] < 0:
            # the bone's translation is its rest offset in every clip: give it a track so in-place
            # storage can move it (a user-named root above a static joint)
            tb = np.sort(np.append(self.translated_bones, np.int32(m))).astype(np.int32)
            self.translated_bones = tb
            self.translation_slot[:] = -1
            self.translation_slot[tb] = np.arange(tb.size, dtype=np.int32)
            self.rest_translations = np.ascontiguousarray(sk.rest_offsets[tb], dtype=np.float32).reshape(-1, 3)
        return m

    @property
    def n_translated(self) -> int:
        """Number of bones with a translation track (0 for 3-channel skeletons)."""
        return int(self.translated_bones.size)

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
                f"{self.n_translated} translated, motion_root={self.skeleton.names[self.motion_root]!r}, "
                f"root_motion={self.root_motion})")
