"""Compiled kernel of two-camera stereo: for each pixel of camera A, the sub-pixel point
of camera B whose decoded projector coordinates are the same (scanner.stereo).

Camera B's projector coordinate maps u(x, y), v(x, y) are taken as bilinear between its
pixel centres; Newton steps on that piecewise bilinear map solve (u, v)(x, y) = the A
pixel's code, starting from a B pixel whose code lies near it (a coarse table of the
projector, ``seed``). Cells whose four corners are not all decoded, or whose codes jump
by more than ``max_jump`` projector pixels (a depth edge: no surface to interpolate), end
the search. Parallel over A's pixels; no interpreter in the loop."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .kernels import PARALLEL_LOCK

NEWTON_STEPS = 12
TOLERANCE_PX = 1e-3  # projector pixels: the code found matches A's this closely
MAX_STEP_PX = 4.0  # camera pixels per Newton step (a wild step leaves the surface)


@njit(cache=True, inline="always", error_model="numpy")
def _solve(cu, cv, x, y, ub, vb, okb, max_jump):
    """Newton on B's bilinear code map from (x, y): (x, y, True) at the solution, else
    (x, y, False)."""
    h, w = ub.shape
    for _ in range(NEWTON_STEPS):
        ix = min(max(np.int64(np.floor(x)), 0), w - 2)
        iy = min(max(np.int64(np.floor(y)), 0), h - 2)
        if not (okb[iy, ix] and okb[iy, ix + 1] and okb[iy + 1, ix] and okb[iy + 1, ix + 1]):
            return x, y, False
        u00, u10, u01, u11 = ub[iy, ix], ub[iy, ix + 1], ub[iy + 1, ix], ub[iy + 1, ix + 1]
        v00, v10, v01, v11 = vb[iy, ix], vb[iy, ix + 1], vb[iy + 1, ix], vb[iy + 1, ix + 1]
        lo_u = min(min(u00, u10), min(u01, u11))
        hi_u = max(max(u00, u10), max(u01, u11))
        lo_v = min(min(v00, v10), min(v01, v11))
        hi_v = max(max(v00, v10), max(v01, v11))
        if hi_u - lo_u > max_jump or hi_v - lo_v > max_jump:
            return x, y, False
        fx = x - ix
        fy = y - iy
        u = (1 - fy) * ((1 - fx) * u00 + fx * u10) + fy * ((1 - fx) * u01 + fx * u11)
        v = (1 - fy) * ((1 - fx) * v00 + fx * v10) + fy * ((1 - fx) * v01 + fx * v11)
        ru = cu - u
        rv = cv - v
        inside = fx >= -1e-6 and fx <= 1 + 1e-6 and fy >= -1e-6 and fy <= 1 + 1e-6
        if inside and abs(ru) < TOLERANCE_PX and abs(rv) < TOLERANCE_PX:
            return x, y, True
        ux = (1 - fy) * (u10 - u00) + fy * (u11 - u01)
        uy = (1 - fx) * (u01 - u00) + fx * (u11 - u10)
        vx = (1 - fy) * (v10 - v00) + fy * (v11 - v01)
        vy = (1 - fx) * (v01 - v00) + fx * (v11 - v10)
        det = ux * vy - uy * vx
        if not (abs(det) > 1e-12):
            return x, y, False
        dx = (vy * ru - uy * rv) / det
        dy = (-vx * ru + ux * rv) / det
        step = max(abs(dx), abs(dy))
        if step > MAX_STEP_PX:
            dx *= MAX_STEP_PX / step
            dy *= MAX_STEP_PX / step
        x += dx
        y += dy
        if x < 0 or y < 0 or x > w - 1 or y > h - 1:
            return x, y, False
    return x, y, False


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _match(ua, va, ub, vb, okb, seed, cell, max_jump, out_xy, out_ok):
    h, w = ub.shape
    th, tw = seed.shape
    for i in prange(ua.shape[0]):
        cu = np.float64(ua[i])
        cv = np.float64(va[i])
        tx = np.int64(np.floor(cu / cell))
        ty = np.int64(np.floor(cv / cell))
        out_ok[i] = False
        found = False
        for r in range(3):  # the code's own cell first, then its neighbours
            for dy in range(-r, r + 1):
                for dx in range(-r, r + 1):
                    if found or max(abs(dx), abs(dy)) != r:
                        continue
                    yy = ty + dy
                    xx = tx + dx
                    if yy < 0 or xx < 0 or yy >= th or xx >= tw:
                        continue
                    k = seed[yy, xx]
                    if k < 0:
                        continue
                    x, y, ok = _solve(cu, cv, np.float64(k % w), np.float64(k // w), ub, vb, okb,
                                      max_jump)
                    if ok:
                        out_xy[i, 0] = x
                        out_xy[i, 1] = y
                        out_ok[i] = True
                        found = True


def match_subpixel(ua: np.ndarray, va: np.ndarray, ub: np.ndarray, vb: np.ndarray,
                   okb: np.ndarray, seed: np.ndarray, cell: float, max_jump: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Camera B points (n, 2) float64 (x, y pixels) whose codes equal the codes ``ua``,
    ``va`` (n,) (camera A's pixels), and whether each was found. ``ub``, ``vb`` (H, W)
    float64 and ``okb`` (H, W) bool are B's maps; ``seed`` (Ht, Wt) int64 holds a B pixel
    index per ``cell``-pixel cell of the projector (-1: none)."""
    n = len(ua)
    out_xy = np.zeros((n, 2))
    out_ok = np.zeros(n, np.bool_)
    with PARALLEL_LOCK:
        _match(np.ascontiguousarray(ua, np.float64), np.ascontiguousarray(va, np.float64),
               np.ascontiguousarray(ub, np.float64),
               np.ascontiguousarray(vb, np.float64), np.ascontiguousarray(okb, np.bool_),
               np.ascontiguousarray(seed, np.int64), float(cell), float(max_jump), out_xy, out_ok)
    return out_xy, out_ok
