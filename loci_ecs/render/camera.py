"""Camera maths for the renderer: projection and view matrices, an orbit camera, and projection of
world points to pixels. Pure numpy (no GL), so tests can check where a joint must land on screen.

Conventions: right-handed world with +Y up; view space looks down -Z; matrices are 4x4 float64
acting on column vectors (``clip = P @ V @ [x, y, z, 1]``); OpenGL clip depth in [-1, 1].
Pixel coordinates have their origin at the TOP-LEFT corner of the image, x to the right and y
down, with pixel centres at half-integers (the convention of image arrays read back top-down).
"""

from __future__ import annotations

from loci_ecs.errors import LociValueError
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["perspective", "look_at", "project_points", "OrbitCamera"]


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL perspective projection (gluPerspective). Returns ndarray, shape (4, 4), float64."""
    if not (0.0 < fov_y_deg < 180.0):
        raise LociValueError(f"Expected 0 < fov_y_deg < 180, got {fov_y_deg}.")
    if not (aspect > 0.0):
        raise LociValueError(f"Expected aspect > 0, got {aspect}.")
    if not (0.0 < near < far):
        raise LociValueError(f"Expected 0 < near < far, got near={near}, far={far}.")
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """View matrix of a camera at ``eye`` looking at ``target``. eye, target, up : (3,). Returns (4, 4)."""
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    for name, v in (("eye", eye), ("target", target), ("up", up)):
        if v.shape != (3,):
            raise LociValueError(f"Expected `{name}` to have shape (3,), got {v.shape}.")
    fwd = target - eye
    norm = np.linalg.norm(fwd)
    if norm == 0.0:
        raise LociValueError("Expected `eye` and `target` to differ.")
    fwd /= norm
    side = np.cross(fwd, up)
    if np.linalg.norm(side) < 1e-9:  # looking straight along `up`: pick any side vector
        side = np.cross(fwd, np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.9 else np.array([1.0, 0.0, 0.0]))
    side /= np.linalg.norm(side)
    true_up = np.cross(side, fwd)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = side, true_up, -fwd
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def project_points(points, view: np.ndarray, projection: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Project world points to pixels.

    points : ndarray, shape (..., 3)
    view, projection : ndarray, shape (4, 4)
    Returns (pixels (..., 2) float64 as (x, y) from the top-left corner, depth (...,) NDC z in [-1, 1]
    for visible points; points behind the camera get NaN pixels).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise LociValueError(f"Expected `points` to have shape (..., 3), got {p.shape}.")
    hom = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1)
    clip = hom @ (projection @ view).T
    w = clip[..., 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = clip[..., :3] / np.where(w > 0, w, np.nan)[..., None]
    px = np.empty(p.shape[:-1] + (2,))
    px[..., 0] = (ndc[..., 0] + 1.0) * 0.5 * width
    px[..., 1] = (1.0 - ndc[..., 1]) * 0.5 * height
    return px, ndc[..., 2]


@dataclass
class OrbitCamera:
    """A camera orbiting ``target``: ``yaw`` about +Y (0 looks down -Z), ``pitch`` up from the ground
    plane (degrees, positive looks down on the scene), at ``distance``.

    ``follow`` (optional) is a (3,) point the target is moved to each frame by the viewer.
    """

    target: np.ndarray = None  # type: ignore[assignment]
    yaw: float = 30.0
    pitch: float = 20.0
    distance: float = 5.0
    fov_y: float = 45.0
    near: float = 0.05
    far: float = 500.0

    def __post_init__(self):
        self.target = np.zeros(3) if self.target is None else np.asarray(self.target, dtype=np.float64).copy()
        if self.target.shape != (3,):
            raise LociValueError(f"Expected `target` to have shape (3,), got {self.target.shape}.")

    @property
    def eye(self) -> np.ndarray:
        """Camera position, shape (3,)."""
        y, p = math.radians(self.yaw), math.radians(self.pitch)
        back = np.array([math.sin(y) * math.cos(p), math.sin(p), math.cos(y) * math.cos(p)])
        return self.target + self.distance * back

    def view_matrix(self) -> np.ndarray:
        return look_at(self.eye, self.target)

    def projection_matrix(self, aspect: float) -> np.ndarray:
        return perspective(self.fov_y, aspect, self.near, self.far)

    def orbit(self, d_yaw: float, d_pitch: float) -> None:
        self.yaw = (self.yaw + d_yaw) % 360.0
        self.pitch = float(np.clip(self.pitch + d_pitch, -89.0, 89.0))

    def zoom(self, factor: float) -> None:
        """Multiply the distance by ``factor`` (> 1 moves away)."""
        factor = float(max(factor, 1e-6))
        self.distance *= factor
        # Keep the depth range proportional, so depth precision survives zooming in or out.
        self.near *= factor
        self.far *= factor

    def pan(self, dx: float, dy: float) -> None:
        """Move the target in the view plane by (dx, dy) times the distance (screen right / up)."""
        v = self.view_matrix()
        self.target = self.target + self.distance * (dx * v[0, :3] + dy * v[1, :3])

    def frame(self, lo, hi, aspect: float = 16 / 9, margin: float = 1.15) -> None:
        """Aim at the axis-aligned box [lo, hi] (each (3,)) and back off until its bounding sphere fits
        the narrower field of view; near/far follow the scene size, so any unit (cm, inch, m) works."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,):
            raise LociValueError(f"Expected `lo` and `hi` to have shape (3,), got {lo.shape} and {hi.shape}.")
        self.target = (lo + hi) / 2.0
        radius = max(float(np.linalg.norm(hi - lo)) / 2.0, 1e-6)
        half_fov = math.radians(self.fov_y) / 2.0
        half_fov = min(half_fov, math.atan(math.tan(half_fov) * aspect))
        self.distance = margin * radius / math.sin(half_fov)
        self.near = max(self.distance - 4.0 * radius, self.distance * 0.01, 1e-4) * 0.5
        self.far = self.distance + 60.0 * radius
