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

from .calibration import Calibration
from .errors import ConfigError
from .geometry import invert_transform
from .sampling import sample_bilinear
from .types import CorrespondenceMap, PointCloud

Method = Literal["ray-ray", "ray-plane"]


TILE = 1 << 15  # pixels per tile: the temporaries of a tile stay in cache


@dataclass
class Triangulator:
    """Precomputed rays of one calibration; call it on correspondence maps.

    Tables are structure-of-arrays float32: per camera pixel its ray d1, d1 . C and
    C x d1; per projector pixel its ray d2 and d2 . C (C: the projector centre in the
    camera frame), so a point costs four gathers and about twenty multiply-adds."""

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
        self._center = c
        cam_rays = cam.rays(cam.pixel_grid())
        # per camera pixel: ray d1, d1 . C and C x d1 (so the gap needs no projector gather)
        self._cam = np.ascontiguousarray(
            np.concatenate([cam_rays, (cam_rays @ c)[:, None], np.cross(c, cam_rays)], axis=1).T,
            np.float32)
        pw, ph = proj.size_wh
        rays = proj.rays(proj.pixel_grid()) @ cam_from_proj[:3, :3].T  # in the camera frame
        self._proj_rays = rays.astype(np.float32).reshape(ph, pw, 3)
        self._proj = np.ascontiguousarray(
            np.concatenate([rays, (rays @ c)[:, None]], axis=1).T, np.float32)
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
        n = corr.valid.size
        valid, u = corr.valid.ravel(), corr.u.ravel()
        v = corr.v.ravel() if corr.v is not None else None
        cap = int(np.count_nonzero(valid))
        points = np.empty((cap, 3), np.float32)  # filled tile by tile, trimmed at the end
        pixels = np.empty(cap, np.int64)
        gaps = np.empty(cap, np.float32)
        count = 0
        with np.errstate(divide="ignore", invalid="ignore"):
            for a in range(0, n, TILE):
                b = min(n, a + TILE)
                if self.method == "ray-plane":
                    idx, s, d1, gap = self._ray_plane(a, b, valid[a:b], u[a:b])
                else:
                    idx, s, d1, gap = self._ray_ray(a, b, valid[a:b], u[a:b], v[a:b], corr.subpixel)
                m = len(idx)
                sk = np.take(s, idx)
                for axis in range(3):  # point = distance along the camera ray x its direction
                    np.multiply(np.take(d1[axis], idx), sk, out=points[count:count + m, axis])
                np.add(idx, a, out=pixels[count:count + m])
                gaps[count:count + m] = gap
                count += m
        grey = np.take(corr.texture.ravel(), pixels[:count])
        return PointCloud(points[:count], np.repeat(grey[:, None], 3, axis=1), None,
                          pixels[:count], gaps[:count])

    def _projector_table(self, u, v, subpixel: bool) -> np.ndarray:
        """(4, n): projector ray and ray . C for each decoded (u, v)."""
        pw = self._proj_rays.shape[1]
        if not subpixel:
            k = (v * pw + u).astype(np.int32)  # NaN (invalid pixels) casts to garbage ...
            return np.take(self._proj, k, axis=1, mode="clip")  # ... which clip keeps in range
        r = sample_bilinear(self._proj_rays, np.nan_to_num(u), np.nan_to_num(v))
        r = r / np.linalg.norm(r, axis=1, keepdims=True)
        c = self._center.astype(np.float32)
        return np.concatenate([r.T, (r @ c)[None]], axis=0)

    def _ray_ray(self, a, b, valid, u, v, subpixel):
        """Distance along the camera ray to its closest point to the projector ray (the
        camera ray is exact, the decoded projector ray is quantised), and the ray gap."""
        d1 = self._cam[:, a:b]
        p = self._projector_table(u, v, subpixel)
        bb = d1[0] * p[0]
        bb += d1[1] * p[1]
        bb += d1[2] * p[2]  # cos of the angle between the rays
        denom = 1.0 - bb * bb  # |d1 x d2|^2
        s = d1[3] - bb * p[3]
        s /= denom
        num = d1[4] * p[0]
        num += d1[5] * p[1]
        num += d1[6] * p[2]  # d2 . (C x d1) = C . (d1 x d2): gap = |num| / |d1 x d2|
        keep = valid & (num * num <= (self.max_gap_mm**2) * denom) & (s > 0)
        idx = np.flatnonzero(keep)
        gap = np.abs(np.take(num, idx)) / np.sqrt(np.take(denom, idx))
        return idx, s, d1, gap

    def _ray_plane(self, a, b, valid, u):
        """Camera ray meets the plane of the decoded column (interpolated if sub-pixel)."""
        d1 = self._cam[:, a:b]
        col = np.nan_to_num(u)
        i0 = col.astype(np.int32)
        pl = np.take(self._planes, i0, axis=1, mode="clip")
        frac = col - i0
        if np.any(frac):
            pl += (np.take(self._planes, i0 + 1, axis=1, mode="clip") - pl) * frac
        den = d1[0] * pl[0]
        den += d1[1] * pl[1]
        den += d1[2] * pl[2]
        t = -pl[3] / den
        idx = np.flatnonzero(valid & (t > 0) & np.isfinite(t))
        return idx, t, d1, np.zeros(len(idx), np.float32)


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
