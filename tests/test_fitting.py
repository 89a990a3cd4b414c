"""Sphere and plane fits used by every accuracy figure: the robust sphere fit must not
be dragged by the far outliers a misidentified stripe leaves."""

import numpy as np

from scanner.fitting import fit_plane, fit_sphere, fit_sphere_robust


def _cap(rng: np.random.Generator, n: int, radius: float, centre: np.ndarray) -> np.ndarray:
    """``n`` points on the camera-facing cap of a sphere, 0.05 mm noise."""
    d = rng.normal(size=(n, 3))
    d[:, 2] = -np.abs(d[:, 2]) * 2
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return centre + radius * d + rng.normal(scale=0.05, size=(n, 3))


def test_robust_sphere_ignores_far_outliers_that_break_the_trimmed_fit():
    rng = np.random.default_rng(3)
    centre = np.array([10.0, -5.0, 600.0])
    pts = _cap(rng, 4000, 25.0, centre)
    # 2 % of the points are a stripe taken for another: 40-120 mm away in depth
    bad = pts[:80] + np.array([0.0, 0.0, 1.0]) * rng.uniform(40, 120, size=(80, 1))
    noisy = np.concatenate([pts, bad])
    trimmed = fit_sphere(noisy, trim_sigma=4.0)
    robust = fit_sphere_robust(noisy)
    assert abs(trimmed.radius - 25.0) > 1.0  # the plain fit is far off: the case exists
    assert abs(robust.radius - 25.0) < 0.02
    assert np.linalg.norm(robust.center - centre) < 0.05
    assert 0.04 < robust.rms < 0.07


def test_robust_sphere_equals_plain_fit_on_clean_points():
    rng = np.random.default_rng(4)
    pts = _cap(rng, 3000, 12.5, np.array([0.0, 0.0, 450.0]))
    assert abs(fit_sphere_robust(pts).radius - fit_sphere(pts).radius) < 0.01


def test_plane_fit_normal_faces_the_camera():
    rng = np.random.default_rng(5)
    xy = rng.uniform(-50, 50, size=(2000, 2))
    pts = np.column_stack([xy, 700.0 + 0.1 * xy[:, 0] + rng.normal(scale=0.02, size=2000)])
    fit = fit_plane(pts)
    assert fit.normal[2] < 0 and abs(fit.rms - 0.02) < 0.005


def test_robust_sphere_ignores_a_cluster_of_near_outliers():
    """A few slits of a single-shot code named one off: 8 % of the points in a patch
    2-7 mm off the surface, which drags the plain fit and the trimming that starts
    from it (the Salvi 1998 right sphere went to a 43.7 mm radius that way)."""
    rng = np.random.default_rng(6)
    centre = np.array([-40.0, 10.0, 620.0])
    pts = _cap(rng, 300, 25.0, centre)
    patch = np.argsort(pts[:, 0])[-25:]  # one side of the cap
    pts[patch] += (pts[patch] - centre) / 25.0 * rng.uniform(2, 7, size=(25, 1))
    assert abs(fit_sphere(pts, trim_sigma=4.0).radius - 25.0) > 0.3
    fit = fit_sphere_robust(pts)
    assert abs(fit.radius - 25.0) < 0.03 and np.linalg.norm(fit.center - centre) < 0.05
