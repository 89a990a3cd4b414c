"""Camera pixel + projector coordinate -> 3D point in the camera frame (mm).

Ray-ray: the point of the camera ray closest to the projector ray (both axes decoded);
the rays' distance there (the ray gap) rejects bad correspondences.
Ray-plane: the camera ray meets the plane of the decoded projector column (columns only),
or the column's curved surface of rays when the projector lens distorts. Lens distortion
of both camera and projector is undone through ray tables computed once per calibration,
so each view costs only lookups and a little arithmetic.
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

    Tables are float32, in the camera frame: per camera pixel its unit ray (structure of
    arrays, read in order); per projector pixel its ray scaled to unit depth along the
    projector's optical axis (so a pinhole's rays are linear in the pixel coordinates
    and interpolate exactly; padded to four floats, so a lookup never straddles a cache
    line); per projector column its plane through the projector centre C. The compiled
    kernels of ``scanner.kernels`` do the geometry in float64 where it cancels.

    Column planes n . X + n3 = 0 are oriented and scaled so that n has unit component
    along the projector's x axis: for a pinhole projector n is then exactly linear in
    the column coordinate u (in the projector frame n = (1, 0, -(u - cx) / fx)), and so
    is n3 = -n . C, so interpolating both between neighbouring columns gives the exact
    plane of a sub-pixel column. A distorting projector lens curves each column's fan of
    rays; ray-plane then moves the point where the camera ray meets the (best-fit) plane
    onto that surface, by Newton steps on the projector column coordinate."""

    calibration: Calibration
    method: Method = "ray-ray"
    max_gap_mm: float = 1.5
    _cam: np.ndarray = field(init=False, repr=False)
    _proj: np.ndarray = field(init=False, repr=False)
    _proj_rays: np.ndarray = field(init=False, repr=False)
    _planes: np.ndarray = field(init=False, repr=False)
    _center: np.ndarray = field(init=False, repr=False)
    _lens: tuple[float, ...] = field(init=False, repr=False)
    _curved: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        cal = self.calibration
        cam, proj = cal.camera.lens(), cal.projector.lens()
        cam_from_proj = invert_transform(cal.proj_from_cam.matrix())
        c = cam_from_proj[:3, 3]
        axes = cam_from_proj[:3, :3]  # projector x, y, z axes (columns) in the camera frame
        self._center = c.astype(np.float64)
        self._curved = bool(np.any(proj.dist != 0))
        pfc = cal.proj_from_cam.matrix()
        self._lens = tuple(float(x) for x in np.concatenate(
            [pfc[:3, :3].ravel(), pfc[:3, 3], [proj.K[0, 0], proj.K[0, 2]], proj.dist]))
        self._cam = np.ascontiguousarray(cam.rays(cam.pixel_grid()).T, np.float32)
        pw, ph = proj.size_wh
        rays = proj.rays(proj.pixel_grid()) @ axes.T  # unit rays in the camera frame
        self._proj = np.zeros((ph * pw, 4), np.float32)  # one cache line per lookup
        self._proj[:, :3] = rays / (rays @ axes[:, 2])[:, None]  # unit projector depth
        self._proj_rays = self._proj[:, :3].reshape(ph, pw, 3)  # a view, for sub-pixel codes
        self._planes = np.ascontiguousarray(
            column_planes(rays.reshape(ph, pw, 3), c, axes[:, 0]).T, np.float32)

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
            self._center, self._lens, u, v, np.ascontiguousarray(corr.valid).ravel(),
            color_rows(corr.texture), self.max_gap_mm, corr.subpixel, self._curved)
        return PointCloud(points, colors, None, pixels, gaps)


def column_planes(rays: np.ndarray, center: np.ndarray, x_axis: np.ndarray) -> np.ndarray:
    """Plane (n0, n1, n2, n3), n . X + n3 = 0, of each projector column: (Wp, 4) float64.

    ``rays`` (Hp, Wp, 3) are the projector's unit rays and ``center`` its centre, in the
    camera frame. Each plane passes through the centre; its normal is the direction least
    aligned with the column's rays (exact without distortion, the best fit with it),
    with its sign and length set by n . ``x_axis`` = 1 (the projector's x axis): every
    normal points the same way, and for a pinhole projector the planes are linear in the
    column coordinate, so they interpolate exactly."""
    cols = np.asarray(rays, np.float64).transpose(1, 0, 2)
    _, vecs = np.linalg.eigh(np.einsum("cvi,cvj->cij", cols, cols))
    normals = vecs[:, :, 0]
    normals = normals / (normals @ np.asarray(x_axis, np.float64))[:, None]
    return np.concatenate([normals, -(normals @ np.asarray(center, np.float64))[:, None]], axis=1)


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
