"""Smooth unit normals of a view's organised point grid, for shading: a quadric fitted
to each pixel's window of neighbours (heights over the principal plane of their
scatter), neighbours on another surface (a depth jump) left out.

The grid's own normals (``scanner.triangulation.organized_normals``, two neighbours'
cross product) follow the point noise: plain Gray code's points lie on the steps of
whole projector pixels (0.4 mm RMS off the true surface on the half-size sim rig), and
a 5x5 window's plane still tilts by 3 to 5 degrees there, enough to shift the
irradiance's cosine by 7 %. A window 6 mm across each way brings the tilt to half a
degree; a quadric rather than a plane keeps it there on a 25 mm sphere.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..kernels import PARALLEL_LOCK

DEFAULT_RADIUS_MM = 6.0  # the window's half width on the surface
TAPS = 17  # pixels a side of the window read at most (farther apart on a finer camera)
STRIDE_DIVISOR = 2.5  # fits on a grid of the window's radius / this; blended in between
MIN_FRACTION = 0.3  # of the window's pixels must take part in a fit
GATE = 3.0  # a neighbour within this many times its lateral offset in depth takes part


@njit(cache=True, inline="always")
def _solve6(a, b):
    """Solve the 6x6 system a x = b in place (Gaussian elimination, partial pivoting);
    False when it is singular. ``b`` holds x afterwards."""
    for col in range(6):
        piv = col
        for r in range(col + 1, 6):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if not abs(a[piv, col]) > 1e-12:
            return False
        if piv != col:
            for c in range(6):
                a[col, c], a[piv, c] = a[piv, c], a[col, c]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, 6):
            f = a[r, col] / a[col, col]
            for c in range(col, 6):
                a[r, c] -= f * a[col, c]
            b[r] -= f * b[col]
    for col in range(5, -1, -1):
        acc = b[col]
        for c in range(col + 1, 6):
            acc -= a[col, c] * b[c]
        b[col] = acc / a[col, col]
    return True


@njit(cache=True, inline="always")
def _takes_part(points, yy, xx, x0, y0, z0, gate):
    """Whether the neighbour at (yy, xx) has a point on the centre's surface (its depth
    within ``gate`` times its lateral distance of the centre's)."""
    pz = points[yy, xx, 2]
    if not np.isfinite(pz):
        return False
    px = points[yy, xx, 0] - x0
    py = points[yy, xx, 1] - y0
    return abs(pz - z0) <= gate * np.sqrt(px * px + py * py) + 1e-3


