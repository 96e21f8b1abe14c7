"""loci_ecs.terrain against independent references: scipy's bilinear interpolator, finite
differences of it, analytic planes and a plain Python staircase."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from loci_ecs.errors import LociValueError
from loci_ecs.terrain import FlatTerrain, Heightfield, Stairs, hills, slope, stairs


def test_invalid_inputs():
    with pytest.raises(LociValueError):
        Heightfield(np.zeros((1, 5)), 1.0)
    with pytest.raises(LociValueError):
        Heightfield(np.zeros((3, 3)), -1.0)
    with pytest.raises(LociValueError):
        Heightfield(np.full((3, 3), np.nan), 1.0)
    with pytest.raises(LociValueError):
        Stairs(0.2, 0.0)
    with pytest.raises(LociValueError):
        FlatTerrain().query(np.zeros((4, 4)))
    with pytest.raises(LociValueError):
        slope(math.pi / 2)


def test_flat():
    t = FlatTerrain(0.25)
    h, n = t.query(np.random.default_rng(0).normal(size=(7, 2)))
    assert np.all(h == 0.25) and np.allclose(n, [0.0, 1.0, 0.0])


def _reference(hf: Heightfield):
    nz, nx = hf.heights.shape
    x = hf.origin[0] + np.arange(nx) * hf.cell[0]
    z = hf.origin[1] + np.arange(nz) * hf.cell[1]
    return RegularGridInterpolator((z, x), hf.heights, method="linear")


def test_heightfield_bilinear_heights_and_normals():
    rng = np.random.default_rng(1)
    hf = Heightfield(rng.normal(size=(9, 13)) * 0.3, (6.0, 4.0), origin=(-2.0, 1.0))
    ref = _reference(hf)
    pts = np.stack([rng.uniform(-2.0, 4.0, 500), rng.uniform(1.0, 5.0, 500)], axis=1)
    h, n = hf.query(pts)
    np.testing.assert_allclose(h, ref(pts[:, ::-1]), atol=1e-12)
    # normals from central differences of the independent interpolator (inside cells)
    e = 1e-6
    inside = pts[(pts[:, 0] > -1.9) & (pts[:, 0] < 3.9) & (pts[:, 1] > 1.1) & (pts[:, 1] < 4.9)]
    gx = (ref(np.stack([inside[:, 1], inside[:, 0] + e], 1)) - ref(np.stack([inside[:, 1], inside[:, 0] - e], 1))) / (2 * e)
    gz = (ref(np.stack([inside[:, 1] + e, inside[:, 0]], 1)) - ref(np.stack([inside[:, 1] - e, inside[:, 0]], 1))) / (2 * e)
    want = np.stack([-gx, np.ones_like(gx), -gz], 1)
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    _, n_in = hf.query(inside)
    # points within 1e-6 of a grid line see a one-sided slope: compare where both sides agree
    cell_u = ((inside[:, 0] - hf.origin[0]) / hf.cell[0]) % 1.0
    cell_v = ((inside[:, 1] - hf.origin[1]) / hf.cell[1]) % 1.0
    ok = (np.minimum(cell_u, 1 - cell_u) > 1e-4) & (np.minimum(cell_v, 1 - cell_v) > 1e-4)
    np.testing.assert_allclose(n_in[ok], want[ok], atol=1e-6)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    # outside the grid: clamped to the edge, normal +Y
    h_out, n_out = hf.query(np.array([[-50.0, 3.0], [100.0, 100.0]]))
    np.testing.assert_allclose(h_out, [ref([[3.0, -2.0]])[0], hf.heights[-1, -1]], atol=1e-12)
    assert n_out[0, 0] == 0.0 and np.allclose(n_out[1], [0.0, 1.0, 0.0])  # flat across the clamped edge


def test_slope_is_an_exact_plane():
    a = math.radians(12.0)
    t = slope(a, direction=math.radians(30.0), resolution=2.0)
    rng = np.random.default_rng(2)
    pts = rng.uniform(-15.0, 15.0, (300, 2))
    h, n = t.query(pts)
    s = math.sin(math.radians(30.0)) * pts[:, 0] + math.cos(math.radians(30.0)) * pts[:, 1]
    np.testing.assert_allclose(h, math.tan(a) * s, atol=1e-9)
    want = np.array([-math.sin(a) * math.sin(math.radians(30.0)), math.cos(a), -math.sin(a) * math.cos(math.radians(30.0))])
    np.testing.assert_allclose(n, np.broadcast_to(want, n.shape), atol=1e-9)


def test_stairs_exact_edges():
    t = stairs(0.17, 0.28, direction=math.radians(90.0), origin=(1.0, 0.0), n_steps=5, base=0.5)

    def ref(x, z):  # a plain staircase along +X from x = 1
        s = x - 1.0
        k = 0 if s < 0.0 else min(int(math.floor(s / 0.28)) + 1, 5)
        return 0.5 + 0.17 * k

    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.uniform(-1.0, 4.0, 400), 1.0 + 0.28 * np.arange(8) - 1e-9, 1.0 + 0.28 * np.arange(8) + 1e-9])
    pts = np.stack([xs, rng.uniform(-3.0, 3.0, xs.size)], 1)
    h, n = t.query(pts)
    np.testing.assert_allclose(h, [ref(x, z) for x, z in pts], atol=1e-12)
    assert np.allclose(n, [0.0, 1.0, 0.0])
    # the edge really is a step: 1e-9 m either side differs by a whole riser
    a, b = t.height(np.array([[1.28 - 1e-9, 0.0], [1.28 + 1e-9, 0.0]]))
    assert b - a == pytest.approx(0.17)


def test_hills_smooth_and_bounded():
    t = hills(size=20.0, origin=(-10.0, -10.0), amplitude=0.3, resolution=0.1, seed=4)
    assert np.abs(t.heights).max() <= 0.3 * (1 + 0.5 + 0.25) + 1e-9
    assert np.abs(np.diff(t.heights, axis=1)).max() < 0.1  # no cliffs at 10 cm spacing


def test_from_image(tmp_path):
    pil = pytest.importorskip("PIL.Image")
    grey = np.tile(np.arange(0, 256, 51, dtype=np.uint8), (4, 1))  # 0, 51, ..., 255 across x
    path = tmp_path / "hf.png"
    pil.fromarray(grey, mode="L").save(path)
    hf = Heightfield.from_image(path, size=(5.0, 3.0), height_range=(-1.0, 2.0))
    np.testing.assert_allclose(hf.heights[0], -1.0 + 3.0 * grey[0] / 255.0)
    np.testing.assert_allclose(hf.height(np.array([[2.5, 1.0]])), [-1.0 + 3.0 * 127.5 / 255.0])


def test_support_ramps_up_to_higher_stair_edges():
    from numba import njit

    from loci_ecs.terrain import terrain_support

    @njit
    def support(t, pts, ramp, out):
        for i in range(pts.shape[0]):
            out[i] = terrain_support(t, pts[i, 0], pts[i, 1], ramp)
        return out

    ramp = 0.05
    rng = np.random.default_rng(7)
    for st in (stairs(0.15, 0.3, origin=(0.5, -1.0), direction=0.4, n_steps=5), stairs(-0.12, 0.4)):
        pts = rng.uniform(-3.0, 3.0, (400, 2))
        got = support(st.table, pts, ramp, np.empty(400))
        # brute force: the ramp from every point q within `ramp` along the ascent direction
        u = np.array([np.sin(st.direction), np.cos(st.direction)])
        off = np.linspace(-ramp, ramp, 2001)
        q = pts[:, None, :] + off[None, :, None] * u
        hq = st.height(q.reshape(-1, 2)).reshape(400, -1)
        h0 = st.height(pts)
        want = np.max(h0[:, None] + np.maximum(hq - h0[:, None], 0.0) * (1.0 - np.abs(off) / ramp), axis=1)
        assert np.all(got >= h0)
        np.testing.assert_allclose(got, want, atol=abs(st.step_height) / ramp * (2 * ramp / 2000) + 1e-12)  # grid spacing x slope
    flat = hills(size=4.0, origin=(-2.0, -2.0), resolution=0.2)
    pts = rng.uniform(-2.5, 2.5, (50, 2))
    np.testing.assert_array_equal(support(flat.table, pts, ramp, np.empty(50)), flat.height(pts))
