"""Interpolation between rotation keys: nlerp, slerp and a C1 cubic (cumulative Bezier form).

Keys are ``times (K,)`` strictly increasing, ``rotations (K, B, 4)`` made hemisphere-continuous
(``dot(q_k, q_k+1) >= 0``) and ``roots (K, 3)``.

Cubic. Each segment ``[t_i, t_i+1]`` (length ``h``) is the quaternion Bezier curve in cumulative
form (Kim, Kim & Shin 1995): ``q(u) = q_i exp(w1 b1(u)) exp(w2 b2(u)) exp(w3 b3(u))`` with
``b1 = 1 - (1-u)^3``, ``b2 = 3u^2 - 2u^3``, ``b3 = u^3``. With ``v_i`` the body-frame velocity at
key i in log units (half-angle vector per second), ``w1 = h v_i / 3`` and ``w3 = h v_i+1 / 3``, and
``w2`` closes the segment onto ``q_i+1``. The curve passes through every key and its angular
velocity at a key is ``2 v_i`` from both sides, so it is continuous across keys. ``v_i`` is the
derivative of the parabola through the neighbouring keys (non-uniform Catmull-Rom); the end keys
use the one-sided slope. Root positions use the cubic Hermite spline with the same tangents.

These are numpy routines for authoring-rate sampling (one time at a time, float64); the frame
loop samples packed clips with :mod:`loci_ecs.kernels`.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import numpy as np

from loci_ecs.math import quat_conjugate, quat_multiply, quat_normalize, quat_slerp

__all__ = ["make_continuous", "quat_log", "quat_exp", "CubicTable", "find_segment", "interpolate_keys"]


def make_continuous(rotations: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so consecutive quaternions satisfy ``dot >= 0``. (K, ..., 4) -> copy."""
    q = np.array(rotations, dtype=np.float64)
    if q.shape[0] < 2:
        return q
    d = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumsum(d < 0.0, axis=0) % 2
    q[1:] *= np.where(flips == 1, -1.0, 1.0)[..., None]
    return q


def quat_log(q: np.ndarray) -> np.ndarray:
    """Log of unit quaternions (..., 4) as half-angle vectors (..., 3) (shortest: w made >= 0)."""
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    half = np.arctan2(s, q[..., 3:4])
    scale = np.where(s > 1e-12, half / np.where(s > 1e-12, s, 1.0), 1.0)
    return v * scale


def quat_exp(r: np.ndarray) -> np.ndarray:
    """Exp of half-angle vectors (..., 3) -> unit quaternions (..., 4)."""
    th = np.linalg.norm(r, axis=-1, keepdims=True)
    k = np.where(th > 1e-12, np.sin(th) / np.where(th > 1e-12, th, 1.0), 1.0)
    return np.concatenate([r * k, np.cos(th)], axis=-1)


class CubicTable:
    """Per-segment control vectors of the C1 quaternion cubic and the root Hermite tangents.

    times : (K,) ; rotations : (K, B, 4) hemisphere-continuous ; roots : (K, 3)
    w1, w2, w3 : (K-1, B, 3) ; root_tangents : (K, 3) (units per second)
    """

    def __init__(self, times: np.ndarray, rotations: np.ndarray, roots: np.ndarray):
        t = np.asarray(times, dtype=np.float64)
        q = np.asarray(rotations, dtype=np.float64)
        p = np.asarray(roots, dtype=np.float64)
        k = t.shape[0]
        self.times, self.rotations, self.roots = t, q, p
        if k < 2:
            self.w1 = self.w2 = self.w3 = np.zeros((0,) + q.shape[1:-1] + (3,))
            self.root_tangents = np.zeros_like(p)
            return
        h = np.diff(t)  # (K-1,)
        rel = quat_multiply(quat_conjugate(q[:-1]), q[1:])
        slope = quat_log(rel) / h[:, None, None]  # (K-1, B, 3) body-frame log velocity per segment
        pslope = np.diff(p, axis=0) / h[:, None]
        v = np.empty(q.shape[:-1] + (3,))
        m = np.empty_like(p)
        v[0], v[-1] = slope[0], slope[-1]
        m[0], m[-1] = pslope[0], pslope[-1]
        if k > 2:
            hl, hr = h[:-1], h[1:]
            wl = (hr / (hl + hr))[:, None, None]
            # parabola through three keys: (h_r s_l + h_l s_r) / (h_l + h_r)
            v[1:-1] = wl * slope[:-1] + (1.0 - wl) * slope[1:]
            m[1:-1] = wl[:, :, 0] * pslope[:-1] + (1.0 - wl[:, :, 0]) * pslope[1:]
        self.w1 = v[:-1] * (h[:, None, None] / 3.0)
        self.w3 = v[1:] * (h[:, None, None] / 3.0)
        e1 = quat_exp(-self.w1)
        e3 = quat_exp(-self.w3)
        self.w2 = quat_log(quat_multiply(quat_multiply(e1, rel), e3))
        self.root_tangents = m

    def evaluate(self, i: int, u: float) -> tuple[np.ndarray, np.ndarray]:
        """Rotations (B, 4) and root (3,) at fraction ``u`` of segment ``i``."""
        b1 = 1.0 - (1.0 - u) ** 3
        b2 = 3.0 * u * u - 2.0 * u ** 3
        b3 = u ** 3
        q = self.rotations[i]
        q = quat_multiply(q, quat_exp(self.w1[i] * b1))
        q = quat_multiply(q, quat_exp(self.w2[i] * b2))
        q = quat_multiply(q, quat_exp(self.w3[i] * b3))
        h = self.times[i + 1] - self.times[i]
        h00 = 2 * u ** 3 - 3 * u * u + 1
        h10 = u ** 3 - 2 * u * u + u
        h01 = -2 * u ** 3 + 3 * u * u
        h11 = u ** 3 - u * u
        p = (h00 * self.roots[i] + h10 * h * self.root_tangents[i] + h01 * self.roots[i + 1]
             + h11 * h * self.root_tangents[i + 1])
        return quat_normalize(q), p


def find_segment(times: np.ndarray, t: float) -> tuple[int, float]:
    """(i, u): segment ``[times[i], times[i+1]]`` holding ``t`` (clamped to the keys) and its fraction."""
    k = times.shape[0]
    if k < 2 or t <= times[0]:
        return 0, 0.0
    if t >= times[-1]:
        return k - 2, 1.0
    i = int(np.searchsorted(times, t, side="right")) - 1
    i = min(max(i, 0), k - 2)
    return i, float((t - times[i]) / (times[i + 1] - times[i]))


def interpolate_keys(times, rotations, roots, t: float, kind: str, out_rotations, out_root,
                     cubic: CubicTable | None = None) -> None:
    """Write the pose at time ``t`` between keys into ``out_rotations (B, 4)`` and ``out_root (3,)``."""
    if times.shape[0] == 1:
        out_rotations[...] = rotations[0]
        out_root[...] = roots[0]
        return
    i, u = find_segment(times, t)
    if kind == "cubic":
        if cubic is None:
            raise LociValueError("Cubic interpolation needs its CubicTable.")
        q, p = cubic.evaluate(i, u)
    else:
        a, b = rotations[i], rotations[i + 1]
        if kind == "slerp":
            q = quat_slerp(a, b, np.full(a.shape[:-1], u))
        else:
            q = quat_normalize((1.0 - u) * a + u * b)
        p = (1.0 - u) * roots[i] + u * roots[i + 1]
    out_rotations[...] = q
    out_root[...] = p
