"""A small pure-core driver for the IK tests: sample a clip, run the IK kernel, measure.

No ECS: the clip's root track is the world path (optionally sped up to make the feet skate),
the actor's base height follows the terrain under the root with a short exponential filter,
and every frame's solved pose goes through the numpy :func:`loci_ecs.fk.local_to_model`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loci_ecs.fk import local_to_model
from loci_ecs.ik import IKPose, new_inputs, new_state, solve_ik
from loci_ecs.math import quat_rotate


@dataclass
class Run:
    positions: np.ndarray   # (T, B, 3) world joints
    rotations: np.ndarray   # (T, B, 4) world rotations
    contact: np.ndarray     # (T, F) bool
    base: np.ndarray        # (T,) actor base heights
    drop: np.ndarray        # (T,) pelvis drop


def drive(skeleton, rig, terrain, rotations, roots, contact, dt, ik=True, base_time=0.15, look=None,
          plant_weight=1.0):
    """rotations (T, B, 4), roots (T, 3) world root positions, contact (T, F) bool; returns a Run.

    look : None or (T, 3) look-at targets (weight 1)."""
    n_frames = rotations.shape[0]
    state = new_state(rig, 1)
    inputs = new_inputs(rig, 1)
    inputs.plant_weight[:] = plant_weight
    out_rot = np.empty((n_frames,) + rotations.shape[1:], np.float32)
    out_root = np.empty((n_frames, 3), np.float32)
    base = np.empty(n_frames)
    drop = np.empty(n_frames)
    b = float(terrain.height(roots[:1, [0, 2]])[0])
    for i in range(n_frames):
        h = float(terrain.height(roots[i : i + 1, [0, 2]])[0])
        b = h if i == 0 else b + (h - b) * (1.0 - np.exp(-dt / base_time))
        base[i] = b
        lr = rotations[i : i + 1].astype(np.float32)
        rp = roots[i : i + 1].astype(np.float32).copy()
        wpos = np.array([[0.0, b, 0.0]], np.float32)
        if ik:
            inputs.contact[0] = contact[i]
            if look is not None:
                inputs.look_target[0] = look[i]
                inputs.look_weight[0] = 1.0
            solve_ik(rig, terrain, IKPose(lr, rp, wpos, np.zeros(1, np.float32)), inputs, state, dt)
        else:
            rp[0, 1] += 0.0
        out_rot[i] = lr[0]
        out_root[i] = rp[0] + wpos[0]
        drop[i] = state.drop[0]
    wr, wp = local_to_model(skeleton, out_rot.astype(np.float64), None, out_root.astype(np.float64))
    return Run(wp, wr, np.asarray(contact, bool), base, drop)


def sole_world(run: Run, rig, foot: int) -> np.ndarray:
    """World sole points of ``foot``: (T, P, 3)."""
    j = rig.chains[foot, 2]
    rot = run.rotations[:, j][:, None, :]
    return run.positions[:, j][:, None, :] + quat_rotate(rot, rig.sole[foot][None])


def contact_windows(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) frame ranges where flags (T,) is True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
    return list(zip(edges[0::2], edges[1::2]))


def support_drift(run: Run, rig, terrain, foot: int, rest_clearance: float = 0.0) -> list[float]:
    """Per contact window of ``foot``: horizontal path length (m) of its support point.

    The support point is the sole point lowest above the terrain; a frame-to-frame step counts
    when the same point is the support at both frames (when the support passes from heel to
    ball, the ball was still in the air on the frame before)."""
    pts = sole_world(run, rig, foot)
    t, p, _ = pts.shape
    h = terrain.height(pts.reshape(-1, 3)).reshape(t, p)
    above = pts[..., 1] - h
    low = np.argmin(above, axis=1)
    out = []
    for s, e in contact_windows(run.contact[:, foot]):
        if e - s < 2:
            continue
        frames = np.arange(s + 1, e)
        k = low[frames]
        frames = frames[k == low[frames - 1]]
        k = low[frames]
        step = pts[frames, k][:, [0, 2]] - pts[frames - 1, k][:, [0, 2]]
        out.append(float(np.sum(np.linalg.norm(step, axis=1))))
    return out


def sole_gap(run: Run, rig, terrain, foot: int, rest_clearance: float) -> np.ndarray:
    """(T,) height of the foot's lowest sole point above the terrain, minus its rest clearance."""
    pts = sole_world(run, rig, foot)
    t, p, _ = pts.shape
    h = terrain.height(pts.reshape(-1, 3)).reshape(t, p)
    return np.min(pts[..., 1] - h, axis=1) - rest_clearance


def max_step(run: Run) -> np.ndarray:
    """(B,) largest per-frame displacement of each joint."""
    return np.max(np.linalg.norm(np.diff(run.positions, axis=0), axis=-1), axis=0)


def cycle_frames(clip, info, n_frames, dt, speed_factor=1.0, contact_bones=("LeftFoot", "RightFoot")):
    """Loop a procedural cycle for n_frames at dt: rotations (T, B, 4), roots (T, 3), contact (T, F).

    speed_factor scales the root's horizontal travel (>1 makes planted feet skate)."""
    t = np.arange(n_frames) * dt
    period = clip.duration
    k = np.floor(t / period)
    local_t = t - k * period
    b = clip.n_bones
    rot = np.empty((n_frames, b, 4))
    root = np.empty((n_frames, 3))
    for i in range(n_frames):
        clip.sample(local_t[i], rot[i], root[i])
    root += k[:, None] * info.cycle_displacement[None]
    root[:, [0, 2]] *= speed_factor
    contact = np.zeros((n_frames, len(contact_bones)), bool)
    for f, bone in enumerate(contact_bones):
        down, up = info.step_times[bone]
        contact[:, f] = ((local_t >= down) & (local_t < up)) if down < up else ((local_t >= down) | (local_t < up))
    return rot, root, contact


def one_tread(run: Run, rig, terrain, foot: int, toes: float) -> np.ndarray:
    """(T,) bool: heel, ball and the point ``toes`` metres past the ball (along heel -> ball) all
    stand at one height: frames where a rigid foot can stand flat (the toes reach past the ball,
    so a ball just short of a riser has no flat footing; the solver lifts it onto the edge)."""
    pts = sole_world(run, rig, foot)
    d = pts[:, 1] - pts[:, 0]
    d[:, 1] = 0.0
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    tip = pts[:, 1] + toes * d
    h = terrain.height(np.concatenate([pts[:, 0], pts[:, 1], tip]))
    t = pts.shape[0]
    return (np.abs(h[:t] - h[t:2 * t]) < 1e-9) & (np.abs(h[:t] - h[2 * t:]) < 1e-9)
