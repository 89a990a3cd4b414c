"""One cloud from a scan's views: crop, per-view normals oriented toward the camera that
saw each point, confidence-weighted voxel averaging where views overlap, and statistical
outlier removal.

A voxel's point is the weighted mean of the points in it, each weighted by its
decoder confidence (floored at ``MIN_WEIGHT``, so points of confidence 0 still count a
little): on the sim turntable scene the error to the true surface falls with confidence
(RMS 0.28 mm at confidence 0, 0.18 mm above 0.1), so the better of two overlapping views
dominates the mean. Normals are averaged the same way and renormalised; colours too."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..mesh_config import CropBox, MeshConfig
from ..types import PointCloud

MIN_WEIGHT = 1e-3  # a point's weight: its confidence, at least this
NORMAL_NEIGHBOURS = 20  # for clouds without normals: neighbours of the plane fit


@dataclass(frozen=True)
class MergeStats:
    """What the merge did, for the report and session.json."""

    input_points: int
    cropped_points: int  # left after the crop box
    voxels: int  # points after voxel averaging
    outliers: int  # of those, removed as outliers
    points: int  # in the merged cloud
    normals_estimated: bool  # the input had no normals: fitted per view
    timings: dict[str, float] = field(default_factory=dict)

    def record(self) -> dict:
        return {"input_points": self.input_points, "cropped_points": self.cropped_points,
                "voxels": self.voxels, "outliers": self.outliers, "points": self.points,
                "normals_estimated": self.normals_estimated, "timings": dict(self.timings)}


def view_of_points(counts: list[int]) -> np.ndarray:
    """The view (position in ``counts``) of each point of a cloud made of views with
    ``counts`` points, one after another (as scan.ply is)."""
    return np.repeat(np.arange(len(counts), dtype=np.int32), np.asarray(counts, np.int64))


def inside_box(points: np.ndarray, box: CropBox) -> np.ndarray:
    """Mask of the points inside the crop box."""
    lo, hi = np.asarray(box.min_mm), np.asarray(box.max_mm)
    return np.all((points >= lo) & (points <= hi), axis=1)


def orient_toward(normals: np.ndarray, points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """``normals`` flipped where they face away from each point's camera centre (N, 3)."""
    facing = np.einsum("ij,ij->i", normals.astype(np.float64), centres - points)
    return np.where((facing < 0)[:, None], -normals, normals).astype(np.float32)


def estimate_normals(points: np.ndarray, view: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Normals of a cloud that has none: a plane fit to each point's neighbours within its
    own view (views are not yet merged), oriented toward that view's camera centre."""
    import open3d as o3d

    normals = np.zeros(points.shape, np.float32)
    for v in np.unique(view):
        sel = np.flatnonzero(view == v)
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[sel].astype(np.float64)))
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(NORMAL_NEIGHBOURS))
        normals[sel] = np.asarray(pcd.normals, np.float32)
    return orient_toward(normals, points, centres[view])


def voxel_average(points: np.ndarray, weights: np.ndarray, voxel_mm: float,
                  **attributes: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Points grouped by the voxel of a ``voxel_mm`` grid they fall in, each group
    replaced by its ``weights``-weighted mean; ``attributes`` (arrays of one row per
    point) averaged the same way. Returns the means (V, 3) float64, each voxel's weight
    sum (V,), and the averaged attributes (float64), voxels in the order of their keys."""
    p = np.asarray(points, np.float64)
    w = np.asarray(weights, np.float64)
    cell = np.floor(p / voxel_mm).astype(np.int64)
    cell -= cell.min(axis=0)
    span = cell.max(axis=0) + 1
    key = (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
    _, group = np.unique(key, return_inverse=True)
    group = group.ravel()
    n = int(group.max()) + 1 if len(group) else 0
    wsum = np.bincount(group, w, n)

    def mean(a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, np.float64).reshape(len(p), -1)
        out = np.stack([np.bincount(group, w * a[:, k], n) for k in range(a.shape[1])], axis=1)
        return out / wsum[:, None]

    return mean(p), wsum, {name: mean(a) for name, a in attributes.items()}


def statistical_inliers(points: np.ndarray, neighbours: int, std_ratio: float) -> np.ndarray:
    """Indices of the points kept by Open3D's statistical outlier removal: a point goes
    when its mean distance to its ``neighbours`` nearest is over ``std_ratio`` standard
    deviations above the cloud's mean of that distance."""
    import open3d as o3d

    if neighbours == 0 or len(points) <= neighbours:
        return np.arange(len(points))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    _, kept = pcd.remove_statistical_outlier(neighbours, std_ratio)
    return np.asarray(kept, np.int64)


def merge_views(cloud: PointCloud, view: np.ndarray, centres: np.ndarray,
                config: MeshConfig, crop_from_scan: np.ndarray | None = None) -> tuple[PointCloud, MergeStats]:
    """The merged cloud of a scan: ``cloud`` holds every view's points in the scan frame,
    ``view`` the view of each point and ``centres`` (views, 3) each view's camera centre in
    the scan frame. Normals (estimated where the cloud has none) face the camera that saw
    each point; the result's confidence is each voxel's weighted mean confidence.
    ``crop_from_scan`` (views, 4, 4): the frame each view's points are cropped in (its
    table's, when the object was turned over between sets); default the scan frame."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    points = cloud.points.astype(np.float64)
    keep = np.all(np.isfinite(points), axis=1)
    if config.crop is not None:
        if crop_from_scan is None:
            keep &= inside_box(points, config.crop)
        else:
            m = np.asarray(crop_from_scan, np.float64)[view]
            keep &= inside_box(np.einsum("nij,nj->ni", m[:, :3, :3], points) + m[:, :3, 3], config.crop)
    sel = np.flatnonzero(keep)
    points, view = points[sel], view[sel]
    conf = (cloud.confidence[sel] if cloud.confidence is not None
            else np.ones(len(sel), np.float32))
    estimated = cloud.normals is None
    if estimated:
        normals = estimate_normals(points, view, centres) if len(sel) else np.zeros((0, 3), np.float32)
    else:
        normals = orient_toward(cloud.normals[sel], points, centres[view])
    timings["normals_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    attrs = {"normals": normals, "confidence": conf}
    if cloud.colors is not None:
        attrs["colors"] = cloud.colors[sel]
    weights = np.maximum(conf.astype(np.float64), MIN_WEIGHT)
    if len(sel) == 0:  # nothing inside the crop box
        return PointCloud(np.zeros((0, 3), np.float32)), MergeStats(
            len(cloud), 0, 0, 0, 0, estimated, timings)
    means, _, avg = voxel_average(points, weights, config.voxel_mm, **attrs)
    nrm = avg["normals"]
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    good = length[:, 0] > 1e-6  # opposite normals in one voxel (a thin wall) cancel
    timings["voxel_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    idx = np.flatnonzero(good)
    kept = idx[statistical_inliers(means[idx], config.outlier_neighbours, config.outlier_std_ratio)]
    timings["outliers_s"] = time.perf_counter() - t0
    merged = PointCloud(
        means[kept].astype(np.float32),
        None if "colors" not in avg else np.clip(np.rint(avg["colors"][kept]), 0, 255).astype(np.uint8),
        (nrm[kept] / length[kept]).astype(np.float32),
        confidence=avg["confidence"][kept, 0].astype(np.float32))
    stats = MergeStats(len(cloud), len(sel), len(idx), len(idx) - len(kept), len(kept), estimated, timings)
    return merged, stats
