"""The scene renderer: batches of actors in, a fixed number of draw calls out.

Per frame the caller submits one batch per skeleton (world joint rotations and positions and
per-actor tints, usually ``[:n]`` views of an actor bank); :meth:`Renderer.draw` turns all batches
into ONE float32 instance buffer (one kernel call per batch) and issues exactly three draws,
whatever the number of actors: the mirrored impostors (reflection), the floor quad blended over
it, then the impostors of every bone and joint of every actor.

Skinned batches (:meth:`Renderer.submit_skinned`: a :class:`~loci_ecs.character.SkinnedCharacter`
and its actors' palettes) are drawn as meshes skinned in the vertex shader: all palettes and tints
go up once per frame into two texture buffers. One kernel call per batch then culls the actors
against the view (and the mirrored view) and gives each part of each actor a level of detail
from its projected size (:mod:`loci_ecs.meshlod`: the coarsest level whose error is under
``lod_tolerance`` pixels; the reflection allows ``reflection_lod_scale`` times more), and the
actor ids, grouped by (pass, part, level), go up in one buffer. Each (pass, part, level) that has
actors is ONE instanced draw, whatever the number of actors: draw calls per frame are at most
1 (floor) + 2 (bones, when any) + 2 x (levels of the parts of the submitted characters), a bound
that does not depend on the actor count. Closed, consistently oriented parts draw front faces
only (``cull_back_faces``), which changes no pixel.

The same code draws into a window or a headless EGL surface (see :mod:`loci_ecs.render.context`).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Any

import numpy as np

from loci_ecs.render.camera import OrbitCamera
from loci_ecs.render.context import RenderError, create_window
from loci_ecs.render.instances import (
    FLOATS_PER_INSTANCE, BoneGeometry, SkinnedSelection, build_bone_geometry, frustum_planes, select_skinned,
    write_instances,
)
from loci_ecs.render.shaders import FLOOR_FS, FLOOR_VS, IMPOSTOR_FS, IMPOSTOR_VS, skin_sources
from loci_ecs.skeleton import Skeleton
from loci_ecs.skinning import skin_vertices

__all__ = ["Renderer", "RenderStats"]

_QUAD = np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype=np.float32)


@dataclass
class RenderStats:
    """What the last :meth:`Renderer.draw` did (``actors``: rows of all submitted batches, so an
    actor drawn as bones and as a mesh counts twice)."""

    actors: int = 0
    instances: int = 0
    draw_calls: int = 0
    skinned_instances: int = 0   # skinned actors drawn, summed over passes and parts (after culling)
    triangles: int = 0           # skinned-mesh triangles submitted, all passes


class _Batch:
    __slots__ = ("geometry", "rotations", "positions", "tints")

    def __init__(self, geometry, rotations, positions, tints):
        self.geometry = geometry
        self.rotations = rotations
        self.positions = positions
        self.tints = tints


class _SkinBatch:
    __slots__ = ("character", "palettes", "tints", "positions")

    def __init__(self, character, palettes, tints, positions):
        self.character = character
        self.palettes = palettes
        self.tints = tints
        self.positions = positions


class _PartGpu:
    """One mesh part on the GPU: every level of detail's vertices in one buffer, their triangles in
    one element buffer (level ``l``: indices ``starts[l]:starts[l + 1]``)."""

    __slots__ = ("vao", "vbo", "ebo", "starts", "has_normals", "color", "influences", "cull_face")

    def __init__(self, vao, vbo, ebo, starts, has_normals, color, influences, cull_face):
        self.vao, self.vbo, self.ebo = vao, vbo, ebo
        self.starts, self.has_normals, self.color = starts, has_normals, color
        self.influences, self.cull_face = influences, cull_face

    @property
    def count(self) -> int:
        """Indices of the full-detail level."""
        return int(self.starts[1] - self.starts[0])


class _SkinTables:
    """Per character, what culling and level choice read (see :func:`select_skinned`)."""

    __slots__ = ("bones", "bind_joints", "reach", "errors", "n_levels")

    def __init__(self, character: Any):
        used = np.unique(np.concatenate([p.mesh.joints[p.mesh.weights > 0].reshape(-1) for p in character.parts]))
        self.bones = used.astype(np.int32) if used.size else np.zeros(1, np.int32)
        ibm = np.asarray(character.inverse_bind, dtype=np.float64)
        self.bind_joints = np.ascontiguousarray(np.linalg.inv(ibm[self.bones])[:, :3, 3])
        # no skin vertex is farther from its joints' box than this (world units; see module docstring)
        reach = 0.0
        for p in character.parts:
            m = p.mesh
            hom = np.concatenate([m.positions, np.ones((m.positions.shape[0], 1))], axis=1).astype(np.float64)
            local = np.einsum("vkij,vj->vki", ibm[m.joints][:, :, :3, :], hom)
            dist = np.linalg.norm(local, axis=2) * np.asarray(character.bone_scales)[m.joints]
            reach = max(reach, float(np.max(np.where(m.weights > 0, dist, 0.0), initial=0.0)))
        self.reach = reach
        L = max(p.lods.n_levels for p in character.parts)
        self.errors = np.full((len(character.parts), L), np.inf)
        for i, p in enumerate(character.parts):
            self.errors[i, :p.lods.n_levels] = p.lods.errors
        self.n_levels = np.array([p.lods.n_levels for p in character.parts], dtype=np.int64)


class _RawProgram:
    """A GLSL program through plain GL calls, for what pyglet's ShaderProgram cannot introspect
    (``samplerBuffer`` uniforms). Same surface as pyglet's: ``use``, ``stop``, ``uniforms``, ``[name] = v``."""

    def __init__(self, gl, vertex: str, fragment: str):
        self.gl = gl
        shaders = []
        for src, kind in ((vertex, gl.GL_VERTEX_SHADER), (fragment, gl.GL_FRAGMENT_SHADER)):
            sh = gl.glCreateShader(kind)
            buf = ctypes.create_string_buffer(src.encode("utf-8"))
            ptr = ctypes.cast(ctypes.pointer(ctypes.pointer(buf)), ctypes.POINTER(ctypes.POINTER(gl.GLchar)))
            gl.glShaderSource(sh, 1, ptr, None)
            gl.glCompileShader(sh)
            ok = gl.GLint()
            gl.glGetShaderiv(sh, gl.GL_COMPILE_STATUS, ctypes.byref(ok))
            if not ok.value:
                raise RenderError(f"Skinning shader did not compile: {self._log(sh, gl.glGetShaderInfoLog)}")
            shaders.append(sh)
        self.id = gl.glCreateProgram()
        for sh in shaders:
            gl.glAttachShader(self.id, sh)
        gl.glLinkProgram(self.id)
        ok = gl.GLint()
        gl.glGetProgramiv(self.id, gl.GL_LINK_STATUS, ctypes.byref(ok))
        if not ok.value:
            raise RenderError(f"Skinning program did not link: {self._log(self.id, gl.glGetProgramInfoLog)}")
        for sh in shaders:
            gl.glDeleteShader(sh)
        count = gl.GLint()
        gl.glGetProgramiv(self.id, gl.GL_ACTIVE_UNIFORMS, ctypes.byref(count))
        self.uniforms: dict[str, int] = {}
        name = ctypes.create_string_buffer(256)
        size, kind, length = gl.GLint(), gl.GLenum(), gl.GLsizei()
        for i in range(count.value):
            gl.glGetActiveUniform(self.id, i, 256, ctypes.byref(length), ctypes.byref(size), ctypes.byref(kind),
                                  ctypes.cast(name, ctypes.POINTER(gl.GLchar)))
            key = name.value.decode()
            self.uniforms[key] = gl.glGetUniformLocation(self.id, name)

    @staticmethod
    def _log(obj, getter) -> str:
        buf = ctypes.create_string_buffer(4096)
        getter(obj, 4096, None, ctypes.cast(buf, ctypes.POINTER(ctypes.c_char)))
        return buf.value.decode(errors="replace")

    def use(self) -> None:
        self.gl.glUseProgram(self.id)

    def stop(self) -> None:
        self.gl.glUseProgram(0)

    def __setitem__(self, key: str, value) -> None:
        gl, loc = self.gl, self.uniforms[key]
        if isinstance(value, (bool, int, np.integer)):
            gl.glUniform1i(loc, int(value))
        elif isinstance(value, (float, np.floating)):
            gl.glUniform1f(loc, float(value))
        elif len(value) == 16:
            gl.glUniformMatrix4fv(loc, 1, gl.GL_FALSE, (gl.GLfloat * 16)(*value))
        elif len(value) == 3:
            gl.glUniform3f(loc, *(float(v) for v in value))
        else:
            gl.glUniform4f(loc, *(float(v) for v in value))


