"""A BVH file anyone can have: the procedural humanoid's cycles written out with the BVH writer.

``write_example_bvh("walk.bvh")`` gives the tutorial (and ``loci-ecs play`` / ``info``) a real
file on a machine with no mocap at all; units are metres, 30 fps, 3 rotation channels per joint
and root position channels.
"""

from __future__ import annotations

import os
from pathlib import Path

from loci_ecs.errors import LociKeyError

__all__ = ["write_example_bvh"]


def write_example_bvh(path: str | os.PathLike = "walk.bvh", kind: str = "walk", frame_rate: float = 30.0) -> Path:
    """Write the procedural ``kind`` cycle (idle, walk, run, turn_left, turn_right) to ``path``."""
    from loci_ecs.io import Mocap, save_bvh
    from loci_ecs.procedural.gait import KINDS, make_cycle
    from loci_ecs.procedural.humanoid import humanoid

    if kind not in KINDS:
        raise LociKeyError(f"Unknown cycle {kind!r}; the procedural cycles are {list(KINDS)}.")
    skeleton = humanoid()
    save_bvh(Mocap(skeleton, make_cycle(kind, skeleton, frame_rate)), path)
    return Path(path)
