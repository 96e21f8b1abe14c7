"""Anim-tree node specs: the user-facing, declarative description of a tree.

A tree is described once with these small frozen dataclasses (in Python or from an XML script),
then compiled into a template that many actors share. Numbers that vary per actor are *named
parameters* (``str`` where a number is allowed): each actor holds its own value, set at run time
with ``sim.set_param(actor, name, value)``. ``Tree.params`` declares every parameter and its
default value (a float, or a tuple of floats for vector parameters such as n-ary blend weights).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Union

__all__ = ["SYNC_MARKERS", "SYNC_DOC", "STAGE_TRANSITIONS", "DEFAULT_STAGE_HALFLIFE_MS", "MAX_STAGE_HALFLIFE_MS", "Node", "Clip", "Blend", "BlendSpace1D", "Mask", "Additive", "Stage", "Sequence", "TimeScale", "Tree"]

SYNC_MARKERS = ("foot_down", "foot_up")
"""Names of the clip markers that serve as sync points of a sync group."""

SYNC_DOC = """Sync groups (``Blend(..., sync=True)`` / ``BlendSpace1D(..., sync=True)``, the default).

* Members: the *direct* children of the blend that are looping :class:`Clip` nodes outside any
  sequence, with a clip longer than 0 s, and the members of its direct children that are synced
  blends (``Blend`` / ``BlendSpace1D`` with ``sync=True``): those *join* the group, so
  ``Blend((BlendSpace1D("speed", (idle, walk, run)), turn_left, turn_right), "turn")`` steps all
  five clips on one phase. Joining goes one level deep: a synced blend below a joined one forms
  its own group. A group needs at least two members; other children (non-looping clips,
  ``sync=False`` blends, sequences, TimeScales, ...) keep their own clocks.
* Sync points: the ``foot_down`` / ``foot_up`` markers (:data:`SYNC_MARKERS`) of each member
  clip, authored or detected, as a cyclic sequence of (name, bone) in time order. Each member's
  sequence is rotated to start at the first marked member's first point. When all marked
  members repeat one *pattern* (the first marked member's shortest repeating unit, e.g.
  ``down L, up R, down R, up L``), member i has ``K_i`` segments (its number of points, a whole
  number of patterns; an unmarked member, e.g. an idle, takes one pattern of even segments).
  When down and up points do not share a pattern (a walk's double support against a run's
  flight: the cyclic orders differ), the ``foot_down`` points alone are tried; failing that,
  every member has one segment from its first point on the leading bone (0 s if none).
* One phase ``psi`` (segments, unwrapped) per group and actor. Each step
  ``psi += dt * r * sum_i w_i * speed_i * K_i / D_i``: ``r`` is the product of the TimeScales above
  the blend, ``w_i`` the members' blend weights renormalised over the members (equal when they
  all vanish; a joined blend's member weighs its weight in that blend times the blend's own),
  ``D_i`` the clip durations. The blended step rate is the weight-average of the
  members' step rates, so the blended cycle length follows the weights.
* Member i's playhead: ``floor(psi / K_i) * D_i + warp_i(psi mod K_i)``, ``warp_i`` piecewise
  linear through ``(j, s_ij)`` and ``(K_i, s_i0 + D_i)``: equal segments of all members are the
  same stretch of the gait (left stance with left stance), so footfalls line up.
* A group starts at ``psi = K_0 * start_0 / D_0`` (the first member's ``start`` offset; the other
  members' offsets are ignored): with ``start=0`` every member starts on its first sync point.
  Restarting a member restarts its whole group.
* ``floor_lift=True`` (off by default): a blend of rotations puts a planted foot under the floor
  even when every member keeps it on the floor (a walk/run blend at 2.4 m/s: 20 mm). When the
  synced blend is the tree's pose (the root, under TimeScales only) and every child is a member,
  the compiler tabulates, over the group phase and the blend weight of each neighbouring pair of
  members, how far the blended feet would go under the members' floor (each foot joint's lowest
  height in the member clips) and the blend stage raises the root by that much (bilinear
  lookup). Feet never go under the floor by more than the table's interpolation error; the swing
  foot rises with the body. A second table over the same grid moves the root's x, z against the
  mean ground velocity of the blended feet that touch (:mod:`loci_ecs.animtree.lift`, Planting),
  by a few centimetres, fading in over the first and last 20% of a pair's weight (a member alone
  plays as authored). Without those conditions the flag does nothing.
* Footsteps (``foot_down`` / ``foot_up`` markers) of a group fire once per step, from its leading
  member (the largest weight among members with footstep markers, the lowest leaf index on ties)
  while the members' summed weight
  reaches the event threshold, moved to where the *blended* foot lands and lifts: a table of the
  blended pose's contacts per partner weight, built at compile time
  (:mod:`loci_ecs.animtree.steps`). Of an actor's groups with footstep markers only the loudest
  (largest summed weight) steps: two groups side by side (under a ``sync=False`` blend, or below
  a joined blend) run on their own clocks. Other markers keep the per-leaf rule (see
  :mod:`loci_ecs.events`).
