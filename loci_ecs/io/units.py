"""Length units of loaded takes: measure a figure's standing height and guess the file's unit.

BVH and ASF/AMC carry no unit. ``detect_unit`` measures the figure (:func:`standing_height`: the
largest extent of its joints and End Sites over a few frames, any axis, so Z-up files measure
too; joints above the motion root, such as a static ``joint_Root`` left at the origin, are left
out) and picks the usual unit that brings it closest (in ratio) to ``TYPICAL_HEIGHT_M``, provided
the result lies in ``PLAUSIBLE_HEIGHT_M``. A figure no unit makes roughly human-sized (an
elephant, a giant) is reported as ``"unknown"`` with scale 1: it is not forced to a human height.
Small non-humans whose file is in metres (the Truebones crab) come out as metres, which they are.
The measured height is of the joints and End Sites, a few centimetres under the stature; a take
that crouches throughout measures shorter (the Bandai walks measure 1.29-1.51 m).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["UNITS", "TYPICAL_HEIGHT_M", "PLAUSIBLE_HEIGHT_M", "UnitGuess", "standing_height", "detect_unit"]

# (name, metres per file unit), in the order they are tried. "cmu" is the CMU/ASF convention
# (inches / 0.45) that cgspeed-style CMU conversions and their derivatives keep.
UNITS: tuple[tuple[str, float], ...] = (
    ("cm", 0.01), ("m", 1.0), ("mm", 0.001), ("in", 0.0254), ("cmu", 0.0254 / 0.45), ("dm", 0.1), ("ft", 0.3048),
)
TYPICAL_HEIGHT_M = 1.7  # joints + End Sites of a standing adult, metres
PLAUSIBLE_HEIGHT_M = (1.0, 2.6)  # a unit is accepted only if it puts the figure in this range


class UnitGuess(NamedTuple):
    """unit : a name from UNITS or "unknown"; scale : metres per file unit (1.0 when unknown);
    height : the measured standing height in file units; height_m : ``height * scale``."""
    unit: str
    scale: float
    height: float
    height_m: float


def standing_height(mocap: Any, n_frames: int = 8) -> float:
    """The figure's height in file units: the largest per-axis extent of its joints and End Sites,
    maximised over ``n_frames`` frames spread over the take (the bind pose when the clip is empty)."""
    from loci_ecs.fk import local_to_model
    from loci_ecs.math import quat_rotate
    from loci_ecs.motion.library import detect_motion_root

    sk, clip = mocap.skeleton, mocap.clip
    frames = np.unique(np.linspace(0, clip.n_frames - 1, max(1, int(n_frames))).round().astype(np.int64))
    trans = None if clip.translations is None else clip.translations[frames]
    mr, mp = local_to_model(sk, clip.rotations[frames], trans, clip.root_positions[frames])
    m = detect_motion_root(sk, clip)
    keep = np.ones(sk.n_bones, dtype=bool)
    b = int(sk.parents[m])
    while b >= 0:  # the chain above the motion root
        keep[b] = False
        b = int(sk.parents[b])
    pts = [mp[:, keep]]
    for i, off in getattr(mocap, "end_sites", {}).items():
        pts.append((mp[:, int(i)] + quat_rotate(mr[:, int(i)], np.broadcast_to(off, mp[:, int(i)].shape)))[:, None])
    allp = np.concatenate(pts, axis=1)
    return float(np.ptp(allp, axis=1).max())


def detect_unit(mocap: Any) -> UnitGuess:
    """Guess the length unit of a loaded take from its standing height (module docstring)."""
    h = standing_height(mocap)
    lo, hi = PLAUSIBLE_HEIGHT_M
    best = None
    for name, s in UNITS:
        hm = h * s
        if lo <= hm <= hi:
            score = abs(np.log(hm / TYPICAL_HEIGHT_M))
            if best is None or score < best[0] - 1e-12:
                best = (score, name, s)
    if best is None:
        return UnitGuess("unknown", 1.0, h, h)
    return UnitGuess(best[1], best[2], h, h * best[2])
