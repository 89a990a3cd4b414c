"""Pairwise registration of two overlapping views: point-to-plane ICP (Besl and McKay;
Chen and Medioni's metric, Open3D's implementation) with a Tukey kernel against
outliers, from coarse to fine correspondence distances; the overlap of the pair, and a
sample of corresponding point pairs for the global step (Pulli 1999)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..geometry import make_transform, rotation_from_rotvec, rotvec_from_rotation
from .clouds import transform_points

reg = o3d.pipelines.registration


@dataclass(frozen=True)
class PairResult:
    """One registered pair: ``target_from_source`` maps view ``source``'s camera frame
    into view ``target``'s. ``overlap`` is the larger of the fractions of either view's
    (downsampled) points with a point of the other within the overlap distance; ``rmse_mm``
    the ICP's inlier RMS at the finest distance. The samples are source points in the
    overlap (source frame) and the same points in the target frame: the pairwise result
    as point pairs, which the global step aligns."""

    target: int
    source: int
    target_from_source: np.ndarray
    overlap: float
    rmse_mm: float
    samples_target: np.ndarray  # (K, 3)
    samples_source: np.ndarray  # (K, 3)
    information: np.ndarray | None  # (6, 6) Open3D's, for the pose graph (None: not asked for)
    distance_mm: float = 0.0  # the ICP's last correspondence distance

    def record(self) -> dict:
        return {"target": self.target, "source": self.source, "overlap": round(self.overlap, 4),
                "rmse_mm": round(self.rmse_mm, 4), "distance_mm": round(self.distance_mm, 4),
                "samples": len(self.samples_source)}


def distance_schedule(first_mm: float, last_mm: float) -> list[float]:
    """Correspondence distances, halved from ``first_mm`` down to ``last_mm``."""
    out = [max(first_mm, last_mm)]
    while out[-1] > last_mm * 1.0001:
        out.append(max(out[-1] / 2, last_mm))
    return out


# Open3D's ICP stops at a distance once fitness and inlier RMS change less than these
# (relative) between iterations, else after ``iterations``: loose at the coarse distances,
# which only bring the next one into range, tighter at the last. On the full-resolution
# window scan (8 views, 2 deg / 2 mm off) 1e-4 / 1e-5 take 40 % less registration time
# than 1e-7 throughout (which never stopped early) for the same poses within 0.0002 deg.
COARSE_RELATIVE = 1e-4
LAST_RELATIVE = 1e-5


def icp(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, init: np.ndarray,
        first_mm: float, last_mm: float, iterations: int = 40) -> tuple[np.ndarray, float]:
    """Point-to-plane ICP of ``source`` onto ``target`` (which needs normals), the
    correspondence distance and the Tukey kernel's width halved from ``first_mm`` to
    ``last_mm``; the 4x4 target_from_source and the inlier RMS at the last distance."""
    t = np.asarray(init, np.float64)
    rmse = float("nan")
    schedule = distance_schedule(first_mm, last_mm)
    for k, d in enumerate(schedule):
        rel = LAST_RELATIVE if k == len(schedule) - 1 else COARSE_RELATIVE
        est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=d))
        res = reg.registration_icp(source, target, d, t, est,
                                   reg.ICPConvergenceCriteria(rel, rel, iterations))
        t, rmse = np.asarray(res.transformation), float(res.inlier_rmse)
    return t, rmse


def mean_transform(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rigid transform halfway between two close ones (rotation on the geodesic)."""
    half = rotation_from_rotvec(0.5 * rotvec_from_rotation(a[:3, :3].T @ b[:3, :3]))
    return make_transform(a[:3, :3] @ half, 0.5 * (a[:3, 3] + b[:3, 3]))


def near_fraction(points: np.ndarray, tree: cKDTree, distance_mm: float) -> tuple[float, np.ndarray]:
    """The fraction of ``points`` with a point of ``tree`` within ``distance_mm``, and
    which they are."""
    if len(points) == 0:
        return 0.0, np.zeros(0, bool)
    d, _ = tree.query(points, distance_upper_bound=distance_mm)
    near = np.isfinite(d)
    return float(near.mean()), near


def overlap(a: np.ndarray, b: np.ndarray, a_from_b: np.ndarray, distance_mm: float,
            trees: tuple[cKDTree, cKDTree] | None = None) -> float:
    """Overlap of two point sets (each in its own frame): the larger of the fractions of
    either's points with a point of the other within ``distance_mm``."""
    ta, tb = trees if trees is not None else (cKDTree(a), cKDTree(b))
    f_b, _ = near_fraction(transform_points(a_from_b, b), ta, distance_mm)
    f_a, _ = near_fraction(transform_points(np.linalg.inv(a_from_b), a), tb, distance_mm)
    return max(f_a, f_b)


def plane_residual(source: np.ndarray, target: np.ndarray, target_normals: np.ndarray, tree: cKDTree,
                   target_from_source: np.ndarray, within_mm: float) -> float:
    """Median point-to-plane distance (mm) of the ``source`` points (own frame) that have
    a ``target`` point (its tree given) within ``within_mm``: the pair's noise, which
    sets how tight the final pass's correspondence distance can be."""
    q = transform_points(target_from_source, source)
    d, idx = tree.query(q, distance_upper_bound=within_mm)
    ok = np.isfinite(d)
    if not ok.any():
        return float("nan")
    return float(np.median(np.abs(((q[ok] - target[idx[ok]]) * target_normals[idx[ok]]).sum(axis=1))))


def register_pair(target_id: int, source_id: int, target: o3d.geometry.PointCloud,
                  source: o3d.geometry.PointCloud, target_small: np.ndarray, init: np.ndarray,
                  first_mm: float, last_mm: float, overlap_mm: float, samples: int,
                  rng: np.random.Generator, trees: tuple[cKDTree, cKDTree] | None = None,
                  reverse: tuple[o3d.geometry.PointCloud, o3d.geometry.PointCloud] | None = None,
                  information: bool = True) -> PairResult:
    """ICP of the downsampled ``source`` onto the full ``target`` from ``init`` (and, with
    ``reverse`` = (downsampled target, full source), back the other way, the two results
    averaged: each direction's bias from its own sampling and normals halves); the
    overlap between the downsampled clouds (``target_small``, source) afterwards, and
    ``samples`` source points of the overlap (seeded by ``rng``) with their target-frame
    positions; ``information``: with Open3D's information matrix (only the pose graph
    uses it; on the full-size session it took 8 % of the registration)."""
    t, rmse = icp(source, target, init, first_mm, last_mm)
    if reverse is not None:  # and the other way round, from there: the two averaged
        back, _ = icp(reverse[0], reverse[1], np.linalg.inv(t), 2 * last_mm, last_mm)
        t = mean_transform(t, np.linalg.inv(back))
    src = np.asarray(source.points)
    tt, ts = trees if trees is not None else (cKDTree(target_small), cKDTree(src))
    f_s, near = near_fraction(transform_points(t, src), tt, overlap_mm)
    f_t, _ = near_fraction(transform_points(np.linalg.inv(t), target_small), ts, overlap_mm)
    inside = np.flatnonzero(near)
    pick = np.sort(rng.choice(inside, min(samples, len(inside)), replace=False)) if len(inside) else inside
    info = np.asarray(reg.get_information_matrix_from_point_clouds(source, target, last_mm, t)) if information else None
    return PairResult(target_id, source_id, t, max(f_s, f_t), rmse, transform_points(t, src[pick]),
                      src[pick], info, float(last_mm))
