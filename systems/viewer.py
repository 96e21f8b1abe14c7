"""Where demos find the scene runner: a thin alias of :func:`systems.render.run_scene`."""

from __future__ import annotations

from loci_ecs.systems.render import Viewer, run_scene

__all__ = ["run_scene", "Viewer"]
