"""Procedural looping locomotion cycles (idle, walk, run, turn_left, turn_right) as SampledClips.

How a cycle is made (all frames at once, numpy; no data files):

* **Path.** The root's heading frame moves along a planar path at constant ``speed`` while its
  yaw about +Y changes at a constant rate (``cycle_yaw / period``): a straight line for walk and
  run, a circular arc for the turns (+yaw turns left, towards +X), standing still for idle.
* **Feet.** Each foot has a stance phase (``duty`` of the cycle) centred at phase 0 (left) or
  0.5 (right); *t = 0 is the left foot's mid-stance*. A stance foot is planted in world space
  under the hip as it passes (the plant sits on the path at the stance's centre time), flat
  until heel-off, then rolls about the ball of the foot while the toes stay on the ground. Swing
  moves the ankle from toe-off to the next plant with a quintic ease and a lift bump. Because
  every plant is the path's frame at a stance centre, the feet share the path's screw symmetry,
  so the cycle loops exactly.
* **Pelvis.** Bob (highest at mid-stance when walking, lowest when running: the run's flight
  phase), lateral sway over the stance foot, transverse twist, obliquity and forward lean. The
  root rotation is ``yaw(heading + twist) * swing(pitch, roll)`` with the swing about a
  horizontal axis, so its twist about +Y (the heading the root-motion system extracts) is
  exactly ``heading + twist``, and the twist is 0 at t = 0 and t = duration.
* **Legs** follow the feet by analytic two-bone IK in the pelvis frame; the pelvis height is
  lowered once, uniformly, just enough that no leg is ever straighter than ``reach`` of its
  length. **Spine, head and arms** are sinusoids on the gait phase: the chest counter-rotates,
  the head stays level, the arms counter-swing with the legs.

Timing: a cycle has ``n_frames`` samples from t = 0 to t = period; the last frame equals the
first (the loop seam) up to the cycle's root displacement and turn. With ``n_frames=None`` the
nominal period is snapped to whole frames at ``frame_rate`` (so ``frame_time == 1/frame_rate``);
with an explicit ``n_frames`` the period is kept and ``frame_time = period / (n_frames - 1)``.
A ``speed`` other than the nominal one scales the period by ``sqrt(nominal / speed)`` (longer,
slower steps), so the stride grows with the square root of the speed.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import math
from dataclasses import dataclass

import numpy as np

from loci_ecs.math import (
    UP,
    euler_to_quat,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_rotate,
)
from loci_ecs.motion.markers import Marker
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.procedural.humanoid import _HIPS, HUMANOID_BONES, humanoid
from loci_ecs.procedural.ik import two_bone_ik
from loci_ecs.skeleton import Skeleton

__all__ = ["KINDS", "CycleInfo", "CYCLE_INFO", "cycle_info", "make_cycle", "locomotion_clips"]

KINDS = ("idle", "walk", "run", "turn_left", "turn_right")
_X = np.array([1.0, 0.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class _Style:
    """Per-kind gait parameters; lengths are fractions of the standing height H, angles degrees."""

    period: float           # nominal seconds per cycle (two steps)
    speed: float            # nominal metres per second along the path
    yaw: float              # radians per cycle (+ = left)
    duty: float             # stance fraction of each foot (>= 1: feet never leave the ground)
    speed_range: tuple[float, float]
    foot_width: float       # lateral distance of each ankle from the path
    plant_forward: float    # plant position relative to the hip at mid-stance
    toe_out: float
    lift: float             # ankle lift during swing
    lift_peak: float        # swing fraction at which the lift peaks
    landing: float          # 2: the foot comes down softly; 1: it drops onto the ground
    heel_off: float         # stance fraction at which the heel starts to rise
    toe_off_pitch: float    # foot pitch at toe-off
    heel_strike_pitch: float  # toe-up pitch as the heel touches down
    heel_rocker: float      # stance fraction spent rocking flat about the heel
    sway: float             # lateral pelvis shift towards the stance foot
    bob: float              # vertical pelvis amplitude (cos 4 pi u; < 0: lowest at mid-stance)
    sink: float             # pelvis carried this much below its rest height (before the reach cap)
    twist: float            # pelvis rotation about +Y
    roll: float             # pelvis obliquity
    lean: float             # forward lean of the pelvis
    pitch_wobble: float
    spine_counter: float    # chest yaw = -spine_counter * pelvis twist
    arm_swing: float
    arm_bias: float         # arms carried this much forward
    arm_down: float         # arm abduction from the T-pose down to the side
    elbow: float
    elbow_swing: float
    reach: float            # the straightest a leg may get, fraction of its length


_WALK = _Style(period=1.1, speed=1.4, yaw=0.0, duty=0.6, speed_range=(0.6, 2.0), foot_width=0.05,
               plant_forward=-0.06, toe_out=5.0, lift=0.055, lift_peak=0.4, landing=2.0, heel_off=0.45,
               toe_off_pitch=55.0, heel_strike_pitch=20.0, heel_rocker=0.12, sway=0.012, bob=0.012, sink=0.005, twist=5.0, roll=4.0, lean=4.0,
               pitch_wobble=1.5, spine_counter=1.6, arm_swing=18.0, arm_bias=3.0, arm_down=78.0, elbow=15.0,
               elbow_swing=15.0, reach=0.998)
_STYLES = {
    "walk": _WALK,
    "turn_left": _Style(**{**_WALK.__dict__, "yaw": math.pi / 4}),
    "turn_right": _Style(**{**_WALK.__dict__, "yaw": -math.pi / 4}),
    "run": _Style(period=0.7, speed=3.5, yaw=0.0, duty=0.36, speed_range=(2.0, 5.0), foot_width=0.03,
                  plant_forward=-0.085, toe_out=3.0, lift=0.13, lift_peak=0.4, landing=1.0, heel_off=0.3, toe_off_pitch=65.0,
                  heel_strike_pitch=6.0, heel_rocker=0.1, sway=0.005, bob=-0.02, sink=0.0, twist=8.0, roll=3.0, lean=10.0, pitch_wobble=2.0,
                  spine_counter=1.4, arm_swing=35.0, arm_bias=10.0, arm_down=75.0, elbow=80.0, elbow_swing=15.0,
                  reach=0.998),
    "idle": _Style(period=4.0, speed=0.0, yaw=0.0, duty=1.0, speed_range=(0.0, 0.0), foot_width=0.065,
                   plant_forward=0.0, toe_out=10.0, lift=0.0, lift_peak=0.5, landing=2.0, heel_off=1.0, toe_off_pitch=0.0,
                   heel_strike_pitch=0.0, heel_rocker=0.1, sway=0.015, bob=0.003, sink=0.01, twist=2.0, roll=1.5, lean=2.0, pitch_wobble=0.5,
                   spine_counter=1.0, arm_swing=2.0, arm_bias=0.0, arm_down=84.0, elbow=10.0, elbow_swing=4.0,
                   reach=0.99),
}


@dataclass(frozen=True)
class CycleInfo:
    """The exact root motion of one cycle of a procedural clip.

    kind : str
    period : float — seconds per cycle (== the clip's duration)
    frame_time : float — seconds between the clip's frames
    n_frames : int — samples in the clip, both seam frames included
    speed : float — metres per second along the path
    cycle_distance : float — metres travelled along the path per cycle (``speed * period``), i.e.
        measured in the moving heading frame
    cycle_yaw : float — radians the heading turns per cycle (+ = left, towards +X)
    cycle_displacement : ndarray, shape (3,)
        The root joint's planar displacement from the first frame to the last, expressed in the
        first frame's heading frame (x, 0, z); for walk and run it is ``(0, 0, cycle_distance)``.
    step_times : dict of str -> (float, float)
        Per foot bone, the (foot_down, foot_up) times within the cycle (empty for idle).
    """

    kind: str
    period: float
    frame_time: float
    n_frames: int
    speed: float
    cycle_distance: float
    cycle_yaw: float
    cycle_displacement: np.ndarray
    step_times: dict

    @property
    def yaw_rate(self) -> float:
        """Radians per second."""
        return self.cycle_yaw / self.period


def _check_kind(kind: str) -> _Style:
    try:
        return _STYLES[kind]
    except KeyError:
        raise LociValueError(f"Expected a cycle kind in {KINDS}, got {kind!r}.") from None


def _check_skeleton(skeleton: Skeleton | None) -> Skeleton:
    if skeleton is None:
        return humanoid()
    if not isinstance(skeleton, Skeleton) or skeleton.names != HUMANOID_BONES:
        raise LociValueError("Expected a skeleton made by loci_ecs.procedural.humanoid() (its 31 bones, in order).")
    return skeleton


def _timing(kind: str, frame_rate: float, n_frames: int | None, speed: float | None):
    style = _check_kind(kind)
    fr = float(frame_rate)
    if not (math.isfinite(fr) and fr > 0.0):
        raise LociValueError(f"Expected `frame_rate` > 0 frames per second, got {frame_rate!r}.")
    v = style.speed if speed is None else float(speed)
    lo, hi = style.speed_range
    if not (math.isfinite(v) and lo <= v <= hi):
        raise LociValueError(f"Expected `speed` for {kind!r} in [{lo}, {hi}] m/s, got {speed!r}.")
    period = style.period if style.speed == 0.0 else style.period * math.sqrt(style.speed / v)
    if n_frames is None:
        n = max(4, int(round(period * fr))) + 1
        period = (n - 1) / fr
    else:
        n = int(n_frames)
        if n != n_frames or n < 4:
            raise LociValueError(f"Expected `n_frames` to be an integer >= 4, got {n_frames!r}.")
    return style, v, period, n


def _yaw_quat(angle: np.ndarray) -> np.ndarray:
    return quat_from_axis_angle(UP, angle)


def _path(t: np.ndarray, speed: float, yaw_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Heading-frame origin (n, 3) on the ground and heading (n,) at times t (n,)."""
    psi = yaw_rate * t
    p = np.zeros(t.shape + (3,))
    if abs(yaw_rate) < 1e-12:
        p[..., 2] = speed * t
    else:
        r = speed / yaw_rate
        p[..., 0] = r * (1.0 - np.cos(psi))
        p[..., 2] = r * np.sin(psi)
    return p, psi


def _smooth(s: np.ndarray) -> np.ndarray:
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _bump(s: np.ndarray, peak: float, landing: float) -> np.ndarray:
    """0 -> 1 -> 0 over s in [0, 1], peaking at ``peak``: leaves the ground briskly (linear), lands
    as ``sin**landing`` (2: softly, zero vertical speed at touchdown; 1: dropping onto the foot)."""
    s = np.clip(s, 0.0, 1.0)
    g = math.log(0.5) / math.log(peak)
    return np.sin(np.pi * s ** g) ** (1.0 + (landing - 1.0) * s)


def _step_times(style: _Style, period: float) -> dict:
    if style.duty >= 1.0:
        return {}
    out = {}
    for bone, centre in (("LeftFoot", 0.0), ("RightFoot", 0.5)):
        out[bone] = (((centre - style.duty / 2) % 1.0) * period, ((centre + style.duty / 2) % 1.0) * period)
    return out


def cycle_info(kind: str, skeleton: Skeleton | None = None, frame_rate: float = 30.0,
               n_frames: int | None = None, speed: float | None = None) -> CycleInfo:
    """The exact root motion of ``make_cycle`` with the same arguments, computed analytically."""
    skel = _check_skeleton(skeleton)
    style, v, period, n = _timing(kind, frame_rate, n_frames, speed)
    yaw = style.yaw
    end, _ = _path(np.array([period]), v, yaw / period)
    sway = style.sway * skel.rest_offsets[0, 1] / _HIPS  # sway at t = 0 (cos 0 = 1)
    disp = end[0] + quat_rotate(_yaw_quat(np.array(yaw)), np.array([sway, 0.0, 0.0])) - np.array([sway, 0.0, 0.0])
    disp[1] = 0.0
    return CycleInfo(kind=kind, period=period, frame_time=period / (n - 1), n_frames=n, speed=v,
                     cycle_distance=v * period, cycle_yaw=yaw, cycle_displacement=disp,
                     step_times=_step_times(style, period))


def _foot_targets(style: _Style, side: float, centre: float, t: np.ndarray, period: float, speed: float,
                  yaw_rate: float, width: float, forward: float, ankle: float, ball: np.ndarray, lift: float):
    """World ankle position (n, 3), foot yaw (n,), foot pitch (n,) and toe bend (n,) of one foot.

    ball : (3,) the ball of the foot (the Toe joint) in the foot's frame; the heel pivot sits
    behind the ankle at the ball's height. Pitch > 0 is toe-down (heel raised).
    """
    toe_out = side * math.radians(style.toe_out)

    def plant(k: np.ndarray):
        tc = (centre + k) * period
        p, psi = _path(tc, speed, yaw_rate)
        off = np.broadcast_to(np.array([side * width, 0.0, forward]), p.shape)
        pos = p + quat_rotate(_yaw_quat(psi), off)
        pos[:, 1] = ankle
        return pos, psi + toe_out

    if style.duty >= 1.0:
        pos, yaw = plant(np.zeros(t.shape))
        pos, yaw = np.broadcast_to(pos[:1], t.shape + (3,)).copy(), np.broadcast_to(yaw[:1], t.shape).copy()
        zero = np.zeros(t.shape)
        return pos, yaw, zero, zero
    heel = np.array([0.0, ball[1], -0.55 * ball[2]])

    def rolled(pos, yaw, pitch, pivot):
        """Ankle of a foot planted at ``pos`` (flat), pitched by ``pitch`` about ``pivot``."""
        qy = _yaw_quat(yaw)
        back = quat_rotate(quat_multiply(qy, quat_from_axis_angle(_X, pitch)), np.broadcast_to(-pivot, pos.shape))
        return pos + quat_rotate(qy, np.broadcast_to(pivot, pos.shape)) + back

    tau = t - centre * period
    k = np.floor(tau / period + 0.5)
    rel = tau - k * period
    half = 0.5 * style.duty * period
    stance = np.abs(rel) <= half
    ka = np.where(stance | (rel > half), k, k - 1)   # plant the foot is on, or is leaving
    pos_a, yaw_a = plant(ka)
    pos_b, yaw_b = plant(ka + 1)                    # the plant it is swinging to
    since = np.where(rel >= -half, rel + half, rel + period + half)  # time since foot_down of plant ka
    sigma = np.clip(since / (2.0 * half), 0.0, 1.0)
    swing = np.clip((since - 2.0 * half) / (period - 2.0 * half), 0.0, 1.0)
    # Stance: heel strike toe-up, rock flat about the heel, stay flat, roll about the ball of the foot.
    theta_on = math.radians(style.heel_strike_pitch)
    theta_off = math.radians(style.toe_off_pitch)
    rock = np.clip(1.0 - sigma / style.heel_rocker, 0.0, 1.0)
    ramp = np.clip((sigma - style.heel_off) / (1.0 - style.heel_off), 0.0, 1.0)
    heel_pitch = -theta_on * rock * rock
    ball_pitch = theta_off * ramp * ramp
    ankle_stance = np.where((sigma < style.heel_rocker)[:, None], rolled(pos_a, yaw_a, heel_pitch, heel),
                            rolled(pos_a, yaw_a, ball_pitch, ball))
    pitch_stance = heel_pitch + ball_pitch
    # Swing: from toe-off on plant a to heel strike on plant b, eased, with a lift bump.
    lift_off = rolled(pos_a, yaw_a, np.full(t.shape, theta_off), ball)
    strike = rolled(pos_b, yaw_b, np.full(t.shape, -theta_on), heel)
    q = _smooth(swing)
    ankle_swing = lift_off + (strike - lift_off) * q[:, None]
    ankle_swing[:, 1] += lift * _bump(swing, style.lift_peak, style.landing)
    in_swing = (~stance) & (swing > 0.0)
    pos = np.where(in_swing[:, None], ankle_swing, ankle_stance)
    yaw = np.where(in_swing, yaw_a + (yaw_b - yaw_a) * q, yaw_a)
    pitch = np.where(in_swing, theta_off * (1.0 - q) - theta_on * q, pitch_stance)
    toe = np.where(in_swing, -theta_off * (1.0 - q) ** 2, -ball_pitch)
    return pos, yaw, pitch, toe


def _lowpass_periodic(y: np.ndarray, harmonics: int) -> np.ndarray:
    """Keep the first ``harmonics`` Fourier harmonics of a cycle sampled seam to seam (n,)."""
    spec = np.fft.rfft(y[:-1])
    spec[harmonics + 1:] = 0.0
    out = np.fft.irfft(spec, n=y.size - 1)
    return np.concatenate([out, out[:1]])


def _pelvis_height(kind: str, style: _Style, feet: dict, root_pos: np.ndarray, root_rot: np.ndarray,
                   skel: Skeleton, wanted: np.ndarray) -> np.ndarray:
    """Root height per frame (n,): ``wanted``, capped so each leg stays within ``style.reach``.

    The cap is exact per frame (lowering the root changes no horizontal distance); the capped
    curve is low-passed to a few harmonics (smooth and periodic) and then shifted down by its
    largest remaining violation, so the result never exceeds the cap.
    """
    cap = np.full(wanted.shape, np.inf)
    for side_name, (ankle, *_rest) in feet.items():
        off = skel.rest_offsets
        leg = np.linalg.norm(off[skel.index(side_name + "Leg")]) + np.linalg.norm(off[skel.index(side_name + "Foot")])
        reach = style.reach * leg
        hip = root_pos + quat_rotate(root_rot, off[skel.index(side_name + "UpLeg")])
        d = ankle - hip
        horizontal = np.hypot(d[:, 0], d[:, 2])
        if np.any(horizontal >= reach):
            raise LociValueError(f"The {kind!r} cycle needs a longer stride than the legs reach; lower `speed`.")
        cap = np.minimum(cap, root_pos[:, 1] + np.sqrt(reach * reach - horizontal * horizontal) + d[:, 1])
    y = _lowpass_periodic(np.minimum(wanted, cap), harmonics=4)
    return y - max(0.0, float(np.max(y - cap)))


def _hemisphere_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along the frame axis of (n_frames, n_bones, 4) so neighbours have dot >= 0."""
    d = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([np.ones((1,) + d.shape[1:]), np.where(d < 0.0, -1.0, 1.0)])
    return q * np.cumprod(flips, axis=0)[..., None]


def make_cycle(kind: str, skeleton: Skeleton | None = None, frame_rate: float = 30.0,
               n_frames: int | None = None, speed: float | None = None) -> SampledClip:
    """One looping cycle of ``kind`` (see :data:`KINDS`) for a :func:`humanoid` skeleton.

    skeleton : Skeleton or None — a ``humanoid(height)`` (None: ``humanoid()``)
    frame_rate : float — frames per second used to snap the period (see the module docstring)
    n_frames : int or None — samples over the one cycle, both seam frames included (>= 4)
    speed : float or None — metres per second along the path (None: walk 1.4, run 3.5, idle 0)

    Returns a SampledClip named ``kind`` whose root track carries the root motion, with
    ``foot_down`` / ``foot_up`` markers on ``LeftFoot`` and ``RightFoot`` (none for idle).
    The exact per-cycle root motion is :func:`cycle_info` with the same arguments.
    """
    skel = _check_skeleton(skeleton)
    style, v, period, n = _timing(kind, frame_rate, n_frames, speed)
    idx = skel.index
    off = skel.rest_offsets
    height = off[0, 1] / _HIPS
    t = np.linspace(0.0, period, n)
    u = t / period
    yaw_rate = style.yaw / period
    path, psi = _path(t, v, yaw_rate)
    two_pi_u = 2.0 * np.pi * u

    # Pelvis.
    sway = style.sway * height * np.cos(two_pi_u)
    bob = style.bob * height * np.cos(2.0 * two_pi_u)
    twist = np.radians(style.twist) * np.sin(two_pi_u)
    roll = np.radians(style.roll) * np.cos(two_pi_u)
    pitch = np.radians(style.lean) + np.radians(style.pitch_wobble) * np.cos(2.0 * two_pi_u)
    root_pos = path + quat_rotate(_yaw_quat(psi), np.stack([sway, 0 * sway, 0 * sway], axis=-1))
    root_pos[:, 1] = off[0, 1]
    tilt = np.stack([pitch, 0 * pitch, roll], axis=-1)
    tilt_angle = np.linalg.norm(tilt, axis=-1)
    root_rot = quat_multiply(_yaw_quat(psi + twist), quat_from_axis_angle(tilt, tilt_angle))

    rot = np.zeros((n, skel.n_bones, 4))
    rot[..., 3] = 1.0
    rot[:, 0] = root_rot

    # Feet, then the pelvis height that keeps every leg within reach, then leg IK.
    ankle = off[0, 1] + sum(off[idx("Left" + b), 1] for b in ("UpLeg", "Leg", "Foot"))
    feet = {}
    for side_name, side, centre in (("Left", 1.0, 0.0), ("Right", -1.0, 0.5)):
        ball = off[idx(side_name + "Toe")]
        feet[side_name] = _foot_targets(style, side, centre, t, period, v, yaw_rate, style.foot_width * height,
                                        style.plant_forward * height, ankle, ball, style.lift * height)
    root_pos[:, 1] = _pelvis_height(kind, style, feet, root_pos, root_rot, skel, off[0, 1] + bob - style.sink * height)
    inv_root = quat_conjugate(root_rot)
    for side_name, (pos, fyaw, fpitch, toe) in feet.items():
        hip_local = off[idx(side_name + "UpLeg")]
        l1 = float(np.linalg.norm(off[idx(side_name + "Leg")]))
        l2 = float(np.linalg.norm(off[idx(side_name + "Foot")]))
        target = quat_rotate(inv_root, pos - root_pos)
        qyaw = _yaw_quat(fyaw)
        pole = quat_rotate(inv_root, quat_rotate(qyaw, np.broadcast_to(_Z, pos.shape)))
        upper, lower, reached = two_bone_ik(hip_local, target, pole, l1, l2, max_reach=(l1 + l2) * 0.99999)
        assert bool(np.all(reached)), "pelvis drop failed to bring the feet within reach"
        foot_world = quat_multiply(qyaw, quat_from_axis_angle(_X, fpitch))
        foot_local = quat_multiply(quat_conjugate(quat_multiply(upper, lower)), quat_multiply(inv_root, foot_world))
        rot[:, idx(side_name + "UpLeg")] = upper
        rot[:, idx(side_name + "Leg")] = lower
        rot[:, idx(side_name + "Foot")] = foot_local
        rot[:, idx(side_name + "Toe")] = quat_from_axis_angle(_X, toe)

    # Spine, neck and head (Euler YXZ degrees: yaw, pitch, roll), on the gait phase.
    twist_deg, roll_deg = np.degrees(twist), np.degrees(roll)
    breath = 1.0 * np.sin(2.0 * two_pi_u) if style.duty >= 1.0 else 0.0 * u
    spine_yaw = -style.spine_counter * twist_deg / 3.0
    spine_pitch = (-0.5 * style.lean + breath - 0.5 * np.degrees(pitch - np.radians(style.lean))) / 3.0
    spine_roll = -0.8 * roll_deg / 3.0
    for bone in ("Spine", "Spine1", "Spine2"):
        rot[:, idx(bone)] = euler_to_quat(np.stack([spine_yaw, spine_pitch, spine_roll], axis=-1), "YXZ")
    chest_yaw = twist_deg + 3.0 * spine_yaw
    chest_pitch = np.degrees(pitch) + 3.0 * spine_pitch
    look = 6.0 * np.sin(two_pi_u + 1.0) if style.duty >= 1.0 else 0.0 * u
    head = np.stack([(look - chest_yaw) / 2.0, -chest_pitch / 2.0, -0.2 * roll_deg / 2.0], axis=-1)
    rot[:, idx("Neck")] = euler_to_quat(head, "YXZ")
    rot[:, idx("Head")] = euler_to_quat(head, "YXZ")

    # Arms: hang, counter-swing with the opposite leg, elbows bend more on the forward swing.
    phase = np.sin(two_pi_u)
    for side_name, side in (("Left", 1.0), ("Right", -1.0)):
        fwd = np.radians(style.arm_bias + side * style.arm_swing * phase)
        hang = quat_from_axis_angle(_Z, np.full(n, -side * np.radians(style.arm_down)))
        rot[:, idx(side_name + "Arm")] = quat_multiply(quat_from_axis_angle(_X, -fwd), hang)
        flex = np.radians(style.elbow + style.elbow_swing * 0.5 * (1.0 + side * phase))
        rot[:, idx(side_name + "ForeArm")] = quat_from_axis_angle(UP, -side * flex)
        rot[:, idx(side_name + "Shoulder")] = quat_from_axis_angle(UP, -side * 0.15 * fwd)

    markers = []
    for bone, (down, up) in _step_times(style, period).items():
        markers += [Marker("foot_down", down, bone=bone), Marker("foot_up", up, bone=bone)]
    markers.sort(key=lambda m: (m.time, m.name, m.bone))
    return SampledClip(frame_time=period / (n - 1), rotations=_hemisphere_continuous(rot),
                       root_positions=root_pos, name=kind, markers=markers)


def locomotion_clips(skeleton: Skeleton | None = None, frame_rate: float = 30.0) -> dict[str, SampledClip]:
    """All five cycles (``KINDS``) at their nominal speeds, keyed by kind."""
    skel = _check_skeleton(skeleton)
    return {kind: make_cycle(kind, skel, frame_rate) for kind in KINDS}


CYCLE_INFO: dict[str, CycleInfo] = {kind: cycle_info(kind) for kind in KINDS}
"""Root motion of each default cycle (``locomotion_clips()``: ``humanoid()``, 30 fps)."""
