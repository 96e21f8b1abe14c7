"""Foot-skate cleanup at packing time: planted foot joints stay where they landed.

Motion capture rarely holds a planted foot perfectly still: marker noise, soft tissue and the
solver's fit let it slide a few millimetres per frame (ACCAD's Female1 C03 run about 4 mm per
60 Hz frame at 1.7 m during its contacts). Blending two such takes adds their slides. This module
removes the slide from the clip itself, once, when the library packs it (Kovar, Schreiner and
Gleicher 2002, "Footskate cleanup for motion capture editing", reduced to per-joint pins and an
analytic leg solve), so nothing changes at run time.

1. **Pins.** World joint positions come from FK of the clip as captured (root track included).
   A foot joint (:func:`loci_ecs.contacts.find_feet`: ankle and toe) is *low* on a frame when it
   is within ``PIN_HEIGHT`` of the skeleton size of its lowest height
   within ``floor_window`` seconds, and *slow* when its ground-plane speed towards the previous
   or the next frame (the slower) is under ``PIN_SPEED`` sizes per second. Each run of low
   and slow frames (at least two) is a *pin*, grown by up to ``PIN_EXTEND`` seconds either side
   while the joint stays low, so it also covers the landing and the lift-off. The pin sits at the
   joint's mean ground-plane (X, Z) position over its slow frames. Pins never change heights.
2. **Targets.** ``lerp(captured, pin, w)`` with ``w`` 1 on the pin, easing to 0 by a smoothstep
   over ``ramp`` seconds on either side, so the joint slows into its spot and out of it without a
   jump. Overlapping ramps are weight-averaged.
3. **Loops.** A clip played looped (``loop=True``: frame ``F - 1`` is the seam, equal to frame 0)
   is pinned on a timeline unrolled over three periods (the neighbouring periods moved by the
   clip's own root displacement and turn over one period), so a contact across the seam is one pin.
4. **Solve.** Per frame and leg, the ankle goes to its target (the toe's offset when only the toe
   is planted, i.e. heel-off) by the analytic two-bone solve of :mod:`loci_ecs.ik.twobone` (hip and
   knee, animated bend plane kept; a target out of reach is moved back towards the captured ankle
   until the bent leg reaches it, so a pin never lifts a foot), and the foot keeps its captured
   world orientation, turned by the shortest arc that points it at the toe's target. Only the
   hip, knee and ankle rotations of the legs change (and the root height, step 5); the root's
   ground track, so root motion, is untouched.
5. **Level floor.** Capture floors are not always level (in ACCAD's Female1 B03 walk the planted
   feet rise about 7 cm over the take, so a looped walk climbs and the issue's contact test,
   against one floor height, finds few contacts). With ``level`` (the default) the pins' heights
   (each joint's against its median pin height) are fitted with a line over the clip; when it
   rises more than ``LEVEL_TOLERANCE`` of the skeleton size over the clip and explains at least
   ``LEVEL_FIT`` of their variance (not a jump or a climb), the root height is lowered along that
   line (about the clip's middle), so the contacts land at one height.
6. **Never worse.** When the cleaned clip slides more than the take by :func:`foot_skate` (its
   contacts misread, e.g. a shuffle the rule sees as pins), the take is kept as it was and the
   report says 0 pins.

:func:`foot_skate` measures the quantity the cleanup removes (mean ground-plane travel per frame of
planted joints, in clip units per 60 Hz frame) so a report can give it before and after.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.ndimage import minimum_filter1d

from loci_ecs.errors import LociValueError
from loci_ecs.fk import local_to_model
from loci_ecs.ik._vec import _J, any_orthogonal, dot, load3, load4, norm, qarc, qconj, qmul, qrot, store4, sub, unit
from loci_ecs.ik.twobone import solve_two_bone
from loci_ecs.math import heading_angle, quat_conjugate, quat_from_axis_angle, quat_normalize, quat_rotate
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = ["PIN_HEIGHT", "PIN_SPEED", "PIN_RAMP", "PIN_EXTEND", "LEVEL_TOLERANCE", "SkateReport", "foot_skate", "floor_rise", "clean_foot_skate"]

PIN_HEIGHT = 0.015  # of the skeleton size (2.6 cm at 1.7 m)
PIN_SPEED = 0.35  # skeleton sizes per second (0.6 m/s at 1.7 m)
PIN_RAMP = 0.1  # seconds of ease in and out around a pin
PIN_EXTEND = 0.05  # seconds a pin may grow past its slow frames while the joint is low
LEVEL_TOLERANCE = 0.005  # of the skeleton size: a floor rising less than this over a clip is left alone
LEVEL_FIT = 0.5  # the least share of the pin heights' variance a sloping floor must explain
_MIN_FRAMES = 2
_REACH = 0.998  # of a leg's length: the farthest an ankle target may be from its hip


@dataclass(frozen=True)
class SkateReport:
    """Mean ground-plane slide of planted foot joints per 60 Hz frame (clip units), before and after."""

    before: float
    after: float
    pins: int

    def describe(self, size: float) -> str:
        k = 1700.0 / size  # mm at 1.7 m
        return f"foot skate {self.before * k:.2f} -> {self.after * k:.2f} mm per frame ({self.pins} pins)"


@dataclass(frozen=True)
class _Leg:
    hip: int
    knee: int
    ankle: int
    toe: int  # -1: no toe joint


def _legs(skeleton: Skeleton) -> list[_Leg]:
    from loci_ecs.contacts import find_feet

    legs = []
    par = skeleton.parents
    for f in find_feet(skeleton):
        ankle = int(f.joints[0])
        knee = int(par[ankle])
        hip = int(par[knee]) if knee > 0 else -1
        if hip <= 0:  # the chain needs a parent above the hip (the pelvis) to be a leg
            continue
        toe = int(f.joints[1]) if len(f.joints) > 1 else -1
        legs.append(_Leg(hip, knee, ankle, toe))
    return legs


def _world(skeleton: Skeleton, clip: SampledClip) -> tuple[np.ndarray, np.ndarray]:
    tr = clip.translations
    if tr is not None:
        tr = np.array(tr, dtype=np.float64)
        tr[:, 0] = clip.root_positions
    return local_to_model(skeleton, quat_normalize(np.asarray(clip.rotations, np.float64)), tr,
                          np.asarray(clip.root_positions, np.float64))


def _planted(xz: np.ndarray, y: np.ndarray, ft: float, size: float, floor_window: float) -> tuple[np.ndarray, np.ndarray]:
    """(low (F, J) bool, slow (F, J) bool) (module docstring, 1)."""
    half = max(1, int(round(0.5 * floor_window / ft)))
    floor = minimum_filter1d(y, size=2 * half + 1, axis=0, mode="nearest")
    step = np.linalg.norm(np.diff(xz, axis=0), axis=-1) / ft  # (F - 1, J)
    edge = np.full((1,) + step.shape[1:], np.inf)
    speed = np.minimum(np.concatenate([edge, step]), np.concatenate([step, edge]))  # the slower side
    return y - floor <= PIN_HEIGHT * size, speed <= PIN_SPEED * size


def _runs(on: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of the True runs of a 1-D bool array."""
    d = np.diff(np.concatenate(([0], on.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _pins(low: np.ndarray, slow: np.ndarray, extend: int) -> list[tuple[int, int]]:
    """[start, end) of one joint's pins: runs of low and slow frames (at least ``_MIN_FRAMES``),
    grown by up to ``extend`` frames either side while the joint stays low (its landing and its
    lift-off); pins that then touch are merged."""
    pins: list[tuple[int, int]] = []
    n = low.shape[0]
    for s, e in _runs(low & slow):
        if e - s < _MIN_FRAMES:
            continue
        s2, e2 = s, e
        while s2 > 0 and low[s2 - 1] and s - s2 < extend:
            s2 -= 1
        while e2 < n and low[e2] and e2 - e < extend:
            e2 += 1
        if pins and s2 <= pins[-1][1]:
            s2 = pins.pop()[0]
        pins.append((s2, e2))
    return pins


def _offsets(xz: np.ndarray, pins: list[tuple[int, int]], slow: np.ndarray, ramp: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground-plane target offsets (F, 2) of one joint and its pin weight (F,) (module docstring, 2).

    The target is ``lerp(captured, pin, w)``: ``w`` is 1 on a pin and eases to 0 over ``ramp``
    frames on either side, so the joint slows into its pin and out of it without a jump.
    """
    n = xz.shape[0]
    acc = np.zeros((n, 2))
    wsum = np.zeros(n)
    idx = np.arange(n)
    for s, e in pins:
        still = slow[s:e]
        pin = xz[s:e][still].mean(axis=0)
        dist = np.maximum(s - idx, idx - (e - 1)).clip(min=0)
        x = np.clip(1.0 - dist / (ramp + 1.0), 0.0, 1.0)
        w = x * x * (3.0 - 2.0 * x)
        acc += w[:, None] * (pin[None] - xz)
        wsum += w
    return acc / np.maximum(wsum, 1.0)[:, None], np.minimum(wsum, 1.0)


def _period_transform(root_rot: np.ndarray, root_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn (quaternion about +Y) and ground-plane shift taking frame 0's heading frame to frame F - 1's."""
    yaw = np.unwrap(heading_angle(root_rot))
    turn = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), float(yaw[-1] - yaw[0]))
    p0 = root_pos[0].copy()
    p1 = root_pos[-1].copy()
    p0[1] = p1[1] = 0.0
    return turn, p1 - quat_rotate(turn, p0)


def _unrolled(pos: np.ndarray, turn: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """(3N + 1, J, 3) joint positions over three periods of a loop with N = F - 1 (module docstring, 3)."""
    body = pos[:-1]
    inv = quat_conjugate(turn)
    before = quat_rotate(inv, body - shift)
    after = quat_rotate(turn, body) + shift
    last = quat_rotate(turn, after[:1]) + shift
    return np.concatenate([before, body, after, last])


def _foot_joints(legs: list) -> list:
    """The ankle and (where there is one) toe joint of each leg, in leg order."""
    return [j for lg in legs for j in ((lg.ankle, lg.toe) if lg.toe >= 0 else (lg.ankle,))]


def _planted_joints(skeleton: Skeleton, clip: SampledClip, floor_window: float,
                    min_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """World positions (F, J, 3) of the legs' ankle and toe joints as captured, and their low and
    slow flags (:func:`_planted`); None without foot joints or with fewer than ``min_frames``."""
    from loci_ecs.contacts import skeleton_size

    joints = _foot_joints(_legs(skeleton))
    if not joints or clip.n_frames < min_frames:
        return None
    _, pos = _world(skeleton, clip)
    p = pos[:, joints]
    low, slow = _planted(p[..., [0, 2]], p[..., 1], float(clip.frame_time), skeleton_size(skeleton), floor_window)
    return p, low, slow


def foot_skate(skeleton: Skeleton, clip: SampledClip, floor_window: float = 2.0) -> float:
    """Mean ground-plane travel per 60 Hz frame of planted foot joints (clip units; 0 when none)."""
    got = _planted_joints(skeleton, clip, floor_window, 3)
    if got is None:
        return 0.0
    p, low, slow = got
    ft = float(clip.frame_time)
    on = low & slow
    step = np.zeros(on.shape)
    step[1:] = np.linalg.norm(np.diff(p[..., [0, 2]], axis=0), axis=-1)
    ok = on.copy()
    ok[0] = False
    return float(step[ok].mean() * (1.0 / 60.0) / ft) if ok.any() else 0.0


def clean_foot_skate(skeleton: Skeleton, clip: SampledClip, loop: bool = False, ramp: float = PIN_RAMP,
                     floor_window: float = 2.0, level: bool = True) -> tuple[SampledClip, SkateReport]:
    """``clip`` with its planted foot joints pinned (module docstring) and a :class:`SkateReport`.

    loop : the clip is played looped (its last frame is the seam); ramp : seconds of ease in and
    out; level : also level a sloping capture floor (module docstring, 5). Returns the same clip
    object (and an all-zero report) when the skeleton has no legs.
    """
    from loci_ecs.contacts import skeleton_size

    if not isinstance(clip, SampledClip):
        raise LociValueError(f"Expected a SampledClip, got {type(clip).__name__}.")
    if not (np.isfinite(ramp) and ramp >= 0.0):
        raise LociValueError(f"Expected a pin ramp >= 0 s, got {ramp!r}.")
    legs = _legs(skeleton)
    if not legs or clip.n_frames < 4:
        return clip, SkateReport(0.0, 0.0, 0)
    before = foot_skate(skeleton, clip, floor_window)
    original = clip
    ft = float(clip.frame_time)
    size = skeleton_size(skeleton)
    wrot, wpos = _world(skeleton, clip)
    n = clip.n_frames
    joints = _foot_joints(legs)
    p = wpos[:, joints]
    if loop:
        turn, shift = _period_transform(np.asarray(clip.rotations[:, 0], np.float64), wpos[:, 0])
        p = _unrolled(p, turn, shift)
        lo = n - 1
    else:
        lo = 0
    low, slow = _planted(p[..., [0, 2]], p[..., 1], ft, size, floor_window)
    ramp_frames = int(round(ramp / ft))
    off = np.zeros((n, len(joints), 2))
    weight = np.zeros((n, len(joints)))
    pins = 0
    heights = []  # (frame in the clip, pin height above the joint's median pin height)
    for k in range(len(joints)):
        found = _pins(low[:, k], slow[:, k], int(round(PIN_EXTEND / ft)))
        o, w = _offsets(p[:, k, [0, 2]], found, slow[:, k], ramp_frames)
        off[:, k], weight[:, k] = o[lo:lo + n], w[lo:lo + n]
        mine = [(s, e) for s, e in found if lo <= s < lo + n - int(loop)]
        pins += len(mine)
        heights += _pin_heights(p[:, k, 1], slow[:, k], mine, lo)
    slope = _floor_slope(heights, n, LEVEL_TOLERANCE * size) if level else 0.0
    if slope != 0.0:  # a capture floor that rises or falls: level it by the root height (docstring, 5)
        root = np.array(clip.root_positions, dtype=np.float64)
        root[:, 1] -= slope * (np.arange(n) - 0.5 * (n - 1))
        clip = dataclasses.replace(clip, root_positions=root)
        wrot, wpos = _world(skeleton, clip)
    rot = quat_normalize(np.array(clip.rotations, dtype=np.float64))
    col = {j: k for k, j in enumerate(joints)}
    par = skeleton.parents
    offsets = np.asarray(skeleton.rest_offsets, np.float64)
    if clip.translations is not None:
        local_t = np.array(clip.translations, np.float64)
    else:
        local_t = np.broadcast_to(offsets, (n,) + offsets.shape).copy()
    for lg in legs:
        a = col[lg.ankle]
        t = col[lg.toe] if lg.toe >= 0 else a
        _solve_leg(rot, wrot, wpos, local_t, int(par[lg.hip]), lg.hip, lg.knee, lg.ankle, lg.toe,
                   off[:, a], weight[:, a], off[:, t], weight[:, t], _hinge(wrot, wpos, lg))
    out = dataclasses.replace(clip, rotations=rot)
    after = foot_skate(skeleton, out, floor_window)
    if after > before:  # pins that do not help (contacts the rule misreads): keep the take (docstring, 6)
        return original, SkateReport(before, before, 0)
    return out, SkateReport(before, after, pins)


def _pin_heights(y: np.ndarray, slow: np.ndarray, pins: list, lo: int) -> list:
    """[(frame in the clip, height above the joint's median pin height)] of one joint's pins."""
    hk = [(float(np.flatnonzero(slow[s:e]).mean() + s - lo), float(y[s:e][slow[s:e]].mean())) for s, e in pins]
    if not hk:
        return []
    mid = float(np.median([h for _, h in hk]))
    return [(t, h - mid) for t, h in hk]


def floor_rise(skeleton: Skeleton, clip: SampledClip, floor_window: float = 2.0) -> float:
    """How far the planted feet rise over the clip (clip units; the fitted line of step 5, whatever
    its size), 0 when the pins do not span half the clip."""
    got = _planted_joints(skeleton, clip, floor_window, 4)
    if got is None:
        return 0.0
    p, low, slow = got
    ft = float(clip.frame_time)
    heights = []
    for k in range(p.shape[1]):
        heights += _pin_heights(p[:, k, 1], slow[:, k], _pins(low[:, k], slow[:, k], int(round(PIN_EXTEND / ft))), 0)
    return _floor_slope(heights, clip.n_frames, 0.0) * (clip.n_frames - 1)


def _floor_slope(heights: list, n: int, tol: float) -> float:
    """Least-squares slope (clip units per frame) of pin heights over the clip; 0 when the pins span
    less than half the clip, the line explains less than ``LEVEL_FIT`` of their variance, or the
    fitted rise over the whole clip is within ``tol``."""
    if len(heights) < 3:
        return 0.0
    t = np.array([x for x, _ in heights])
    h = np.array([y for _, y in heights])
    if t.max() - t.min() < 0.5 * (n - 1):
        return 0.0
    slope, icept = np.polyfit(t, h, 1)
    resid = h - (slope * t + icept)
    if np.sum(resid ** 2) > (1.0 - LEVEL_FIT) * np.sum((h - h.mean()) ** 2):
        return 0.0  # pin heights that a line does not explain (jumps, stairs): no slope to level
    return float(slope) if abs(slope) * (n - 1) > tol else 0.0


def _hinge(wrot: np.ndarray, wpos: np.ndarray, lg: _Leg) -> np.ndarray:
    """The knee's mean bend axis in the hip's frame (the solve's fallback plane near a straight leg)."""
    a, b, c = wpos[:, lg.hip], wpos[:, lg.knee], wpos[:, lg.ankle]
    cr = np.cross(b - a, c - b)
    local = quat_rotate(quat_conjugate(wrot[:, lg.hip]), cr)
    m = local.sum(axis=0)
    nm = np.linalg.norm(m)
    return m / nm if nm > 1e-12 else np.array([1.0, 0.0, 0.0])


@njit(**_J)
def _reachable(a, b, c, at):
    """``at`` moved back towards the captured ankle ``c`` until the leg (hip a, knee b) reaches it
    bent (within ``_REACH`` of its length), so an out-of-reach pin never lifts the foot."""
    r = _REACH * (norm(sub(b, a)) + norm(sub(c, b)))
    d0 = sub(c, a)
    dd = sub(at, c)
    k0 = dot(d0, d0) - r * r
    if dot(sub(at, a), sub(at, a)) <= r * r:
        return at
    if k0 >= 0.0:
        return c
    k2 = dot(dd, dd)
    k1 = dot(d0, dd)
    s = (-k1 + math.sqrt(k1 * k1 - k2 * k0)) / k2
    return (c[0] + s * dd[0], c[1] + s * dd[1], c[2] + s * dd[2])


@njit(**_J)
def _solve_leg(rot, wrot, wpos, local_t, pelvis, hip, knee, ankle, toe, off_a, w_a, off_t, w_t, hinge):
    """Per frame: hip and knee solved so the ankle reaches its target, the foot aimed at the toe's.

    off_a, off_t : (F, 2) ground-plane offsets of the ankle's and the toe's targets; w_a, w_t : (F,)
    their pin weights. An ankle that is not fully pinned follows the toe's offset by the rest
    (heel-off: the foot pivots about the planted toe), so a planted toe is met exactly.
    """
    hinge_t = (hinge[0], hinge[1], hinge[2])
    zero = (0.0, 0.0, 0.0)
    for f in range(rot.shape[0]):
        wt = w_t[f] if toe >= 0 else 0.0
        if w_a[f] <= 0.0 and wt <= 0.0:
            continue
        a = load3(wpos, f, hip)
        b = load3(wpos, f, knee)
        c = load3(wpos, f, ankle)
        ox = w_a[f] * off_a[f, 0] + (1.0 - w_a[f]) * (off_t[f, 0] if wt > 0.0 else 0.0)
        oz = w_a[f] * off_a[f, 1] + (1.0 - w_a[f]) * (off_t[f, 1] if wt > 0.0 else 0.0)
        at = _reachable(a, b, c, (c[0] + ox, c[1], c[2] + oz))
        w_ankle = load4(wrot, f, ankle)
        lu, lm, wm, nb, nc = solve_two_bone(
            a, b, c, load4(wrot, f, pelvis), load4(wrot, f, hip), load4(wrot, f, knee), load4(rot, f, hip),
            load4(rot, f, knee), load3(local_t, f, knee), load3(local_t, f, ankle), at, zero, hinge_t, 0.999, 1.0)
        store4(rot, f, hip, lu)
        store4(rot, f, knee, lm)
        wa = w_ankle
        if wt > 0.0:
            t0 = load3(wpos, f, toe)
            tt = (t0[0] + off_t[f, 0], t0[1], t0[2] + off_t[f, 1])
            u0 = unit(qrot(w_ankle, load3(local_t, f, toe)), (0.0, 0.0, 1.0))
            u1 = unit(sub(tt, nc), u0)
            wa = qmul(qarc(u0, u1, any_orthogonal(u0)), w_ankle)
        store4(rot, f, ankle, qmul(qconj(wm), wa))
