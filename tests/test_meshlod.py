"""Levels of detail of skinned mesh parts (loci_ecs.meshlod), checked against independent references:
the file's own triangles (level 0), a numpy brute-force point-to-triangle distance (level errors),
and plain edge counting (closed / winding)."""

from __future__ import annotations

import numpy as np
import pytest

from loci_ecs.character import load_characters
from loci_ecs.errors import LociValueError
from loci_ecs.meshlod import build_lods, level_error
from loci_ecs.skinning import skin_mesh

pytest.importorskip("meshoptimizer", reason="meshoptimizer (a declared dependency) builds the levels")

MODELS = ["CesiumMan/CesiumMan.glb", "RiggedFigure/RiggedFigure.glb", "RiggedSimple/RiggedSimple.glb",
          "Fox/Fox.glb", "SimpleSkin/SimpleSkin.gltf"]


def _box():
    """A closed unit cube, 8 vertices, 12 counter-clockwise (outward) triangles, one bone."""
    p = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float32)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    tris = np.array(tris)
    centre = p.mean(0)
    for t in tris:  # make every face point away from the centre
        n = np.cross(p[t[1]] - p[t[0]], p[t[2]] - p[t[0]])
        if np.dot(n, p[t].mean(0) - centre) < 0:
            t[[1, 2]] = t[[2, 1]]
    j = np.zeros((8, 4), np.int32)
    w = np.zeros((8, 4), np.float32)
    w[:, 0] = 1
    return skin_mesh(p, j, w), tris.reshape(-1).astype(np.uint32)


def _brute_distance(points, tri_pos):
    """Largest distance from each point to the nearest triangle: dense barycentric sampling is NOT used;
    exact closest points via the projection / edge / vertex cases, all in numpy."""
    a, b, c = tri_pos[:, 0][None], tri_pos[:, 1][None], tri_pos[:, 2][None]
    p = points[:, None]
    n = np.cross(b - a, c - a)
    nn = np.maximum(np.einsum("ntk,ntk->nt", n, n), 1e-30)
    d = np.einsum("ntk,ntk->nt", p - a, n) / nn
    q = p - d[..., None] * n
    inside = np.ones(d.shape, bool)
    for x, y in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ntk,ntk->nt", np.cross(y - x, q - x), n) >= 0
    dist = np.where(inside, np.abs(d) * np.sqrt(nn), np.inf)
    for x, y in ((a, b), (b, c), (c, a)):
        e = y - x
        t = np.clip(np.einsum("ntk,ntk->nt", p - x, e) / np.maximum(np.einsum("ntk,ntk->nt", e, e), 1e-30), 0, 1)
        dist = np.minimum(dist, np.linalg.norm(p - (x + t[..., None] * e), axis=-1))
    return dist.min(axis=1).max()


def test_bad_inputs_are_rejected():
    mesh, idx = _box()
    with pytest.raises(LociValueError, match="triangle list"):
        build_lods(mesh, idx[:-1])
    with pytest.raises(LociValueError, match="triangle list"):
        build_lods(mesh, np.append(idx[:-3], [0, 1, 99]).astype(np.uint32))
    with pytest.raises(LociValueError, match="fractions"):
        build_lods(mesh, idx, fractions=(0.5, 0.25))
    with pytest.raises(LociValueError, match="fractions"):
        build_lods(mesh, idx, fractions=(1.0, 0.5, 0.6))


def test_closed_and_winding_of_a_cube():
    mesh, idx = _box()
    lods = build_lods(mesh, idx)
    assert lods.closed and lods.ccw_out
    flipped = idx.reshape(-1, 3)[:, [0, 2, 1]].reshape(-1)
    assert not build_lods(mesh, flipped).ccw_out
    assert not build_lods(mesh, idx[:-3]).closed  # a face missing: a border
    mixed = idx.reshape(-1, 3).copy()
    mixed[0] = mixed[0, [0, 2, 1]]
    assert not build_lods(mesh, mixed.reshape(-1)).closed  # one triangle wound the other way


def test_vertices_with_other_skinning_are_not_welded():
    """Two cubes sharing a face's positions but skinned to different bones stay two pieces: the
    weld that lets the simplifier cross UV seams must not glue limbs together."""
    mesh, idx = _box()
    p = np.concatenate([mesh.positions, mesh.positions])
    j = np.concatenate([mesh.joints, mesh.joints + np.array([1, 0, 0, 0], np.int32)])
    w = np.concatenate([mesh.weights, mesh.weights])
    two = skin_mesh(p, j, w)
    tris = np.concatenate([idx, idx + 8]).astype(np.uint32)
    lods = build_lods(two, tris)
    assert lods.closed  # each cube closed on its own; welded across bones they would be non-manifold
    for level in range(lods.n_levels):
        t = lods.vertices[lods.indices[lods.starts[level]:lods.starts[level + 1]]].reshape(-1, 3)
        assert np.all((t < 8).all(axis=1) | (t >= 8).all(axis=1)), "a triangle mixes the two bones' vertices"


@pytest.mark.parametrize("model", MODELS)
def test_levels_of_the_khronos_models(gltf_dir, model):
    (c,) = load_characters(gltf_dir / model)[:1]
    part = c.parts[0]
    lods = part.lods
    v = part.mesh.positions.shape[0]
    assert lods.vertices.min() >= 0 and lods.vertices.max() < v
    assert lods.indices.max() < lods.vertices.size
    # level 0: the file's own triangles, same winding (cyclic rotations allowed), any order
    ref = part.indices.reshape(-1, 3)
    got = lods.vertices[lods.indices[lods.starts[0]:lods.starts[1]]].reshape(-1, 3)

    def canon(t):
        r = np.argmin(t, axis=1)
        return np.sort([tuple(np.roll(row, -k)) for row, k in zip(t, r)], axis=0)

    assert got.shape == ref.shape and np.array_equal(canon(got), canon(ref))
    tris = [lods.triangles(i) for i in range(lods.n_levels)]
    assert all(b < a for a, b in zip(tris, tris[1:])), tris
    assert lods.errors[0] == 0 and np.all(np.diff(lods.errors) > 0), lods.errors
    if model.startswith(("CesiumMan", "Fox")):
        assert lods.n_levels >= 4 and tris[-1] <= tris[0] // 10
    if model.startswith("SimpleSkin"):
        assert not lods.closed  # a flat sheet: its back faces are visible
    else:
        assert lods.closed and lods.ccw_out
    # each level's recorded error covers the true largest distance of the full mesh from it
    pos = part.mesh.positions.astype(np.float64)
    for level in range(1, min(lods.n_levels, 4)):
        t = lods.vertices[lods.indices[lods.starts[level]:lods.starts[level + 1]]].reshape(-1, 3)
        want = _brute_distance(pos, pos[t])
        assert lods.errors[level] >= want * (1 - 1e-6) - 1e-9
        assert lods.errors[level] <= 1.5 * want + 1e-9  # and is not a loose over-estimate


def test_level_error_against_numpy():
    rng = np.random.default_rng(3)
    pos = rng.normal(size=(30, 3))
    tris = rng.integers(0, 30, (12, 3))
    pts = rng.normal(size=(50, 3)) * 2
    assert level_error(pos, tris, pts) == pytest.approx(_brute_distance(pts, pos[tris]), rel=1e-9)
    assert level_error(pos, tris[:0], pts) == 0.0
