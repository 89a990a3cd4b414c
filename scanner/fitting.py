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


def fit_sphere_robust(points: np.ndarray) -> SphereFit:
    """Sphere fit that survives far and clustered outliers (a stripe or code taken for
    another lands mm to tens of mm away, and a few such points drag a least-squares fit
    and any trimming that starts from it): points farther than five median distances
    from the median point go first; a Cauchy-loss fit, its scale then set to the robust
    sigma (1.4826 median absolute residual), finds the sphere of the majority; the
    result is the plain least-squares fit of the points within four robust sigmas."""
    p = np.asarray(points, np.float64)
    dist = np.linalg.norm(p - np.median(p, axis=0), axis=1)
    p = p[dist <= 5 * np.median(dist)]
    x = _algebraic_sphere(p)

    def resid(x):
        return np.linalg.norm(p - x[:3], axis=1) - x[3]

    scale = 1.0  # mm: the first pass only has to find the majority
    for _ in range(3):
        x = least_squares(resid, x, loss="cauchy", f_scale=scale).x
        scale = max(1.4826 * float(np.median(np.abs(resid(x)))), 1e-3)
    return _fit_sphere(p[np.abs(resid(x)) <= 4 * scale])


def _algebraic_sphere(p: np.ndarray) -> np.ndarray:
    """Centre and radius of the linear (Kasa) sphere fit, the start of the others."""
    a = np.concatenate([2 * p, np.ones((len(p), 1))], axis=1)
    sol, *_ = np.linalg.lstsq(a, (p * p).sum(axis=1), rcond=None)
    return np.append(sol[:3], np.sqrt(sol[3] + sol[:3] @ sol[:3]))


def fit_plane(points: np.ndarray, trim_sigma: float | None = None) -> PlaneFit:
    """Total least-squares plane, optionally refit once without outliers."""
    fit = _fit_plane(np.asarray(points, np.float64))
    if trim_sigma is None:
        return fit
    p = np.asarray(points, np.float64)
    r = np.abs(p @ fit.normal - fit.offset)
    return _fit_plane(p[r <= trim_sigma * fit.rms])


def _fit_sphere(p: np.ndarray) -> SphereFit:
    def resid(x):
        return np.linalg.norm(p - x[:3], axis=1) - x[3]

    res = least_squares(resid, _algebraic_sphere(p), method="lm")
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
