"""The parametric procedural humanoid: a 31-joint skeleton in metres, +Y up, facing +Z.

Proportions are fractions of the standing height (classic artists' canons, rounded), so
``humanoid(1.2)`` is a child-sized copy of ``humanoid(1.75)``. The bind pose is a T-pose with
identity bind rotations: every rest offset is expressed in model axes, which keeps the leg
bones straight down the -Y axis (the procedural leg IK relies on that) and the arms along +-X.
The character's left is +X (it faces +Z with +Y up).

Hierarchy (depth in brackets, 9 levels)::

    Hips [0]
      LeftUpLeg [1] > LeftLeg > LeftFoot > LeftToe > LeftToeEnd [5]      (and Right...)
      Spine [1] > Spine1 > Spine2 [3]
        Neck [4] > Head > HeadEnd [6]
        LeftShoulder [4] > LeftArm > LeftForeArm > LeftHand [7]          (and Right...)
          LeftHandThumb, LeftHandIndex, LeftHandPinky [8]  (finger tips, one segment each)
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import math

from loci_ecs.skeleton import BonePose, Skeleton, SkeletonBuilder

__all__ = ["humanoid", "HUMANOID_BONES", "DEFAULT_HEIGHT"]

DEFAULT_HEIGHT = 1.75

# Fractions of the standing height H. The sole of the foot is at y = 0 in the bind pose
# (joints sit a little above it: ankle at ANKLE, ball of the foot at BALL).
_HIPS = 0.555        # root joint height
_HIP_X = 0.055       # hip joint lateral offset from the root
_HIP_DOWN = 0.030    # hip joint below the root
_THIGH = 0.245
_SHIN = 0.235        # -> ankle at 0.555 - 0.030 - 0.245 - 0.235 = 0.045
_BALL_UP = 0.033     # ankle above the ball of the foot
_BALL_FWD = 0.075    # ball ahead of the ankle
_TOE = 0.045         # ball -> toe tip
_SPINE = (0.050, 0.070, 0.070)
_NECK = 0.090        # Spine2 -> Neck
_HEAD = 0.050        # Neck -> Head (skull base)
_HEAD_TOP = 0.1      # Head -> top of the head: 0.555+0.19+0.09+0.05+0.1 = 0.985 (hair adds the rest)
_SHOULDER = (0.020, 0.065)  # Spine2 -> Shoulder (x, y)
_CLAVICLE = 0.090
_UPPER_ARM = 0.160
_FOREARM = 0.145
_FINGERS = {"HandThumb": (0.030, 0.0, 0.040), "HandIndex": (0.100, 0.0, 0.015), "HandPinky": (0.085, 0.0, -0.020)}

ANKLE = _HIPS - _HIP_DOWN - _THIGH - _SHIN


def _names() -> tuple[str, ...]:
    legs = ("UpLeg", "Leg", "Foot", "Toe", "ToeEnd")
    arms = ("Shoulder", "Arm", "ForeArm", "Hand", *_FINGERS)
    out = ["Hips"]
    for side in ("Left", "Right"):
        out += [side + b for b in legs]
    out += ["Spine", "Spine1", "Spine2", "Neck", "Head", "HeadEnd"]
    for side in ("Left", "Right"):
        out += [side + b for b in arms]
    return tuple(out)


HUMANOID_BONES: tuple[str, ...] = _names()
"""The 31 bone names of :func:`humanoid`, in its depth-first order."""


def humanoid(height: float = DEFAULT_HEIGHT) -> Skeleton:
    """A 31-bone humanoid of the given standing height (metres), T-pose bind, facing +Z.

    Bone names follow Mixamo without its prefix (``"LeftUpLeg"``, ``"RightFoot"``, ...); see
    :data:`HUMANOID_BONES`. Raises ValueError unless ``0 < height`` is finite.
    """
    h = float(height)
    if not (math.isfinite(h) and h > 0.0):
        raise LociValueError(f"Expected `height` > 0 metres, got {height!r}.")

    def at(x: float, y: float, z: float = 0.0) -> BonePose:
        return BonePose(offset=(x * h, y * h, z * h))

    b = SkeletonBuilder("Hips", at(0.0, _HIPS))
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        c = b.add_bone(b.root(), side + "UpLeg", at(s * _HIP_X, -_HIP_DOWN))
        c = b.add_bone(c, side + "Leg", at(0.0, -_THIGH))
        c = b.add_bone(c, side + "Foot", at(0.0, -_SHIN))
        c = b.add_bone(c, side + "Toe", at(0.0, -_BALL_UP, _BALL_FWD))
        b.add_bone(c, side + "ToeEnd", at(0.0, 0.0, _TOE))
    c = b.add_bone(b.root(), "Spine", at(0.0, _SPINE[0]))
    c = b.add_bone(c, "Spine1", at(0.0, _SPINE[1]))
    chest = b.add_bone(c, "Spine2", at(0.0, _SPINE[2]))
    c = b.add_bone(chest, "Neck", at(0.0, _NECK))
    c = b.add_bone(c, "Head", at(0.0, _HEAD))
    b.add_bone(c, "HeadEnd", at(0.0, _HEAD_TOP))
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        c = b.add_bone(chest, side + "Shoulder", at(s * _SHOULDER[0], _SHOULDER[1]))
        c = b.add_bone(c, side + "Arm", at(s * _CLAVICLE, 0.0))
        c = b.add_bone(c, side + "ForeArm", at(s * _UPPER_ARM, 0.0))
        hand = b.add_bone(c, side + "Hand", at(s * _FOREARM, 0.0))
        for finger, (fx, fy, fz) in _FINGERS.items():
            b.add_bone(hand, side + finger, at(s * fx, fy, fz))
    skel = b.build()
    assert skel.names == HUMANOID_BONES, "HUMANOID_BONES is out of step with the builder"
    return skel
