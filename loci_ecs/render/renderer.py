"""The scene renderer: batches of actors in, three draw calls out.

Per frame the caller submits one batch per skeleton (world joint rotations and positions and
per-actor tints, usually ``[:n]`` views of an actor bank); :meth:`Renderer.draw` turns all batches
into ONE float32 instance buffer (one kernel call per batch) and issues exactly three draws,
whatever the number of actors: the mirrored impostors (reflection), the floor quad blended over
it, then the impostors of every bone and joint of every actor.

The same code draws into a window or a headless EGL surface (see :mod:`loci_ecs.render.context`).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Any

import numpy as np

from loci_ecs.render.camera import OrbitCamera
from loci_ecs.render.context import RenderError, create_window
from loci_ecs.render.instances import FLOATS_PER_INSTANCE, BoneGeometry, build_bone_geometry, write_instances
from loci_ecs.render.shaders import FLOOR_FS, FLOOR_VS, IMPOSTOR_FS, IMPOSTOR_VS
from loci_ecs.skeleton import Skeleton

__all__ = ["Renderer", "RenderStats"]

_QUAD = np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype=np.float32)


@dataclass
class RenderStats:
    """What the last :meth:`Renderer.draw` did."""

    actors: int = 0
    instances: int = 0
    draw_calls: int = 0


class _Batch:
    __slots__ = ("geometry", "rotations", "positions", "tints")

    def __init__(self, geometry, rotations, positions, tints):
        self.geometry = geometry
        self.rotations = rotations
        self.positions = positions
        self.tints = tints


class Renderer:
    """Draws skeleton batches as lit ellipsoid bones with a reflection and a checker floor.

    width, height : surface size in pixels (the window's initial size in window mode)
    mode : ``"auto"`` (window when a display exists, else headless), ``"window"`` or ``"headless"``
    reflection, floor, joints : toggles (joints: a sphere at every joint, same draw call)
    floor_height : world height of the floor plane (UP = +Y)
    thickness : bone width as a fraction of its length

    Raises :class:`RenderError` when no OpenGL 3.3 context can be created.
    """

    def __init__(self, width: int = 1280, height: int = 720, mode: str = "auto", *, reflection: bool = True,
                 floor: bool = True, joints: bool = False, floor_height: float = 0.0, thickness: float = 0.3,
                 title: str = "loci-ecs", background=(0.16, 0.18, 0.22)):
        self.pyglet, self.window, self.mode = create_window(width, height, mode, title)
        self.gl = self.pyglet.gl
        self.reflection = bool(reflection)
        self.floor = bool(floor)
        self.joints = bool(joints)
        self.floor_height = float(floor_height)
        self.thickness = float(thickness)
        self.background = tuple(float(c) for c in background)
        self.camera = OrbitCamera()
        self.light_dir = np.array([0.35, 0.85, 0.4])  # world space, towards the light
        self.ambient = 0.3
        self.reflection_dim = 0.6
        self.floor_alpha = 0.7
        self.floor_tile: float | None = None   # None: from the scene scale
        self.floor_colors = ((0.78, 0.78, 0.80), (0.42, 0.43, 0.47))
        self.stats = RenderStats()
        self._scale = 1.0  # scene scale (an actor's extent), for the floor size and tile
        self._geometry: dict[tuple[int, bool], tuple[Skeleton, BoneGeometry]] = {}
        self._batches: list[_Batch] = []
        self._instances = np.zeros((0, FLOATS_PER_INSTANCE), dtype=np.float32)
        self._instance_capacity_bytes = 0
        self.frames_drawn = 0
        self._closed = False
        self.terrain = None  # a non-flat ground (render/terrain.py set_terrain): drawn instead of the floor
        self._setup_gl()

    # ------------------------------------------------------------------ GL objects
    def _setup_gl(self) -> None:
        gl = self.gl
        from pyglet.graphics.shader import Shader, ShaderProgram

        self._impostor = ShaderProgram(Shader(IMPOSTOR_VS, "vertex"), Shader(IMPOSTOR_FS, "fragment"))
        self._floor_prog = ShaderProgram(Shader(FLOOR_VS, "vertex"), Shader(FLOOR_FS, "fragment"))
        self._quad_vbo = self._gen_buffer()
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._quad_vbo)
        gl.glBufferData(gl.GL_ARRAY_BUFFER, _QUAD.nbytes, _QUAD.ctypes.data, gl.GL_STATIC_DRAW)
        self._instance_vbo = self._gen_buffer()
        # Impostor VAO: per-vertex corner + per-instance 3 matrix rows and a colour.
        self._impostor_vao = self._gen_vao()
        gl.glBindVertexArray(self._impostor_vao)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._quad_vbo)
        gl.glEnableVertexAttribArray(0)
        gl.glVertexAttribPointer(0, 2, gl.GL_FLOAT, gl.GL_FALSE, 8, ctypes.c_void_p(0))
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._instance_vbo)
        stride = FLOATS_PER_INSTANCE * 4
        for loc in range(1, 5):
            gl.glEnableVertexAttribArray(loc)
            gl.glVertexAttribPointer(loc, 4, gl.GL_FLOAT, gl.GL_FALSE, stride, ctypes.c_void_p((loc - 1) * 16))
            gl.glVertexAttribDivisor(loc, 1)
        self._floor_vao = self._gen_vao()
        gl.glBindVertexArray(self._floor_vao)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._quad_vbo)
        gl.glEnableVertexAttribArray(0)
        gl.glVertexAttribPointer(0, 2, gl.GL_FLOAT, gl.GL_FALSE, 8, ctypes.c_void_p(0))
        gl.glBindVertexArray(0)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)

    def _gen_buffer(self) -> int:
        h = self.gl.GLuint()
        self.gl.glGenBuffers(1, ctypes.byref(h))
        return h.value

    def _gen_vao(self) -> int:
        h = self.gl.GLuint()
        self.gl.glGenVertexArrays(1, ctypes.byref(h))
        return h.value

    # ------------------------------------------------------------------ scene input
    @property
    def size(self) -> tuple[int, int]:
        """Framebuffer size (width, height) in pixels."""
        w, h = self.window.get_framebuffer_size()
        return int(w), int(h)

    def geometry(self, skeleton: Skeleton) -> BoneGeometry:
        """The cached :class:`BoneGeometry` of ``skeleton`` (built on first use)."""
        key = (id(skeleton), self.joints)
        hit = self._geometry.get(key)
        if hit is None or hit[0] is not skeleton:
            hit = (skeleton, build_bone_geometry(skeleton, self.thickness, joints=self.joints))
            self._geometry[key] = hit
        return hit[1]

    def clear(self) -> None:
        """Forget the submitted batches (the next :meth:`draw` shows only the floor)."""
        self._batches.clear()

    def submit(self, skeleton: Skeleton, rotations: np.ndarray, positions: np.ndarray,
               tints: np.ndarray | None = None) -> None:
        """Add one batch for the next :meth:`draw`; arrays are referenced, not copied.

        rotations : ndarray, shape (n, B, 4), float32 — world joint rotations (x, y, z, w)
        positions : ndarray, shape (n, B, 3), float32 — world joint positions
        tints : ndarray, shape (n, 3), float32, or None (a neutral light grey)
        """
        rotations = np.asarray(rotations)
        positions = np.asarray(positions)
        B = skeleton.n_bones
        if rotations.ndim != 3 or rotations.shape[1:] != (B, 4):
            raise RenderError(f"Expected `rotations` to have shape (n, {B}, 4), got {rotations.shape}.")
        n = rotations.shape[0]
        if positions.shape != (n, B, 3):
            raise RenderError(f"Expected `positions` to have shape ({n}, {B}, 3), got {positions.shape}.")
        if tints is None:
            tints = np.full((n, 3), 0.8, dtype=np.float32)
        tints = np.asarray(tints)
        if tints.shape != (n, 3):
            raise RenderError(f"Expected `tints` to have shape ({n}, 3), got {tints.shape}.")
        self._batches.append(_Batch(self.geometry(skeleton), rotations, positions, tints))

    def scene_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Axis-aligned bounds (lo (3,), hi (3,)) of every submitted joint, or None when empty."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for b in self._batches:
            if b.positions.shape[0]:
                lo = np.minimum(lo, b.positions.min(axis=(0, 1)))
                hi = np.maximum(hi, b.positions.max(axis=(0, 1)))
        return None if not np.all(np.isfinite(lo)) else (lo, hi)

    def frame_scene(self, floor: bool = True) -> None:
        """Aim the camera at everything submitted, sized from its extent (any unit), and, with
        ``floor``, put the floor under the lowest joint."""
        bounds = self.scene_bounds()
        if bounds is None:
            return
        lo, hi = bounds
        ext = max((b.geometry.extent for b in self._batches), default=0.0)
        self._scale = float(max(ext, np.max(hi - lo) / 10.0, 1e-6))
        if floor:
            self.floor_height = float(lo[1])
        w, h = self.size
        self.camera.frame(lo, hi, aspect=w / max(h, 1))

    def set_scale(self, scale: float) -> None:
        """Scene scale (about one actor's height): sets the floor tile and size."""
        self._scale = float(scale)

    # ------------------------------------------------------------------ drawing
    def _fill_instances(self) -> int:
        total = sum(b.rotations.shape[0] * b.geometry.per_actor for b in self._batches)
        if self._instances.shape[0] < total:
            self._instances = np.zeros((max(total, 2 * self._instances.shape[0]), FLOATS_PER_INSTANCE), np.float32)
        row = 0
        for b in self._batches:  # one kernel call per batch (skeleton), never per actor
            k = b.rotations.shape[0] * b.geometry.per_actor
            write_instances(b.geometry, b.rotations, b.positions, b.tints, self._instances[row:row + k])
            row += k
        return total

    def _set(self, program, name: str, value) -> None:
        if name in program.uniforms:
            program[name] = value

    @staticmethod
    def _mat(m: np.ndarray) -> tuple:
        return tuple(float(x) for x in np.asarray(m, dtype=np.float64).T.ravel())  # column-major for GL

    def draw(self) -> RenderStats:
        """Render the submitted batches into the current surface (does not swap buffers)."""
        if self._closed:
            raise RenderError("The renderer is closed.")
        gl = self.gl
        self.window.switch_to()
        w, h = self.size
        gl.glViewport(0, 0, w, h)
        gl.glDisable(gl.GL_DITHER)  # exact colours, so reads back match the clear colour and tints
        gl.glClearColor(*self.background, 1.0)
        gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT)
        n_inst = self._fill_instances()
        calls = 0
        view = self.camera.view_matrix()
        proj = self.camera.projection_matrix(w / max(h, 1))
        mirror = np.eye(4)
        mirror[1, 1] = -1.0
        mirror[1, 3] = 2.0 * self.floor_height
        light_view = view[:3, :3] @ (self.light_dir / np.linalg.norm(self.light_dir))
        gl.glEnable(gl.GL_DEPTH_TEST)
        gl.glDepthFunc(gl.GL_LESS)
        gl.glDepthMask(gl.GL_TRUE)
        gl.glDisable(gl.GL_CULL_FACE)
        gl.glDisable(gl.GL_BLEND)
        if n_inst:
            gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._instance_vbo)
            nbytes = n_inst * FLOATS_PER_INSTANCE * 4
            if nbytes > self._instance_capacity_bytes:
                self._instance_capacity_bytes = max(nbytes, 2 * self._instance_capacity_bytes)
                gl.glBufferData(gl.GL_ARRAY_BUFFER, self._instance_capacity_bytes, None, gl.GL_STREAM_DRAW)
            gl.glBufferSubData(gl.GL_ARRAY_BUFFER, 0, nbytes, self._instances.ctypes.data)
            prog = self._impostor
            prog.use()
            self._set(prog, "u_view", self._mat(view))
            self._set(prog, "u_proj", self._mat(proj))
            self._set(prog, "u_light_dir", tuple(float(x) for x in light_view))
            self._set(prog, "u_ambient", float(self.ambient))
            gl.glBindVertexArray(self._impostor_vao)
            if self.reflection and self.terrain is None:  # no mirror where the ground is not flat
                # Discard mirrored points above the floor (they are body parts below it).
                plane_world = np.array([0.0, 1.0, 0.0, -self.floor_height])
                plane_view = np.linalg.inv(view).T @ plane_world
                self._set(prog, "u_mirror", self._mat(mirror))
                self._set(prog, "u_dim", float(self.reflection_dim))
                self._set(prog, "u_clip_plane", tuple(float(x) for x in plane_view))
                self._set(prog, "u_clip", 1)
                gl.glDrawArraysInstanced(gl.GL_TRIANGLE_STRIP, 0, 4, n_inst)
                calls += 1
            prog.stop()
        if self.terrain is not None:
            calls += self.terrain.draw(view, proj)
        elif self.floor:
            calls += self._draw_floor(view, proj)
        if n_inst:
            prog = self._impostor
            prog.use()
            gl.glDisable(gl.GL_BLEND)
            gl.glBindVertexArray(self._impostor_vao)
            self._set(prog, "u_mirror", self._mat(np.eye(4)))
            self._set(prog, "u_dim", 1.0)
            self._set(prog, "u_clip", 0)
            gl.glDrawArraysInstanced(gl.GL_TRIANGLE_STRIP, 0, 4, n_inst)
            calls += 1
            prog.stop()
        gl.glBindVertexArray(0)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)
        gl.glDisable(gl.GL_DEPTH_TEST)
        gl.glEnable(gl.GL_BLEND)  # pyglet's own drawing (HUD labels) expects blending on
        gl.glBlendFunc(gl.GL_SRC_ALPHA, gl.GL_ONE_MINUS_SRC_ALPHA)
        self.stats = RenderStats(sum(b.rotations.shape[0] for b in self._batches), n_inst, calls)
        self.frames_drawn += 1
        return self.stats

    def _draw_floor(self, view: np.ndarray, proj: np.ndarray) -> int:
        gl = self.gl
        prog = self._floor_prog
        prog.use()
        tile = self.floor_tile if self.floor_tile else self._scale * 0.5
        half = max(30.0 * self._scale, 1.5 * self.camera.distance)
        centre = np.array([self.camera.target[0], self.floor_height, self.camera.target[2]])
        # Snap the centre to whole tile pairs, so moving the camera never slides the checker.
        centre[[0, 2]] = np.round(centre[[0, 2]] / (2 * tile)) * 2 * tile
        self._set(prog, "u_view", self._mat(view))
        self._set(prog, "u_proj", self._mat(proj))
        self._set(prog, "u_center", tuple(float(x) for x in centre))
        self._set(prog, "u_half", float(half))
        self._set(prog, "u_tile", float(tile))
        self._set(prog, "u_color_a", self.floor_colors[0])
        self._set(prog, "u_color_b", self.floor_colors[1])
        self._set(prog, "u_alpha", float(self.floor_alpha))
        gl.glEnable(gl.GL_BLEND)
        gl.glBlendFunc(gl.GL_SRC_ALPHA, gl.GL_ONE_MINUS_SRC_ALPHA)
        gl.glBindVertexArray(self._floor_vao)
        gl.glDrawArrays(gl.GL_TRIANGLE_STRIP, 0, 4)
        gl.glDisable(gl.GL_BLEND)
        prog.stop()
        return 1

    # ------------------------------------------------------------------ read back
    def finish(self) -> None:
        """Block until the GL has finished drawing (for honest timings)."""
        self.gl.glFinish()

    def read_pixels(self) -> np.ndarray:
        """The current surface as ndarray, shape (height, width, 4), uint8, first row at the TOP."""
        gl = self.gl
        self.window.switch_to()  # another renderer may have made its context current since
        w, h = self.size
        buf = np.empty((h, w, 4), dtype=np.uint8)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        gl.glReadPixels(0, 0, w, h, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, buf.ctypes.data)
        return np.ascontiguousarray(buf[::-1])

    def screenshot(self, path) -> np.ndarray:
        """Save the current surface as a PNG (drawing first if nothing was drawn yet); returns the pixels."""
        from loci_ecs.render.output import save_png

        if self.frames_drawn == 0:
            self.draw()
        pixels = self.read_pixels()
        save_png(path, pixels)
        return pixels

    def record(self, path_pattern: str, frames: int, update=None, video=None, fps: float = 30.0,
               progress: bool | None = None) -> list:
        """Write ``frames`` numbered PNGs (and ``video`` .mp4/.gif); see :func:`loci_ecs.render.output.record`."""
        from loci_ecs.render.output import record

        return record(self, path_pattern, frames, update=update, video=video, fps=fps, progress=progress)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self.window.close()
            except Exception:
                pass

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