class Renderer:
    """Draws skeleton batches as lit ellipsoid bones with a reflection and a checker floor.

    width, height : surface size in pixels (the window's initial size in window mode)
    mode : ``"auto"`` (window when a display exists, else headless), ``"window"`` or ``"headless"``
    reflection, floor, joints : toggles (joints: a sphere at every joint, same draw call)
    floor_height : world height of the floor plane (UP = +Y)
    thickness : bone width as a fraction of its length

    Skinned meshes, attributes that may be changed between frames:
    ``lod_tolerance`` (px, default 1.0): each actor draws each part at the coarsest level of detail
    whose geometric error, projected at the actor's nearest depth, is at most this many pixels
    (0: always full detail); ``reflection_lod_scale`` (default 4): the mirrored pass allows that many
    times more; ``cull_instances``: actors whose bounding sphere is outside the view (or, for the
    reflection, whose mirror image is) are not drawn; ``cull_back_faces``: parts that are closed
    and consistently oriented draw front faces only (the same pixels, fewer rasterised triangles).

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
        self.lod_tolerance = 1.0
        self.reflection_lod_scale = 4.0
        self.cull_instances = True
        self.cull_back_faces = True
        self._scale = 1.0  # scene scale (an actor's extent), for the floor size and tile
        self._geometry: dict[tuple[int, bool], tuple[Skeleton, BoneGeometry]] = {}
        self._batches: list[_Batch] = []
        self._skin_batches: list[_SkinBatch] = []
        self._parts: dict[int, tuple[Any, list[_PartGpu], _SkinTables]] = {}  # id(character) -> GPU parts
        self._selections: list[SkinnedSelection] = []  # one per skinned batch, reused every frame
        self._skin_programs: dict[tuple[int, bool, bool], _RawProgram] = {}
        self._id_capacity_bytes = 0
        self._id_offsets: list[int] = []
        self._palette_capacity_bytes = 0
        self._tint_capacity_bytes = 0
        self._tint_stage = np.zeros((0, 4), dtype=np.float32)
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
        for influences in (4, 8):
            for clip in (False, True):
                for normals in (False, True):
                    self._skin_programs[influences, clip, normals] = _RawProgram(
                        gl, *skin_sources(influences, clip, normals))
        self._id_vbo = self._gen_buffer()  # per-instance actor ids, grouped by (batch, pass, part, level)
        self._palette_buf, self._tint_buf = self._gen_buffer(), self._gen_buffer()
        self._palette_tex, self._tint_tex = self._gen_texture(), self._gen_texture()
        for tex, buf in ((self._palette_tex, self._palette_buf), (self._tint_tex, self._tint_buf)):
            gl.glBindBuffer(gl.GL_TEXTURE_BUFFER, buf)
            gl.glBufferData(gl.GL_TEXTURE_BUFFER, 16, None, gl.GL_STREAM_DRAW)
            gl.glBindTexture(gl.GL_TEXTURE_BUFFER, tex)
            gl.glTexBuffer(gl.GL_TEXTURE_BUFFER, gl.GL_RGBA32F, buf)
        gl.glBindTexture(gl.GL_TEXTURE_BUFFER, 0)
        gl.glBindBuffer(gl.GL_TEXTURE_BUFFER, 0)
        limit = gl.GLint()
        gl.glGetIntegerv(gl.GL_MAX_TEXTURE_BUFFER_SIZE, ctypes.byref(limit))
        self.max_palette_texels = int(limit.value)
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

    def _gen_texture(self) -> int:
        h = self.gl.GLuint()
        self.gl.glGenTextures(1, ctypes.byref(h))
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

    def geometry(self, skeleton: Skeleton, stretch=(), hide=()) -> BoneGeometry:
        """The cached :class:`BoneGeometry` of ``skeleton`` (built on first use); ``stretch``: bones
        with animated length (a clip library's ``translated_bones``); ``hide``: bones not drawn."""
        st = tuple(int(b) for b in np.asarray(stretch).reshape(-1))
        hd = tuple(int(b) for b in np.asarray(hide).reshape(-1))
        key = (id(skeleton), self.joints, st, hd)
        hit = self._geometry.get(key)
        if hit is None or hit[0] is not skeleton:
            hit = (skeleton, build_bone_geometry(skeleton, self.thickness, joints=self.joints, stretch=st, hide=hd))
            self._geometry[key] = hit
        return hit[1]

    def clear(self) -> None:
        """Forget the submitted batches (the next :meth:`draw` shows only the floor)."""
        self._batches.clear()
        self._skin_batches.clear()

    def mesh_parts(self, character: Any) -> list[_PartGpu]:
        """The GPU buffers of ``character``'s mesh parts (uploaded on first use, then cached)."""
        return self._character_gpu(character)[0]

    def _character_gpu(self, character: Any) -> tuple[list[_PartGpu], _SkinTables]:
        hit = self._parts.get(id(character))
        if hit is not None and hit[0] is character:
            return hit[1], hit[2]
        gl = self.gl
        parts = []
        for part in character.parts:
            m, lods = part.mesh, part.lods
            k = m.joints.shape[1]
            rows = lods.vertices
            sections = [np.ascontiguousarray(m.positions[rows], np.float32),
                        np.ascontiguousarray(m.normals[rows], np.float32),
                        np.ascontiguousarray(m.joints[rows, :4], np.int32),
                        np.ascontiguousarray(m.weights[rows, :4], np.float32)]
            if k > 4:
                sections += [np.ascontiguousarray(m.joints[rows, 4:], np.int32),
                             np.ascontiguousarray(m.weights[rows, 4:], np.float32)]
            blob = b"".join(a.tobytes() for a in sections)
            vao, vbo, ebo = self._gen_vao(), self._gen_buffer(), self._gen_buffer()
            gl.glBindVertexArray(vao)
            gl.glBindBuffer(gl.GL_ARRAY_BUFFER, vbo)
            gl.glBufferData(gl.GL_ARRAY_BUFFER, len(blob), blob, gl.GL_STATIC_DRAW)
            offset = 0
            for loc, a in enumerate(sections):
                gl.glEnableVertexAttribArray(loc)
                width = a.shape[1]
                if a.dtype == np.int32:
                    gl.glVertexAttribIPointer(loc, width, gl.GL_INT, width * 4, ctypes.c_void_p(offset))
                else:
                    gl.glVertexAttribPointer(loc, width, gl.GL_FLOAT, gl.GL_FALSE, width * 4, ctypes.c_void_p(offset))
                offset += a.nbytes
            gl.glEnableVertexAttribArray(6)  # the actor id: pointed at its slice before each draw
            gl.glVertexAttribDivisor(6, 1)
            idx = np.ascontiguousarray(lods.indices, dtype=np.uint32)
            gl.glBindBuffer(gl.GL_ELEMENT_ARRAY_BUFFER, ebo)
            gl.glBufferData(gl.GL_ELEMENT_ARRAY_BUFFER, idx.nbytes, idx.ctypes.data, gl.GL_STATIC_DRAW)
            gl.glBindVertexArray(0)
            cull_face = None
            if lods.closed:  # back faces of a closed surface are always hidden behind front ones
                cull_face = gl.GL_BACK if lods.ccw_out else gl.GL_FRONT
            parts.append(_PartGpu(vao, vbo, ebo, np.asarray(lods.starts, dtype=np.int64), bool(part.has_normals),
                                  tuple(float(c) for c in np.asarray(part.base_color).reshape(4)),
                                  4 if k <= 4 else 8, cull_face))
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)
        tables = _SkinTables(character)
        self._parts[id(character)] = (character, parts, tables)
        return parts, tables

    def submit_skinned(self, character: Any, palettes: np.ndarray, tints: np.ndarray | None = None,
                       positions: np.ndarray | None = None) -> None:
        """Add a batch of skinned actors of one character for the next :meth:`draw` (referenced, not copied).

        character : :class:`~loci_ecs.character.SkinnedCharacter`
        palettes : ndarray, shape (n, B, 3, 4), float32, C-contiguous — from ``character.palettes``
        tints : ndarray, shape (n, 3), float32, or None (white: the parts' own colours)
        positions : ndarray, shape (n, B, 3), or None — world joint positions, only for framing
        """
        palettes = np.asarray(palettes)
        B = character.n_bones
        if palettes.ndim != 4 or palettes.shape[1:] != (B, 3, 4) or palettes.dtype != np.float32:
            raise RenderError(f"Expected float32 `palettes` of shape (n, {B}, 3, 4), got {palettes.dtype} "
                              f"{palettes.shape}.")
        if not palettes.flags.c_contiguous:
            raise RenderError("Expected C-contiguous `palettes` (a [:n] view of a bank field is).")
        n = palettes.shape[0]
        tints = np.ones((n, 3), dtype=np.float32) if tints is None else np.asarray(tints)
        if tints.shape != (n, 3):
            raise RenderError(f"Expected `tints` to have shape ({n}, 3), got {tints.shape}.")
        if positions is not None and np.shape(positions) != (n, B, 3):
            raise RenderError(f"Expected `positions` to have shape ({n}, {B}, 3), got {np.shape(positions)}.")
        self._skin_batches.append(_SkinBatch(character, palettes, tints, positions))

    def submit(self, skeleton: Skeleton, rotations: np.ndarray, positions: np.ndarray,
               tints: np.ndarray | None = None, stretch=(), hide=()) -> None:
        """Add one batch for the next :meth:`draw`; arrays are referenced, not copied.

        rotations : ndarray, shape (n, B, 4), float32 — world joint rotations (x, y, z, w)
        positions : ndarray, shape (n, B, 3), float32 — world joint positions
        tints : ndarray, shape (n, 3), float32, or None (a neutral light grey)
        stretch : bones drawn at their animated length (``library.translated_bones``; default none)
        hide : bones not drawn (see :func:`~loci_ecs.render.instances.build_bone_geometry`)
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
        self._batches.append(_Batch(self.geometry(skeleton, stretch, hide), rotations, positions, tints))

    def scene_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Axis-aligned bounds (lo (3,), hi (3,)) of every submitted joint, or None when empty."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for b in self._batches:
            if b.positions.shape[0]:
                lo = np.minimum(lo, b.positions.min(axis=(0, 1)))
                hi = np.maximum(hi, b.positions.max(axis=(0, 1)))
        for b in self._skin_batches:
            if b.positions is not None and b.positions.shape[0]:
                # the skin reaches past its joints (a head above the head joint, soles below the
                # ankles): skin actor 0 on the CPU once and widen every actor's joint box by as much
                pal = np.zeros((1, b.palettes.shape[1], 4, 4), dtype=np.float32)
                pal[0, :, :3] = b.palettes[0]
                pal[0, :, 3, 3] = 1.0
                verts = np.concatenate([skin_vertices(pal, p.mesh)[0] for p in b.character.parts])
                j0 = b.positions[0]
                below, above = verts.min(axis=0) - j0.min(axis=0), verts.max(axis=0) - j0.max(axis=0)
                lo = np.minimum(lo, b.positions.min(axis=(0, 1)) + np.minimum(below, 0))
                hi = np.maximum(hi, b.positions.max(axis=(0, 1)) + np.maximum(above, 0))
        return None if not np.all(np.isfinite(lo)) else (lo, hi)

    def frame_scene(self, floor: bool = True) -> None:
        """Aim the camera at everything submitted, sized from its extent (any unit), and, with
        ``floor``, put the floor under the lowest joint."""
        bounds = self.scene_bounds()
        if bounds is None:
            return
        lo, hi = bounds
        ext = max((b.geometry.extent for b in self._batches), default=0.0)
        for sb in self._skin_batches:
            if sb.positions is not None and sb.positions.shape[0]:
                ext = max(ext, float(np.max(np.ptp(sb.positions[0], axis=0))))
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
        n_skinned = self._upload_palettes()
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
        mirrored = bool(n_skinned and self.reflection and self.terrain is None)
        skin_instances = self._select_skinned(view, proj, mirror, mirrored, h) if n_skinned else 0
        skin_triangles = 0
        if mirrored:
            plane_view = np.linalg.inv(view).T @ np.array([0.0, 1.0, 0.0, -self.floor_height])
            c, t = self._draw_skinned(1, view, proj, light_view, mirror, self.reflection_dim, plane_view)
            calls, skin_triangles = calls + c, skin_triangles + t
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
        if n_skinned:
            c, t = self._draw_skinned(0, view, proj, light_view, np.eye(4), 1.0, None)
            calls, skin_triangles = calls + c, skin_triangles + t
        gl.glBindVertexArray(0)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)
        gl.glDisable(gl.GL_DEPTH_TEST)
        gl.glEnable(gl.GL_BLEND)  # pyglet's own drawing (HUD labels) expects blending on
        gl.glBlendFunc(gl.GL_SRC_ALPHA, gl.GL_ONE_MINUS_SRC_ALPHA)
        actors = sum(b.rotations.shape[0] for b in self._batches) + n_skinned
        self.stats = RenderStats(actors, n_inst, calls, skin_instances, skin_triangles)
        self.frames_drawn += 1
        return self.stats

    def _upload_palettes(self) -> int:
        """All skinned batches' palettes and tints into the two texture buffers; returns the actor count."""
        batches = [b for b in self._skin_batches if b.palettes.shape[0]]
        if not batches:
            return 0
        gl = self.gl
        texels = sum(b.palettes.shape[0] * b.palettes.shape[1] * 3 for b in batches)
        if texels > self.max_palette_texels:
            raise RenderError(f"{texels} palette texels exceed this GL's texture-buffer limit "
                              f"({self.max_palette_texels}); draw fewer skinned actors.")
        actors = sum(b.palettes.shape[0] for b in batches)
        if self._tint_stage.shape[0] < actors:
            self._tint_stage = np.zeros((max(actors, 2 * self._tint_stage.shape[0]), 4), dtype=np.float32)
        gl.glBindBuffer(gl.GL_TEXTURE_BUFFER, self._palette_buf)
        nbytes = texels * 16
        if nbytes > self._palette_capacity_bytes:
            self._palette_capacity_bytes = max(nbytes, 2 * self._palette_capacity_bytes)
        # orphan, then one write per batch: the driver need not wait for last frame's draws
        gl.glBufferData(gl.GL_TEXTURE_BUFFER, self._palette_capacity_bytes, None, gl.GL_STREAM_DRAW)
        offset, row = 0, 0
        for b in batches:
            gl.glBufferSubData(gl.GL_TEXTURE_BUFFER, offset, b.palettes.nbytes, b.palettes.ctypes.data)
            offset += b.palettes.nbytes
            n = b.palettes.shape[0]
            self._tint_stage[row:row + n, :3] = b.tints
            row += n
        gl.glBindBuffer(gl.GL_TEXTURE_BUFFER, self._tint_buf)
        tbytes = actors * 16
        if tbytes > self._tint_capacity_bytes:
            self._tint_capacity_bytes = max(tbytes, 2 * self._tint_capacity_bytes)
        gl.glBufferData(gl.GL_TEXTURE_BUFFER, self._tint_capacity_bytes, None, gl.GL_STREAM_DRAW)
        gl.glBufferSubData(gl.GL_TEXTURE_BUFFER, 0, tbytes, self._tint_stage.ctypes.data)
        gl.glBindBuffer(gl.GL_TEXTURE_BUFFER, 0)
        return actors

    def _select_skinned(self, view, proj, mirror, mirrored: bool, height: int) -> int:
        """Cull every skinned batch's actors and sort them into levels of detail (one kernel call
        per batch), then upload all their actor ids at once; returns the instances drawn."""
        clip = proj @ view
        planes = np.stack([frustum_planes(clip), frustum_planes(clip @ mirror)])
        depth_rows = np.stack([view[2], view[2] @ mirror])
        focal = float(proj[1, 1]) * height / 2.0
        tol = max(float(self.lod_tolerance), 0.0)
        tolerance = (tol, tol * max(float(self.reflection_lod_scale), 1.0))
        batches = [b for b in self._skin_batches if b.palettes.shape[0]]
        while len(self._selections) < len(batches):
            self._selections.append(SkinnedSelection())
        total, offset = 0, 0
        sizes = []
        for b, sel in zip(batches, self._selections):
            _, tables = self._character_gpu(b.character)
            total += select_skinned(b.palettes, tables, planes, depth_rows, (True, mirrored), focal,
                                    self.camera.near, tolerance, tol > 0.0, self.cull_instances, sel)
            sizes.append(int(sel.counts.sum()))
        gl = self.gl
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._id_vbo)
        nbytes = 4 * max(sum(sizes), 1)
        if nbytes > self._id_capacity_bytes:
            self._id_capacity_bytes = max(nbytes, 2 * self._id_capacity_bytes)
        gl.glBufferData(gl.GL_ARRAY_BUFFER, self._id_capacity_bytes, None, gl.GL_STREAM_DRAW)  # orphan
        self._id_offsets = []
        for size, sel in zip(sizes, self._selections):
            if size:
                gl.glBufferSubData(gl.GL_ARRAY_BUFFER, 4 * offset, 4 * size, sel.ids.ctypes.data)
            self._id_offsets.append(offset)
            offset += size
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)
        return total

    def _draw_skinned(self, pass_index: int, view, proj, light_view, mirror, dim, plane_view) -> tuple[int, int]:
        """Pass 0 (main) or 1 (mirrored) of every skinned batch: one instanced draw per part and
        level of detail that has actors; returns (draw calls, triangles)."""
        gl = self.gl
        gl.glActiveTexture(gl.GL_TEXTURE0)
        gl.glBindTexture(gl.GL_TEXTURE_BUFFER, self._palette_tex)
        gl.glActiveTexture(gl.GL_TEXTURE1)
        gl.glBindTexture(gl.GL_TEXTURE_BUFFER, self._tint_tex)
        gl.glActiveTexture(gl.GL_TEXTURE0)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._id_vbo)
        # the mirror flips the winding of every triangle on screen
        gl.glFrontFace(gl.GL_CW if pass_index == 1 else gl.GL_CCW)
        calls, triangles, texel, actor, current = 0, 0, 0, 0, None
        batches = [b for b in self._skin_batches if b.palettes.shape[0]]
        for b, sel, id_offset in zip(batches, self._selections, self._id_offsets):
            n, B = b.palettes.shape[:2]
            parts = self.mesh_parts(b.character)
            for p, part in enumerate(parts):
                prog = self._skin_programs[part.influences, pass_index == 1, part.has_normals]
                if prog is not current:
                    current = prog
                    prog.use()
                    self._set(prog, "u_palette", 0)
                    self._set(prog, "u_tints", 1)
                    self._set(prog, "u_view", self._mat(view))
                    self._set(prog, "u_proj", self._mat(proj))
                    self._set(prog, "u_mirror", self._mat(mirror))
                    self._set(prog, "u_light_dir", tuple(float(x) for x in light_view))
                    self._set(prog, "u_ambient", float(self.ambient))
                    self._set(prog, "u_dim", float(dim))
                    if plane_view is not None:
                        self._set(prog, "u_clip_plane", tuple(float(x) for x in plane_view))
                    current_batch = None
                if current_batch is not b:
                    current_batch = b
                    self._set(prog, "u_palette_base", texel)
                    self._set(prog, "u_actor_base", actor)
                    self._set(prog, "u_bones", B)
                self._set(prog, "u_color", part.color)
                if self.cull_back_faces and part.cull_face is not None:
                    gl.glEnable(gl.GL_CULL_FACE)
                    gl.glCullFace(part.cull_face)
                else:
                    gl.glDisable(gl.GL_CULL_FACE)
                gl.glBindVertexArray(part.vao)
                for level in range(part.starts.size - 1):
                    count = int(sel.counts[pass_index, p, level])
                    lo, hi = int(part.starts[level]), int(part.starts[level + 1])
                    if count == 0 or hi == lo:
                        continue
                    first = id_offset + int(sel.starts[pass_index, p, level])
                    gl.glVertexAttribIPointer(6, 1, gl.GL_INT, 4, ctypes.c_void_p(4 * first))
                    gl.glDrawElementsInstanced(gl.GL_TRIANGLES, hi - lo, gl.GL_UNSIGNED_INT,
                                               ctypes.c_void_p(4 * lo), count)
                    calls += 1
                    triangles += count * (hi - lo) // 3
            texel += n * B * 3
            actor += n
        gl.glBindVertexArray(0)
        gl.glDisable(gl.GL_CULL_FACE)
        gl.glFrontFace(gl.GL_CCW)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)
        gl.glBindTexture(gl.GL_TEXTURE_BUFFER, 0)
        if current is not None:
            current.stop()
        return calls, triangles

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
