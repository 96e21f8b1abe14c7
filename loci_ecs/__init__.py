"""loci-ecs: human-figure animation as an entity-component system.

The core (this package) holds the maths, skeletons, motions, anim-trees and kernels, and never
imports esper, pyglet, ``components`` or ``systems``. The front door, :class:`Simulation`, lives
in ``systems`` and is re-exported here lazily, so importing ``loci_ecs`` stays light and the
import direction stays one-way at import time.
"""

from __future__ import annotations

import importlib
from typing import Any

from loci_ecs.fk import forward_kinematics, local_to_model
from loci_ecs.pose import Pose
from loci_ecs.skeleton import BonePose, Cursor, Hierarchy, Skeleton, SkeletonBuilder, traverse, traverse_with

__version__ = "0.1.0"

# name -> module that defines it; resolved on first attribute access
_LAZY = {
    "load_bvh": "loci_ecs.io",
    "save_bvh": "loci_ecs.io",
    "BvhDocument": "loci_ecs.io",
    "BvhError": "loci_ecs.io",
    "load_asf_amc": "loci_ecs.io",
    "AsfAmcError": "loci_ecs.io",
    "Mocap": "loci_ecs.io",
    "load_gltf": "loci_ecs.io",
    "save_gltf": "loci_ecs.io",
    "GltfError": "loci_ecs.io",
    "Simulation": "systems.simulation",
}

__all__ = [
    "BonePose", "Cursor", "Hierarchy", "Pose", "Skeleton", "SkeletonBuilder",
    "forward_kinematics", "local_to_model", "traverse", "traverse_with", *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'loci_ecs' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
