"""The interactive window around a :class:`Renderer`: camera controls, pause/step and a HUD.

Controls: left drag orbits, right (or shift+left) drag pans, wheel zooms; ``F`` cycles the
followed actor (off, 0, 1, ...), ``Space`` pauses, ``.`` (period) steps one frame while paused,
``R`` re-frames the scene, ``J`` toggles joint spheres, ``M`` the reflection, ``Esc`` quits.
The HUD shows fps, actors, instances, draw calls and the simulation's frame time.
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import time
from typing import Any, Callable

import numpy as np

__all__ = ["Viewer", "CONTROLS"]

CONTROLS = ("mouse: left-drag orbit, right/shift-drag pan, wheel zoom | keys: F follow, Space pause, "
            ". step, R re-frame, J joints, M reflection, Esc quit")


class Viewer:
    """Runs the frame loop of a windowed renderer.

    step : called with ``dt`` (seconds) to advance the scene and submit batches (it may draw, e.g.
        through a RenderSystem; if it does not, the viewer draws). Not called while paused.
    follow : called with an actor number, returns that actor's world root position (3,) or None.
    fixed_dt : the step used by single-stepping (and by every frame when ``fixed`` is True).
    """

    def __init__(self, renderer: Any, step: Callable[[float], None] | None = None,
                 follow: Callable[[int], np.ndarray | None] | None = None, fixed_dt: float = 1 / 60,
                 fixed: bool = False, controls: str | None = None):
        if renderer.mode != "window":
            raise LociValueError(f"Expected a renderer in window mode, got mode {renderer.mode!r}.")
        self.renderer = renderer
        self.step = step
        self.follow_fn = follow
        self.fixed_dt = float(fixed_dt)
        self.fixed = bool(fixed)
        self.paused = False
        self.follow_actor: int | None = None
        self._step_once = False
        self._fps = 0.0
        self._sim_ms = 0.0
        self._quit = False
        pyglet = renderer.pyglet
        self._hud = pyglet.text.Label("", x=8, y=8, anchor_y="bottom", font_size=11, color=(255, 255, 255, 230))
        self.controls = CONTROLS if controls is None else f"{controls} | {CONTROLS}"
        self._help = pyglet.text.Label(self.controls, x=8, y=renderer.window.height - 8, anchor_y="top", font_size=10,
                                       color=(230, 230, 230, 200))
        self.sim_seconds = 0.0  # simulated time stepped so far
        self._install_handlers()

    def _install_handlers(self) -> None:
        window = self.renderer.window
        key = self.renderer.pyglet.window.key
        mouse = self.renderer.pyglet.window.mouse
        cam = self.renderer.camera

        @window.event
        def on_mouse_drag(x, y, dx, dy, buttons, modifiers):
            h = max(window.height, 1)
            if buttons & mouse.RIGHT or (buttons & mouse.LEFT and modifiers & key.MOD_SHIFT):
                cam.pan(-dx / h, -dy / h)
            elif buttons & mouse.LEFT:
                cam.orbit(-dx * 0.3, dy * 0.3)

        @window.event
        def on_mouse_scroll(x, y, scroll_x, scroll_y):
            cam.zoom(0.9 ** scroll_y)

        @window.event
        def on_key_press(symbol, modifiers):
            if symbol == key.ESCAPE:
                self._quit = True
            elif symbol == key.SPACE:
                self.paused = not self.paused
            elif symbol == key.PERIOD:
                self._step_once = True
            elif symbol == key.R:
                self.renderer.frame_scene()
            elif symbol == key.J:
                self.renderer.joints = not self.renderer.joints
            elif symbol == key.M:
                self.renderer.reflection = not self.renderer.reflection
            elif symbol == key.F:
                actors = self.renderer.stats.actors
                nxt = 0 if self.follow_actor is None else self.follow_actor + 1
                self.follow_actor = nxt if nxt < actors else None
            return True  # keep pyglet's default Esc-closes handler out of the way

        @window.event
        def on_close():
            self._quit = True

    def _update_hud(self) -> None:
        s = self.renderer.stats
        state = "paused" if self.paused else "running"
        follow = "-" if self.follow_actor is None else str(self.follow_actor)
        self._hud.text = (f"{self._fps:5.1f} fps | actors {s.actors} | instances {s.instances} | "
                          f"draw calls {s.draw_calls} | frame {self._sim_ms:5.2f} ms | {state} | follow {follow}")

    def stop(self) -> None:
        """End :meth:`run` after the current frame."""
        self._quit = True

    def run(self, max_frames: int | None = None, max_seconds: float | None = None) -> int:
        """Loop until the window closes, Esc, ``max_frames`` frames or ``max_seconds`` of simulated
        time; returns the number of frames shown. Prints the controls first."""
        r = self.renderer
        window = r.window
        print(f"controls: {self.controls}", flush=True)
        last = time.perf_counter()
        frames = 0
        smooth = None
        while not self._quit and not r._closed:
            window.dispatch_events()
            if self._quit:
                break
            now = time.perf_counter()
            dt = now - last
            last = now
            smooth = dt if smooth is None else 0.9 * smooth + 0.1 * dt
            self._fps = 1.0 / max(smooth, 1e-9)
            before = r.frames_drawn
            if self.step is not None and (not self.paused or self._step_once):
                t0 = time.perf_counter()
                step_dt = self.fixed_dt if (self.fixed or self._step_once) else min(dt, 0.1)
                self.step(step_dt)
                self.sim_seconds += step_dt
                self._sim_ms = (time.perf_counter() - t0) * 1000.0
                self._step_once = False
            if self.follow_actor is not None and self.follow_fn is not None:
                p = self.follow_fn(self.follow_actor)
                if p is not None:
                    r.camera.target = np.asarray(p, dtype=np.float64).copy()
                    before = -1  # the camera moved after the step drew: draw again
            if r.frames_drawn == before or before == -1:
                r.draw()
            self._update_hud()
            self._hud.draw()
            self._help.y = window.height - 8
            self._help.draw()
            window.flip()
            frames += 1
            if self._quit:
                break
            if max_frames is not None and frames >= max_frames:
                break
            if max_seconds is not None and self.sim_seconds >= max_seconds:
                break
        r.close()
        return frames
