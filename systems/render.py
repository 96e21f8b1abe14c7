"""RenderSystem: the thin esper Processor that hands every actor bank to the renderer and draws.

Each frame: ``renderer.clear()``, then for each bank of the simulation one ``submit`` of the live
rows ``[:n]`` (views, no copies) of its world-space joint rotations, positions and tints, then one
``renderer.draw()`` (three draw calls in all, whatever the number of actors or banks). It also
re-exports what demos need from the renderer, since demos may not import ``loci_ecs.render``.

    renderer = Renderer(1280, 720, mode="auto")
    sim.add_system(RenderSystem(renderer, sim))
"""

from __future__ import annotations

from typing import Any

import esper

from loci_ecs.render import (
    OrbitCamera, RenderError, build_bone_geometry, display_available, encoders, project_points, resolve_mode,
)
from loci_ecs.render.renderer import Renderer, RenderStats
from loci_ecs.render.viewer import Viewer

__all__ = ["RenderSystem", "Renderer", "RenderStats", "Viewer", "OrbitCamera", "RenderError", "display_available",
           "resolve_mode", "encoders", "project_points", "build_bone_geometry", "submit_banks"]


def submit_banks(renderer: Renderer, banks: Any) -> int:
    """Clear ``renderer`` and submit the live rows of every bank; returns the number of actors."""
    renderer.clear()
    total = 0
    for bank in banks:
        n = int(bank.n)
        if n == 0:
            continue
        renderer.submit(bank.skeleton, bank.model_rotations[:n], bank.model_positions[:n], bank.tints[:n])
        total += n
    return total


class RenderSystem(esper.Processor):
    """Submit all banks of ``sim`` (anything with a ``banks`` iterable) and draw, once per process().

    frame_on_first : aim the camera at the actors the first time there are any.
    """

    def __init__(self, renderer: Renderer, sim: Any, frame_on_first: bool = True):
        super().__init__()
        self.renderer = renderer
        self.sim = sim
        self.frame_on_first = bool(frame_on_first)
        self._framed = False

    def process(self, *args: Any, **kwargs: Any) -> None:
        n = submit_banks(self.renderer, self.sim.banks)
        if n and self.frame_on_first and not self._framed:
            self.renderer.frame_scene()
            self._framed = True
        self.renderer.draw()
