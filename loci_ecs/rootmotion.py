"""Root motion: velocity-based blending of the root's planar motion and heading.

Each clip's root track is a planar path ``root_xz(t)`` and an unwrapped heading ``root_yaw(t)``
(the twist of the root rotation about +Y; pitch and roll stay in the pose). Over one step a leaf
moves its playhead from ``t0`` to ``t1``; the motion it contributes is the rigid planar transform
(an SE(2) element) from the clip's root frame at ``t0`` to the frame at ``t1``, expressed in the
frame at ``t0``:

    delta = (dx, dz, dyaw),  (dx, dz) = R(-yaw(t0)) @ (xz(t1) - xz(t0)),  dyaw = yaw(t1) - yaw(t0)

Across a loop seam the delta is composed as ``[t0, end] o cycle^k o [0, t1]`` (cycle powers by
repeated squaring, so a huge ``dt`` costs O(log k)); the motion continues forward and never snaps
back. Reverse playback uses the inverse transform; clamped leaves clamp both ends first.

Leaf deltas are blended with the leaves' weights (velocity-based blending) and integrated into
the actor's world position and heading: ``pos += R(heading) @ (dx, dz); heading += dyaw``. A
character that leaves a turn clip (weight -> 0) therefore keeps its new heading and stops turning.

Yaw convention: a positive yaw turns +Z towards +X (a right-handed rotation about +Y).
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import numpy as np
from numba import njit, prange

__all__ = ["RootTracks", "root_deltas", "root_deltas_parallel", "integrate_root_motion", "integrate_root_motion_parallel",
           "rotate_xz"]


class RootTracks:
    """Per-clip root tracks packed for the kernels.

    offset, n_frames : ndarray, shape (n_clips,), int64
        Where each clip's frames start in the packed arrays, and how many there are.
    frame_time, duration : ndarray, shape (n_clips,), float64
    root_xz : ndarray, shape (total_frames, 2), float64 — world x, z of the root
    root_yaw : ndarray, shape (total_frames,), float64 — unwrapped heading, radians
    root_cs : ndarray, shape (total_frames, 2), float64 — cos and sin of ``root_yaw`` (the kernels
        turn by the heading between two frames from these and a short polynomial: no trig per call)
    cycle : ndarray, shape (n_clips, 3), float64 — the delta of one whole cycle (0 -> duration)
    """

    def __init__(self, offset, n_frames, frame_time, duration, root_xz, root_yaw):
        self.offset = np.ascontiguousarray(offset, dtype=np.int64)
        self.n_frames = np.ascontiguousarray(n_frames, dtype=np.int64)
        self.frame_time = np.ascontiguousarray(frame_time, dtype=np.float64)
        self.duration = np.ascontiguousarray(duration, dtype=np.float64)
        self.root_xz = np.ascontiguousarray(root_xz, dtype=np.float64)
        self.root_yaw = np.ascontiguousarray(root_yaw, dtype=np.float64)
        c = self.offset.size
        for name, arr in (("n_frames", self.n_frames), ("frame_time", self.frame_time), ("duration", self.duration)):
            if arr.shape != (c,):
                raise LociValueError(f"Expected `{name}` to have shape ({c},), got {arr.shape}.")
        total = int(self.root_yaw.shape[0])
        if self.root_xz.shape != (total, 2):
            raise LociValueError(f"Expected `root_xz` to have shape ({total}, 2), got {self.root_xz.shape}.")
        self.root_cs = np.ascontiguousarray(np.stack([np.cos(self.root_yaw), np.sin(self.root_yaw)], axis=-1))
        self.cycle = np.zeros((c, 3))
        for k in range(c):
            self.cycle[k] = _segment(self.offset[k], self.n_frames[k], self.frame_time[k], self.root_xz,
                                     self.root_yaw, self.root_cs, 0.0, float(self.duration[k]))

    @classmethod
    def from_library(cls, library) -> "RootTracks":
        """Build from a ClipLibrary (its per-clip tables plus ``root_xz`` / ``root_yaw``)."""
        return cls(library.offset, library.n_frames, library.frame_time, library.duration,
                   library.root_xz, library.root_yaw)


@njit(cache=True, inline="always")
def rotate_xz(angle, x, z):
    """Rotate the planar vector (x, z) by ``angle`` about +Y (+Z turns towards +X)."""
    c = np.cos(angle)
    s = np.sin(angle)
    return x * c + z * s, -x * s + z * c


@njit(cache=True, inline="always")
def _sample_track(off, nf, ft, xz, yaw, t):
    """Linear interpolation of (x, z, yaw) at clip-local time t in [0, duration]."""
    if nf == 1:
        return xz[off, 0], xz[off, 1], yaw[off]
    u = t / ft
    i = int(u)  # t >= 0 here, so truncation is floor
    if i > nf - 2:
        i = nf - 2
    a = u - i
    j = off + i
    x = xz[j, 0] + a * (xz[j + 1, 0] - xz[j, 0])
    z = xz[j, 1] + a * (xz[j + 1, 1] - xz[j, 1])
    y = yaw[j] + a * (yaw[j + 1] - yaw[j])
    return x, z, y


SMALL_TURN = 0.25  # rad: a heading step between two frames below this is turned by polynomial


@njit(cache=True, inline="always")
def _cos_sin_at(off, nf, ft, yaw, cs, t):
    """(cos, sin) of the interpolated heading at clip-local time t (as :func:`_sample_track`): frame
    j's tabled cos / sin turned by the fraction ``e`` of the step to frame j + 1, with Taylor
    polynomials of cos e and sin e (error below 3e-11 for |e| <= SMALL_TURN; larger steps call
    cos and sin). It repeats :func:`_sample_track`'s frame lookup on purpose: one shared lookup
    for both (a cell helper returning ``(j, a)``) measured root_deltas 0.53 -> 0.83 ms at 10,000
    B1 actors."""
    if nf == 1:
        return cs[off, 0], cs[off, 1]
    u = t / ft
    i = int(u)
    if i > nf - 2:
        i = nf - 2
    j = off + i
    e = (u - i) * (yaw[j + 1] - yaw[j])
    if abs(e) > SMALL_TURN:
        y = yaw[j] + e
        return np.cos(y), np.sin(y)
    e2 = e * e
    ce = 1.0 - e2 * (0.5 - e2 * (1.0 / 24.0 - e2 * (1.0 / 720.0 - e2 * (1.0 / 40320.0))))
    se = e * (1.0 - e2 * (1.0 / 6.0 - e2 * (1.0 / 120.0 - e2 * (1.0 / 5040.0))))
    return cs[j, 0] * ce - cs[j, 1] * se, cs[j, 1] * ce + cs[j, 0] * se


@njit(cache=True, inline="always")
def _segment(off, nf, ft, xz, yaw, cs, t0, t1):
    """Delta (dx, dz, dyaw) from t0 to t1 inside one cycle (no wrap), in the frame at t0."""
    x0, z0, y0 = _sample_track(off, nf, ft, xz, yaw, t0)
    x1, z1, y1 = _sample_track(off, nf, ft, xz, yaw, t1)
    c, s = _cos_sin_at(off, nf, ft, yaw, cs, t0)
    dx = x1 - x0
    dz = z1 - z0
    return dx * c - dz * s, dx * s + dz * c, y1 - y0  # R(-y0) (dx, dz)


@njit(cache=True, inline="always")
def _compose(ax, az, ay, bx, bz, by):
    """(a o b): apply a, then b expressed in a's end frame."""
    rx, rz = rotate_xz(ay, bx, bz)
    return ax + rx, az + rz, ay + by


