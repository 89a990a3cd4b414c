"""Pinhole lens with OpenCV's distortion model: project points and cast pixel rays.

Shared by triangulation (camera and projector are both lenses) and the simulator, so
both use exactly one model of a lens.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_OPENCV_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)  # longer models


@dataclass(frozen=True)
class Lens:
    """Intrinsics of a camera or projector: size (w, h), K and distortion (k1 k2 p1 p2 k3)."""

    size_wh: tuple[int, int]
    K: np.ndarray
    dist: np.ndarray

    @classmethod
    def from_params(
        cls, size_wh: tuple[int, int], fx: float, fy: float, cx: float, cy: float, dist
    ) -> "Lens":
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], np.float64)
        d = np.zeros(5)
        d[: len(dist)] = dist
        return cls((int(size_wh[0]), int(size_wh[1])), K, d)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of points (N, 3) in this lens's frame (z > 0)."""
        p = np.asarray(points, np.float64)
        z = p[:, 2]
        x, y = p[:, 0] / z, p[:, 1] / z
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        K = self.K
        return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit ray directions (N, 3) through pixel coordinates (N, 2), undistorted."""
        pts = np.ascontiguousarray(np.asarray(pixels, np.float64).reshape(-1, 2))
        d = np.empty((pts.shape[0], 3), np.float64)
        K = self.K
        if len(self.dist) > 5 and np.any(self.dist[5:]):  # OpenCV's longer models (sim lenses)
            und = cv2.undistortPoints(pts.reshape(-1, 1, 2), K, self.dist, R=None, P=None,
                                      criteria=_OPENCV_CRITERIA).reshape(-1, 2)
        else:
            und = np.empty((pts.shape[0], 2), np.float64)
            from .optics_kernels import undistorted  # numba: loaded when a lens casts rays

            undistorted(pts, K[0, 0], K[1, 1], K[0, 2], K[1, 2], *map(float, self.dist[:5]), und)
        d[:, :2] = und
        d[:, 2] = 1.0
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return d

    def pixel_grid(self, step: float = 1.0, offset: float = 0.0) -> np.ndarray:
        """Pixel coordinates (h*w, 2) of every pixel centre, row-major."""
        w, h = self.size_wh
        xs = np.arange(w, dtype=np.float64) * step + offset
        ys = np.arange(h, dtype=np.float64) * step + offset
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel()], axis=1)
