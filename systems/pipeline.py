"""The ONE place that declares the frame pipeline order and its named slots.

    slot          system               what it does
    activities    ActivitySystem       advance activity crossfades (per-actor weights over activities)
    playheads     PlayheadSystem       advance leaf playheads by dt x speed, update leaf weights
    blend         BlendSystem          sample the active leaves, accumulate w * q into ONE pose, normalise
    root_motion   RootMotionSystem     blend leaf root deltas with the same weights, integrate Transform
    events        AnimEventSystem      markers crossed in (previous, current] -> batched dispatch
    world_pose    WorldPoseSystem      local-to-model with the world transform -> model buffers
    render        RenderSystem         (optional, added by run_scene) one instanced draw for all bones

User systems go in by slot name, ``sim.add_system(system, before="playheads")`` or
``after="root_motion"``: a system placed before a slot runs after every system placed before it
earlier (first added, first run), and likewise after a slot. esper runs processors by descending
priority; the priorities are derived here and nowhere else.
"""

from __future__ import annotations

from loci_ecs.errors import LociKeyError, LociValueError
from loci_ecs.systems.activity import ActivitySystem
from loci_ecs.systems.animation import BlendSystem, PlayheadSystem, RootMotionSystem, WorldPoseSystem
from loci_ecs.systems.events import AnimEventSystem

__all__ = ["STAGES", "PIPELINE", "SLOT_NAMES", "stage_priority", "slot_priority"]

STAGES = (
    ("activities", ActivitySystem),
    ("playheads", PlayheadSystem),
    ("blend", BlendSystem),
    ("root_motion", RootMotionSystem),
    ("events", AnimEventSystem),
    ("world_pose", WorldPoseSystem),
)
PIPELINE = tuple(system for _, system in STAGES)
SLOT_NAMES = tuple(name for name, _ in STAGES) + ("render",)

_SPACING = 10_000      # priority distance between two stages
_SLOT_ROOM = 4_000     # user systems one slot side can hold


def stage_priority(slot: str) -> int:
    """esper priority of the stage in ``slot`` (higher runs first); "render" runs last of all."""
    try:
        return (len(SLOT_NAMES) - SLOT_NAMES.index(slot)) * _SPACING
    except ValueError:
        raise LociKeyError(f"Unknown pipeline slot {slot!r}; the slots are {list(SLOT_NAMES)}.") from None


def slot_priority(before: str | None, after: str | None, nth: int) -> int:
    """Priority for the ``nth`` user system (0-based) placed ``before`` or ``after`` a slot.

    Neither given: after "world_pose", before "render" (the end of the animation pipeline).
    """
    if before is not None and after is not None:
        raise LociValueError("Give before= or after=, not both.")
    if nth >= _SLOT_ROOM:
        raise LociValueError(f"At most {_SLOT_ROOM} systems fit on one side of a slot.")
    if before is not None:
        return stage_priority(before) + _SLOT_ROOM + 1 - nth   # after earlier before-systems
    return stage_priority(after or "world_pose") - 1 - nth
