"""The views as registration sees them: points and normals in each view's camera
frame, with the view's prior transform into the scan frame, as Open3D clouds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d


@dataclass(frozen=True)
class RegView:
    """One view to register: finite points with unit normals (camera frame of the view),
    its scan set and its prior transform into the scan frame (identity: none)."""

    index: int
    set_index: int
    points: np.ndarray  # (N, 3) float64
    normals: np.ndarray  # (N, 3) float64, toward the camera
    prior: np.ndarray  # (4, 4) scan_from_view

    @property
    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0) if len(self.points) else np.zeros(3)


def reg_view(index: int, set_index: int, points: np.ndarray, prior: np.ndarray,
             keep: np.ndarray | None = None, neighbours: int = 30) -> RegView:
    """A RegView from a view cloud: the finite points ``keep`` selects (all by default),
    with normals by PCA of each point's ``neighbours`` nearest, turned toward the camera.
    (The pixel grid's normals of a view are too noisy for point-to-plane ICP: their
    median angle to these is about 15 degrees with Gray code.)"""
    pts = np.asarray(points, np.float64)
    sel = np.isfinite(pts).all(axis=1)
    if keep is not None:
        sel &= np.asarray(keep, bool)
    pts = pts[sel]
    nrm = estimate_normals(pts, neighbours) if len(pts) >= neighbours else np.zeros_like(pts)
    return RegView(index, set_index, pts, nrm, np.asarray(prior, np.float64))


def facing(view: RegView, max_incidence_deg: float) -> RegView:
    """``view`` without the points whose normal turns more than ``max_incidence_deg``
    from the line of sight to its camera (the origin): those seen at grazing incidence,
    whose triangulation error is largest (and most systematic)."""
    dist = np.linalg.norm(view.points, axis=1)
    keep = -(view.points * view.normals).sum(axis=1) > np.cos(np.radians(max_incidence_deg)) * np.maximum(dist, 1e-12)
    return RegView(view.index, view.set_index, view.points[keep], view.normals[keep], view.prior)


def estimate_normals(points: np.ndarray, neighbours: int = 20) -> np.ndarray:
    """Unit normals by PCA of each point's neighbours, turned toward the camera (origin)."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(neighbours))
    pc.orient_normals_towards_camera_location(np.zeros(3))
    return np.asarray(pc.normals)


def o3d_cloud(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    return pc


def downsampled(points: np.ndarray, normals: np.ndarray, voxel_mm: float) -> o3d.geometry.PointCloud:
    """One point per voxel (the mean of its points; normals averaged and renormalised)."""
    pc = o3d_cloud(points, normals).voxel_down_sample(voxel_mm)
    pc.normalize_normals()
    return pc


def transform_points(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ m[:3, :3].T + m[:3, 3]
