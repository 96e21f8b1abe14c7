"""The ONE place that declares the frame pipeline order.

    dt -> ActivitySystem     advance activity crossfades (per-actor blend weights over activities)
       -> SamplingSystem     advance playheads, update leaf weights (blend params x masks)
       -> BlendingSystem     sample active leaves, accumulate w * q into one pose, normalise
       -> RootMotionSystem   blend leaf root deltas with the same weights, integrate Transform
       -> AnimEventSystem    markers crossed in (previous, current] -> batched dispatch
       -> PoseSystem         local-to-model with the world transform -> model buffers
       -> RenderSystem       (optional, systems/render.py) one instanced draw for all bones

esper runs processors by descending priority; priorities are derived from this order.
"""

from __future__ import annotations

from loci_ecs.systems.activity import ActivitySystem
from loci_ecs.systems.animation import BlendingSystem, PoseSystem, RootMotionSystem, SamplingSystem
from loci_ecs.systems.events import AnimEventSystem

__all__ = ["PIPELINE", "priority_of"]

PIPELINE = (ActivitySystem, SamplingSystem, BlendingSystem, RootMotionSystem, AnimEventSystem, PoseSystem)
RENDER_PRIORITY = 0  # the renderer, when attached, always runs last


def priority_of(stage: type) -> int:
    """esper priority for a pipeline stage (higher runs first)."""
    return (len(PIPELINE) - PIPELINE.index(stage)) * 10
