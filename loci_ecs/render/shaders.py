"""GLSL 330 core sources: ray-cast ellipsoid impostors (bones and joints) and the checker floor.

Impostors: each instance is ONE quad (a 4-vertex triangle strip). The vertex shader places it in
the plane perpendicular to the view ray through the ellipsoid's front support plane, sized by the
ellipsoid's support function along the quad's two axes. Projecting from the eye onto a plane in
front of every point of the ellipsoid only shrinks lateral offsets, so the quad always covers the
silhouette (conservative) while staying tight for long thin bones. The fragment shader intersects
the view ray with the ellipsoid in unit-sphere space, discards misses, writes the true depth and
lights the analytic normal. Two triangles per bone, whatever the screen size, is what keeps a
10,000-actor crowd cheap on a CPU rasteriser (llvmpipe), where triangle setup dominates.

The reflection pass reuses the same program with ``u_mirror`` = reflection about the floor plane
and discards points that the mirror carries above the floor (parts of the body below it).

Skinned meshes (``SKIN_VS`` / ``SKIN_FS``): linear blend skinning in the vertex shader. Every
actor's palette (3 vec4 rows per bone, :func:`loci_ecs.skinning.bone_palette`) sits in one
RGBA32F texture buffer uploaded once per frame, and every actor's tint in a second one; an
instanced draw of one level of detail of one mesh part covers every actor of a batch drawn at
that level (a per-instance attribute, ``a_actor``, names the actor: the renderer culls and sorts
actors into levels on the CPU). The same lighting, mirror and clip plane as the impostors; parts
without normals are shaded with their triangles' own normals (screen-space derivatives).
"""

from __future__ import annotations

__all__ = ["IMPOSTOR_VS", "IMPOSTOR_FS", "FLOOR_VS", "FLOOR_FS", "CHECKER_GLSL", "SKIN_VS", "SKIN_FS", "skin_sources"]

IMPOSTOR_VS = """
#version 330 core
layout(location = 0) in vec2 corner;
layout(location = 1) in vec4 row0;
layout(location = 2) in vec4 row1;
layout(location = 3) in vec4 row2;
layout(location = 4) in vec4 color;

uniform mat4 u_view;
uniform mat4 u_proj;
uniform mat4 u_mirror;

out vec3 v_ray;            // view-space point on the quad (= ray direction from the eye)
flat out vec3 v_origin;    // eye in unit-sphere space
flat out mat3 v_inv;       // view -> unit-sphere linear map
flat out vec4 v_color;

void main() {
    mat3 a_world = transpose(mat3(row0.xyz, row1.xyz, row2.xyz));
    vec3 c_world = vec3(row0.w, row1.w, row2.w);
    mat3 mirror3 = mat3(u_mirror);
    vec3 c_m = (u_mirror * vec4(c_world, 1.0)).xyz;
    mat3 a = mat3(u_view) * mirror3 * a_world;
    vec3 c = (u_view * vec4(c_m, 1.0)).xyz;
    mat3 inv = inverse(a);

    float dist = length(c);
    vec3 w = c / max(dist, 1e-20);
    // Quad axes: u along the projected long axis (column 0), v completing the frame.
    vec3 ax = a[0];
    vec3 u = ax - dot(ax, w) * w;
    if (dot(u, u) < 1e-12 * dot(ax, ax)) {
        u = abs(w.x) < 0.9 ? cross(w, vec3(1.0, 0.0, 0.0)) : cross(w, vec3(0.0, 1.0, 0.0));
    }
    u = normalize(u);
    vec3 v = cross(w, u);
    mat3 at = transpose(a);
    float hu = length(at * u);   // support function: half-extent of the ellipsoid along u
    float hv = length(at * v);
    float hw = length(at * w);
    float d_front = max(dist - hw, 1e-4 * dist);
    vec3 p = w * d_front + (corner.x * hu * 1.02) * u + (corner.y * hv * 1.02) * v;

    v_ray = p;
    v_origin = -(inv * c);
    v_inv = inv;
    v_color = color;
    gl_Position = u_proj * vec4(p, 1.0);
}
"""

