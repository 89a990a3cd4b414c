"""Pairwise registration of two overlapping views: point-to-plane ICP (Besl and McKay;
Chen and Medioni's metric) with a Tukey kernel against outliers, from coarse to fine
correspondence distances; the overlap of the pair, and a sample of corresponding point
pairs for the global step (Pulli 1999).

The pairs' ICP (``point_to_plane_icp``) is this module's own, the same Gauss-Newton step
as Open3D's with two differences that make it 3-5 times faster on the sim turntable's
views: each view's KD-tree (``IcpTarget``) is built once and serves every pair, every
correspondence distance and both passes (Open3D builds the target's tree on every call),
and each distance stops as soon as an iteration moves the matched source points by less
than a tolerance (RMS), where Open3D's relative fitness and RMSE criteria let it run its
40 iterations while the correspondences flicker between neighbouring target points. No
OpenMP: the tree queries run on scipy's worker threads, which degrade gracefully on a
loaded machine. Open3D's ICP (``icp``) stays for coarse alignment's group clouds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..geometry import make_transform, rotation_from_rotvec, rotvec_from_rotation
from .clouds import transform_points

reg = o3d.pipelines.registration
STEP_TOLERANCE_MM = 3e-4  # an ICP's last distance stops when an iteration moves the matched points less (RMS)
COARSE_STEP_TOLERANCE_MM = 1e-2  # the same for the distances before it (the next one goes on), and
# for the first pass's pairs (their result only seeds the global step and the final pass)
MIN_MATCHES = 6  # fewer correspondences leave the pose undetermined: the ICP stops there
WORKERS = -1  # scipy KD-tree query threads: every core


@dataclass(frozen=True)
class IcpTarget:
    """A view's points (own frame) with unit normals and their KD-tree, built once: the
    target of every ICP onto the view and of its residual and overlap queries."""

    points: np.ndarray  # (N, 3) float64
    normals: np.ndarray  # (N, 3) float64
    tree: cKDTree

    @classmethod
    def of(cls, points: np.ndarray, normals: np.ndarray) -> "IcpTarget":
        p = np.ascontiguousarray(points, np.float64)
        return cls(p, np.ascontiguousarray(normals, np.float64), cKDTree(p))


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
    information: np.ndarray  # (6, 6) Open3D's, for the pose graph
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


def icp(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, init: np.ndarray,
        first_mm: float, last_mm: float, iterations: int = 40) -> tuple[np.ndarray, float]:
    """Point-to-plane ICP of ``source`` onto ``target`` (which needs normals), the
    correspondence distance and the Tukey kernel's width halved from ``first_mm`` to
    ``last_mm``; the 4x4 target_from_source and the inlier RMS at the last distance."""
    t = np.asarray(init, np.float64)
    rmse = float("nan")
    for d in distance_schedule(first_mm, last_mm):
        est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=d))
        res = reg.registration_icp(source, target, d, t, est,
                                   reg.ICPConvergenceCriteria(1e-7, 1e-7, iterations))
        t, rmse = np.asarray(res.transformation), float(res.inlier_rmse)
    return t, rmse


def _step(p: np.ndarray, n: np.ndarray, r: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
    """One Gauss-Newton step of the weighted point-to-plane residuals ``r`` of the
    transformed source points ``p`` (target normals ``n``), rotating about the points'
    centroid: the 4x4 update and the RMS distance it moves the points."""
    c = p.mean(axis=0)
    jac = np.concatenate([np.cross(p - c, n), n], axis=1)
    jw = jac * w[:, None]
    x = np.linalg.solve(jw.T @ jac, -(jw.T @ r))
    rot = rotation_from_rotvec(x[:3])
    d = p - c
    s = d.T @ d / len(d)  # the points' spread: mean |w x d|^2 = w.(tr(S) I - S).w
    move = float(np.sqrt(x[3:] @ x[3:] + x[:3] @ (np.trace(s) * np.eye(3) - s) @ x[:3]))
    return make_transform(rot, c + x[3:] - rot @ c), move


def point_to_plane_icp(source: np.ndarray, target: IcpTarget, init: np.ndarray, first_mm: float,
                       last_mm: float, iterations: int = 40,
                       tolerance_mm: float = STEP_TOLERANCE_MM) -> tuple[np.ndarray, float, int, np.ndarray]:
    """Point-to-plane ICP of ``source`` points (own frame) onto ``target`` from ``init``,
    the correspondence distance and the Tukey kernel's width halved from ``first_mm`` to
    ``last_mm``; each distance until an iteration moves the matched points less than
    ``tolerance_mm`` (RMS; ten times that before the last distance), or ``iterations``.
    Returns the 4x4 target_from_source, the inlier RMS (point to point, as Open3D's) at
    the last distance, the iterations run and the target points (indices) matched in the
    last one. The points that find no target within twice a distance in its first
    iteration are not queried again (they cannot come within reach unless the pose moves
    by more than the distance): half the queries on views that half overlap."""
    t = np.asarray(init, np.float64).copy()
    active = np.asarray(source, np.float64)
    rmse, runs, matched = float("nan"), 0, np.zeros(0, np.int64)
    schedule = distance_schedule(first_mm, last_mm)
    for k, dist in enumerate(schedule):
        tol = tolerance_mm if k == len(schedule) - 1 else max(tolerance_mm, COARSE_STEP_TOLERANCE_MM)
        for it in range(iterations):
            q = active @ t[:3, :3].T + t[:3, 3]
            gap, idx = target.tree.query(q, distance_upper_bound=dist * (2 if it == 0 else 1), workers=WORKERS)
            if it == 0:
                near = np.isfinite(gap)
                active, q, gap, idx = active[near], q[near], gap[near], idx[near]
                gap[gap >= dist] = np.inf
            ok = np.flatnonzero(np.isfinite(gap))
            if len(ok) < MIN_MATCHES:
                return t, rmse, runs, matched
            runs += 1
            matched = idx[ok]
            p, n = q[ok], target.normals[idx[ok]]
            r = np.einsum("ij,ij->i", p - target.points[idx[ok]], n)
            w = np.where(np.abs(r) < dist, (1.0 - (r / dist) ** 2) ** 2, 0.0)  # Tukey's biweight
            rmse = float(np.sqrt(np.mean(gap[ok] ** 2)))
            try:
                update, move = _step(p, n, r, w)
            except np.linalg.LinAlgError:  # degenerate: too few weighted matches
                return t, rmse, runs, matched
            t = update @ t
            if move < tol:
                break
    return t, rmse, runs, matched


def information_matrix(matched: np.ndarray) -> np.ndarray:
    """Open3D's information matrix of a registered pair (6x6, for the pose graph) from the
    target points ``matched`` (K, 3) to the source: the sum of G^T G over them, G = [-[t]x | I]
    (get_information_matrix_from_point_clouds, at the ICP's last correspondences)."""
    t = np.asarray(matched, np.float64)
    g = np.zeros((len(t), 3, 6))
    g[:, 0, 1], g[:, 0, 2], g[:, 0, 3] = t[:, 2], -t[:, 1], 1.0
    g[:, 1, 0], g[:, 1, 2], g[:, 1, 4] = -t[:, 2], t[:, 0], 1.0
    g[:, 2, 0], g[:, 2, 1], g[:, 2, 5] = t[:, 1], -t[:, 0], 1.0
    return np.einsum("nki,nkj->ij", g, g)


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


def register_pair(target_id: int, source_id: int, target: IcpTarget, source: np.ndarray,
                  target_small: np.ndarray, init: np.ndarray, first_mm: float, last_mm: float,
                  overlap_mm: float, samples: int, rng: np.random.Generator,
                  trees: tuple[cKDTree, cKDTree] | None = None,
                  reverse: tuple[np.ndarray, IcpTarget] | None = None,
                  tolerance_mm: float = STEP_TOLERANCE_MM) -> PairResult:
    """ICP of the ``source`` points (downsampled) onto ``target`` from ``init`` (and, with
    ``reverse`` = (downsampled target points, source view as target), back the other way,
    the two results averaged: each direction's bias from its own sampling and normals
    halves); the overlap between the downsampled clouds (``target_small``, source)
    afterwards, and ``samples`` source points of the overlap (seeded by ``rng``) with
    their target-frame positions. ``tolerance_mm``: the ICP's (point_to_plane_icp)."""
    src = np.asarray(source, np.float64)
    t, rmse, _, matched = point_to_plane_icp(src, target, init, first_mm, last_mm, tolerance_mm=tolerance_mm)
    if reverse is not None:  # and the other way round, from there: the two averaged
        back, _, _, _ = point_to_plane_icp(reverse[0], reverse[1], np.linalg.inv(t), 2 * last_mm, last_mm,
                                        tolerance_mm=tolerance_mm)
        t = mean_transform(t, np.linalg.inv(back))
    tt, ts = trees if trees is not None else (cKDTree(target_small), cKDTree(src))
    f_s, near = near_fraction(transform_points(t, src), tt, overlap_mm)
    f_t, _ = near_fraction(transform_points(np.linalg.inv(t), target_small), ts, overlap_mm)
    inside = np.flatnonzero(near)
    pick = np.sort(rng.choice(inside, min(samples, len(inside)), replace=False)) if len(inside) else inside
    info = information_matrix(target.points[matched])
    return PairResult(target_id, source_id, t, max(f_s, f_t), rmse, transform_points(t, src[pick]),
                      src[pick], info, float(last_mm))
