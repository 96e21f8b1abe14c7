"""Levels of detail of a skinned mesh part, built once at load: simplified triangle lists that keep
every vertex's skin weights, in an order a vertex cache likes.

Why: a software rasteriser (llvmpipe) pays per vertex shaded and per triangle set up, not per
pixel, so a crowd of small far figures costs as much as near ones unless far figures draw fewer
triangles. Each level here is a triangle list over the ORIGINAL vertices (edge collapse onto
existing vertices, meshoptimizer's ``meshopt_simplify``), so a level's vertices carry their own
positions, normals, joints and weights exactly: nothing is re-weighted or interpolated.

Build steps (:func:`build_lods`):

1. Weld vertices that share position, normal, joints and weights (glTF splits them at UV seams,
   which the renderer does not use; the simplifier would treat every seam as a border and barely
   reduce the mesh). Vertices with the same position but another normal (hard edges) stay apart:
   meshoptimizer keeps such seams paired, so a hard edge stays hard. Only the welded vertices are
   handed over (an unused duplicate would lock its twin as a seam). Where seams stop the
   simplifier well short of a level's target, that level welds across normals too (step 3).
2. Simplify the welded mesh to each target triangle count (levels are built from the full mesh,
   not chained). A level's error is the largest distance from any vertex of the full mesh to the
   level's surface (measured, brute force; meshoptimizer's own estimate runs 1-7x lower), in mesh
   units: the renderer turns it into pixels to choose a level per actor. A level that removes less
   than ``min_step`` of the previous one's triangles is dropped, and so is one no more accurate
   than a coarser one.
3. Where normals were welded across, give each triangle corner back the original vertex (of those
   welded together) whose normal best matches the triangle's face normal: hard edges stay hard.
4. Level 0 is the part's own triangle list, re-ordered for the vertex cache (same triangles, same
   winding, so full detail draws the same pixels); every level gets its own compact vertex range
   in first-use order (``meshopt_optimizeVertexCache`` + fetch order), so a small direct-mapped
   post-transform cache (llvmpipe's is 256 entries, reset every 1,024 indices) hits often.

It also tells whether the welded mesh is closed and consistently oriented (every edge used once
in each direction) and which winding faces out: the renderer culls back faces only then.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit

from loci_ecs.errors import LociValueError

__all__ = ["MeshLods", "build_lods", "level_error", "DEFAULT_LOD_FRACTIONS"]

DEFAULT_LOD_FRACTIONS = (1.0, 0.4, 0.17, 0.07, 0.027, 0.012)
"""Target triangle counts of the levels, as fractions of the full mesh."""


@dataclass(frozen=True)
class MeshLods:
    """The levels of detail of one mesh part (see the module docstring).

    vertices : ndarray, shape (V_gpu,), int32 — the part's vertex drawn at each GPU vertex slot:
        every level's vertex range, concatenated (upload ``mesh.positions[vertices]`` etc.)
    indices : ndarray, shape (I,), uint32 — every level's triangles, concatenated, into the GPU slots
    starts : ndarray, shape (L + 1,), int64 — level ``l`` is ``indices[starts[l]:starts[l + 1]]``
    errors : ndarray, shape (L,), float64 — geometric error of each level in mesh units (level 0: 0),
        non-decreasing
    closed : bool — the welded mesh is closed and consistently oriented (back faces may be culled)
    ccw_out : bool — counter-clockwise triangles (as seen) face outwards; meaningful when ``closed``
    """

    vertices: np.ndarray
    indices: np.ndarray
    starts: np.ndarray
    errors: np.ndarray
    closed: bool
    ccw_out: bool

    @property
    def n_levels(self) -> int:
        return int(self.errors.size)

    def triangles(self, level: int) -> int:
        """Triangles of ``level``."""
        return int((self.starts[level + 1] - self.starts[level]) // 3)


def _weld(positions: np.ndarray, joints: np.ndarray, weights: np.ndarray, normals: np.ndarray | None = None
          ) -> tuple[np.ndarray, np.ndarray]:
    """(representative (U,) int64: first vertex of each group, group of each vertex (V,) int64)."""
    cols = [positions.astype(np.float32).view(np.int32), joints.astype(np.int32), weights.astype(np.float32).view(np.int32)]
    if normals is not None:
        cols.append(normals.astype(np.float32).view(np.int32))
    key = np.concatenate(cols, axis=1)
    _, first, group = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first.astype(np.int64), group.reshape(-1).astype(np.int64)


def _closed_and_winding(tris: np.ndarray, positions: np.ndarray) -> tuple[bool, bool]:
    """(closed and consistently oriented, counter-clockwise faces outwards) of welded triangles (T, 3)."""
    if tris.shape[0] == 0:
        return False, True
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    if np.any(directed[:, 0] == directed[:, 1]):
        return False, True
    n = int(tris.max()) + 1
    code = directed[:, 0] * n + directed[:, 1]
    reverse = directed[:, 1] * n + directed[:, 0]
    uniq = np.unique(code)
    closed = uniq.size == code.size and np.isin(reverse, uniq).all()
    p = positions.astype(np.float64)
    a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    volume = float(np.einsum("ij,ij->", a, np.cross(b, c))) / 6.0  # > 0: counter-clockwise faces out
    return bool(closed), volume >= 0.0


@njit(cache=True, error_model="numpy")
def _closest_sq(px, py, pz, a, b, c):
    """Squared distance from point p to triangle (a, b, c) (Ericson, Real-Time Collision Detection 5.1.5)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = a[0], a[1], a[2]
    else:
        bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = b[0], b[1], b[2]
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = c[0], c[1], c[2]
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz = a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz = a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
        else:
            den = 1.0 / (va + vb + vc)
            v, w = vb * den, vc * den
            qx, qy, qz = a[0] + v * abx + w * acx, a[1] + v * aby + w * acy, a[2] + v * abz + w * acz
    return (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2


@njit(cache=True, error_model="numpy")
def _surface_distance(points, a, b, c, upper):
    """Largest distance from ``points`` (N, 3) to the nearest of the triangles (a, b, c) (T, 3
    each); ``upper`` (N,): a distance each point is known to be within (its nearest corner), so
    triangles whose bounding sphere lies farther are skipped."""
    T = a.shape[0]
    centre = (a + b + c) / 3.0
    radius = np.empty(T)
    for t in range(T):
        r = 0.0
        for q in (a, b, c):
            r = max(r, np.sqrt((q[t, 0] - centre[t, 0]) ** 2 + (q[t, 1] - centre[t, 1]) ** 2
                               + (q[t, 2] - centre[t, 2]) ** 2))
        radius[t] = r
    worst = 0.0
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best = upper[i] * upper[i] * (1.0 + 1e-9) + 1e-300
        for t in range(T):
            dc = np.sqrt((px - centre[t, 0]) ** 2 + (py - centre[t, 1]) ** 2 + (pz - centre[t, 2]) ** 2) - radius[t]
            if dc > 0.0 and dc * dc >= best:
                continue
            best = min(best, _closest_sq(px, py, pz, a[t], b[t], c[t]))
        worst = max(worst, best)
    return np.sqrt(worst)


def level_error(positions: np.ndarray, triangles: np.ndarray, points: np.ndarray | None = None) -> float:
    """Largest distance (mesh units) from any of ``points`` (N, 3; default ``positions``) to the
    surface of ``triangles`` (T, 3) over ``positions`` (V, 3): how far a level strays from the
    full mesh."""
    p = np.ascontiguousarray(positions, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    q = p if points is None else np.ascontiguousarray(points, dtype=np.float64)
    if t.shape[0] == 0 or q.shape[0] == 0:
        return 0.0
    from scipy.spatial import cKDTree

    upper, _ = cKDTree(p[np.unique(t)]).query(q)  # a corner is on the surface: an upper bound
    return float(_surface_distance(q, p[t[:, 0]], p[t[:, 1]], p[t[:, 2]], np.asarray(upper, dtype=np.float64)))


def _welded_input(mesh, tris: np.ndarray, normals: bool):
    """(representative vertex of each weld group, group of each vertex, welded triangle list (3T,)
    uint32, welded positions (U, 3) float32, meshoptimizer's error scale) of one weld."""
    import meshoptimizer

    first, group = _weld(mesh.positions, mesh.joints, mesh.weights, mesh.normals if normals else None)
    wpos = np.ascontiguousarray(mesh.positions[first], dtype=np.float32)
    wflat = np.ascontiguousarray(group[tris], dtype=np.uint32).reshape(-1)
    return first, group, wflat, wpos, float(meshoptimizer.simplify_scale(wpos))


def _simplify(wflat: np.ndarray, wpos: np.ndarray, target: int) -> tuple[np.ndarray, float]:
    """(triangles (T', 3) int64 into the welded vertices, relative error) simplified towards ``target``."""
    import meshoptimizer

    dst = np.empty_like(wflat)
    err = np.zeros(1, dtype=np.float32)
    k = meshoptimizer.simplify(dst, wflat, wpos, index_count=wflat.size, vertex_count=wpos.shape[0],
                               target_index_count=3 * target, target_error=1.0, result_error=err)
    return dst[:k].astype(np.int64).reshape(-1, 3), float(err[0])


def _corner_vertices(simple: np.ndarray, first: np.ndarray, group: np.ndarray, mesh) -> np.ndarray:
    """Original vertex of each corner of triangles (T, 3) over weld groups: of the vertices in the
    corner's group, the one whose normal is closest to the triangle's face normal, so a hard edge
    welded across keeps the shading of the side each triangle lies on."""
    out = first[simple]
    counts = np.bincount(group, minlength=first.size)
    shared = counts[simple] > 1
    if not shared.any():
        return out
    order = np.argsort(group, kind="stable")
    offsets = np.concatenate([[0], np.cumsum(counts)])
    p = mesh.positions.astype(np.float64)
    face = np.cross(p[out[:, 1]] - p[out[:, 0]], p[out[:, 2]] - p[out[:, 0]])
    for t, k in zip(*np.nonzero(shared)):  # load time, once per corner on a welded seam
        members = order[offsets[simple[t, k]]:offsets[simple[t, k] + 1]]
        out[t, k] = members[int(np.argmax(mesh.normals[members] @ face[t]))]
    return out


def _cache_order(tris: np.ndarray, n_vertices: int) -> np.ndarray:
    import meshoptimizer

    flat = np.ascontiguousarray(tris, dtype=np.uint32).reshape(-1)
    out = np.empty_like(flat)
    meshoptimizer.optimize_vertex_cache(out, flat, index_count=flat.size, vertex_count=n_vertices)
    return out.reshape(-1, 3)


def build_lods(mesh, indices: np.ndarray, fractions=DEFAULT_LOD_FRACTIONS, min_triangles: int = 24,
               min_step: float = 0.2) -> MeshLods:
    """The levels of detail of one skinned mesh part (see the module docstring).

    mesh : SkinMesh — positions (V, 3), normals (V, 3), joints and weights (V, K)
    indices : ndarray, shape (3T,) — the part's triangle list
    fractions : target triangle counts as fractions of T, first 1.0 (the full mesh), decreasing
    min_triangles : no level below this many triangles
    min_step : a level must have at most ``1 - min_step`` of the previous level's triangles
    """
    idx = np.asarray(indices).reshape(-1)
    v = int(mesh.positions.shape[0])
    if idx.size % 3 or (idx.size and (idx.min() < 0 or idx.max() >= v)):
        raise LociValueError(f"Expected a triangle list into {v} vertices, got {idx.size} indices "
                             f"in {idx.min(initial=0)}..{idx.max(initial=0)}.")
    fr = [float(f) for f in fractions]
    if not fr or fr[0] != 1.0 or any(b >= a or b <= 0 for a, b in zip(fr, fr[1:])):
        raise LociValueError(f"Expected `fractions` to start at 1.0 and decrease, got {fr}.")
    tris = idx.astype(np.int64).reshape(-1, 3)
    first, group = _weld(mesh.positions, mesh.joints, mesh.weights)
    closed, ccw_out = _closed_and_winding(group[tris], mesh.positions[first])
    if tris.shape[0] == 0:
        return MeshLods(np.zeros(0, np.int32), np.zeros(0, np.uint32), np.zeros(2, np.int64), np.zeros(1), False, True)
    # simplify over vertices welded where position, normal and skinning agree: UV seams vanish,
    # hard edges (same position, other normal) stay as seams, which meshoptimizer keeps paired.
    # Where seams stop that short of a level's target, weld across normals too (coarse levels of
    # small figures: their hard edges are a pixel or two).
    try:
        import meshoptimizer  # noqa: F401
    except ImportError:  # a declared dependency; without it, full detail only, in the file's order
        warnings.warn("meshoptimizer is not installed: skinned meshes get no levels of detail", stacklevel=2)
        fr = fr[:1]
    levels = [_cache_order(tris, v).astype(np.int64) if len(fr) > 1 else tris]
    errors = [0.0]
    welds = [_welded_input(mesh, tris, normals=True), _welded_input(mesh, tris, normals=False)] if len(fr) > 1 else []
    for f in fr[1:]:
        target = max(int(round(tris.shape[0] * f)), min_triangles)
        if target > (1.0 - min_step) * len(levels[-1]):
            continue
        for first, group, wflat, wpos, scale in welds:
            simple, err = _simplify(wflat, wpos, target)
            if simple.shape[0] <= 1.25 * target:
                break
        if simple.shape[0] == 0 or simple.shape[0] > (1.0 - min_step) * len(levels[-1]):
            continue
        corners = _corner_vertices(simple, first, group, mesh)
        # meshoptimizer's own estimate runs 1-7x under the true distance on the Khronos models:
        # the renderer's pixel bound uses the measured one
        used = np.unique(welds[1][0])  # one vertex per distinct position
        levels.append(_cache_order(corners, v).astype(np.int64))
        errors.append(max(err * scale, level_error(mesh.positions, corners, mesh.positions[used])))
    # a level no more accurate than a coarser one is never the best choice: drop it
    i = 1
    while i < len(levels) - 1:
        if errors[i] >= errors[i + 1]:
            del levels[i], errors[i]
            i = max(i - 1, 1)
        else:
            i += 1
    # every level: its own compact vertex range in first-use order
    gpu_vertices, gpu_indices, starts = [], [], [0]
    base = 0
    for lv in levels:
        flat = lv.reshape(-1)
        used, first_use = np.unique(flat, return_index=True)
        order = used[np.argsort(first_use)]
        slot = np.empty(v, dtype=np.int64)
        slot[order] = np.arange(order.size) + base
        gpu_vertices.append(order)
        gpu_indices.append(slot[flat])
        base += order.size
        starts.append(starts[-1] + flat.size)
    return MeshLods(np.concatenate(gpu_vertices).astype(np.int32), np.concatenate(gpu_indices).astype(np.uint32),
                    np.asarray(starts, dtype=np.int64), np.asarray(errors, dtype=np.float64), closed, ccw_out)
