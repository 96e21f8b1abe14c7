"""Foot-contact detection: ``foot_down`` / ``foot_up`` markers for clips nobody authored.

The rule, per foot (a *foot* is a chain of joints such as ankle -> toe -> toe tip; it touches
the ground when any of its joints does, so heel-off with the toes still down stays in contact):

1. World joint positions come from :func:`loci_ecs.fk.forward_kinematics`; +Y is up.
2. A joint is *low* when its height is within ``height_threshold`` of its own lowest height in
   the clip, taken over a sliding window of ``floor_window`` seconds (None: the whole clip).
   Per joint, because ankle and toe joints sit at different heights above the sole; sliding,
   because capture floors are not level (in ACCAD's Female1 Walk1 the planted feet rise 7 cm
   over 7 s, more than the threshold). A foot that never touches the ground within a window is
   still judged against its lowest point there; the speed test below keeps that from passing
   for a contact unless the foot also stops.
3. A joint is *still* when its horizontal (XZ) speed, by central differences, is under
   ``speed_threshold``.
4. A foot is in contact on a frame when one of its joints is both low and still.
5. Debounce: gaps shorter than ``min_duration`` inside a contact are filled, then contacts
   shorter than ``min_duration`` are dropped.
6. Each contact that starts after the first frame emits ``Marker("foot_down", t, bone=foot)``
   at its first frame; each contact that ends before the last frame emits ``foot_up`` at the
   first frame off the ground. ``bone`` is the chain's first joint (the ankle).

Defaults are relative to the skeleton's size in the file's units: ``size`` is the largest
extent of the bind pose (about the standing height; the arm span of a T-pose is similar), the
height threshold is ``0.025 * size`` (4.4 cm on a 1.75 m figure) and the speed threshold
``0.3 * size`` per second (0.5 m/s).

Feet are found by name when ``feet`` is None: joints whose names contain ``foot``, ``ankle`` or
``toe`` (any case), grouped into chains (a joint whose parent also matched joins its parent's
foot). Sides are read from the name (``Left``/``Right``, ``l_``/``L_``/``r_``/``R_`` or a lone
``l``/``L``/``r``/``R`` before a capital, ``_L``/``.l`` suffixes) only to order the result. With
no such names, the two lowest leaf joints of the bind pose are the feet (never the root: a
one-bone skeleton has no feet). A skeleton without feet, or whose bind pose has no extent to
size the default thresholds by, simply gets no markers from :func:`detect_foot_contacts` when
``feet`` is None; passing ``feet`` explicitly still raises for such a skeleton.
"""

from __future__ import annotations

from loci_ecs.extent import _bind_positions, detect_motion_root, has_extent, skeleton_size  # noqa: F401 (skeleton_size: re-exported)
from loci_ecs.errors import LociValueError
import re
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.ndimage import minimum_filter1d

from loci_ecs.fk import forward_kinematics
from loci_ecs.motion.markers import Marker
from loci_ecs.skeleton import Skeleton

__all__ = ["Foot", "find_feet", "skeleton_size", "foot_contacts", "detect_foot_contacts"]

_FOOT_WORD = re.compile(r"foot|ankle|toe", re.IGNORECASE)
_SIDE_PATTERNS = {
    # whole word, "_L"/".l" suffix, "l_"/"L_" prefix, "lFoot"/"LFoot" camel prefix, ASF "lfoot"
    side: re.compile(rf"(?i:{word})|[_.\-](?i:{c})$|^(?i:{c})[_.\-]|^[{c}{c.upper()}](?=[A-Z])|^{c}(?=foot|toe|ankle|femur|tibia)")
    for side, word, c in (("left", "left", "l"), ("right", "right", "r"))
}


@dataclass(frozen=True)
class Foot:
    """One foot: the bone its markers name and the joints that can touch the ground.

    bone : str — the chain's first joint (markers carry this name)
    joints : tuple of int — bone indices of the chain
    side : str — ``"left"``, ``"right"`` or ``""`` when the name does not say
    """

    bone: str
    joints: tuple[int, ...]
    side: str = ""


