"""The compiled kernel of ``scanner.optics``: kept apart so that loading a lens (every
config and calibration file) does not load numba; only casting rays does."""

from __future__ import annotations

from numba import njit, prange

UNDISTORT_ITERATIONS = 30  # at most; each pixel stops once its step is below UNDISTORT_EPS
UNDISTORT_EPS = 1e-15  # normalised image units: far below a nanometre at a metre


@njit(cache=True, parallel=True)
def undistorted(px, fx, fy, cx, cy, k1, k2, p1, p2, k3, out):
    """Ideal normalised coordinates of distorted pixels: Newton's method on the
    distortion model (the same model ``Lens.project`` applies), from the distorted point,
    per pixel until its step is below UNDISTORT_EPS (3 to 5 steps on real lenses)."""
    for i in prange(px.shape[0]):
        xd = (px[i, 0] - cx) / fx
        yd = (px[i, 1] - cy) / fy
        x, y = xd, yd
        for _ in range(UNDISTORT_ITERATIONS):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
            ex = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xd
            ey = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - yd
            jxx = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
            jxy = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
            jyx = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
            jyy = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
            det = jxx * jyy - jxy * jyx
            if det == 0.0:
                break
            sx = (ex * jyy - ey * jxy) / det
            sy = (ey * jxx - ex * jyx) / det
            x -= sx
            y -= sy
            if abs(sx) + abs(sy) < UNDISTORT_EPS:
                break
        if not (abs(x) < 1e6 and abs(y) < 1e6):  # diverged (NaN too): outside the model's range
            x, y = xd, yd
        out[i, 0] = x
        out[i, 1] = y