@njit(cache=True)
def _power(cx, cz, cy, k):
    """cycle^k for k >= 0 by repeated squaring."""
    rx, rz, ry = 0.0, 0.0, 0.0
    bx, bz, by = cx, cz, cy
    while k > 0:
        if k & 1:
            rx, rz, ry = _compose(rx, rz, ry, bx, bz, by)
        bx, bz, by = _compose(bx, bz, by, bx, bz, by)
        k >>= 1
    return rx, rz, ry


@njit(cache=True, inline="always")
def _forward_delta(off, nf, ft, dur, cx, cz, cy, xz, yaw, cs, loop, t0, t1):
    """Delta for a forward move t0 <= t1 (unwrapped times)."""
    if not loop or dur <= 0.0:
        a = min(max(t0, 0.0), dur)
        b = min(max(t1, 0.0), dur)
        return _segment(off, nf, ft, xz, yaw, cs, a, b)
    c0 = np.floor(t0 / dur)
    c1 = np.floor(t1 / dur)
    a = min(max(t0 - c0 * dur, 0.0), dur)
    b = min(max(t1 - c1 * dur, 0.0), dur)
    k = int(c1 - c0)
    if k == 0:
        return _segment(off, nf, ft, xz, yaw, cs, a, b)
    rx, rz, ry = _segment(off, nf, ft, xz, yaw, cs, a, dur)
    if k > 1:
        px, pz, py = _power(cx, cz, cy, k - 1)
        rx, rz, ry = _compose(rx, rz, ry, px, pz, py)
    bx, bz, by = _segment(off, nf, ft, xz, yaw, cs, 0.0, b)
    return _compose(rx, rz, ry, bx, bz, by)


# The row body is written out in both kernels on purpose: factoring it into a helper function
# made the serial kernel 3x slower (numba stopped optimising across the call).