"""

Number = Union[float, str]  # a constant, or the name of a per-actor parameter


@dataclass(frozen=True)
class Clip:
    """Play one clip of the library. ``start`` is a time offset in seconds; ``loop=False`` clamps."""

    clip: str
    speed: Number = 1.0
    loop: bool = True
    start: Number = 0.0
    name: str | None = None


@dataclass(frozen=True)
class Blend:
    """N-ary blend. ``weights``: constants, or the name of a vector parameter of len(children).

    ``sync=True`` (the default) makes the looping clip children one *sync group* (see
    :data:`SYNC_DOC`); ``sync=False`` lets every child keep its own clock. ``floor_lift=True`` also
    keeps the blended feet off the floor (see :data:`SYNC_DOC`).
    """

    children: tuple["Node", ...]
    weights: Union[str, tuple[float, ...]]
    name: str | None = None
    sync: bool = True
    floor_lift: bool = False


@dataclass(frozen=True)
class BlendSpace1D:
    """1-D blend space: ``param`` picks a point between sorted ``thresholds`` (one per child).

    ``sync`` and ``floor_lift`` as for :class:`Blend`.
    """

    param: str
    children: tuple["Node", ...]
    thresholds: tuple[float, ...]
    name: str | None = None
    sync: bool = True
    floor_lift: bool = False


@dataclass(frozen=True)
class Mask:
    """Per-bone layering: bone b gets ``(1 - w_b) * base + w_b * layer`` with ``w_b = weight * mask_b``.

    The mask is either ``bone_weights`` (bone name -> weight in [0, 1], others 0) or the whole
    ``subtree`` under a bone name (weight 1 there, 0 elsewhere).
    """

    base: "Node"
    layer: "Node"
    bone_weights: Mapping[str, float] | None = None
    subtree: str | None = None
    weight: Number = 1.0
    name: str | None = None


@dataclass(frozen=True)
class Additive:
    """``base`` plus ``weight`` times the delta of ``delta`` against the ``reference`` clip's first frame."""

    base: "Node"
    delta: "Node"
    reference: str
    weight: Number = 1.0
    name: str | None = None


STAGE_TRANSITIONS = ("crossfade", "inertial")
"""How a sequence enters a stage (``Stage.transition``)."""

DEFAULT_STAGE_HALFLIFE_MS = 100.0
"""Half-life of an inertial stage change when ``Stage.halflife_ms`` is not given (ms)."""

MAX_STAGE_HALFLIFE_MS = 10_000.0
"""The longest half-life an inertial stage takes (ms; ``set_activity``'s limit, 10 s)."""


@dataclass(frozen=True)
class Stage:
    """One sequence stage; ``overlap_ms`` is the crossfade into this stage from the previous one.

    The first stage's overlap also blends the loop back to the start (the seed's semantics).
    A stage plays for ``duration`` seconds, by default its node's nominal length (a clip's length
    divided by its constant or default speed; the longest child of a blend; the base of a mask or
    additive; a time scale divides by its scale).

    ``transition="inertial"`` enters the stage at once instead of crossfading: from its start only
    its own node is sampled, and the jump from the pose shown just before is hidden by offsets that
    carry that pose's position and velocity and decay with ``halflife_ms`` (default
    :data:`DEFAULT_STAGE_HALFLIFE_MS`; see :mod:`loci_ecs.kernels.inertial`). Such a stage takes no
    overlap (``overlap_ms`` must be 0: it does not play alongside the previous stage, so the
    sequence keeps its full length) and ``halflife_ms`` is only for inertial stages. On the first
    stage it hides the loop back to the start of a looping sequence; on the first stage of a
    sequence that does not loop there is nothing before it, and it does nothing.
    """

    node: "Node"
    overlap_ms: float = 0.0
    duration: float | None = None  # seconds this stage plays; None: its node's nominal length
    transition: str = "crossfade"  # one of STAGE_TRANSITIONS
    halflife_ms: float | None = None  # inertial stages only; None: DEFAULT_STAGE_HALFLIFE_MS


@dataclass(frozen=True)
class Sequence:
    """Play stages one after another, crossfading by each stage's overlap (or switching at once,
    inertialized, into a stage with ``transition="inertial"``); optionally loop."""

    stages: tuple[Stage, ...]
    loop: bool = False
    name: str | None = None


@dataclass(frozen=True)
class TimeScale:
    """Scale the playback rate of a whole subtree."""

    child: "Node"
    scale: Number = 1.0
    name: str | None = None


Node = Union[Clip, Blend, BlendSpace1D, Mask, Additive, Sequence, TimeScale]


@dataclass(frozen=True)
class Tree:
    """A whole tree: the root node plus every per-actor parameter with its default."""

    root: Node
    params: Mapping[str, Union[float, tuple[float, ...]]] = field(default_factory=dict)
