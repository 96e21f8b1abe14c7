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

__all__ = ["Node", "Clip", "Blend", "BlendSpace1D", "Mask", "Additive", "Stage", "Sequence", "TimeScale", "Tree"]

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
    """N-ary blend. ``weights``: constants, or the name of a vector parameter of len(children)."""

    children: tuple["Node", ...]
    weights: Union[str, tuple[float, ...]]
    name: str | None = None


@dataclass(frozen=True)
class BlendSpace1D:
    """1-D blend space: ``param`` picks a point between sorted ``thresholds`` (one per child)."""

    param: str
    children: tuple["Node", ...]
    thresholds: tuple[float, ...]
    name: str | None = None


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
