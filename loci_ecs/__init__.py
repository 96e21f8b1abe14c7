"""loci-ecs: human-figure animation as an entity-component system.

Everything installs under this one namespace: the core modules (maths, skeletons, motions,
anim-trees, kernels, io) plus ``loci_ecs.components`` (actor banks and handles),
``loci_ecs.systems`` (the pipeline and :class:`Simulation`) and ``loci_ecs.demos``. The core never
imports esper, pyglet, components or systems; the front door, :class:`Simulation`, and the
extension contract's :class:`BankSystem` are re-exported here lazily, so importing ``loci_ecs``
stays light and the import direction stays one-way at import time.
"""

from __future__ import annotations

import importlib
from typing import Any

import loci_ecs.threads  # noqa: F401  (sets OMP_WAIT_POLICY before numba's threads start)
from loci_ecs.errors import (
    LocatedError, LociError, LociKeyError, LociLookupError, LociRuntimeError, LociTypeError, LociValueError,
)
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
    "Simulation": "loci_ecs.systems.simulation",
    "BankSystem": "loci_ecs.systems.base",
    "SLOT_NAMES": "loci_ecs.systems.pipeline",
    "StaleHandleError": "loci_ecs.components.bank",
    "TreeError": "loci_ecs.animtree",
    "ScriptError": "loci_ecs.script",
}

__all__ = [
    "BonePose", "Cursor", "Hierarchy", "Pose", "Skeleton", "SkeletonBuilder",
    "LociError", "LociValueError", "LociTypeError", "LociLookupError", "LociKeyError", "LociRuntimeError", "LocatedError",
    "forward_kinematics", "local_to_model", "traverse", "traverse_with", *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'loci_ecs' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
