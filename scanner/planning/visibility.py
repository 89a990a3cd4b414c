"""Which surface a view would see well. A view is the rig's camera and projector placed in
the scan frame; a surface element (a point with its outward normal) is seen well when the
rays from both to it meet it within ``max_incidence_deg`` of its normal, fall inside both
images, and are hidden neither by the surface itself nor by the table top (a disc about
the axis in the table frame of the view's scan set). This is what the planner predicts
for views not yet taken, and what it judges the views taken by."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calibration.model import Calibration, LensParams
from ..geometry import invert_transform

RAY_START_MM = 0.3  # rays start this far out along the normal, off their own triangle


@dataclass(frozen=True)
class ViewGeometry:
    """Where a view's camera and projector are: each device's frame from the scan frame,
    its lens, and the view's table frame (scan_from_table: the table top is its z = 0)."""

    camera_from_scan: np.ndarray
    projector_from_scan: np.ndarray | None
    camera: LensParams
    projector: LensParams | None
    scan_from_table: np.ndarray


def view_geometry(calibration: Calibration, scan_from_camera: np.ndarray,
                  scan_from_table: np.ndarray) -> ViewGeometry:
    """A view's devices in the scan frame, from its camera's pose (scan_from_camera)."""
    cam_from_scan = invert_transform(np.asarray(scan_from_camera, np.float64))
    proj = None
    if calibration.proj_from_cam is not None and calibration.projector is not None:
        proj = calibration.proj_from_cam.matrix() @ cam_from_scan
    return ViewGeometry(cam_from_scan, proj, calibration.camera,
                        calibration.projector if proj is not None else None,
                        np.asarray(scan_from_table, np.float64))


class Occluder:
    """The closed surface the planner reasons on, for ray tests (Open3D raycasting)."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                                 o3d.core.Tensor(np.asarray(triangles, np.uint32)))

    def free(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Whether the segment from each start to its end misses the surface."""
        d = ends - starts
        length = np.linalg.norm(d, axis=1)
        rays = np.concatenate([starts, d / np.maximum(length, 1e-12)[:, None]], axis=1)
        hit = self.scene.cast_rays(self._o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        return hit >= length


def _device_sees(points: np.ndarray, normals: np.ndarray, from_scan: np.ndarray, lens: LensParams,
                 cos_limit: float, occluder: Occluder | None, table: np.ndarray,
                 table_radius_mm: float) -> np.ndarray:
    """Which points one device (camera or projector) sees within the incidence limit."""
    centre = invert_transform(from_scan)[:3, 3]
    to_dev = centre - points
    dist = np.linalg.norm(to_dev, axis=1)
    ok = np.einsum("ij,ij->i", normals, to_dev) > cos_limit * dist
    local = points @ from_scan[:3, :3].T + from_scan[:3, 3]
    z = local[:, 2]
    ok &= z > 0
    w, h = lens.size_wh
    with np.errstate(divide="ignore", invalid="ignore"):
        u = lens.fx * local[:, 0] / z + lens.cx
        v = lens.fy * local[:, 1] / z + lens.cy
    ok &= (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    if table_radius_mm > 0:
        ok &= ~_behind_table(points, centre, table, table_radius_mm)
    idx = np.flatnonzero(ok)
    if occluder is not None and len(idx):
        start = points[idx] + RAY_START_MM * normals[idx]
        ok[idx] = occluder.free(start, np.broadcast_to(centre, start.shape).copy())
    return ok


def _behind_table(points: np.ndarray, centre: np.ndarray, scan_from_table: np.ndarray,
                  radius_mm: float) -> np.ndarray:
    """Whether the segment from each point to ``centre`` passes through the table top:
    the disc of ``radius_mm`` about the axis at z = 0 of the table frame."""
    m = invert_transform(scan_from_table)
    p = points @ m[:3, :3].T + m[:3, 3]
    c = m[:3, :3] @ centre + m[:3, 3]
    zp, zc = p[:, 2], c[2]
    crosses = (zp > 0) != (zc > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, zp / (zp - zc), 0.0)
    q = p[:, :2] + t[:, None] * (c[:2] - p[:, :2])
    return crosses & (np.linalg.norm(q, axis=1) < radius_mm)


def seen_well(points: np.ndarray, normals: np.ndarray, view: ViewGeometry, max_incidence_deg: float,
              occluder: Occluder | None = None, table_radius_mm: float = 0.0) -> np.ndarray:
    """Mask of the surface elements (points, unit outward normals; scan frame) that
    ``view`` sees well: camera and projector both (a structured-light point needs both)."""
    cos_limit = float(np.cos(np.radians(max_incidence_deg)))
    p = np.asarray(points, np.float64)
    n = np.asarray(normals, np.float64)
    ok = _device_sees(p, n, view.camera_from_scan, view.camera, cos_limit, occluder,
                      view.scan_from_table, table_radius_mm)
    if view.projector_from_scan is not None and ok.any():
        idx = np.flatnonzero(ok)
        ok[idx] = _device_sees(p[idx], n[idx], view.projector_from_scan, view.projector, cos_limit,
                               occluder, view.scan_from_table, table_radius_mm)
    return ok
