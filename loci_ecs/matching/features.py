"""Motion-matching features of one clip, in the character's heading frame.

Per frame ``i`` of a clip (the character's frame is the root joint's ground position and its
heading, the twist of the root rotation about +Y, as :mod:`loci_ecs.rootmotion` defines it):

=====================  ====  ===============================================================
group                  dims  what
=====================  ====  ===============================================================
trajectory_position     6    future root (x, z) at 3 horizons, relative, heading frame
trajectory_direction    6    future facing (sin, cos of the yaw change) at the same horizons
foot_position           6    both feet (x, y, z) relative to the root's ground point
foot_velocity           6    both feet's velocities (file units / s)
hip_velocity            3    the root joint's velocity
=====================  ====  ===============================================================

The horizons are 20, 40 and 60 frames at 60 Hz (1/3, 2/3 and 1 s), scaled to the clip's rate
(10, 20, 30 frames at 30 Hz). A frame whose furthest horizon lies past the clip's last frame has
no future and is not searchable, unless the clip loops: then the future wraps (the seam frame
``n - 1`` repeats frame 0, so a loop's period is ``n - 1`` frames and the seam frame itself is
not searchable). Velocities are forward differences ``(p[i+1] - p[i]) / frame_time`` (the last
frame of a non-looping clip takes the backward one).

:func:`clip_features` is the unit of work of a database build (see :mod:`loci_ecs.matching.build`):
a pure function of one clip, so it runs in any worker process and merges deterministically.
"""

from __future__ import annotations

from loci_ecs.errors import LociTypeError, LociValueError
from dataclasses import dataclass

import numpy as np

from loci_ecs.contacts import find_feet, foot_contacts
from loci_ecs.fk import local_to_model
from loci_ecs.math import heading_angle, quat_normalize
from loci_ecs.motion.interpolate import make_continuous
from loci_ecs.motion.library import remove_root_heading
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton

__all__ = [
    "GROUPS", "GROUP_SIZES", "N_FEATURES", "HORIZONS_60HZ", "group_slices", "ClipFeatures", "clip_features",
    "horizon_frames", "foot_bones",
]

GROUPS: tuple[str, ...] = ("trajectory_position", "trajectory_direction", "foot_position", "foot_velocity",
                           "hip_velocity")
GROUP_SIZES: tuple[int, ...] = (6, 6, 6, 6, 3)
N_FEATURES = int(sum(GROUP_SIZES))
HORIZONS_60HZ: tuple[int, ...] = (20, 40, 60)


def group_slices() -> dict[str, slice]:
    """Column slice of each feature group in a feature row."""
    out, start = {}, 0
    for g, n in zip(GROUPS, GROUP_SIZES):
        out[g] = slice(start, start + n)
        start += n
    return out


def horizon_frames(frame_time: float) -> np.ndarray:
    """Horizons in frames of a clip at ``1 / frame_time`` Hz: 20, 40, 60 frames at 60 Hz; shape (3,), int64."""
    return np.maximum(1, np.rint(np.asarray(HORIZONS_60HZ) / 60.0 / float(frame_time))).astype(np.int64)


def foot_bones(skeleton: Skeleton) -> tuple[int, int]:
    """The two foot bones (left, right) found by name (:func:`loci_ecs.contacts.find_feet`)."""
    feet = find_feet(skeleton)
    if len(feet) < 2:
        raise LociValueError(f"Expected two feet on the skeleton, found {[f.bone for f in feet]}.")
    return int(feet[0].joints[0]), int(feet[1].joints[0])


@dataclass
class ClipFeatures:
    """Everything a database keeps of one clip.

    features : ndarray, shape (n_frames, N_FEATURES), float64 — raw (not normalised) features
    searchable : ndarray, shape (n_frames,), bool — has a future (or loops), see the module docstring
    rotations : ndarray, shape (n_frames, n_bones, 4), float32 — local rotations, root heading removed,
        hemisphere-continuous along frames
    root_height : ndarray, shape (n_frames,), float32 — root joint height
    root_xz : ndarray, shape (n_frames, 2), float64 ; root_yaw : ndarray, shape (n_frames,), float64 (unwrapped)
    root_velocity : ndarray, shape (n_frames, 3), float32 — (vx, vz) in the heading frame and yaw rate (rad/s)
    angular_velocity : ndarray, shape (n_frames, n_bones, 3), float32 — local angular velocity (rad/s,
        left-multiplied: ``q[i+1] = exp(w dt) q[i]``)
    contacts : ndarray, shape (n_frames, 2), bool — foot contacts (left, right)
    """

    features: np.ndarray
    searchable: np.ndarray
    rotations: np.ndarray
    root_height: np.ndarray
    root_xz: np.ndarray
    root_yaw: np.ndarray
    root_velocity: np.ndarray
    angular_velocity: np.ndarray
    contacts: np.ndarray


