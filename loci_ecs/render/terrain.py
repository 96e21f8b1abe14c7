"""Drawing a non-flat ground: a triangle mesh from a terrain's heights, checker-shaded along the surface.

:func:`terrain_mesh` samples a :class:`~loci_ecs.terrain.Terrain` on a regular grid (heights and
normals from the terrain's own batched query, so the drawn surface is the one the feet stand on:
exact for heightfields whose cells the grid matches, risers of stairs as steep as one grid cell);
:class:`TerrainDrawer` uploads it once and draws it opaque with a variant of the floor shader:
the same box-filtered checker, in world x/z (so the tiles follow the surface), lit by the normal;
faces steeper than about 45 degrees (stair risers) are lit by their own face normal in a plain
tone instead of the checker, and the treads of stairs alternate in tone, so treads and risers
read as distinct step faces.
A renderer with a terrain (``renderer.terrain``, set by :func:`set_terrain`) draws it instead of
the floor and skips the reflection, which only makes sense on a flat mirror.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from loci_ecs.render.shaders import CHECKER_GLSL

__all__ = ["terrain_mesh", "TerrainDrawer", "set_terrain", "TERRAIN_VS", "TERRAIN_FS"]

TERRAIN_VS = """
#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
uniform mat4 u_view;
uniform mat4 u_proj;
out vec3 v_world;
out vec3 v_normal;
void main() {
    v_world = position;
    v_normal = normal;
    gl_Position = u_proj * u_view * vec4(position, 1.0);
}
"""

TERRAIN_FS = """
#version 330 core
in vec3 v_world;
in vec3 v_normal;
uniform vec3 u_center;
uniform float u_half;
uniform float u_tile;
uniform vec3 u_color_a;
uniform vec3 u_color_b;
uniform vec3 u_light;      // world direction towards the light
uniform vec3 u_background;
uniform float u_band;      // stairs: the riser height (treads alternate in tone); 0: off
out vec4 frag_color;
""" + CHECKER_GLSL + """
void main() {
    // the face's own normal: a stair riser is one steep row of cells whose vertex normals are
    // the treads' +Y, so it would be lit (and checkered) as a tread and the steps would read as
    // shifted squares; steep faces are shaded by the face normal in a plain riser tone instead
    vec3 face = normalize(cross(dFdx(v_world), dFdy(v_world)));
    if (face.y < 0.0) face = -face;
    float steep = 1.0 - smoothstep(0.6, 0.8, face.y);
    vec3 n = normalize(mix(normalize(v_normal), face, steep));
    vec3 tread = mix(u_color_a, u_color_b, checker_parity(v_world.xz, u_tile));
    if (u_band > 0.0 && mod(floor(v_world.y / u_band + 0.5), 2.0) > 0.5) tread *= 0.82;
    vec3 riser = 0.5 * (u_color_a + u_color_b) * vec3(0.5, 0.47, 0.44);
    vec3 rgb = mix(tread, riser, steep);
    float lit = 0.45 + 0.55 * max(dot(n, normalize(u_light)), 0.0);
    float r = length(v_world.xz - u_center.xz) / u_half;
    float fade = 1.0 - smoothstep(0.7, 1.0, r);
    frag_color = vec4(mix(u_background, rgb * lit, fade), 1.0);
}
"""


def terrain_mesh(terrain: Any, center: Any, half: float, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangle indices of ``terrain`` over the square ``center +- half`` (x, z).

    Returns (vertices (V, 6) f32: position xyz, normal xyz; indices (T * 3,) u32), V = (k+1)^2
    for k = ceil(2 half / resolution) cells per side.
    """
    k = max(1, int(np.ceil(2.0 * float(half) / float(resolution))))
    cx, cz = float(center[0]), float(center[-1])
    xs = np.linspace(cx - half, cx + half, k + 1)
    zs = np.linspace(cz - half, cz + half, k + 1)
    xx, zz = np.meshgrid(xs, zs)
    pts = np.stack([xx.ravel(), zz.ravel()], axis=1)
    h, nrm = terrain.query(pts)
    verts = np.empty((pts.shape[0], 6), np.float32)
    verts[:, 0] = pts[:, 0]
    verts[:, 1] = h
    verts[:, 2] = pts[:, 1]
    verts[:, 3:] = nrm
    i = np.arange(k)
    a = (i[:, None] * (k + 1) + i[None, :]).ravel()  # lower-left corner of each cell (row z, col x)
    quads = np.stack([a, a + 1, a + k + 1, a + 1, a + k + 2, a + k + 1], axis=1)
    return verts, quads.astype(np.uint32).ravel()


