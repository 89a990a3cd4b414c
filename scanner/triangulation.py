"""Camera pixel + projector coordinate -> 3D point in the camera frame (mm).

Ray-ray: the midpoint of the shortest segment between the camera ray and the projector
ray (both axes decoded); the segment's length (the ray gap) rejects bad correspondences.
Ray-plane: the camera ray meets the plane of the decoded projector column (columns only).
Lens distortion of both camera and projector is undone through ray tables computed once
per calibration, so each view costs only lookups and a little arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from . import kernels
from .calibration.model import Calibration
from .errors import ConfigError
from .frames import color_rows
from .geometry import invert_transform
from .types import CorrespondenceMap, PointCloud

Method = Literal["ray-ray", "ray-plane"]


@dataclass
class Triangulator:
    """Precomputed rays of one calibration; call it on correspondence maps.

    Tables are float32: per camera pixel its unit ray d1 (structure of arrays, read in
    order); per projector pixel its unit ray d2 and d2 . C (C: the projector centre in
    the camera frame; one row of four, so a lookup reads one cache line). A point costs
    two table reads and about thirty multiply-adds, done per pixel by the compiled
    kernel of ``scanner.kernels``."""

    calibration: Calibration
    method: Method = "ray-ray"
    max_gap_mm: float = 1.5
    _cam: np.ndarray = field(init=False, repr=False)
    _proj: np.ndarray = field(init=False, repr=False)
    _proj_rays: np.ndarray = field(init=False, repr=False)
    _planes: np.ndarray = field(init=False, repr=False)
    _center: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        cal = self.calibration
        cam, proj = cal.camera.lens(), cal.projector.lens()
        cam_from_proj = invert_transform(cal.proj_from_cam.matrix())
        c = cam_from_proj[:3, 3]
        self._center = c.astype(np.float32)
        self._cam = np.ascontiguousarray(cam.rays(cam.pixel_grid()).T, np.float32)
        pw, ph = proj.size_wh
        rays = proj.rays(proj.pixel_grid()) @ cam_from_proj[:3, :3].T  # in the camera frame
        self._proj = np.ascontiguousarray(  # one cache line per lookup
            np.concatenate([rays, (rays @ c)[:, None]], axis=1), np.float32)
        self._proj_rays = self._proj[:, :3].reshape(ph, pw, 3)  # a view, for sub-pixel codes
        # plane of each projector column through the projector centre: the direction
        # least aligned with its rays' span (exact without distortion, best fit with it)
        cols = rays.reshape(ph, pw, 3).transpose(1, 0, 2)
        _, vecs = np.linalg.eigh(np.einsum("cvi,cvj->cij", cols, cols))
        normals = vecs[:, :, 0]
        self._planes = np.ascontiguousarray(
            np.concatenate([normals, -(normals @ c)[:, None]], axis=1).T, np.float32)

    @property
    def camera_shape(self) -> tuple[int, int]:
        w, h = self.calibration.camera.size_wh
        return h, w

    def __call__(self, corr: CorrespondenceMap) -> PointCloud:
        if corr.shape != self.camera_shape:
            raise ValueError(f"correspondence map is {corr.shape}, calibration camera is {self.camera_shape}")
        if self.method == "ray-ray" and corr.v is None:
            raise ConfigError("triangulation.method: ray-ray needs decoded rows (codec rows: true); "
                              "use ray-plane")
        u = np.ascontiguousarray(corr.u, np.float32).ravel()
        v = u if corr.v is None else np.ascontiguousarray(corr.v, np.float32).ravel()
        method = kernels.RAY_RAY if self.method == "ray-ray" else kernels.RAY_PLANE
        points, colors, pixels, gaps = kernels.triangulate_pixels(
            corr.shape[1], method, self._cam, self._proj, self._proj_rays, self._planes,
            self._center, u, v, np.ascontiguousarray(corr.valid).ravel(),
            color_rows(corr.texture), self.max_gap_mm, corr.subpixel)
        return PointCloud(points, colors, None, pixels, gaps)


_cache: dict[tuple, Triangulator] = {}


def triangulate(
    corr: CorrespondenceMap,
    calibration: Calibration,
    method: Method = "ray-ray",
    max_gap_mm: float = 1.5,
) -> PointCloud:
    """Points of a correspondence map; ray tables are cached per calibration."""
    key = (calibration.model_dump_json(), method, max_gap_mm)
    tri = _cache.get(key)
    if tri is None:
        if len(_cache) > 4:
            _cache.clear()
        tri = _cache[key] = Triangulator(calibration, method, max_gap_mm)
    return tri(corr)


def organized_normals(cloud: PointCloud, shape: tuple[int, int]) -> np.ndarray:
    """Unit normals from the cross product of neighbouring points in the pixel grid,
    oriented toward the camera; zero where a neighbour is missing."""
    h, w = shape
    grid = np.full((h, w, 3), np.nan, np.float32)
    grid.reshape(-1, 3)[cloud.pixels] = cloud.points
    dx = np.full_like(grid, np.nan)
    dy = np.full_like(grid, np.nan)
    dx[:, 1:-1] = grid[:, 2:] - grid[:, :-2]
    dy[1:-1] = grid[2:] - grid[:-2]
    n = np.cross(dy.reshape(-1, 3)[cloud.pixels], dx.reshape(-1, 3)[cloud.pixels])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    facing = np.einsum("ij,ij->i", n, cloud.points) > 0
    n[facing] *= -1
    n[~np.isfinite(n).all(axis=1)] = 0.0
    return n.astype(np.float32)