IMPOSTOR_FS = """
#version 330 core
in vec3 v_ray;
flat in vec3 v_origin;
flat in mat3 v_inv;
flat in vec4 v_color;

uniform mat4 u_proj;
uniform vec3 u_light_dir;     // view space, unit, pointing TOWARDS the light
uniform float u_ambient;
uniform float u_dim;          // 1 for actors, < 1 for the reflection
uniform vec4 u_clip_plane;    // view space; fragments with dot(plane, p) > 0 are discarded
uniform int u_clip;

out vec4 frag_color;

void main() {
    vec3 d = v_inv * v_ray;
    vec3 o = v_origin;
    float qa = dot(d, d);
    float qb = dot(o, d);
    float qc = dot(o, o) - 1.0;
    float disc = qb * qb - qa * qc;
    if (disc < 0.0) discard;
    float t = (-qb - sqrt(disc)) / qa;
    if (t <= 0.0) discard;
    vec3 hit = t * v_ray;                       // view space
    if (u_clip != 0 && dot(u_clip_plane, vec4(hit, 1.0)) > 0.0) discard;
    vec3 s = o + t * d;                         // on the unit sphere: its own normal
    vec3 n = normalize(transpose(v_inv) * s);   // inverse-transpose carries normals to view space
    if (dot(n, hit) > 0.0) n = -n;              // mirrored instances flip handedness
    float diffuse = max(dot(n, u_light_dir), 0.0);
    vec3 h = normalize(u_light_dir - normalize(hit));
    float spec = pow(max(dot(n, h), 0.0), 32.0) * 0.25;
    vec3 rgb = v_color.rgb * (u_ambient + (1.0 - u_ambient) * diffuse) + vec3(spec);
    frag_color = vec4(rgb * u_dim, 1.0);
    vec4 clip = u_proj * vec4(hit, 1.0);
    gl_FragDepth = clamp(0.5 * (clip.z / clip.w) + 0.5, 0.0, 1.0);
}
"""

FLOOR_VS = """
#version 330 core
layout(location = 0) in vec2 corner;
uniform mat4 u_view;
uniform mat4 u_proj;
uniform vec3 u_center;   // floor centre (world), y = floor height
uniform float u_half;    // half size of the floor quad
out vec3 v_world;
void main() {
    vec3 p = u_center + vec3(corner.x * u_half, 0.0, corner.y * u_half);
    v_world = p;
    gl_Position = u_proj * u_view * vec4(p, 1.0);
}
"""

# Box-filtered checker (analytic integral over the pixel footprint): crisp up close, a flat
# average far away instead of moire. Shared by the floor and the terrain fragment shaders.
CHECKER_GLSL = """
float checker_parity(vec2 xz, float tile) {
    vec2 p = xz / tile;
    vec2 w = fwidth(p) + 1e-5;
    vec2 i = 2.0 * (abs(fract((p - 0.5 * w) * 0.5) - 0.5) - abs(fract((p + 0.5 * w) * 0.5) - 0.5)) / w;
    return 0.5 - 0.5 * i.x * i.y;
}
"""

FLOOR_FS = """
#version 330 core
in vec3 v_world;
uniform vec3 u_center;
uniform float u_half;
uniform float u_tile;
uniform vec3 u_color_a;
uniform vec3 u_color_b;
uniform float u_alpha;
out vec4 frag_color;
""" + CHECKER_GLSL + """
void main() {
    vec3 rgb = mix(u_color_a, u_color_b, checker_parity(v_world.xz, u_tile));
    float r = length(v_world.xz - u_center.xz) / u_half;
    float fade = 1.0 - smoothstep(0.6, 1.0, r);   // soft edge instead of a hard horizon
    frag_color = vec4(rgb, u_alpha * fade);
}
"""