@njit(cache=True)
def root_deltas(offset, n_frames, frame_time, duration, cycle, root_xz, root_yaw, root_cs,
                leaf_clip, leaf_loop, leaf_moves, prev_time, time, weight, n, out):
    """Blended root deltas for rows [0, n).

    offset .. root_cs : a :class:`RootTracks`' arrays
    leaf_clip : (n_leaves,) int32; leaf_loop : (n_leaves,) bool
    leaf_moves : (n_leaves,) bool — False for leaves that must not move the root (additive deltas:
        their pose is layered on top, their weight is not part of the sum-to-1 blend)
    prev_time, time : (cap, n_leaves) float64 — unwrapped playheads before / after the step
    weight : (cap, n_leaves) float32 — effective leaf weights (summing to 1 per actor)
    out : (cap, 3) float64 — written for rows [0, n): (dx, dz, dyaw) in each actor's heading frame
    """
    for r in range(n):
        sx = 0.0
        sz = 0.0
        sy = 0.0
        for l in range(leaf_clip.shape[0]):
            w = weight[r, l]
            if w <= 1e-6 or not leaf_moves[l]:
                continue
            c = leaf_clip[l]
            t0 = prev_time[r, l]
            t1 = time[r, l]
            if t1 >= t0:
                dx, dz, dy = _forward_delta(offset[c], n_frames[c], frame_time[c], duration[c], cycle[c, 0],
                                            cycle[c, 1], cycle[c, 2], root_xz, root_yaw, root_cs, leaf_loop[l], t0, t1)
            else:
                fx, fz, fy = _forward_delta(offset[c], n_frames[c], frame_time[c], duration[c], cycle[c, 0],
                                            cycle[c, 1], cycle[c, 2], root_xz, root_yaw, root_cs, leaf_loop[l], t1, t0)
                # inverse of (f, fy): (-R(-fy) f, -fy)
                ix, iz = rotate_xz(-fy, fx, fz)
                dx, dz, dy = -ix, -iz, -fy
            sx += w * dx
            sz += w * dz
            sy += w * dy
        out[r, 0] = sx
        out[r, 1] = sz
        out[r, 2] = sy
    return out


@njit(cache=True, parallel=True)
def root_deltas_parallel(offset, n_frames, frame_time, duration, cycle, root_xz, root_yaw, root_cs,
                         leaf_clip, leaf_loop, leaf_moves, prev_time, time, weight, n, out):
    """:func:`root_deltas` with rows spread over numba's threads (same arguments, same result)."""
    for r in prange(n):
        sx = 0.0
        sz = 0.0
        sy = 0.0
        for l in range(leaf_clip.shape[0]):
            w = weight[r, l]
            if w <= 1e-6 or not leaf_moves[l]:
                continue
            c = leaf_clip[l]
            t0 = prev_time[r, l]
            t1 = time[r, l]
            if t1 >= t0:
                dx, dz, dy = _forward_delta(offset[c], n_frames[c], frame_time[c], duration[c], cycle[c, 0],
                                            cycle[c, 1], cycle[c, 2], root_xz, root_yaw, root_cs, leaf_loop[l], t0, t1)
            else:
                fx, fz, fy = _forward_delta(offset[c], n_frames[c], frame_time[c], duration[c], cycle[c, 0],
                                            cycle[c, 1], cycle[c, 2], root_xz, root_yaw, root_cs, leaf_loop[l], t1, t0)
                # inverse of (f, fy): (-R(-fy) f, -fy)
                ix, iz = rotate_xz(-fy, fx, fz)
                dx, dz, dy = -ix, -iz, -fy
            sx += w * dx
            sz += w * dz
            sy += w * dy
        out[r, 0] = sx
        out[r, 1] = sz
        out[r, 2] = sy
    return out


@njit(cache=True, inline="always")
def _integrate_row(r, deltas, inv_dt, position, heading, linear_velocity, yaw_rate):
    """Row ``r`` of :func:`integrate_root_motion` (inlined at numba IR level into both kernels)."""
    wx, wz = rotate_xz(heading[r], deltas[r, 0], deltas[r, 1])
    position[r, 0] += wx
    position[r, 2] += wz
    heading[r] += deltas[r, 2]
    linear_velocity[r, 0] = wx * inv_dt
    linear_velocity[r, 1] = 0.0
    linear_velocity[r, 2] = wz * inv_dt
    yaw_rate[r] = deltas[r, 2] * inv_dt


@njit(cache=True)
def integrate_root_motion(deltas, dt, n, position, heading, linear_velocity, yaw_rate):
    """Apply blended deltas to world transforms for rows [0, n), and store velocities.

    deltas : (cap, 3) float64 from :func:`root_deltas`
    position : (cap, 3) float64 world position (y untouched); heading : (cap,) float64 radians
    linear_velocity : (cap, 3) float32 world-space m/s; yaw_rate : (cap,) float32 rad/s
    """
    inv_dt = 1.0 / dt if dt != 0.0 else 0.0
    for r in range(n):
        _integrate_row(r, deltas, inv_dt, position, heading, linear_velocity, yaw_rate)


@njit(cache=True, parallel=True)
def integrate_root_motion_parallel(deltas, dt, n, position, heading, linear_velocity, yaw_rate):
    """:func:`integrate_root_motion` with rows spread over numba's threads (same arguments, same result)."""
    inv_dt = 1.0 / dt if dt != 0.0 else 0.0
    for r in prange(n):
        _integrate_row(r, deltas, inv_dt, position, heading, linear_velocity, yaw_rate)
