"""Procedural content that needs no data files: a parametric humanoid and looping locomotion cycles.

``humanoid(height)`` builds the 31-bone skeleton; ``locomotion_clips()`` / ``make_cycle()`` make
idle, walk, run and turn cycles as SampledClips with root motion and foot-contact markers;
``CYCLE_INFO`` / ``cycle_info()`` give each cycle's exact displacement and turn;
``write_example_bvh(path)`` writes a cycle as a BVH file.
"""

from __future__ import annotations

from loci_ecs.procedural.example import write_example_bvh
from loci_ecs.procedural.gait import CYCLE_INFO, KINDS, CycleInfo, cycle_info, locomotion_clips, make_cycle
from loci_ecs.procedural.humanoid import DEFAULT_HEIGHT, HUMANOID_BONES, humanoid
from loci_ecs.procedural.ik import two_bone_ik

__all__ = [
    "CYCLE_INFO", "CycleInfo", "DEFAULT_HEIGHT", "HUMANOID_BONES", "KINDS", "cycle_info",
    "humanoid", "locomotion_clips", "make_cycle", "two_bone_ik", "write_example_bvh",
]