class TerrainDrawer:
    """A terrain mesh on the GPU of ``renderer`` (built once), drawn by :meth:`draw` in one call.

    half : half size of the drawn square (metres); resolution : grid spacing (metres);
    center : (x, z) of the square (default the origin).
    """

    def __init__(self, renderer: Any, terrain: Any, half: float = 30.0, resolution: float = 0.1,
                 center: Any = (0.0, 0.0)):
        from pyglet.graphics.shader import Shader, ShaderProgram

        self.renderer = renderer
        self.terrain = terrain
        self.half = float(half)
        self.center = np.array([float(center[0]), 0.0, float(center[-1])])
        self.band = abs(float(getattr(terrain, "step_height", 0.0) or 0.0))  # stairs: alternate tread tones
        gl = renderer.gl
        renderer.window.switch_to()
        self._prog = ShaderProgram(Shader(TERRAIN_VS, "vertex"), Shader(TERRAIN_FS, "fragment"))
        verts, idx = terrain_mesh(terrain, (center[0], center[-1]), half, resolution)
        self.n_indices = int(idx.size)
        self._vao = renderer._gen_vao()
        self._vbo = renderer._gen_buffer()
        self._ebo = renderer._gen_buffer()
        gl.glBindVertexArray(self._vao)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._vbo)
        gl.glBufferData(gl.GL_ARRAY_BUFFER, verts.nbytes, verts.ctypes.data, gl.GL_STATIC_DRAW)
        gl.glBindBuffer(gl.GL_ELEMENT_ARRAY_BUFFER, self._ebo)
        gl.glBufferData(gl.GL_ELEMENT_ARRAY_BUFFER, idx.nbytes, idx.ctypes.data, gl.GL_STATIC_DRAW)
        for loc in range(2):
            gl.glEnableVertexAttribArray(loc)
            gl.glVertexAttribPointer(loc, 3, gl.GL_FLOAT, gl.GL_FALSE, 24, ctypes.c_void_p(12 * loc))
        gl.glBindVertexArray(0)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)

    def draw(self, view: np.ndarray, proj: np.ndarray) -> int:
        """Draw the mesh (depth-tested, opaque); returns the number of draw calls (1)."""
        r = self.renderer
        gl = r.gl
        prog = self._prog
        prog.use()
        tile = r.floor_tile if r.floor_tile else r._scale * 0.5
        r._set(prog, "u_view", r._mat(view))
        r._set(prog, "u_proj", r._mat(proj))
        r._set(prog, "u_center", tuple(float(x) for x in self.center))
        r._set(prog, "u_half", self.half)
        r._set(prog, "u_tile", float(tile))
        r._set(prog, "u_color_a", r.floor_colors[0])
        r._set(prog, "u_color_b", r.floor_colors[1])
        r._set(prog, "u_light", tuple(float(x) for x in r.light_dir))
        r._set(prog, "u_background", tuple(float(x) for x in r.background))
        r._set(prog, "u_band", self.band)
        gl.glDisable(gl.GL_BLEND)
        gl.glBindVertexArray(self._vao)
        gl.glDrawElements(gl.GL_TRIANGLES, self.n_indices, gl.GL_UNSIGNED_INT, ctypes.c_void_p(0))
        gl.glBindVertexArray(0)
        prog.stop()
        return 1


def set_terrain(renderer: Any, terrain: Any, half: float = 30.0, resolution: float = 0.1,
                center: Any = (0.0, 0.0)) -> TerrainDrawer | None:
    """Draw ``terrain`` in ``renderer`` instead of the flat floor (None or a flat terrain: the
    floor and reflection come back). Returns the drawer."""
    from loci_ecs.terrain import FlatTerrain

    if terrain is None or isinstance(terrain, FlatTerrain):
        renderer.terrain = None
        if isinstance(terrain, FlatTerrain):
            renderer.floor_height = terrain.height_value
        return None
    renderer.terrain = TerrainDrawer(renderer, terrain, half, resolution, center)
    return renderer.terrain
