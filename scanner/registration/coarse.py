"""Coarse alignment without a prior: FPFH features (Rusu et al. 2009) matched by RANSAC
or by Fast Global Registration (Zhou et al. 2016), Open3D's implementations, on clouds
downsampled to the feature voxel; seeded, so a run repeats."""

from __future__ import annotations

import numpy as np
import open3d as o3d

reg = o3d.pipelines.registration


def fpfh(cloud: o3d.geometry.PointCloud, voxel_mm: float) -> o3d.pipelines.registration.Feature:
    """FPFH descriptors of a downsampled cloud with normals (radius 5 voxels)."""
    return reg.compute_fpfh_feature(
        cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel_mm, max_nn=100))


def coarse_align(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud,
                 voxel_mm: float, method: str = "ransac", seed: int = 0,
                 features: tuple | None = None) -> tuple[np.ndarray, float]:
    """4x4 target_from_source from feature matches, and its fitness (the fraction of
    source points with a target point within 1.5 voxels)."""
    f_src, f_tgt = features if features is not None else (fpfh(source, voxel_mm), fpfh(target, voxel_mm))
    dist = 1.5 * voxel_mm
    o3d.utility.random.seed(int(seed))
    if method == "fgr":
        res = reg.registration_fgr_based_on_feature_matching(
            source, target, f_src, f_tgt,
            reg.FastGlobalRegistrationOption(maximum_correspondence_distance=dist))
    else:
        res = reg.registration_ransac_based_on_feature_matching(
            source, target, f_src, f_tgt, True, dist,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
             reg.CorrespondenceCheckerBasedOnDistance(dist)],
            reg.RANSACConvergenceCriteria(200_000, 0.9999))
    return np.asarray(res.transformation), float(res.fitness)
