"""Ground surfaces for foot planting: flat ground, heightfields and analytic stairs.

Every terrain answers two questions at horizontal points (x, z): the surface height and the unit
surface normal (+Y up). Queries are batched (one numba call for all points) and the same code runs
inside the IK kernels, which read a terrain through its :class:`TerrainTable` (a named tuple of
arrays, one compiled type for every kind).

Kinds:

* :class:`FlatTerrain` — ``y = height`` everywhere, normal +Y.
* :class:`Heightfield` — a regular grid of heights ``heights[iz, ix]`` at
  ``origin + (ix * dx, iz * dz)``; heights are **bilinear** between grid points and the normal is
  that of the bilinear surface (``normalize(-dh/dx, 1, -dh/dz)``, continuous inside a cell, as the
  surface's slope is). Points outside the grid take the height of the nearest edge (clamped), so the
  surface is flat across the edge and the normal keeps only the slope along it. Built from an array, from a greyscale image (PIL, optional) or by
  :func:`hills` and :func:`slope` (a plane is exact under bilinear interpolation).
* :class:`Stairs` — analytic steps with **exact** edges (a heightfield would smear every edge
  over one cell and tilt the normal there): along the ascent direction ``s`` (metres from the
  origin), the height is ``step_height * clip(floor(s / step_depth) + 1, 0, n_steps)`` for
  ``s >= 0`` and 0 before the first riser at ``s = 0``. Treads are flat, so the normal is +Y
  everywhere (risers are vertical and have no area).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from loci_ecs.errors import LociTypeError, LociValueError

__all__ = [
    "TerrainTable", "Terrain", "FlatTerrain", "Heightfield", "Stairs", "hills", "slope", "stairs",
    "terrain_query", "terrain_height_normal", "terrain_support",
]

KIND_FLAT = 0
KIND_HEIGHTFIELD = 1
KIND_STAIRS = 2


class TerrainTable(NamedTuple):
    """What the kernels read. kind : int (0 flat, 1 heightfield, 2 stairs);
    heights : (nz, nx) f64 (heightfield grid; (1, 1) otherwise); origin : (2,) f64 (x, z);
    params : (6,) f64 — flat: (height, ...); heightfield: (dx, dz, ...);
    stairs: (step_height, step_depth, sin(yaw), cos(yaw), n_steps (<0: endless), base height)."""

    kind: int
    heights: np.ndarray
    origin: np.ndarray
    params: np.ndarray


@njit(cache=True, error_model="numpy", inline="always")
def terrain_height_normal(t, x, z):
    """Height and unit normal of terrain table ``t`` at (x, z): returns (h, nx, ny, nz)."""
    if t.kind == KIND_HEIGHTFIELD:
        hs = t.heights
        nzc = hs.shape[0]
        nxc = hs.shape[1]
        dx = t.params[0]
        dz = t.params[1]
        fx = (x - t.origin[0]) / dx
        fz = (z - t.origin[1]) / dz
        outside_x = fx < 0.0 or fx > nxc - 1.0
        outside_z = fz < 0.0 or fz > nzc - 1.0
        fx = min(max(fx, 0.0), nxc - 1.0)
        fz = min(max(fz, 0.0), nzc - 1.0)
        ix = min(int(fx), nxc - 2) if nxc > 1 else 0
        iz = min(int(fz), nzc - 2) if nzc > 1 else 0
        u = fx - ix
        v = fz - iz
        ix1 = min(ix + 1, nxc - 1)
        iz1 = min(iz + 1, nzc - 1)
        h00 = hs[iz, ix]
        h10 = hs[iz, ix1]
        h01 = hs[iz1, ix]
        h11 = hs[iz1, ix1]
        h = (h00 * (1.0 - u) + h10 * u) * (1.0 - v) + (h01 * (1.0 - u) + h11 * u) * v
        gx = 0.0 if outside_x else ((h10 - h00) * (1.0 - v) + (h11 - h01) * v) / dx
        gz = 0.0 if outside_z else ((h01 - h00) * (1.0 - u) + (h11 - h10) * u) / dz
        inv = 1.0 / math.sqrt(gx * gx + 1.0 + gz * gz)
        return h, -gx * inv, inv, -gz * inv
    if t.kind == KIND_STAIRS:
        p = t.params
        s = (x - t.origin[0]) * p[2] + (z - t.origin[1]) * p[3]
        if s < 0.0:
            k = 0.0
        else:
            k = math.floor(s / p[1]) + 1.0
            if p[4] >= 0.0 and k > p[4]:
                k = p[4]
        return p[5] + p[0] * k, 0.0, 1.0, 0.0
    return t.params[0], 0.0, 1.0, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def terrain_support(t, x, z, ramp):
    """Height a rigid foot's sole point at (x, z) must keep above: the terrain height, except
    within ``ramp`` metres of a stair riser whose top is higher, where it rises linearly to
    that top (reaching it at the edge). A foot's sole points are a few samples of a sole that
    is longer (the toes reach past the ball), so an edge just ahead of a point already carries
    it; and the need becomes continuous in x, z, so a point creeping over an edge does not jump
    by a whole riser in one frame. Never below :func:`terrain_height_normal`'s height; equal to
    it on flat ground and heightfields (continuous already)."""
    h, _nx, _ny, _nz = terrain_height_normal(t, x, z)
    if t.kind != KIND_STAIRS or ramp <= 0.0:
        return h
    p = t.params
    s = (x - t.origin[0]) * p[2] + (z - t.origin[1]) * p[3]
    d = p[1]
    k = -1.0 if s < 0.0 else math.floor(s / d)  # tread index (-1: before the first riser)
    hi = 1e300 if p[4] < 0.0 else p[4]
    h_next = p[5] + p[0] * min(max(k + 2.0, 0.0), hi)
    h_prev = p[5] + p[0] * min(max(k, 0.0), hi)
    best = h
    if h_next > h:
        best = max(best, h + (h_next - h) * max(0.0, 1.0 - ((k + 1.0) * d - s) / ramp))
    if h_prev > h and k >= 0.0:
        best = max(best, h + (h_prev - h) * max(0.0, 1.0 - (s - k * d) / ramp))
    return best


@njit(cache=True, error_model="numpy")
def terrain_query(t, points, out_height, out_normal):
    """Heights (n,) and normals (n, 3) at ``points`` (n, 2 or 3: x, z or x, y, z); returns heights."""
    n = points.shape[0]
    three = points.shape[1] == 3
    for i in range(n):
        x = points[i, 0]
        z = points[i, 2] if three else points[i, 1]
        h, nx, ny, nz = terrain_height_normal(t, x, z)
        out_height[i] = h
        out_normal[i, 0] = nx
        out_normal[i, 1] = ny
        out_normal[i, 2] = nz
    return out_height


class Terrain:
    """Base of the terrain kinds: batched queries through :attr:`table`."""

    table: TerrainTable

    def query(self, points: Any, out_height: np.ndarray | None = None,
              out_normal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Heights and unit normals at horizontal points.

        points : ndarray, shape (n, 2) (x, z) or (n, 3) (x, y, z; y is ignored)
        out_height : (n,) float64, out_normal : (n, 3) float64 — optional caller-owned buffers
        Returns (heights (n,), normals (n, 3)).
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise LociValueError(f"Expected `points` to have shape (n, 2) or (n, 3), got {p.shape}.")
        n = p.shape[0]
        h = np.empty(n) if out_height is None else out_height
        nrm = np.empty((n, 3)) if out_normal is None else out_normal
        if h.shape != (n,) or nrm.shape != (n, 3):
            raise LociValueError(f"Expected out buffers of shapes ({n},) and ({n}, 3), got {h.shape} and {nrm.shape}.")
        terrain_query(self.table, np.ascontiguousarray(p), h, nrm)
        return h, nrm

    def height(self, points: Any) -> np.ndarray:
        """Heights (n,) at points (n, 2) or (n, 3)."""
        return self.query(points)[0]

    def normal(self, points: Any) -> np.ndarray:
        """Unit normals (n, 3) at points (n, 2) or (n, 3)."""
        return self.query(points)[1]


def _no_grid() -> np.ndarray:
    """The (1, 1) heights of a terrain without a grid, read-only like a heightfield's: every table
    then has one numba type, so a kernel compiles once for all terrains (a writable array is
    another type: each IK kernel compiled twice, about 5 minutes of a cold test run)."""
    h = np.zeros((1, 1))
    h.setflags(write=False)
    return h


def _params(*values: float) -> np.ndarray:
    p = np.zeros(6)
    p[: len(values)] = values
    return p


class FlatTerrain(Terrain):
    """Level ground at ``height`` metres."""

    def __init__(self, height: float = 0.0):
        h = float(height)
        if not math.isfinite(h):
            raise LociValueError(f"Expected a finite `height`, got {height!r}.")
        self.height_value = h
        self.table = TerrainTable(KIND_FLAT, _no_grid(), np.zeros(2), _params(h))

    def __repr__(self) -> str:
        return f"FlatTerrain(height={self.height_value})"


class Heightfield(Terrain):
    """Bilinear heights on a regular grid.

    heights : array_like, shape (nz, nx), nz, nx >= 2 — metres; ``heights[iz, ix]`` sits at
        ``origin + (ix * size[0] / (nx - 1), iz * size[1] / (nz - 1))``
    size : float or (2,) — extent of the grid in x and z, metres (> 0)
    origin : (2,) — world (x, z) of grid point [0, 0]
    """

    def __init__(self, heights: Any, size: Any, origin: Any = (0.0, 0.0)):
        h = np.array(heights, dtype=np.float64)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise LociValueError(f"Expected `heights` to have shape (nz, nx) with nz, nx >= 2, got {h.shape}.")
        if not np.all(np.isfinite(h)):
            raise LociValueError("Expected finite heights.")
        sz = np.broadcast_to(np.asarray(size, dtype=np.float64), (2,)).copy()
        if not (np.all(np.isfinite(sz)) and np.all(sz > 0.0)):
            raise LociValueError(f"Expected `size` > 0 metres, got {size!r}.")
        org = np.asarray(origin, dtype=np.float64)
        if org.shape != (2,) or not np.all(np.isfinite(org)):
            raise LociValueError(f"Expected `origin` to have shape (2,) (x, z), got {org.shape}.")
        h.setflags(write=False)
        self.heights = h
        self.size = sz
        self.origin = org.copy()
        nz, nx = h.shape
        self.cell = np.array([sz[0] / (nx - 1), sz[1] / (nz - 1)])
        self.table = TerrainTable(KIND_HEIGHTFIELD, h, self.origin, _params(self.cell[0], self.cell[1]))

    @classmethod
    def from_image(cls, image: Any, size: Any, height_range: tuple[float, float] = (0.0, 1.0),
                   origin: Any = (0.0, 0.0)) -> "Heightfield":
        """A heightfield from a greyscale image: black is ``height_range[0]``, white ``[1]``.

        image : a path, a PIL image or an array (nz, nx) of grey levels (any integer or float
            range: integers are scaled by their dtype's maximum, floats taken as 0..1). Row 0 is
            z = origin z (the image's top row). Paths and PIL images need Pillow.
        """
        if isinstance(image, np.ndarray):
            a = image
        else:
            try:
                from PIL import Image
            except ImportError as exc:  # pragma: no cover - pillow is a test dependency
                raise LociTypeError("Reading an image heightfield needs Pillow (pip install pillow).") from exc
            img = image if isinstance(image, Image.Image) else Image.open(image)
            img = img.convert("I;16") if img.mode in ("I;16", "I") else img.convert("L")
            a = np.asarray(img)
        if a.ndim != 2:
            raise LociValueError(f"Expected a greyscale image of shape (nz, nx), got {a.shape}.")
        if np.issubdtype(a.dtype, np.integer):
            scale = float(np.iinfo(a.dtype).max) if a.dtype != np.int32 else 65535.0
            g = a.astype(np.float64) / scale
        else:
            g = a.astype(np.float64)
        lo, hi = (float(v) for v in height_range)
        return cls(lo + (hi - lo) * g, size, origin)

    def __repr__(self) -> str:
        return f"Heightfield({self.heights.shape[1]}x{self.heights.shape[0]} points, size {tuple(self.size)} m)"


class Stairs(Terrain):
    """Analytic stairs with exact step edges (see the module docstring).

    step_height, step_depth : float — metres (height may be negative: going down)
    direction : float — ascent heading, radians about +Y (0 ascends along +Z, pi/2 along +X)
    origin : (2,) — world (x, z) of the first riser's foot
    n_steps : int or None — steps before a flat landing (None: endless)
    base : float — height before the first riser
    """

    def __init__(self, step_height: float, step_depth: float, direction: float = 0.0, origin: Any = (0.0, 0.0),
                 n_steps: int | None = None, base: float = 0.0):
        sh, sd, yaw, b = float(step_height), float(step_depth), float(direction), float(base)
        if not (math.isfinite(sh) and math.isfinite(yaw) and math.isfinite(b)):
            raise LociValueError("Expected finite `step_height`, `direction` and `base`.")
        if not (math.isfinite(sd) and sd > 0.0):
            raise LociValueError(f"Expected `step_depth` > 0 metres, got {step_depth!r}.")
        if n_steps is not None and int(n_steps) < 0:
            raise LociValueError(f"Expected `n_steps` >= 0 or None, got {n_steps!r}.")
        org = np.asarray(origin, dtype=np.float64)
        if org.shape != (2,):
            raise LociValueError(f"Expected `origin` to have shape (2,) (x, z), got {org.shape}.")
        self.step_height, self.step_depth, self.direction, self.base = sh, sd, yaw, b
        self.n_steps = None if n_steps is None else int(n_steps)
        self.origin = org.copy()
        self.table = TerrainTable(KIND_STAIRS, _no_grid(), self.origin,
                                  _params(sh, sd, math.sin(yaw), math.cos(yaw),
                                          -1.0 if n_steps is None else float(n_steps), b))

    def __repr__(self) -> str:
        return f"Stairs(step_height={self.step_height}, step_depth={self.step_depth})"


def _grid(size: Any, resolution: float, origin: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    sz = np.broadcast_to(np.asarray(size, dtype=np.float64), (2,))
    r = float(resolution)
    if not (r > 0.0 and np.all(sz > 0.0)):
        raise LociValueError(f"Expected `size` and `resolution` > 0, got {size!r} and {resolution!r}.")
    nx = max(2, int(math.ceil(sz[0] / r)) + 1)
    nz = max(2, int(math.ceil(sz[1] / r)) + 1)
    org = np.asarray(origin, dtype=np.float64)
    x = org[0] + np.linspace(0.0, sz[0], nx)
    z = org[1] + np.linspace(0.0, sz[1], nz)
    return x, z, sz, org


def hills(size: Any = 40.0, amplitude: float = 0.3, wavelength: float = 6.0, resolution: float = 0.1,
          origin: Any = (-20.0, -20.0), seed: int = 0, octaves: int = 3) -> Heightfield:
    """Smooth rolling hills: a sum of ``octaves`` randomly oriented sinusoids per octave.

    amplitude : float — metres (the largest octave's; each further octave halves it and the
        wavelength); wavelength : float — metres of the largest octave; resolution : grid spacing.
    """
    x, z, sz, org = _grid(size, resolution, origin)
    rng = np.random.default_rng(seed)
    xx, zz = np.meshgrid(x, z)
    h = np.zeros_like(xx)
    for o in range(int(octaves)):
        for _ in range(3):
            ang = rng.uniform(0.0, 2.0 * np.pi)
            ph = rng.uniform(0.0, 2.0 * np.pi)
            k = 2.0 * np.pi / (wavelength / 2.0 ** o)
            h += (amplitude / 2.0 ** o) / 3.0 * np.sin(k * (np.cos(ang) * xx + np.sin(ang) * zz) + ph)
    return Heightfield(h, sz, org)


def slope(angle: float, size: Any = 40.0, direction: float = 0.0, resolution: float = 1.0,
          origin: Any = (-20.0, -20.0), height_at_origin: float = 0.0) -> Heightfield:
    """A plane rising at ``angle`` radians towards heading ``direction`` (0: +Z). Bilinear
    interpolation reproduces a plane exactly, so a coarse grid is enough; the height is 0 at
    world (0, 0) plus ``height_at_origin``."""
    a = float(angle)
    if not (math.isfinite(a) and abs(a) < 0.5 * math.pi):
        raise LociValueError(f"Expected |angle| < pi/2 radians, got {angle!r}.")
    x, z, sz, org = _grid(size, resolution, origin)
    xx, zz = np.meshgrid(x, z)
    g = math.tan(a)
    h = height_at_origin + g * (math.sin(direction) * xx + math.cos(direction) * zz)
    return Heightfield(h, sz, org)


def stairs(step_height: float = 0.17, step_depth: float = 0.28, **kwargs: Any) -> Stairs:
    """:class:`Stairs` with the given riser height and tread depth (metres); see its arguments."""
    return Stairs(step_height, step_depth, **kwargs)
