"""RenderSystem: the thin esper Processor that hands every actor bank to the renderer and draws.

Each frame: ``renderer.clear()``, then for each bank of the simulation one ``submit`` of the live
rows ``[:n]`` (views, no copies) of its world-space joint rotations, positions and tints, then one
``renderer.draw()`` (three draw calls in all, whatever the number of actors or banks). It also
re-exports what demos need from the renderer, since demos may not import ``loci_ecs.render``.

    renderer = Renderer(1280, 720, mode="auto")
    sim.add_system(RenderSystem(renderer, sim, zoom=zoom, draw=draw), at="render")
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Callable

import esper
import numpy as np

from loci_ecs.render import (
    OrbitCamera, RenderError, build_bone_geometry, display_available, encoders, project_points, resolve_mode,
)
from loci_ecs.render.output import encode_video, save_png
from loci_ecs.render.renderer import Renderer, RenderStats
from loci_ecs.render.viewer import Viewer
from loci_ecs.systems.skinning import PALETTE_FIELD, skinned_character

__all__ = ["RenderSystem", "Renderer", "RenderStats", "Viewer", "OrbitCamera", "RenderError", "display_available",
           "resolve_mode", "encoders", "project_points", "build_bone_geometry", "submit_banks", "actor_root",
           "run_scene", "DRAW_MODES", "encode_video", "save_png"]


DRAW_MODES = ("bones", "mesh", "both")


def submit_banks(renderer: Renderer, banks: Any, draw: str = "mesh", sim: Any = None) -> int:
    """Clear ``renderer`` and submit the live rows of every bank; returns the number of actors.

    draw : for banks of skinned characters (see :mod:`loci_ecs.systems.skinning`; needs ``sim``):
        ``"mesh"`` the skinned mesh, ``"bones"`` the bone impostors, ``"both"``. Other banks are
        always drawn as bones.
    """
    if draw not in DRAW_MODES:
        raise RenderError(f"Expected draw in {DRAW_MODES}, got {draw!r}.")
    renderer.clear()
    total = 0
    for bank in banks:
        n = int(bank.n)
        if n == 0:
            continue
        character = None if sim is None else skinned_character(sim, bank)
        if character is not None and draw != "bones":
            renderer.submit_skinned(character, bank.fields[PALETTE_FIELD][:n], bank.tints[:n],
                                    bank.model_positions[:n])
        if character is None or draw != "mesh":
            lib = getattr(bank, "library", None)
            m = int(getattr(lib, "motion_root", 0))
            renderer.submit(bank.skeleton, bank.model_rotations[:n], bank.model_positions[:n], bank.tints[:n],
                            getattr(lib, "translated_bones", ()), (m,) if m else ())
        total += n
    return total


class RenderSystem(esper.Processor):
    """Submit all banks of ``sim`` (anything with a ``banks`` iterable) and draw, once per process().

    frame_on_first : aim the camera at the actors the first time there are any.
    keep_in_view : afterwards, whenever a corner of the actors' bounds leaves the picture (or comes
        within ``KEEP_MARGIN`` of its edge), ease the camera towards a framing of them again, so
        actors that walk away stay in shot. Off while the camera follows one actor.
    draw : ``"mesh"`` / ``"bones"`` / ``"both"`` for skinned characters (see :func:`submit_banks`).
    """

    KEEP_MARGIN = 0.04   # fraction of the picture kept clear at each edge
    KEEP_RATE = 0.2      # fraction of the way to the new framing taken per frame

    def __init__(self, renderer: Renderer, sim: Any, frame_on_first: bool = True, zoom: float = 1.0,
                 keep_in_view: bool = True, draw: str = "mesh"):
        super().__init__()
        if draw not in DRAW_MODES:
            raise RenderError(f"Expected draw in {DRAW_MODES}, got {draw!r}.")
        self.draw = draw
        self.renderer = renderer
        self.sim = sim
        self.frame_on_first = bool(frame_on_first)
        self.zoom = float(zoom)  # applied after the first framing (<1 moves in)
        self.keep_in_view = bool(keep_in_view)
        self.following = False   # set by run_scene / the viewer while the camera tracks an actor
        self._framed = False

    def process(self, *args: Any, **kwargs: Any) -> None:
        n = submit_banks(self.renderer, self.sim.banks, self.draw, self.sim)
        if n and self.frame_on_first and not self._framed:
            self.renderer.frame_scene()
            if self.zoom != 1.0:
                self.renderer.camera.zoom(self.zoom)
            self._framed = True
        elif n and self.keep_in_view and self._framed and not self.following:
            self._keep_actors_in_view()
        self.renderer.draw()

    def _keep_actors_in_view(self) -> None:
        r = self.renderer
        bounds = r.scene_bounds()
        if bounds is None:
            return
        lo, hi = bounds
        lo = lo.copy()
        if r.reflection and getattr(r, "terrain", None) is None:  # the mirrored figures count too
            lo[1] = min(lo[1], 2.0 * r.floor_height - hi[1])
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        w, h = r.size
        cam = r.camera
        xy, _ = project_points(corners, cam.view_matrix(), cam.projection_matrix(w / max(h, 1)), w, h)
        m = self.KEEP_MARGIN
        inside = np.all((xy[:, 0] >= m * w) & (xy[:, 0] <= (1 - m) * w) & (xy[:, 1] >= m * h) & (xy[:, 1] <= (1 - m) * h))
        if inside:
            return
        goal = OrbitCamera(target=cam.target, yaw=cam.yaw, pitch=cam.pitch, distance=cam.distance, fov_y=cam.fov_y,
                           near=cam.near, far=cam.far)
        goal.frame(lo, hi, aspect=w / max(h, 1))
        k = self.KEEP_RATE
        cam.target = cam.target + k * (goal.target - cam.target)
        cam.zoom((cam.distance + k * (goal.distance - cam.distance)) / cam.distance)


def actor_root(banks: Any, actor: int) -> np.ndarray | None:
    """World position (3,) of the motion root (the joint that carries the travel, see
    ``ClipLibrary.motion_root``) of the ``actor``-th live actor counting across banks, or None."""
    for bank in banks:
        n = int(bank.n)
        if actor < n:
            root = int(getattr(getattr(bank, "library", None), "motion_root", 0))
            return np.asarray(bank.model_positions[actor, root], dtype=np.float64)
        actor -= n
    return None


def run_scene(sim: Any, step: Callable[[float], None] | None = None, frames: int = 600, dt: float = 1 / 60,
              headless: bool | None = None, out_dir: str | Path | None = None, every: int = 0,
              size: tuple[int, int] = (1280, 720), title: str = "loci-ecs",
              on_finish: Callable[[list[float]], None] | None = None, follow: int | None = None,
              setup: Callable[[Renderer], None] | None = None, zoom: float = 1.0,
              window_frames: int | None = None, controls: str | None = None, draw: str = "mesh",
              keep_in_view: bool = True, **renderer_options: Any) -> int:
    """Run ``sim`` with a renderer attached: a window when a display exists (``headless=None``), or
    headless for ``frames`` frames writing PNGs to ``out_dir`` (every ``every``-th frame; 0: the last
    one only). ``step(dt)`` advances the scene (default ``sim.step``); the RenderSystem draws inside it.
    ``on_finish`` gets the per-frame step+draw times in ms. ``follow``: the camera tracks that live
    actor (counted across banks) from the start. ``setup(renderer)`` runs once the renderer (and, in
    window mode, the viewer with its key handlers) exists, e.g. to push a demo's own key handlers.
    ``zoom`` scales the camera distance after the first automatic framing. In window mode the window
    closes after ``frames * dt`` simulated seconds (when ``frames > 0``), after ``window_frames``
    frames, or when the user closes it; ``controls`` adds a demo's own keys to the printed and
    on-screen help. Ctrl-C ends either mode early and still reports (``on_finish``).
    ``draw``: skinned characters as ``"mesh"``, ``"bones"`` or ``"both"``. ``keep_in_view``: the
    camera eases back onto the actors whenever they leave the picture (see :class:`RenderSystem`).
    Returns a process exit code.
    """
    mode = "auto" if headless is None else ("headless" if headless else "window")
    try:
        renderer = Renderer(int(size[0]), int(size[1]), mode, title=title, **renderer_options)
    except RenderError as err:
        print(f"{title}: {err}", file=sys.stderr)
        return 1
    step = step or sim.step
    render_system = RenderSystem(renderer, sim, zoom=zoom, draw=draw, keep_in_view=keep_in_view)
    render_system.following = follow is not None
    sim.add_system(render_system, at="render")
    frame_ms: list[float] = []
    try:
        if renderer.mode == "window":
            viewer = Viewer(renderer, None, follow=lambda a: actor_root(sim.banks, a), fixed_dt=dt,
                            controls=controls)
            viewer.follow_actor = follow

            def timed(_: float) -> None:  # every shown frame advances the scene by the fixed dt
                render_system.following = viewer.follow_actor is not None
                t0 = time.perf_counter()
                step(dt)
                frame_ms.append((time.perf_counter() - t0) * 1e3)
                if 0 < frames <= len(frame_ms):  # --seconds reached
                    viewer.stop()

            viewer.step = timed
            if setup is not None:
                setup(renderer)
            viewer.run(max_frames=window_frames)
        else:
            from loci_ecs.render.output import frame_path, save_png

            out = Path(out_dir if out_dir is not None else "out")
            shown = max(frames // 10, 1)
            if setup is not None:
                setup(renderer)
            for i in range(int(frames)):
                t0 = time.perf_counter()
                before = renderer.frames_drawn
                if follow is not None and i > 0:  # aim before the step draws (frame 0 frames the scene)
                    root = actor_root(sim.banks, follow)
                    if root is not None:
                        renderer.camera.target = root.copy()
                step(dt)
                if renderer.frames_drawn == before:  # a step that bypassed the processors
                    submit_banks(renderer, sim.banks, draw, sim)
                    renderer.draw()
                renderer.finish()
                frame_ms.append((time.perf_counter() - t0) * 1e3)
                last = i == frames - 1
                if (every > 0 and i % every == 0) or last:
                    save_png(frame_path(str(out / "frame_%05d.png"), i), renderer.read_pixels())
                if frames >= 30 and ((i + 1) % shown == 0 or last):
                    print(f"{title}: {i + 1}/{frames} frames", file=sys.stderr, flush=True)
            print(f"{title}: wrote PNG frames to {out}/", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"{title}: interrupted", file=sys.stderr)
    finally:
        renderer.close()
    if on_finish is not None:
        on_finish(frame_ms)
    return 0
