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

import cv2
import numpy as np

from .calibration import Calibration
from .geometry import invert_transform
from .types import CorrespondenceMap, PointCloud

Method = Literal["ray-ray", "ray-plane"]


@dataclass
class Triangulator:
    """Precomputed rays of one calibration; call it on correspondence maps."""

    calibration: Calibration
    method: Method = "ray-ray"
    max_gap_mm: float = 1.5
    _cam_rays: np.ndarray = field(init=False, repr=False)
    _proj_rays: np.ndarray = field(init=False, repr=False)
    _planes: np.ndarray = field(init=False, repr=False)
    _center: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        cal = self.calibration
        cam, proj = cal.camera.lens(), cal.projector.lens()
        w, h = cam.size_wh
        self._cam_rays = cam.rays(cam.pixel_grid()).astype(np.float32).reshape(h * w, 3)
        cam_from_proj = invert_transform(cal.proj_from_cam.matrix())
        rot = cam_from_proj[:3, :3]
        self._center = cam_from_proj[:3, 3].astype(np.float64)
        pw, ph = proj.size_wh
        rays = proj.rays(proj.pixel_grid()) @ rot.T  # projector rays in camera frame
        self._proj_rays = rays.astype(np.float32).reshape(ph, pw, 3)
        # plane of each projector column through the projector centre: the direction
        # least aligned with its rays' span (exact without distortion, best fit with it)
        cols = rays.reshape(ph, pw, 3).transpose(1, 0, 2)
        scatter = np.einsum("cvi,cvj->cij", cols, cols)
        _, vecs = np.linalg.eigh(scatter)
        normals = vecs[:, :, 0]
        self._planes = np.concatenate(
            [normals, -(normals @ self._center)[:, None]], axis=1
        ).astype(np.float32)  # n . X + d = 0

    @property
    def camera_shape(self) -> tuple[int, int]:
        w, h = self.calibration.camera.size_wh
        return h, w

    def __call__(self, corr: CorrespondenceMap) -> PointCloud:
        if corr.shape != self.camera_shape:
            raise ValueError(f"correspondence map is {corr.shape}, calibration camera is {self.camera_shape}")
        pix = np.flatnonzero(corr.valid)
        u = corr.u.ravel()[pix]
        d_cam = self._cam_rays[pix]
        if self.method == "ray-plane":
            pts, gaps = self._ray_plane(d_cam, u)
        else:
            if corr.v is None:
                raise ValueError("ray-ray triangulation needs decoded rows; use ray-plane")
            pts, gaps = self._ray_ray(d_cam, u, corr.v.ravel()[pix], corr.subpixel)
        keep = np.isfinite(pts[:, 2]) & (pts[:, 2] > 0) & (gaps <= self.max_gap_mm)
        pix, pts, gaps = pix[keep], pts[keep], gaps[keep]
        grey = corr.texture.ravel()[pix]
        colors = np.repeat(grey[:, None], 3, axis=1)
        return PointCloud(pts, colors, None, pix, gaps)

    def _projector_rays(self, u: np.ndarray, v: np.ndarray, subpixel: bool) -> np.ndarray:
        if not subpixel:
            return self._proj_rays[v.astype(np.intp), u.astype(np.intp)]
        n, width = len(u), 4096  # remap wants both map sides below 32767
        rows = -(-n // width)
        mu = np.zeros(rows * width, np.float32)
        mv = np.zeros(rows * width, np.float32)
        mu[:n], mv[:n] = u, v
        r = cv2.remap(self._proj_rays, mu.reshape(rows, width), mv.reshape(rows, width),
                      cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        r = r.reshape(-1, 3)[:n]
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    def _ray_ray(self, d1: np.ndarray, u, v, subpixel: bool):
        d2 = self._projector_rays(u, v, subpixel)
        c = self._center.astype(np.float32)
        b = np.einsum("ij,ij->i", d1, d2)
        dc = d1 @ c  # d1 . C
        ec = d2 @ c  # d2 . C
        denom = 1.0 - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (dc - b * ec) / denom  # along the camera ray
            t = (b * dc - ec) / denom  # along the projector ray
        p1 = d1 * s[:, None]
        p2 = d2 * t[:, None]
        p2 += c
        gap_vec = p1 - p2
        gaps = np.sqrt(np.einsum("ij,ij->i", gap_vec, gap_vec))
        p1 += p2
        p1 *= 0.5
        return p1, gaps

    def _ray_plane(self, d: np.ndarray, u: np.ndarray):
        col = np.clip(u, 0, self._planes.shape[0] - 1)
        i0 = np.floor(col).astype(np.intp)
        frac = (col - i0).astype(np.float32)[:, None]
        i1 = np.minimum(i0 + 1, self._planes.shape[0] - 1)
        plane = self._planes[i0] * (1 - frac) + self._planes[i1] * frac
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -plane[:, 3] / np.einsum("ij,ij->i", plane[:, :3], d)
        pts = d * t[:, None]
        return pts, np.zeros(len(t), np.float32)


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
