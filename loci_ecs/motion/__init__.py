"""Motions: the Motion protocol, sampled clips, keyed motions, markers and the clip library."""

from __future__ import annotations

from loci_ecs.motion.markers import Marker
from loci_ecs.motion.sampled import SampledClip

__all__ = ["Marker", "SampledClip"]
