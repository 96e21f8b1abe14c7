"""Demo glue for IK on terrain: ``--terrain flat|hills|stairs|slope`` and ``--ik on|off``.

Used by the crowd and prototype demos: :func:`add_ik_arguments` adds the options, and
:func:`attach_demo_ik` builds the terrain, attaches the IK stage (systems/ik.py) with every actor
looking at the camera, and returns what the demo passes to ``run_scene``: ``setup`` (draws the
terrain instead of the floor) and ``step`` (feeds the camera's eye to the IK stage, then steps).
With ``--ik off`` the actors still stand on the terrain (their base follows it) but the solve is
skipped: the before/after pair ``docs/ik_off.png`` / ``docs/ik_on.png`` is made this way.
"""

from __future__ import annotations

import argparse
import math
from typing import Any, Callable


__all__ = ["add_ik_arguments", "attach_demo_ik", "make_terrain"]


def add_ik_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--terrain", choices=("flat", "hills", "stairs", "slope"), default=None,
                   help="ground to walk on, with foot planting and look-at at the camera (default: none)")
    p.add_argument("--ik", choices=("on", "off"), default="on", help="with --terrain: solve IK (default on)")


def make_terrain(name: str, radius: float) -> Any:
    """The demo terrain ``name`` covering a disc of ``radius`` metres around the origin."""
    from loci_ecs.terrain import FlatTerrain, hills, slope, stairs

    half = radius + 15.0
    if name == "hills":
        return hills(size=2 * half, origin=(-half, -half), amplitude=0.35, wavelength=7.0, resolution=0.1, seed=4)
    if name == "slope":
        return slope(math.radians(8.0), size=2 * half, origin=(-half, -half), direction=0.6)
    if name == "stairs":
        return stairs(0.12, 0.45, origin=(0.0, -0.5 * radius), n_steps=max(4, int(radius / 0.45)))
    return FlatTerrain()


class _DemoIK:
    def __init__(self, sim: Any, terrain: Any, ik: Any, step: Callable[[float], None], half: float):
        self.sim, self.terrain, self.ik, self._step, self.half = sim, terrain, ik, step, half
        self.renderer = None

    def setup(self, renderer: Any) -> None:
        from loci_ecs.systems.ik import show_terrain

        self.renderer = renderer
        show_terrain(renderer, self.terrain, half=self.half, resolution=0.06)

    def step(self, dt: float) -> None:
        if self.renderer is not None:
            self.ik.camera[:] = self.renderer.camera.eye
        self._step(dt)


def attach_demo_ik(sim: Any, args: argparse.Namespace, step: Callable[[float], None], radius: float) -> _DemoIK | None:
    """IK on ``sim`` per ``args`` (None without ``--terrain``); see the module docstring."""
    if getattr(args, "terrain", None) is None:
        return None
    from loci_ecs.systems.ik import attach_ik

    terrain = make_terrain(args.terrain, radius)
    ik = attach_ik(sim, terrain)
    ik.solve = args.ik == "on"
    for bank in sim.banks:
        bank.field("look_weight")[:] = 1.0
        bank.field("look_mode")[:] = 1  # LOOK_CAMERA
    return _DemoIK(sim, terrain, ik, step, radius + 10.0)