def _side(name: str) -> str:
    for side in ("left", "right"):
        if re.search(side, name, re.IGNORECASE):
            return side
    for side, pattern in _SIDE_PATTERNS.items():
        if pattern.search(name):
            return side
    return ""


def find_feet(skeleton: Skeleton) -> list[Foot]:
    """Feet found by name (see the module docstring), left before right, else the two lowest leaves."""
    names = skeleton.names
    parents = skeleton.parents
    match = [bool(_FOOT_WORD.search(n)) for n in names]
    chains: dict[int, list[int]] = {}
    head = [-1] * len(names)
    for i, m in enumerate(match):  # depth-first order: a parent is seen before its children
        if not m:
            continue
        p = int(parents[i])
        head[i] = head[p] if p >= 0 and match[p] else i
        chains.setdefault(head[i], []).append(i)
    if chains:
        feet = [Foot(names[h], tuple(j), _side(names[h])) for h, j in chains.items()]
    else:
        has_child = np.zeros(len(names), dtype=bool)
        has_child[parents[parents >= 0]] = True
        has_child[0] = True  # the root is never a foot (in a one-bone skeleton it is the only leaf)
        leaves = np.nonzero(~has_child)[0]
        height = _bind_positions(skeleton)[leaves, 1]
        lowest = leaves[np.argsort(height, kind="stable")[:2]]
        feet = [Foot(names[i], (int(i),), "") for i in sorted(lowest)]
    order = {"left": 0, "right": 1, "": 2}
    return sorted(feet, key=lambda f: (order[f.side], f.joints[0]))


def _resolve_feet(skeleton: Skeleton, feet: Sequence[Any] | None) -> list[Foot]:
    if feet is None:
        return find_feet(skeleton)
    out = []
    for item in feet:
        if isinstance(item, Foot):
            out.append(item)
            continue
        group = [item] if isinstance(item, (str, int, np.integer)) else list(item)
        if not group:
            raise LociValueError("Expected each entry of `feet` to name at least one bone, got an empty group.")
        idx = tuple(skeleton.index(b) if isinstance(b, str) else int(b) for b in group)
        for i in idx:
            if not 0 <= i < skeleton.n_bones:
                raise LociValueError(f"Expected bone indices in [0, {skeleton.n_bones}), got {i}.")
        out.append(Foot(skeleton.names[idx[0]], idx, _side(skeleton.names[idx[0]])))
    return out


def _debounce(on: np.ndarray, min_frames: int) -> np.ndarray:
    """Fill gaps, then drop contacts, shorter than ``min_frames``; on : (n_frames,) bool."""
    on = on.copy()
    for value in (False, True):  # gaps first, then blips
        edges = np.flatnonzero(np.diff(np.concatenate([[False], on == value, [False]]).astype(np.int8)))
        starts, ends = edges[0::2], edges[1::2]
        for s, e in zip(starts, ends):
            inner = s > 0 and e < on.size  # a run touching the clip's ends may be longer than we see
            if e - s < min_frames and (inner or value):
                on[s:e] = not value
    return on


class _Mocap:
    __slots__ = ("skeleton", "clip")

    def __init__(self, skeleton, clip):
        self.skeleton = skeleton
        self.clip = clip


