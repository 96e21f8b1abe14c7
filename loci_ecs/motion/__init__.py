"""Motions: the Motion protocol, sampled clips, keyed motions, markers and the clip library."""

from __future__ import annotations

from loci_ecs.motion.interpolate import CubicTable
from loci_ecs.motion.keyed import KeyedMotion
from loci_ecs.motion.library import ClipLibrary, remove_root_heading, resample_motion, root_track
from loci_ecs.motion.lookahead import LookAhead, look_ahead
from loci_ecs.motion.markers import Marker
from loci_ecs.motion.protocol import INTERPOLATIONS, Motion
from loci_ecs.motion.sampled import SampledClip

__all__ = [
    "ClipLibrary", "CubicTable", "INTERPOLATIONS", "KeyedMotion", "LookAhead", "Marker", "Motion", "SampledClip",
    "look_ahead", "remove_root_heading", "resample_motion", "root_track",
]
