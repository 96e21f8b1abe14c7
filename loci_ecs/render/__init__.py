"""The renderer: OpenGL 3.3 core through pyglet, windowed or headless (EGL).

Only ``systems/`` imports this package. The camera and instance maths (pure numpy/numba) load
eagerly; everything that touches pyglet loads on first use, so importing this package never
creates a GL context or chooses between window and headless mode.
"""

from __future__ import annotations

import importlib
from typing import Any

from loci_ecs.render.camera import OrbitCamera, look_at, perspective, project_points
from loci_ecs.render.context import RenderError, display_available, resolve_mode
from loci_ecs.render.instances import FLOATS_PER_INSTANCE, BoneGeometry, build_bone_geometry, write_instances

_LAZY = {
    "Renderer": "loci_ecs.render.renderer",
    "RenderStats": "loci_ecs.render.renderer",
    "Viewer": "loci_ecs.render.viewer",
    "save_png": "loci_ecs.render.output",
    "record": "loci_ecs.render.output",
    "encoders": "loci_ecs.render.output",
    "encode_video": "loci_ecs.render.output",
}

__all__ = [
    "OrbitCamera", "look_at", "perspective", "project_points", "RenderError", "display_available", "resolve_mode",
    "FLOATS_PER_INSTANCE", "BoneGeometry", "build_bone_geometry", "write_instances", *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'loci_ecs.render' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
