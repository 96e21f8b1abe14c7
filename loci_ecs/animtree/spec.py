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

__all__ = ["SYNC_MARKER", "SYNC_DOC", "Node", "Clip", "Blend", "BlendSpace1D", "Mask", "Additive", "Stage", "Sequence", "TimeScale", "Tree"]

SYNC_MARKER = "foot_down"
"""Name of the clip markers that serve as sync points of a sync group."""

SYNC_DOC = """Sync groups (``Blend(..., sync=True)`` / ``BlendSpace1D(..., sync=True)``, the default).

* Members: the *direct* children of the blend that are looping :class:`Clip` nodes outside any
  sequence, with a clip longer than 0 s. A group needs at least two members; other children
  (non-looping clips, nested blends, sequences, ...) keep their own clocks. A nested blend with
  ``sync=True`` forms its own group.
* One normalised phase ``phi`` (cycles, unwrapped) per group and actor. Each step
  ``phi += dt * r * sum_i w_i * speed_i / duration_i``: ``r`` is the product of the TimeScales above the
  blend, ``w_i`` the blend weights of the members renormalised over the members (equal when they
  all vanish). The blended cycle frequency is thus the weight-average of the members' frequencies.
* Alignment by sync points: the ``foot_down`` markers (:data:`SYNC_MARKER`) of each member clip,
  authored or detected. When every member has the same number K >= 1 of them with the same
  cyclic order of bones, member i's playhead is ``floor(phi) * D_i + warp_i(frac(phi))`` with
  ``warp_i`` piecewise linear through ``(k / K, s_ik)`` and ``(1, s_i0 + D_i)`` (``s_i0`` the first
  sync point on the bone of the first member's first sync point). Otherwise K = 1 with that bone's
  first marker (the first marker if a clip lacks the bone, 0 s if it has none).
* A group starts at ``phi = start_0 / D_0`` (the first member's ``start`` offset in its cycles;
  the other members' offsets are ignored): with ``start=0`` every member starts on its first sync
  point. Restarting a member restarts its whole group.
* Footstep markers (``foot_down``/``foot_up``) of a group fire once per step, from its leading
  member (the largest weight, the lowest leaf index on ties) while the members' summed weight
  reaches the event threshold; other markers keep the per-leaf rule (see :mod:`loci_ecs.events`).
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
    :data:`SYNC_DOC`); ``sync=False`` lets every child keep its own clock.
    """

    children: tuple["Node", ...]
    weights: Union[str, tuple[float, ...]]
    name: str | None = None
    sync: bool = True


@dataclass(frozen=True)
class BlendSpace1D:
    """1-D blend space: ``param`` picks a point between sorted ``thresholds`` (one per child).

    ``sync`` as for :class:`Blend`.
    """

    param: str
    children: tuple["Node", ...]
    thresholds: tuple[float, ...]
    name: str | None = None
    sync: bool = True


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


@dataclass(frozen=True)
class Stage:
    """One sequence stage; ``overlap_ms`` is the crossfade into this stage from the previous one.

    The first stage's overlap also blends the loop back to the start (the seed's semantics).
    A stage plays for ``duration`` seconds, by default its node's nominal length (a clip's length
    divided by its constant or default speed; the longest child of a blend; the base of a mask or
    additive; a time scale divides by its scale).
    """

    node: "Node"
    overlap_ms: float = 0.0
    duration: float | None = None  # seconds this stage plays; None: its node's nominal length


@dataclass(frozen=True)
class Sequence:
    """Play stages one after another, crossfading by each stage's overlap; optionally loop."""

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
