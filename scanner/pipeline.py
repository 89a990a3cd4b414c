"""Per-view processing shared by live capture and offline ``scanner process``:
correspondences -> points (+ normals) -> the scan's common frame."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .calibration import Calibration
from .config import TriangulationConfig
from .geometry import invert_transform, make_transform, rotation_about_axis
from .triangulation import organized_normals, triangulate
from .types import CorrespondenceMap, PointCloud


def table_from_camera(calibration: Calibration, angle_rad: float) -> np.ndarray:
    """4x4 map from the camera frame at turntable ``angle_rad`` into the turntable frame.

    The turntable frame has its origin on the axis, z along the axis and x along the
    camera's x axis made orthogonal to it; it turns with the table (angle 0 = view 0)."""
    ax = calibration.turntable
    if ax is None:
        return np.eye(4)
    a = np.asarray(ax.direction, np.float64)
    a /= np.linalg.norm(a)
    c = np.asarray(ax.point_mm, np.float64)
    x = np.array([1.0, 0.0, 0.0]) - a[0] * a
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - a[1] * a
    x /= np.linalg.norm(x)
    cam_from_table0 = make_transform(np.stack([x, np.cross(a, x), a], axis=1), c)
    undo = rotation_about_axis(a, -angle_rad)
    cam0_from_cam = make_transform(undo, c - undo @ c)
    return invert_transform(cam_from_table0) @ cam0_from_cam


@dataclass
class ViewCloud:
    camera_frame: PointCloud  # as triangulated, camera frame at this view
    common_frame: PointCloud  # in the scan's common frame
    triangulate_s: float


def points_of_view(
    corr: CorrespondenceMap,
    calibration: Calibration,
    tri: TriangulationConfig,
    angle_rad: float,
) -> ViewCloud:
    t0 = time.perf_counter()
    cloud = triangulate(corr, calibration, tri.method, tri.max_gap_mm)
    if tri.normals and len(cloud):
        cloud.normals = organized_normals(cloud, corr.shape)
    t_tri = time.perf_counter() - t0
    common = cloud.transformed(table_from_camera(calibration, angle_rad)) if calibration.turntable else cloud
    return ViewCloud(cloud, common, t_tri)
