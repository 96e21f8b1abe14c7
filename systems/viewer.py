"""Where demos find the scene runner: a thin alias of :func:`systems.render.run_scene`."""

from __future__ import annotations

from systems.render import Viewer, run_scene

__all__ = ["run_scene", "Viewer"]