@njit(cache=True, error_model="numpy")
def _fit_at(points, y, x, radius_mm, f_px, taps, gate, min_fraction, a6, b6, f6, out):
    """The quadric fit at pixel (y, x) of ``points`` (H, W, 3) float64 (NaN: no point):
    its unit normal facing the camera and the RMS height of the window's points off it
    (mm) in ``out`` (4,); False where too few neighbours take part. The window is
    ``radius_mm`` across at the pixel's depth (``f_px``: focal length in pixels), read
    every ``step`` pixels so that at most ``taps`` a side take part; the heights are
    over the principal plane of the points' scatter. ``a6``, ``b6``, ``f6``: scratch."""
    h, w = points.shape[0], points.shape[1]
    z0 = points[y, x, 2]
    if not np.isfinite(z0):
        return False
    x0, y0 = points[y, x, 0], points[y, x, 1]
    radius = max(1, int(radius_mm * f_px / z0 + 0.5))
    step = (radius + taps - 1) // taps
    radius = (radius // step) * step
    side = 2 * (radius // step) + 1
    min_count = max(6, int(min_fraction * side * side))
    y_lo, y_hi = y - radius, y + radius + 1
    x_lo, x_hi = x - radius, x + radius + 1
    if y_lo < 0:
        y_lo += ((-y_lo + step - 1) // step) * step
    if x_lo < 0:
        x_lo += ((-x_lo + step - 1) // step) * step
    y_hi, x_hi = min(h, y_hi), min(w, x_hi)
    n = 0
    s0 = s1 = s2 = 0.0
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    for yy in range(y_lo, y_hi, step):
        for xx in range(x_lo, x_hi, step):
            if not _takes_part(points, yy, xx, x0, y0, z0, gate):
                continue
            px = points[yy, xx, 0] - x0
            py = points[yy, xx, 1] - y0
            dz = points[yy, xx, 2] - z0
            n += 1
            s0 += px
            s1 += py
            s2 += dz
            c00 += px * px
            c01 += px * py
            c02 += px * dz
            c11 += py * py
            c12 += py * dz
            c22 += dz * dz
    if n < min_count:
        return False
    m0, m1, m2 = s0 / n, s1 / n, s2 / n
    a00 = c00 / n - m0 * m0
    a01 = c01 / n - m0 * m1
    a02 = c02 / n - m0 * m2
    a11 = c11 / n - m1 * m1
    a12 = c12 / n - m1 * m2
    a22 = c22 / n - m2 * m2
    # the principal plane's normal: the adjugate's columns point along the least
    # axis of a near-planar scatter, and multiplying by it sharpens that estimate
    b00 = a11 * a22 - a12 * a12
    b01 = a02 * a12 - a01 * a22
    b02 = a01 * a12 - a02 * a11
    b11 = a00 * a22 - a02 * a02
    b12 = a01 * a02 - a00 * a12
    b22 = a00 * a11 - a01 * a01
    e0, e1, e2 = b00, b01, b02
    l0 = b00 * b00 + b01 * b01 + b02 * b02
    l1 = b01 * b01 + b11 * b11 + b12 * b12
    l2 = b02 * b02 + b12 * b12 + b22 * b22
    if l1 > l0 and l1 >= l2:
        e0, e1, e2 = b01, b11, b12
    elif l2 > l0 and l2 > l1:
        e0, e1, e2 = b02, b12, b22
    for _ in range(2):
        f0 = b00 * e0 + b01 * e1 + b02 * e2
        f1 = b01 * e0 + b11 * e1 + b12 * e2
        f2 = b02 * e0 + b12 * e1 + b22 * e2
        norm = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if not norm > 0:
            break
        e0, e1, e2 = f0 / norm, f1 / norm, f2 / norm
    norm = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if not norm > 0:
        return False
    e0, e1, e2 = e0 / norm, e1 / norm, e2 / norm
    # tangent axes t (any unit vector across e) and s = e x t
    if abs(e0) < 0.9:
        t0, t1, t2 = 0.0, -e2, e1
    else:
        t0, t1, t2 = e2, 0.0, -e0
    norm = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    t0, t1, t2 = t0 / norm, t1 / norm, t2 / norm
    u0, u1, u2 = e1 * t2 - e2 * t1, e2 * t0 - e0 * t2, e0 * t1 - e1 * t0
    # heights over the plane: h = c0 + c1 a + c2 b + c3 a^2 + c4 a b + c5 b^2
    a6[:, :] = 0.0
    b6[:] = 0.0
    hh = 0.0
    for yy in range(y_lo, y_hi, step):
        for xx in range(x_lo, x_hi, step):
            if not _takes_part(points, yy, xx, x0, y0, z0, gate):
                continue
            px = points[yy, xx, 0] - x0
            py = points[yy, xx, 1] - y0
            dz = points[yy, xx, 2] - z0
            a = px * t0 + py * t1 + dz * t2
            b = px * u0 + py * u1 + dz * u2
            hgt = px * e0 + py * e1 + dz * e2
            f6[0], f6[1], f6[2], f6[3], f6[4], f6[5] = 1.0, a, b, a * a, a * b, b * b
            for i in range(6):
                b6[i] += f6[i] * hgt
                for k in range(i, 6):
                    a6[i, k] += f6[i] * f6[k]
            hh += hgt * hgt
    for i in range(6):
        for k in range(i):
            a6[i, k] = a6[k, i]
    g0, g1 = 0.0, 0.0
    sse = hh
    if n >= 12:
        rhs = b6.copy()
        if _solve6(a6, b6):
            g0, g1 = b6[1], b6[2]
            for i in range(6):
                sse -= b6[i] * rhs[i]
    n0 = e0 - g0 * t0 - g1 * u0
    n1 = e1 - g0 * t1 - g1 * u1
    n2 = e2 - g0 * t2 - g1 * u2
    norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    n0, n1, n2 = n0 / norm, n1 / norm, n2 / norm
    if n0 * x0 + n1 * y0 + n2 * z0 > 0:  # face the camera (at the origin)
        n0, n1, n2 = -n0, -n1, -n2
    out[0], out[1], out[2] = n0, n1, n2
    out[3] = np.sqrt(max(sse, 0.0) / n)
    return True


@njit(cache=True, parallel=True, error_model="numpy")
def _window_normals(points, radius_mm, f_px, taps, gate, min_fraction, stride, normals, spread):
    """``_fit_at`` at every ``stride``-th pixel of rows and columns, then at the pixels
    between: the bilinear blend of the four fits around (renormalised) where all four
    are on the pixel's surface (``_takes_part``), else a fit of its own. Writes unit
    normals (H, W, 3) and residuals (H, W), NaN where no fit."""
    h, w = points.shape[0], points.shape[1]
    gh, gw = (h - 1) // stride + 1, (w - 1) // stride + 1
    coarse = np.full((gh, gw, 4), np.nan)
    for gy in prange(gh):
        a6 = np.empty((6, 6))
        b6 = np.empty(6)
        f6 = np.empty(6)
        out = np.empty(4)
        for gx in range(gw):
            if _fit_at(points, gy * stride, gx * stride, radius_mm, f_px, taps, gate, min_fraction,
                       a6, b6, f6, out):
                coarse[gy, gx] = out
    for y in prange(h):
        a6 = np.empty((6, 6))
        b6 = np.empty(6)
        f6 = np.empty(6)
        out = np.empty(4)
        gy = min(y // stride, gh - 1)
        gy1 = min(gy + 1, gh - 1)
        fy = (y - gy * stride) / stride
        for x in range(w):
            normals[y, x, 0] = normals[y, x, 1] = normals[y, x, 2] = np.nan
            spread[y, x] = np.nan
            z0 = points[y, x, 2]
            if not np.isfinite(z0):
                continue
            gx = min(x // stride, gw - 1)
            gx1 = min(gx + 1, gw - 1)
            fx = (x - gx * stride) / stride
            x0, y0 = points[y, x, 0], points[y, x, 1]
            blend = True
            for cy, cx in ((gy, gx), (gy, gx1), (gy1, gx), (gy1, gx1)):
                if not (np.isfinite(coarse[cy, cx, 0])
                        and _takes_part(points, cy * stride, cx * stride, x0, y0, z0, gate)):
                    blend = False
            if blend:
                for k in range(4):
                    out[k] = ((1 - fy) * ((1 - fx) * coarse[gy, gx, k] + fx * coarse[gy, gx1, k])
                              + fy * ((1 - fx) * coarse[gy1, gx, k] + fx * coarse[gy1, gx1, k]))
                norm = np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
                if not norm > 0:
                    continue
                out[0], out[1], out[2] = out[0] / norm, out[1] / norm, out[2] / norm
            elif not _fit_at(points, y, x, radius_mm, f_px, taps, gate, min_fraction, a6, b6, f6, out):
                continue
            normals[y, x, 0], normals[y, x, 1], normals[y, x, 2] = out[0], out[1], out[2]
            spread[y, x] = out[3]


def point_grid(points: np.ndarray, pixels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) float64 grid of a view's points at their camera pixels, NaN elsewhere."""
    h, w = shape
    grid = np.full((h * w, 3), np.nan)
    grid[np.asarray(pixels, np.int64)] = points
    return grid.reshape(h, w, 3)


def window_normals(grid: np.ndarray, f_px: float, radius_mm: float = DEFAULT_RADIUS_MM,
                   gate: float = GATE) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (H, W, 3) facing the camera and the fit's RMS residual (H, W) in mm of
    a point grid (``point_grid``) seen through a lens of focal length ``f_px`` pixels: a
    quadric fitted to a window ``radius_mm`` around each point (at most ``TAPS`` x
    ``TAPS`` of its pixels); NaN where fewer than ``MIN_FRACTION`` of them take part. A
    neighbour takes part when its depth differs from the pixel's by at most ``gate``
    times their lateral distance (a slope under 72 degrees at the default: another
    surface behind or in front is left out)."""
    grid = np.ascontiguousarray(grid, np.float64)
    h, w = grid.shape[:2]
    normals = np.empty((h, w, 3))
    spread = np.empty((h, w))
    z = grid[:, :, 2]
    depth = float(np.median(z[np.isfinite(z)])) if np.isfinite(z).any() else 1.0
    stride = max(1, int(radius_mm * f_px / depth / STRIDE_DIVISOR))  # the window's radius / 2.5
    with PARALLEL_LOCK:
        _window_normals(grid, float(radius_mm), float(f_px), (TAPS - 1) // 2, float(gate),
                        MIN_FRACTION, stride, normals, spread)
    return normals, spread