SKIN_VS = """
layout(location = 0) in vec3 a_position;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in ivec4 a_joints0;
layout(location = 3) in vec4 a_weights0;
#if INFLUENCES > 4
layout(location = 4) in ivec4 a_joints1;
layout(location = 5) in vec4 a_weights1;
#endif
layout(location = 6) in int a_actor;   // per instance: the actor's row in this batch (after culling)

uniform samplerBuffer u_palette;   // 3 texels (matrix rows) per bone per actor
uniform samplerBuffer u_tints;     // 1 texel per actor
uniform int u_palette_base;        // texel of this batch's first actor
uniform int u_actor_base;          // tint texel of this batch's first actor
uniform int u_bones;
uniform mat4 u_view;
uniform mat4 u_proj;
uniform mat4 u_mirror;
uniform vec4 u_color;

out vec3 v_view;
out vec3 v_normal;
flat out vec3 v_color;

void accumulate(inout vec4 r0, inout vec4 r1, inout vec4 r2, int base, int j, float w) {
    if (w == 0.0) return;
    int t = base + 3 * j;
    r0 += w * texelFetch(u_palette, t);
    r1 += w * texelFetch(u_palette, t + 1);
    r2 += w * texelFetch(u_palette, t + 2);
}

void main() {
    int base = u_palette_base + a_actor * u_bones * 3;
    vec4 r0 = vec4(0.0), r1 = vec4(0.0), r2 = vec4(0.0);
    for (int k = 0; k < 4; ++k) accumulate(r0, r1, r2, base, a_joints0[k], a_weights0[k]);
#if INFLUENCES > 4
    for (int k = 0; k < 4; ++k) accumulate(r0, r1, r2, base, a_joints1[k], a_weights1[k]);
#endif
    vec4 p = vec4(a_position, 1.0);
    vec3 world = vec3(dot(r0, p), dot(r1, p), dot(r2, p));
    vec3 n = vec3(dot(r0.xyz, a_normal), dot(r1.xyz, a_normal), dot(r2.xyz, a_normal));
    vec4 view = u_view * (u_mirror * vec4(world, 1.0));
    v_view = view.xyz;
    v_normal = mat3(u_view) * (mat3(u_mirror) * n);
    v_color = texelFetch(u_tints, u_actor_base + a_actor).rgb * u_color.rgb;
    gl_Position = u_proj * view;
}
"""

SKIN_FS = """
in vec3 v_view;
in vec3 v_normal;
flat in vec3 v_color;

uniform vec3 u_light_dir;
uniform float u_ambient;
uniform float u_dim;
uniform vec4 u_clip_plane;

out vec4 frag_color;

void main() {
#if CLIP
    if (dot(u_clip_plane, vec4(v_view, 1.0)) > 0.0) discard;
#endif
#if NORMALS
    vec3 n = v_normal;
#else
    vec3 n = cross(dFdx(v_view), dFdy(v_view));
#endif
    n = normalize(n + vec3(0.0, 0.0, 1e-20));
    if (dot(n, v_view) > 0.0) n = -n;           // two-sided: light the side that faces the eye
    float diffuse = max(dot(n, u_light_dir), 0.0);
    vec3 h = normalize(u_light_dir - normalize(v_view));
    float s = max(dot(n, h), 0.0);
    s *= s; s *= s; s *= s; s *= s; s *= s;     // s^32 by squaring: pow() is exp2(log2()) on a CPU
    float spec = s * 0.15;
    vec3 rgb = v_color * (u_ambient + (1.0 - u_ambient) * diffuse) + vec3(spec);
    frag_color = vec4(rgb * u_dim, 1.0);
}
"""


def skin_sources(influences: int, clip: bool, normals: bool = True) -> tuple[str, str]:
    """The skinning program's (vertex, fragment) sources for parts with ``influences`` (4 or 8)
    joints per vertex, for the main pass (``clip=False``) or the mirrored one (``clip=True``:
    fragments the mirror carries above the floor are discarded), shading with the vertex normals
    or (``normals=False``) with each triangle's own. Separate programs instead of uniform
    branches: llvmpipe evaluates both sides of a uniform branch for every lane, and a shader
    without ``discard`` keeps the early depth test."""
    head = (f"#version 330 core\n#define INFLUENCES {int(influences)}\n#define CLIP {int(bool(clip))}\n"
            f"#define NORMALS {int(bool(normals))}\n")
    return head + SKIN_VS, head + SKIN_FS
