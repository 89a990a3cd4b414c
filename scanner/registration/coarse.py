"""Coarse alignment without a prior: FPFH features (Rusu et al. 2009) matched by RANSAC
or by Fast Global Registration (Zhou et al. 2016), Open3D's implementations, on clouds
downsampled to the feature voxel; and a vectorised RANSAC of our own that returns the
several best distinct hypotheses (by feature-match inliers) rather than one, for
verification (``verify``). Seeded, so a run repeats."""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..geometry import make_transform, rotation_angle_deg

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


def batch_kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (H, 3, 3) and translations (H, 3) that best map each triple of ``a``
    (H, k, 3) onto the matching ``b`` (Kabsch, vectorised)."""
    ca, cb = a.mean(axis=1), b.mean(axis=1)
    u, _, vt = np.linalg.svd(np.einsum("nki,nkj->nij", a - ca[:, None], b - cb[:, None]))
    v, ut = np.transpose(vt, (0, 2, 1)), np.transpose(u, (0, 2, 1))
    d = np.sign(np.linalg.det(v @ ut))
    v[:, :, 2] *= d[:, None]
    rot = v @ ut
    return rot, cb - np.einsum("nij,nj->ni", rot, ca)


def feature_hypotheses(source: np.ndarray, target: np.ndarray, f_source: np.ndarray, f_target: np.ndarray,
                       voxel_mm: float, seed: int = 0, samples: int = 20_000, neighbours: int = 3,
                       keep: int = 8) -> list[tuple[np.ndarray, int]]:
    """The ``keep`` best distinct target_from_source hypotheses (4x4) with their inlier
    counts, best first: every source point (N, 3) matched to its ``neighbours`` nearest
    target points in FPFH space (features (N, 33)), ``samples`` random triples of matches
    kept where their edge lengths agree within 10 % and exceed 3 voxels, each fitted
    (Kabsch) and scored by the matches it maps within 1.5 voxels. Open3D's RANSAC scores
    by the overlap of the whole clouds instead, which on the sim blob's views prefers a
    wrong alignment 73 deg off; the inlier count of matches puts the right one first there,
    and returning several lets verification choose. Distinct: 10 deg or 10 mm apart."""
    if len(source) < 3 or len(target) < 3:
        return []
    _, nn = cKDTree(f_target).query(f_source, k=neighbours)
    a = source[np.repeat(np.arange(len(source)), neighbours)]
    b = target[np.asarray(nn).reshape(-1)]
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(a), size=(samples, 3))
    ta, tb = a[pick], b[pick]
    ea = np.linalg.norm(ta - ta[:, [1, 2, 0]], axis=2)
    eb = np.linalg.norm(tb - tb[:, [1, 2, 0]], axis=2)
    ok = ((np.minimum(ea, eb) > 0.9 * np.maximum(ea, eb)) & (ea > 3 * voxel_mm)).all(axis=1)
    if not ok.any():
        return []
    rot, t = batch_kabsch(ta[ok], tb[ok])
    inliers = np.zeros(len(rot), np.int64)
    chunk = max(1, 2_000_000 // len(a))
    for s in range(0, len(rot), chunk):
        q = np.einsum("nij,mj->nmi", rot[s:s + chunk], a) + t[s:s + chunk, None]
        inliers[s:s + chunk] = (((q - b) ** 2).sum(axis=2) < (1.5 * voxel_mm) ** 2).sum(axis=1)
    out: list[tuple[np.ndarray, int]] = []
    for h in np.argsort(-inliers, kind="stable"):
        if len(out) >= keep:
            break
        m = make_transform(rot[h], t[h])
        if all(rotation_angle_deg(m[:3, :3] @ o[:3, :3].T) > 10 or np.linalg.norm(m[:3, 3] - o[:3, 3]) > 10
               for o, _ in out):
            out.append((m, int(inliers[h])))
    return out
