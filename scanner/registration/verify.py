"""Coarse alignment verified: for two clouds with no prior (free-hand views, or scan
sets), several candidate alignments (the best distinct hypotheses of a RANSAC on FPFH
matches, Open3D's RANSAC or FGR, and ICP from rotations sampled about a pivot), each
refined by ICP, then at a fine voxel, and scored by the fraction of source points within
``verify_distance_mm`` of the target: the near fraction. Coarse scores (RANSAC's fitness,
the overlap at a few mm) prefer wrong alignments of a lumpy, near-spherical object; the
near fraction after a fine ICP does not. Seeded, deterministic."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..geometry import make_transform, rotation_angle_deg
from ..stage_config import RegistrationConfig
from .clouds import downsampled, transform_points
from .coarse import coarse_align, feature_hypotheses, fpfh
from .pairwise import icp, near_fraction


@dataclass
class Levels:
    """One cloud at the three voxels verification uses: ``coarse`` (feature_voxel_mm,
    with FPFH features), ``mid`` (voxel_mm) and ``fine`` (final_voxel_mm, with its tree)."""

    coarse: o3d.geometry.PointCloud
    features: o3d.pipelines.registration.Feature
    mid: o3d.geometry.PointCloud
    fine: o3d.geometry.PointCloud
    tree: cKDTree

    @property
    def coarse_points(self) -> np.ndarray:
        return np.asarray(self.coarse.points)

    @property
    def mid_points(self) -> np.ndarray:
        return np.asarray(self.mid.points)


def levels(points: np.ndarray, normals: np.ndarray, cfg: RegistrationConfig) -> Levels:
    """A cloud (points with unit normals) downsampled for verification."""
    coarse = downsampled(points, normals, cfg.feature_voxel_mm)
    fine = downsampled(points, normals, cfg.final_voxel_mm)
    return Levels(coarse, fpfh(coarse, cfg.feature_voxel_mm), downsampled(points, normals, cfg.voxel_mm),
                  fine, cKDTree(np.asarray(fine.points)))


@dataclass(frozen=True)
class Verified:
    """The winning target_from_source, its near fraction, the runner-up's (the best
    distinct candidate's after it), where it came from and its place among the verified
    (0: the first), and how many candidates there were and how many were verified."""

    transform: np.ndarray
    score: float
    runner_up: float
    winner: str
    rank: int
    candidates: int
    verified: int
    seconds: float

    def record(self) -> dict:
        return {"score": round(self.score, 4), "runner_up": round(self.runner_up, 4), "winner": self.winner,
                "rank": self.rank, "candidates": self.candidates, "verified": self.verified, "seconds": round(self.seconds, 3)}


def rotation_samples(n: int) -> np.ndarray:
    """``n`` rotations (n, 3, 3) spread evenly over SO(3): Alexa's super-Fibonacci
    spiral (2022), deterministic."""
    s = np.arange(n) + 0.5
    r, big_r = np.sqrt(s / n), np.sqrt(1 - s / n)
    a, b = 2 * np.pi * s / np.sqrt(2), 2 * np.pi * s / 1.533751168755204288118041
    x, y, z, w = r * np.sin(a), r * np.cos(a), big_r * np.sin(b), big_r * np.cos(b)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


def pivot(points: np.ndarray) -> np.ndarray:
    """The point to turn a cloud about: the centre of the sphere that best fits it
    (algebraic fit) where that lies within one cloud extent of the centroid (a curved
    surface), else the centroid. Two views of the sim blob 45 degrees apart put their
    centroids 24 mm apart in the object, their sphere centres 6 mm apart."""
    c = points.mean(axis=0)
    a = np.c_[2 * points, np.ones(len(points))]
    x = np.linalg.lstsq(a, (points**2).sum(axis=1), rcond=None)[0]
    extent = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    return x[:3] if np.isfinite(x).all() and np.linalg.norm(x[:3] - c) < extent else c


def _distinct(m: np.ndarray, others: list[np.ndarray], deg: float = 2.0, mm: float = 2.0) -> bool:
    return all(rotation_angle_deg(m[:3, :3] @ o[:3, :3].T) > deg or np.linalg.norm(m[:3, 3] - o[:3, 3]) > mm
               for o in others)


def verify_alignment(source: Levels, target: Levels, cfg: RegistrationConfig, seed: int,
                     hypotheses: list[tuple[np.ndarray, int]] | None = None) -> Verified:
    """The best verified target_from_source of ``source`` onto ``target`` (``hypotheses``:
    feature_hypotheses already made for this pair, else made here)."""
    t0 = time.perf_counter()
    fv = cfg.feature_voxel_mm
    if hypotheses is None:
        hypotheses = pair_hypotheses(source, target, cfg, seed)
    head: list[tuple[str, np.ndarray]] = [("features", m) for m, _ in hypotheses]
    head.append((cfg.coarse, coarse_align(source.coarse, target.coarse, fv, cfg.coarse, seed,
                                           (source.features, target.features))[0]))
    chosen: list[tuple[str, np.ndarray]] = []
    scored: list[tuple[float, int, str, np.ndarray]] = []
    tried = len(head)
    # the feature candidates first, by inliers: refined at the coarse voxel, the distinct
    # ones (up to verify_candidates) verified
    _verify_more(source, target, cfg, _coarse_refined(source, target, cfg, head), chosen, scored)
    best = max((s[0] for s in scored), default=0.0)
    if cfg.coarse_starts and len(chosen) < cfg.verify_candidates and (cfg.verify_accept is None or best < cfg.verify_accept):
        # then the multi-start ones, by their coarse near fraction: only while places are
        # left among the verified (else none of them would be) and no feature candidate
        # verified at verify_accept or better
        ps, pt = pivot(source.coarse_points), pivot(target.coarse_points)
        tail = [("starts", make_transform(rot, pt - rot @ ps)) for rot in rotation_samples(cfg.coarse_starts)]
        tried += len(tail)
        refined = sorted(_coarse_refined(source, target, cfg, tail), key=lambda r: -r[2])
        _verify_more(source, target, cfg, refined, chosen, scored)
    scored.sort(key=lambda s: -s[0])
    best = scored[0]
    return Verified(best[3], best[0], scored[1][0] if len(scored) > 1 else 0.0, best[2], best[1], tried,
                    len(chosen), time.perf_counter() - t0)


def _coarse_refined(source: Levels, target: Levels, cfg: RegistrationConfig,
                    starts: list[tuple[str, np.ndarray]]) -> list[tuple[str, np.ndarray, float]]:
    """Each start refined by ICP at the coarse voxel, with its near fraction at voxel_mm."""
    fv = cfg.feature_voxel_mm
    out = []
    for name, m in starts:
        m, _ = icp(source.coarse, target.mid, m, 3 * fv, fv, 20)  # 9, 4.5, 3 mm at the defaults
        near, _ = near_fraction(transform_points(m, source.coarse_points), target.tree, cfg.voxel_mm)
        out.append((name, m, near))
    return out


def _verify_more(source: Levels, target: Levels, cfg: RegistrationConfig, refined: list[tuple[str, np.ndarray, float]],
                 chosen: list[tuple[str, np.ndarray]], scored: list[tuple[float, int, str, np.ndarray]]) -> None:
    """Add the ``refined`` candidates distinct from the ``chosen`` ones (5 deg or 5 mm
    apart) to them, up to verify_candidates in all, and score each (a fine ICP, the
    voxel_mm source onto the final_voxel_mm target, then its near fraction at
    verify_distance_mm) into ``scored`` unless it lands on one scored already."""
    for name, m, _ in refined:
        if len(chosen) >= cfg.verify_candidates:
            break
        if not _distinct(m, [c[1] for c in chosen], 5.0, 5.0):
            continue
        chosen.append((name, m))
        m, _ = icp(source.mid, target.fine, m, cfg.voxel_mm, cfg.verify_distance_mm, 20)  # 2, 1, 0.5 mm
        if not _distinct(m, [s[3] for s in scored]):
            continue
        near, _ = near_fraction(transform_points(m, source.mid_points), target.tree, cfg.verify_distance_mm)
        scored.append((near, len(scored), name, m))


def pair_hypotheses(source: Levels, target: Levels, cfg: RegistrationConfig, seed: int) -> list[tuple[np.ndarray, int]]:
    """feature_hypotheses for ``source`` onto ``target`` at the feature voxel."""
    return feature_hypotheses(source.coarse_points, target.coarse_points, np.asarray(source.features.data).T,
                              np.asarray(target.features.data).T, cfg.feature_voxel_mm, seed)
