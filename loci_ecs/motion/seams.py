"""Loop seams: how well a clip loops, and closing a bad seam at packing time.

A looping clip plays frame ``F - 1`` and then frame 0 (the library's convention: the last frame
*is* the seam, equal to the first in a perfect loop). Mocap takes are rarely cut that way: in
ACCAD's Female1 B03 Walk1 the whole figure drops ~17 cm at every loop because the capture floor
rises over the take. This module measures the seam and, when asked, closes it.

Measure (:func:`measure_seam`): ``pose_error`` is the largest angle (radians) between the first
and last frame's local rotation of any bone (the root's rotation with its heading removed, as
packed for root motion), ``height_error`` the root height difference (last minus first, in
the clip's units). Each is compared with the clip's own largest per-frame change
(``max_step_angle``, ``max_step_height``): a seam is *bad* when either error exceeds ``factor``
(default :data:`SEAM_FACTOR`) times that step, i.e. the loop jumps by more than the clip ever
moves in one frame.

Trim (:func:`trim_to_cycles`): a take that holds a whole number of gait cycles loops with its
footfalls in order; one that holds 1.5 cycles (ACCAD's C03 run: left, right, left) plays two
lefts in a row at every loop, which no cross-fade hides and which breaks sync groups. Trimming
keeps the frames from the first ``foot_down`` to the last ``foot_down`` that completes a whole
number of the clip's own footfall patterns (left, right), so the clip starts on a footfall.

Close (:func:`close_seam`): over the last ``window`` seconds (default :data:`SEAM_WINDOW`) the
seam's offset is cross-faded in, so the last frame becomes the first: bone ``b`` of frame
``k`` becomes ``slerp(1, q0_b * conj(qL_b), s_k) * q_kb`` and the root height ``y_k + s_k (y_0 -
y_L)``, with ``s`` a smoothstep from 0 (window start) to 1 (last frame). Planar root motion (the
root track) is untouched. The work is done once, when the library packs the clip, so the seam
costs nothing at run time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loci_ecs.errors import LociValueError
from loci_ecs.math import quat_conjugate, quat_multiply, quat_normalize

__all__ = ["SEAM_WINDOW", "SEAM_FACTOR", "SeamReport", "measure_seam", "close_seam", "trim_to_cycles"]

SEAM_WINDOW = 0.2  # seconds
SEAM_FACTOR = 1.5


@dataclass(frozen=True)
class SeamReport:
    """How a clip loops (see the module docstring); angles in radians, heights in clip units."""

    pose_error: float
    height_error: float
    max_step_angle: float
    max_step_height: float
    closed: bool = False  # the library blended this clip's seam

    def bad(self, factor: float = SEAM_FACTOR) -> bool:
        """True when the seam jumps by more than ``factor`` times the clip's largest frame step."""
        return bool(self.pose_error > factor * self.max_step_angle + 1e-9
                    or abs(self.height_error) > factor * self.max_step_height + 1e-9)

    def describe(self) -> str:
        return (f"seam {np.degrees(self.pose_error):.2f} deg / height {self.height_error:+.4g} "
                f"(largest frame step {np.degrees(self.max_step_angle):.2f} deg / {self.max_step_height:.4g})"
                + (", closed" if self.closed else (", bad" if self.bad() else "")))


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.abs(np.sum(a * b, axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def measure_seam(rotations: np.ndarray, root_positions: np.ndarray) -> SeamReport:
    """Seam of one clip. rotations : (F, B, 4) local rotations; root_positions : (F, 3)."""
    q = np.asarray(rotations, dtype=np.float64)
    p = np.asarray(root_positions, dtype=np.float64)
    if q.ndim != 3 or q.shape[-1] != 4 or p.shape != (q.shape[0], 3):
        raise LociValueError(f"Expected rotations (F, B, 4) and root_positions (F, 3), got {q.shape} and {p.shape}.")
    if q.shape[0] < 2:
        return SeamReport(0.0, 0.0, 0.0, 0.0)
    step_a = float(_angles(q[1:], q[:-1]).max())
    step_h = float(np.abs(np.diff(p[:, 1])).max())
    return SeamReport(float(_angles(q[0], q[-1]).max()), float(p[-1, 1] - p[0, 1]), step_a, step_h)


def _slerp_identity(q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``q ** s`` for unit quaternions q (..., 4) (shortest arc) and weights s broadcast over (...)."""
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    w = np.clip(q[..., 3], -1.0, 1.0)
    half = np.arccos(w)
    sin_half = np.sin(half)
    axis = np.where(sin_half[..., None] > 1e-12, q[..., :3] / np.maximum(sin_half, 1e-12)[..., None], 0.0)
    a = half * s
    return np.concatenate([axis * np.sin(a)[..., None], np.cos(a)[..., None]], axis=-1)


def close_seam(rotations: np.ndarray, root_positions: np.ndarray, frame_time: float,
               window: float = SEAM_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Cross-fade the seam offset into the last ``window`` seconds; returns new (rotations, root_positions).

    rotations : (F, B, 4); root_positions : (F, 3); float64 copies come back, the last frame equal
    to the first in rotation and root height (module docstring).
    """
    q = np.asarray(rotations, dtype=np.float64)
    p = np.array(root_positions, dtype=np.float64)
    w = float(window)
    ft = float(frame_time)
    if not (np.isfinite(w) and w > 0.0):
        raise LociValueError(f"Expected a seam window > 0 s, got {window!r}.")
    n = q.shape[0]
    if n < 3:
        return q.copy(), p
    k = min(max(int(round(w / ft)), 1), n - 2)  # frames over which the offset fades in
    x = np.arange(1, k + 1) / k  # 1/k .. 1 at the last frame
    s = x * x * (3.0 - 2.0 * x)
    delta = quat_normalize(quat_multiply(q[0], quat_conjugate(q[-1])))  # (B, 4)
    out = q.copy()
    part = _slerp_identity(np.broadcast_to(delta, (k,) + delta.shape), s[:, None])
    out[n - k:] = quat_normalize(quat_multiply(part, q[n - k:]))
    out[-1] = q[0]
    p[n - k:, 1] += s * (p[0, 1] - p[-1, 1])
    return out, p


def trim_to_cycles(clip, marker: str = "foot_down"):
    """``clip`` (a SampledClip) cut to whole footfall cycles (module docstring), or ``clip`` itself
    when it has fewer than one whole cycle of ``marker`` markers or already starts and ends on one.

    Returns (clip, (t0, t1)): the kept window in the original clip's seconds.
    """
    import dataclasses

    pts = sorted((m.time, m.bone) for m in clip.markers if m.name == marker)
    ft = float(clip.frame_time)
    if not pts:
        return clip, (0.0, clip.duration)
    bones = [b for _, b in pts]
    period = len(set(bones))
    if any(bones[i] != bones[i % period] for i in range(len(bones))):
        return clip, (0.0, clip.duration)  # not one repeating footfall order: leave it alone
    n_cycles = (len(pts) - 1) // period
    if n_cycles < 1:
        return clip, (0.0, clip.duration)
    f0 = int(round(pts[0][0] / ft))
    f1 = int(round(pts[n_cycles * period][0] / ft))
    if f1 - f0 < 3 or (f0 == 0 and f1 == clip.n_frames - 1):
        return clip, (0.0, clip.duration)
    t0, t1 = f0 * ft, f1 * ft
    markers = [dataclasses.replace(m, time=min(max(m.time - t0, 0.0), t1 - t0)) for m in clip.markers
               if t0 - 1e-9 <= m.time < t1 - 1e-9]
    tr = None if clip.translations is None else clip.translations[f0:f1 + 1]
    out = dataclasses.replace(clip, rotations=clip.rotations[f0:f1 + 1], root_positions=clip.root_positions[f0:f1 + 1],
                              translations=tr, markers=markers)
    return out, (t0, t1)