def foot_contacts(
    skeleton: Skeleton,
    clip: Any,
    feet: Sequence[Any] | None = None,
    height_threshold: float | None = None,
    speed_threshold: float | None = None,
    min_duration: float = 0.05,
    floor_window: float | None = 2.0,
) -> tuple[list[Foot], np.ndarray]:
    """Per-frame contact states, before they become markers.

    clip : a SampledClip of ``skeleton`` (rotations (n_frames, n_bones, 4), root_positions, frame_time)
    feet : None (find by name), or a sequence whose items are a bone name/index (one-joint foot),
        a sequence of names/indices (one foot, its first entry names the markers) or a :class:`Foot`
    Returns (feet, contact) with contact : ndarray, shape (n_frames, n_feet), bool.
    """
    rot = np.asarray(clip.rotations)
    if rot.ndim != 3 or rot.shape[1:] != (skeleton.n_bones, 4):
        raise LociValueError(f"Expected clip rotations of shape (n_frames, {skeleton.n_bones}, 4), got {rot.shape}.")
    found = _resolve_feet(skeleton, feet)
    if not found:
        raise LociValueError("No feet: pass `feet` (bone names) for a skeleton without foot/ankle/toe joints.")
    size = skeleton_size(skeleton, detect_motion_root(skeleton, clip))  # the moving figure, not a static top joint
    h_thr = 0.025 * size if height_threshold is None else float(height_threshold)
    v_thr = 0.3 * size if speed_threshold is None else float(speed_threshold)
    if not (h_thr > 0.0 and v_thr > 0.0):
        raise LociValueError(f"Expected positive thresholds, got height {h_thr!r} and speed {v_thr!r}.")
    ft = float(clip.frame_time)
    n = rot.shape[0]
    joints = sorted({j for f in found for j in f.joints})
    pos = forward_kinematics(_Mocap(skeleton, clip))[:, joints]
    height = pos[..., 1]
    if floor_window is None:
        floor = height.min(axis=0)
    else:
        half = int(round(0.5 * float(floor_window) / ft))
        floor = minimum_filter1d(height, size=2 * half + 1, axis=0, mode="nearest")
    low = height - floor <= h_thr
    if n >= 2:
        speed = np.linalg.norm(np.gradient(pos[..., [0, 2]], ft, axis=0), axis=-1)
    else:
        speed = np.zeros(height.shape)
    touching = low & (speed <= v_thr)
    col = {j: k for k, j in enumerate(joints)}
    min_frames = max(1, int(round(float(min_duration) / ft)))
    contact = np.zeros((n, len(found)), dtype=bool)
    for k, f in enumerate(found):  # a handful of feet
        on = np.any(touching[:, [col[j] for j in f.joints]], axis=1)
        contact[:, k] = _debounce(on, min_frames)
    return found, contact


def detect_foot_contacts(
    skeleton: Skeleton,
    clip: Any,
    feet: Sequence[Any] | None = None,
    height_threshold: float | None = None,
    speed_threshold: float | None = None,
    min_duration: float = 0.05,
    floor_window: float | None = 2.0,
) -> list[Marker]:
    """``foot_down`` / ``foot_up`` markers by the rule in the module docstring, sorted by time.

    With ``feet`` None, a skeleton without feet (or one with no extent, when a threshold is
    left to its default) gets no markers: ``[]``.

    height_threshold : float or None — file units (default ``0.025 * skeleton_size``)
    speed_threshold : float or None — file units per second (default ``0.3 * skeleton_size``)
    min_duration : float — seconds; shorter gaps and contacts are debounced away
    floor_window : float or None — seconds of the sliding window for each joint's floor height
    """
    if feet is None:
        if not find_feet(skeleton):
            return []
        if (height_threshold is None or speed_threshold is None) and not has_extent(skeleton):
            return []  # the default thresholds scale with a size of zero: nothing can be judged
    found, contact = foot_contacts(skeleton, clip, feet, height_threshold, speed_threshold, min_duration,
                                   floor_window)
    ft = float(clip.frame_time)
    markers = []
    for k, f in enumerate(found):
        change = np.diff(contact[:, k].astype(np.int8))
        markers += [Marker("foot_down", (i + 1) * ft, bone=f.bone) for i in np.flatnonzero(change == 1)]
        markers += [Marker("foot_up", (i + 1) * ft, bone=f.bone) for i in np.flatnonzero(change == -1)]
    markers.sort(key=lambda m: (m.time, m.name, m.bone))
    return markers
