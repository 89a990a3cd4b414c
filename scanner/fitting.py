"""Least-squares fits of spheres and planes, for validation against known artefacts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares


@dataclass(frozen=True)
class SphereFit:
    center: np.ndarray
    radius: float
    rms: float


@dataclass(frozen=True)
class PlaneFit:
    normal: np.ndarray  # unit, oriented toward the origin (the camera)
    offset: float  # normal . x = offset
    rms: float


def fit_sphere(points: np.ndarray, trim_sigma: float | None = None) -> SphereFit:
    """Geometric least-squares sphere (algebraic fit as the start).

    With ``trim_sigma``, points farther than that many RMS from a first fit are dropped
    and the fit repeated once (VDI/VDE 2634 allows removing a few outliers)."""
    fit = _fit_sphere(np.asarray(points, np.float64))
    if trim_sigma is None:
        return fit
    p = np.asarray(points, np.float64)
    r = np.abs(np.linalg.norm(p - fit.center, axis=1) - fit.radius)
    return _fit_sphere(p[r <= trim_sigma * fit.rms])


def fit_sphere_robust(points: np.ndarray, rounds: int = 5) -> SphereFit:
    """Sphere fit that survives far outliers (a stripe or code taken for another lands
    tens of mm away, and one such point drags a least-squares fit): points farther than
    five median distances from the median point go first, then ``rounds`` refits keep
    the points within four robust sigmas (1.4826 median absolute residual)."""
    p = np.asarray(points, np.float64)
    dist = np.linalg.norm(p - np.median(p, axis=0), axis=1)
    p = p[dist <= 5 * np.median(dist)]
    fit = _fit_sphere(p)
    for _ in range(rounds):
        r = np.abs(np.linalg.norm(p - fit.center, axis=1) - fit.radius)
        fit = _fit_sphere(p[r <= 4 * 1.4826 * np.median(r) + 1e-6])
    return fit


def fit_plane(points: np.ndarray, trim_sigma: float | None = None) -> PlaneFit:
    """Total least-squares plane, optionally refit once without outliers."""
    fit = _fit_plane(np.asarray(points, np.float64))
    if trim_sigma is None:
        return fit
    p = np.asarray(points, np.float64)
    r = np.abs(p @ fit.normal - fit.offset)
    return _fit_plane(p[r <= trim_sigma * fit.rms])


def _fit_sphere(p: np.ndarray) -> SphereFit:
    a = np.concatenate([2 * p, np.ones((len(p), 1))], axis=1)
    sol, *_ = np.linalg.lstsq(a, (p * p).sum(axis=1), rcond=None)
    c0 = sol[:3]
    r0 = np.sqrt(sol[3] + c0 @ c0)

    def resid(x):
        return np.linalg.norm(p - x[:3], axis=1) - x[3]

    res = least_squares(resid, np.append(c0, r0), method="lm")
    r = resid(res.x)
    return SphereFit(res.x[:3], float(res.x[3]), float(np.sqrt(np.mean(r * r))))


def _fit_plane(p: np.ndarray) -> PlaneFit:
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2]
    if n @ c > 0:
        n = -n
    r = (p - c) @ n
    return PlaneFit(n, float(n @ c), float(np.sqrt(np.mean(r * r))))
