"""Camera pixel + projector coordinate -> 3D point in the camera frame (mm).

Ray-ray: the point of the camera ray closest to the projector ray (both axes decoded);
the rays' distance there (the ray gap) rejects bad correspondences.
Ray-plane: the camera ray meets the plane of the decoded projector column (columns only),
or the column's curved surface of rays when the projector lens distorts. Lens distortion
of both camera and projector is undone through ray tables computed once per calibration,
so each view costs only lookups and a little arithmetic.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from . import kernels, ray_store
from .calibration.model import Calibration
from .errors import ConfigError
from .frames import color_rows
from .geometry import invert_transform
from .types import CorrespondenceMap, PointCloud

Method = Literal["ray-ray", "ray-plane"]


@dataclass(frozen=True)
class RayTables:
    """The ray tables of one calibration (see ``Triangulator``); read-only, shared."""

    cam: np.ndarray
    proj: np.ndarray
    proj_rays: np.ndarray
    planes: np.ndarray
    center: np.ndarray
    lens: tuple[float, ...]
    curved: bool

    @classmethod
    def of(cls, cal: Calibration) -> "RayTables":
        cam, proj = cal.camera.lens(), cal.projector.lens()
        pfc = cal.proj_from_cam.matrix()
        cam_from_proj = invert_transform(pfc)
        c = cam_from_proj[:3, 3]
        axes = cam_from_proj[:3, :3]  # projector x, y, z axes (columns) in the camera frame
        lens = tuple(float(x) for x in np.concatenate(
            [pfc[:3, :3].ravel(), pfc[:3, 3], [proj.K[0, 0], proj.K[0, 2]], proj.dist]))
        cam_rays = np.ascontiguousarray(cam.rays(cam.pixel_grid()).T, np.float32)
        pw, ph = proj.size_wh
        rays = proj.rays(proj.pixel_grid()) @ axes.T  # unit rays in the camera frame
        # each ray at unit projector depth is x' * axis x + y' * axis y + axis z: keep (x', y')
        table = np.ascontiguousarray((rays @ axes[:, :2]) / (rays @ axes[:, 2])[:, None], np.float32)
        planes = np.ascontiguousarray(column_planes(rays.reshape(ph, pw, 3), c, axes[:, 0]).T,
                                      np.float32)
        return cls.from_arrays(cam_rays, table, planes, c.astype(np.float64), np.array(lens),
                               np.bool_(np.any(proj.dist != 0)))

    @classmethod
    def from_arrays(cls, cam: np.ndarray, proj: np.ndarray, planes: np.ndarray, center: np.ndarray,
                    lens: np.ndarray, curved: np.ndarray) -> "RayTables":
        """The tables from what ``arrays`` gives (as the disk cache stores them)."""
        pw = planes.shape[1]
        out = cls(cam, proj, proj.reshape(-1, pw, 2), planes, center,
                  tuple(float(x) for x in lens), bool(curved))
        for a in (out.cam, out.proj, out.proj_rays, out.planes, out.center):
            a.flags.writeable = False  # shared by every triangulator of equal calibrations
        return out

    def projector_rays(self, index: np.ndarray) -> np.ndarray:
        """(n, 3) float64 rays in the camera frame, of unit projector depth, of the
        projector pixels with flat indices ``index`` (row * width + column), as the
        kernels form them from ``proj``: x' times the projector's x axis plus y' times
        its y axis plus its z axis (the rows of proj_from_cam's rotation, ``lens[:9]``)."""
        xy = self.proj[np.asarray(index)].astype(np.float64)
        axes = np.array(self.lens[:9], np.float64).reshape(3, 3)
        return xy[:, :1] * axes[0] + xy[:, 1:] * axes[1] + axes[2]

    def arrays(self) -> dict[str, np.ndarray]:
        """The tables as named arrays (``from_arrays`` takes them back)."""
        return {"cam": self.cam, "proj": self.proj, "planes": self.planes, "center": self.center,
                "lens": np.array(self.lens, np.float64), "curved": np.bool_(self.curved)}


RAY_CACHE_SIZE = 2  # calibrations whose ray tables are kept (~24 MB each at 1280x1024 + 1280x800)
_ray_cache: OrderedDict[tuple[str, str, str], RayTables] = OrderedDict()
_ray_lock = threading.Lock()


def ray_key(cal: Calibration) -> tuple[str, str, str]:
    """What determines the rays: camera lens, projector lens, their extrinsics (not the
    creation time, provenance or errors, so equal calibrations share their tables)."""
    return (cal.camera.model_dump_json(), cal.projector.model_dump_json(),
            cal.proj_from_cam.model_dump_json())


def ray_tables(cal: Calibration) -> RayTables:
    """The calibration's ray tables, from a cache keyed by ``ray_key`` and holding the
    ``RAY_CACHE_SIZE`` most recently used (a long-running process scanning with fresh but
    equal calibrations, as sim-truth gives per scan, keeps one copy); a process that has
    none yet reads them from the disk cache (``scanner.ray_store``), and builds and stores
    them there when it has none either."""
    key = ray_key(cal)
    with _ray_lock:
        tables = _ray_cache.get(key)
        if tables is None:
            tables = _ray_cache[key] = _stored_tables(cal, key)
            while len(_ray_cache) > RAY_CACHE_SIZE:
                _ray_cache.popitem(last=False)
        _ray_cache.move_to_end(key)
        return tables


def _stored_tables(cal: Calibration, key: tuple[str, str, str]) -> RayTables:
    """The tables of ``cal`` from the disk cache, else built (and stored there)."""
    cw, ch = cal.camera.size_wh
    pw, ph = cal.projector.size_wh
    expected = {"cam": ((3, cw * ch), "float32"), "proj": ((ph * pw, 2), "float32"),
                "planes": ((4, pw), "float32"), "center": ((3,), "float64"),
                "lens": ((9 + 3 + 2 + len(cal.projector.dist),), "float64"), "curved": ((), "bool")}
    stored = ray_store.load(key, expected)
    if stored is not None:
        return RayTables.from_arrays(**stored)
    tables = RayTables.of(cal)
    ray_store.save(key, tables.arrays())
    return tables


def ray_cache_entries() -> int:
    """How many calibrations' ray tables the cache holds now."""
    return len(_ray_cache)


@dataclass
class Triangulator:
    """Precomputed rays of one calibration; call it on correspondence maps.

    Tables are float32, in the camera frame: per camera pixel its unit ray (structure of
    arrays, read in order); per projector pixel its ray scaled to unit depth along the
    projector's optical axis (so a pinhole's rays are linear in the pixel coordinates
    and interpolate exactly), stored as its two coordinates (x', y') in the projector
    frame, the ray being x' * axis x + y' * axis y + axis z (8 bytes a lookup instead
    of a padded 16: half the table's memory traffic, ``projector_rays``); per projector
    column its plane through the projector centre C. The compiled
    kernels of ``scanner.kernels`` do the geometry in float64 where it cancels. The
    tables come from ``ray_tables``: triangulators of equal calibrations share them.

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
    tables: RayTables = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.calibration.require_projector("triangulation")
        self.tables = ray_tables(self.calibration)

    @property
    def camera_shape(self) -> tuple[int, int]:
        w, h = self.calibration.camera.size_wh
        return h, w

    def check_view(self, shape: tuple[int, int], projector_size_wh: tuple[int, int] | None,
                   rows: bool) -> None:
        """Refuse a view this calibration cannot triangulate: another camera size, another
        projector (its codes would index another projector's rays), or ray-ray without rows."""
        cam_w, cam_h = self.calibration.camera.size_wh
        if tuple(shape) != (cam_h, cam_w):
            raise ConfigError(f"calibration: its camera is {cam_w}x{cam_h} but the frames are "
                              f"{shape[1]}x{shape[0]}: use the calibration of this camera")
        proj = tuple(self.calibration.projector.size_wh)
        if projector_size_wh is not None and tuple(projector_size_wh) != proj:
            pw, ph = projector_size_wh
            raise ConfigError(f"calibration: its projector is {proj[0]}x{proj[1]} but the codes were "
                              f"decoded for a {pw}x{ph} projector: use the calibration of this "
                              "projector (or the rig's projector size)")
        if self.method == "ray-ray" and not rows:
            raise ConfigError("triangulation.method: ray-ray needs decoded rows (codec rows: true); "
                              "use ray-plane")

    def check(self, corr: CorrespondenceMap) -> None:
        """``check_view`` for a correspondence map, and its planes' shapes."""
        self.check_view(corr.shape, corr.projector_size_wh, corr.v is not None)
        for name in ("u", "v", "valid", "texture"):
            a = getattr(corr, name)
            if a is not None and a.shape[:2] != corr.shape:
                raise ValueError(f"correspondence map: {name} is {a.shape[:2]}, valid is {corr.shape}")

    @property
    def kernel_method(self) -> int:
        """The method as the compiled kernels name it."""
        return kernels.RAY_RAY if self.method == "ray-ray" else kernels.RAY_PLANE

    def __call__(self, corr: CorrespondenceMap) -> PointCloud:
        self.check(corr)
        t = self.tables
        u = np.ascontiguousarray(corr.u, np.float32).ravel()
        v = u if corr.v is None else np.ascontiguousarray(corr.v, np.float32).ravel()
        points, colors, pixels, gaps = kernels.triangulate_pixels(
            corr.shape[1], self.kernel_method, t.cam, t.proj, t.proj_rays, t.planes, t.center, t.lens, u, v,
            np.ascontiguousarray(corr.valid).ravel(), color_rows(corr.texture), self.max_gap_mm,
            corr.subpixel, t.curved)
        confidence = np.ascontiguousarray(corr.confidence, np.float32).ravel()[pixels]
        return PointCloud(points, colors, None, pixels, gaps, confidence)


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


def triangulate(
    corr: CorrespondenceMap,
    calibration: Calibration,
    method: Method = "ray-ray",
    max_gap_mm: float = 1.5,
) -> PointCloud:
    """Points of a correspondence map; ray tables are cached by calibration content."""
    return Triangulator(calibration, method, max_gap_mm)(corr)


def organized_normals(cloud: PointCloud, shape: tuple[int, int]) -> np.ndarray:
    """Unit normals from the cross product of neighbouring points in the pixel grid,
    oriented toward the camera; zero where a neighbour is missing (a compiled pass:
    ``kernels.grid_normals``)."""
    return kernels.grid_normals(cloud.points, cloud.pixels, shape)