def _rot(angle: np.ndarray, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate planar (x, z) by ``angle`` about +Y (+Z towards +X), as :func:`loci_ecs.rootmotion.rotate_xz`."""
    c, s = np.cos(angle), np.sin(angle)
    return x * c + z * s, -x * s + z * c


def _scaled_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of unit quaternions (..., 4), shortest arc."""
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = 2.0 * np.arctan2(s, q[..., 3:4])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(s > 1e-12, ang / np.maximum(s, 1e-30), 2.0)
    return v * scale


def clip_features(skeleton: Skeleton, clip: SampledClip, loop: bool, feet: tuple[int, int] | None = None
                  ) -> ClipFeatures:
    """Features and playback tables of one clip (see the module docstring)."""
    if not isinstance(clip, SampledClip):
        raise LociTypeError(f"Expected a SampledClip, got {type(clip).__name__}.")
    if clip.n_bones != skeleton.n_bones:
        raise LociValueError(f"Clip {clip.name!r} has {clip.n_bones} bones, the skeleton has {skeleton.n_bones}.")
    n = clip.n_frames
    if n < 2:
        raise LociValueError(f"Clip {clip.name!r}: expected at least 2 frames, got {n}.")
    ft = clip.frame_time
    lf, rf = foot_bones(skeleton) if feet is None else feet
    q = quat_normalize(clip.rotations)
    trans = None if clip.translations is None else clip.translations
    _, world = local_to_model(skeleton, q, trans, clip.root_positions)
    world = np.asarray(world, dtype=np.float64)
    yaw = np.unwrap(heading_angle(q[:, 0]))
    root_xz = clip.root_positions[:, [0, 2]].astype(np.float64)
    period = n - 1

    # future root frames; a loop is unrolled with its per-cycle rigid motion
    def unrolled(j: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m, r = np.divmod(j, period)
        x, z, y = root_xz[r, 0].copy(), root_xz[r, 1].copy(), yaw[r].copy()
        dx, dz = _rot(-yaw[0], *(root_xz[period] - root_xz[0]))  # one cycle in frame 0's frame
        dy = yaw[period] - yaw[0]
        # A(j + mP) = A(0) C^m A(0)^-1 A(j): apply m cycles about frame 0
        for k in range(int(m.max()) if m.size else 0):
            sel = m > k
            # p -> A(0) C A(0)^-1 p
            lx, lz = _rot(-yaw[0], x[sel] - root_xz[0, 0], z[sel] - root_xz[0, 1])
            lx, lz = _rot(dy, lx, lz)
            lx, lz = lx + dx, lz + dz
            wx, wz = _rot(yaw[0], lx, lz)
            x[sel], z[sel], y[sel] = wx + root_xz[0, 0], wz + root_xz[0, 1], y[sel] + dy
        return x, z, y

    hz = horizon_frames(ft)
    idx = np.arange(n)
    feats = np.zeros((n, N_FEATURES))
    if loop:
        searchable = idx < period
    else:
        searchable = idx + hz[-1] <= n - 1
    for h, k in enumerate(hz):
        j = idx + k
        if loop:
            fx, fz, fy = unrolled(j)
        else:
            jj = np.minimum(j, n - 1)
            fx, fz, fy = root_xz[jj, 0], root_xz[jj, 1], yaw[jj]
        lx, lz = _rot(-yaw, fx - root_xz[:, 0], fz - root_xz[:, 1])
        feats[:, 2 * h] = lx
        feats[:, 2 * h + 1] = lz
        feats[:, 6 + 2 * h] = np.sin(fy - yaw)
        feats[:, 6 + 2 * h + 1] = np.cos(fy - yaw)

    def to_heading(v: np.ndarray) -> np.ndarray:
        out = v.copy()
        out[:, 0], out[:, 2] = _rot(-yaw, v[:, 0], v[:, 2])
        return out

    def velocity(p: np.ndarray) -> np.ndarray:
        v = np.empty_like(p)
        v[:-1] = (p[1:] - p[:-1]) / ft
        v[-1] = v[0] if loop else v[-2]  # the seam frame repeats frame 0
        return v

    col = 12
    for b in (lf, rf):
        rel = world[:, b] - np.stack([root_xz[:, 0], np.zeros(n), root_xz[:, 1]], axis=1)
        feats[:, col:col + 3] = to_heading(rel)
        feats[:, col + 6:col + 9] = to_heading(velocity(world[:, b]))
        col += 3
    feats[:, 24:27] = to_heading(velocity(world[:, 0]))

    inplace = q.copy()
    inplace[:, 0] = remove_root_heading(q[:, 0])
    inplace = make_continuous(inplace)
    nxt = np.minimum(idx + 1, n - 1)
    rel_q = np.empty_like(inplace)
    from loci_ecs.math import quat_conjugate, quat_multiply

    rel_q[:-1] = quat_multiply(inplace[1:], quat_conjugate(inplace[:-1]))
    ang = np.empty((n, skeleton.n_bones, 3))
    ang[:-1] = _scaled_log(rel_q[:-1]) / ft
    ang[-1] = ang[0] if loop else ang[-2]
    rv = np.empty((n, 3))
    dx, dz = _rot(-yaw[:-1], root_xz[nxt[:-1], 0] - root_xz[:-1, 0], root_xz[nxt[:-1], 1] - root_xz[:-1, 1])
    rv[:-1, 0], rv[:-1, 1], rv[:-1, 2] = dx / ft, dz / ft, (yaw[1:] - yaw[:-1]) / ft
    rv[-1] = rv[0] if loop else rv[-2]
    _, contact = foot_contacts(skeleton, clip, feet=[lf, rf])
    return ClipFeatures(
        features=feats, searchable=searchable,
        rotations=np.ascontiguousarray(inplace, dtype=np.float32),
        root_height=np.ascontiguousarray(clip.root_positions[:, 1], dtype=np.float32),
        root_xz=root_xz, root_yaw=yaw, root_velocity=rv.astype(np.float32),
        angular_velocity=ang.astype(np.float32), contacts=contact,
    )
