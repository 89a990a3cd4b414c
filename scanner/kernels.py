"""Compiled per-pixel kernels of the hot path: Gray code decoding and triangulation.

numpy needs about ten whole-array passes per Gray code bit pair and some twenty-five per
triangulated point, each reading and writing memory; these kernels do each pixel's work
in one pass, compiled to machine code by numba (no interpreter in any pixel loop) and
parallel over image rows. bench/decode.py measures them against the floor (one read of
the frame stack).

Calls are serialised by one lock (``PARALLEL_LOCK``, which other compiled modules take
too): the kernels already use every core, and numba's default thread pool must not be
entered from two Python threads at once.
"""

from __future__ import annotations

import os
import threading

import numba
import numpy as np
from numba import njit, prange

if "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ:
    # OpenMP (libgomp, installed by setup) first: a bundled older TBB only earns a warning
    numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
_LOCK = threading.Lock()
PARALLEL_LOCK = _LOCK  # held by every parallel numba call in the process (sim.raycast too)

RAY_RAY, RAY_PLANE = 0, 1
BAND = 32  # image rows a decode task takes through all bit pairs: long reads, state in cache


# ------------------------------------------------------------------ Gray code decoding
@njit(cache=True, inline="always")
def _accumulate_row(pat, inv, thr, code, unrel, minc, one):
    """Fold one bit pair of one row into its code, unreliable-bit and weakest-contrast rows."""
    for x in range(pat.shape[0]):
        a = pat[x]
        b = inv[x]
        d = np.uint8(max(a, b) - min(a, b))
        code[x] |= one & np.uint16(-np.int16(a > b))
        unrel[x] |= one & np.uint16(-np.int16(d < thr[x]))
        minc[x] = min(minc[x], d)


@njit(cache=True, inline="always")
def _binary_code(gray, unrel, size, robust):
    """Binary code of a Gray code and whether the pixel is kept by the reliability rule.

    ``robust``: a pixel whose only unreliable bit is the one that flips between its code
    and the neighbouring code (a stripe-boundary pixel) is kept, as either value of that
    bit gives one of the two; otherwise any unreliable bit rejects it (OpenCV's rule)."""
    g = np.int64(gray)
    b = g ^ (g >> 1)
    b ^= b >> 2
    b ^= b >> 4
    b ^= b >> 8
    m = np.int64(unrel)
    low = b & (2 * m - 1)
    boundary = robust & ((m & (m - 1)) == 0) & ((low == m - 1) | (low == m))
    return b, ((m == 0) | boundary) & (b < size)


@njit(cache=True, inline="always")
def _finish_row(code, unrel, minc, lit, contrast, sizes, robust, u, v, valid, conf):
    """Codes, validity (shadow mask, reliability rule, code range) and confidence (the
    weakest bit's contrast over white - black) of one row."""
    nan = np.float32(np.nan)
    two_axes = sizes.shape[0] > 1
    size0 = sizes[0]
    size1 = sizes[1] if two_axes else 0
    for x in range(code.shape[1]):
        b0, ok = _binary_code(code[0, x], unrel[0, x], size0, robust)
        ok &= lit[x]
        if two_axes:
            b1, ok1 = _binary_code(code[1, x], unrel[1, x], size1, robust)
            ok &= ok1
            v[x] = np.float32(b1) if ok else nan
        valid[x] = ok
        u[x] = np.float32(b0) if ok else nan
        c = np.float32(max(contrast[x], 1))
        conf[x] = min(np.float32(minc[x]) / c, np.float32(1.0)) if ok else np.float32(0.0)


@njit(cache=True, parallel=True)
def _gray_decode(frames, pair_frame, pair_axis, pair_bit, thr, lit, contrast, sizes, robust,
                 u, v, valid, conf):
    h, w = thr.shape
    naxes = sizes.shape[0]
    for block in prange((h + BAND - 1) // BAND):
        y0 = block * BAND
        n = min(h, y0 + BAND) - y0
        code = np.zeros((naxes, n, w), np.uint16)
        unrel = np.zeros((naxes, n, w), np.uint16)
        minc = np.full((n, w), 255, np.uint8)
        for p in range(pair_frame.shape[0]):
            i = pair_frame[p]
            ax = pair_axis[p]
            one = np.uint16(pair_bit[p])
            for r in range(n):
                y = y0 + r
                _accumulate_row(frames[i, y], frames[i + 1, y], thr[y], code[ax, r], unrel[ax, r],
                                minc[r], one)
        for r in range(n):
            y = y0 + r
            _finish_row(code[:, r], unrel[:, r], minc[r], lit[y], contrast[y], sizes, robust, u[y],
                        v[y], valid[y], conf[y])


@njit(cache=True, parallel=True)
def _gray_accumulate(pat, inv, thr, code, unrel, minc, one):
    for y in prange(thr.shape[0]):
        _accumulate_row(pat[y], inv[y], thr[y], code[y], unrel[y], minc[y], np.uint16(one))


@njit(cache=True, parallel=True)
def _gray_finish(code, unrel, minc, lit, contrast, sizes, robust, u, v, valid, conf):
    for y in prange(lit.shape[0]):
        _finish_row(code[:, y], unrel[:, y], minc[y], lit[y], contrast[y], sizes, robust, u[y],
                    v[y], valid[y], conf[y])


def gray_decode(frames: np.ndarray, pair_frame: np.ndarray, pair_axis: np.ndarray,
                pair_bit: np.ndarray, thr: np.ndarray, lit: np.ndarray, contrast: np.ndarray,
                sizes: np.ndarray, robust: bool, u: np.ndarray, v: np.ndarray, valid: np.ndarray,
                conf: np.ndarray) -> None:
    """Decode a whole (N, H, W) uint8 stack row by row into ``u, v, valid, conf``.

    Pair ``p`` is frames ``pair_frame[p]`` (pattern) and ``+1`` (inverse), giving bit
    ``pair_bit[p]`` of the Gray code of axis ``pair_axis[p]``; ``thr`` is each pixel's
    bit threshold, ``lit`` its shadow mask, ``contrast`` white - black; ``sizes`` the
    projector size per axis (codes at or beyond it are invalid)."""
    with _LOCK:
        _gray_decode(frames, pair_frame, pair_axis, pair_bit, thr, lit, contrast, sizes, robust,
                     u, v, valid, conf)


def gray_accumulate(pat: np.ndarray, inv: np.ndarray, thr: np.ndarray, code: np.ndarray,
                    unrel: np.ndarray, minc: np.ndarray, one: int) -> None:
    """Fold one (pattern, inverse) frame pair into whole-image uint16 code and
    unreliable-bit planes (bit ``one``) and the uint8 weakest-contrast plane."""
    with _LOCK:
        _gray_accumulate(pat, inv, thr, code, unrel, minc, one)


def gray_finish(code: np.ndarray, unrel: np.ndarray, minc: np.ndarray, lit: np.ndarray,
                contrast: np.ndarray, sizes: np.ndarray, robust: bool, u: np.ndarray,
                v: np.ndarray, valid: np.ndarray, conf: np.ndarray) -> None:
    """Finish whole-image (axes, H, W) code planes accumulated by ``gray_accumulate``."""
    with _LOCK:
        _gray_finish(code, unrel, minc, lit, contrast, sizes, robust, u, v, valid, conf)


# ------------------------------------------------------------------ triangulation
@njit(cache=True, inline="always")
def _bilinear_ray(rays, center, x, y):
    """Unit projector ray at sub-pixel (x, y) of an (H, W, 3) ray table, edges replicated,
    and its dot product with the projector centre."""
    h, w = rays.shape[0], rays.shape[1]
    x = min(max(x, np.float32(0.0)), np.float32(w - 1))
    y = min(max(y, np.float32(0.0)), np.float32(h - 1))
    x0 = min(np.int64(x), w - 2) if w > 1 else 0
    y0 = min(np.int64(y), h - 2) if h > 1 else 0
    fx = x - np.float32(x0)
    fy = y - np.float32(y0)
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    r = np.empty(3, np.float32)
    for k in range(3):
        top = rays[y0, x0, k] + (rays[y0, x1, k] - rays[y0, x0, k]) * fx
        bottom = rays[y1, x0, k] + (rays[y1, x1, k] - rays[y1, x0, k]) * fx
        r[k] = top + (bottom - top) * fy
    n = np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    r /= n
    return r[0], r[1], r[2], r[0] * center[0] + r[1] * center[1] + r[2] * center[2]


@njit(cache=True, inline="always")
def _point(i, method, cam, proj, proj_rays, planes, center, u, v, valid, max_gap2, subpixel):
    """(kept, distance along the camera ray, ray gap) of camera pixel ``i``.

    Ray-ray: closest point of the camera ray d1 to the projector ray d2; the gap is
    |C . (d1 x d2)| / |d1 x d2| (C: projector centre). Ray-plane: the camera ray meets
    the (interpolated) plane of the decoded column."""
    if not valid[i]:
        return False, np.float32(0.0), np.float32(0.0)
    d0, d1, d2 = cam[0, i], cam[1, i], cam[2, i]
    if method == RAY_RAY:
        if subpixel:
            p0, p1, p2, p3 = _bilinear_ray(proj_rays, center, u[i], v[i])
        else:
            k = np.int64(v[i]) * proj_rays.shape[1] + np.int64(u[i])
            p0, p1, p2, p3 = proj[k, 0], proj[k, 1], proj[k, 2], proj[k, 3]
        c0, c1, c2 = center[0], center[1], center[2]
        bb = d0 * p0 + d1 * p1 + d2 * p2  # cos of the rays' angle
        denom = np.float32(1.0) - bb * bb  # |d1 x d2|^2
        s = (d0 * c0 + d1 * c1 + d2 * c2 - bb * p3) / denom
        num = (c1 * d2 - c2 * d1) * p0 + (c2 * d0 - c0 * d2) * p1 + (c0 * d1 - c1 * d0) * p2
        keep = num * num <= max_gap2 * denom and s > 0
        gap = abs(num) / np.sqrt(denom) if keep else np.float32(0.0)
        return keep, s, gap
    col = u[i]
    i0 = min(max(np.int64(col), 0), planes.shape[1] - 1)
    i1 = min(i0 + 1, planes.shape[1] - 1)
    f = col - np.float32(i0)
    den = (d0 * (planes[0, i0] + (planes[0, i1] - planes[0, i0]) * f)
           + d1 * (planes[1, i0] + (planes[1, i1] - planes[1, i0]) * f)
           + d2 * (planes[2, i0] + (planes[2, i1] - planes[2, i0]) * f))
    t = -(planes[3, i0] + (planes[3, i1] - planes[3, i0]) * f) / den
    return t > 0 and np.isfinite(t), t, np.float32(0.0)


@njit(cache=True, parallel=True)
def _meet(w, method, cam, proj, proj_rays, planes, center, u, v, valid, max_gap2, subpixel,
          keep, dist, gap):
    """Every pixel's point (dense, vectorisable); returns the kept count per row."""
    rows = valid.shape[0] // w
    counts = np.zeros(rows, np.int64)
    for r in prange(rows):
        n = 0
        for i in range(r * w, (r + 1) * w):
            k, s, g = _point(i, method, cam, proj, proj_rays, planes, center, u, v, valid,
                             max_gap2, subpixel)
            keep[i] = k
            dist[i] = s
            gap[i] = g
            n += k
        counts[r] = n
    return counts


@njit(cache=True, parallel=True)
def _compact(w, offsets, keep, dist, gap, cam, texture, points, colors, pixels, gaps):
    """Kept points, in pixel order, at each row's offset."""
    for r in prange(offsets.shape[0] - 1):
        j = offsets[r]
        for i in range(r * w, (r + 1) * w):
            if keep[i]:
                s = dist[i]
                for k in range(3):
                    points[j, k] = cam[k, i] * s
                    colors[j, k] = texture[i]
                pixels[j] = i
                gaps[j] = gap[i]
                j += 1


_scratch: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def triangulate_pixels(width: int, method: int, cam: np.ndarray, proj: np.ndarray,
                       proj_rays: np.ndarray, planes: np.ndarray, center: np.ndarray,
                       u: np.ndarray, v: np.ndarray, valid: np.ndarray, texture: np.ndarray,
                       max_gap_mm: float, subpixel: bool
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points (n, 3) float32, grey colours (n, 3) uint8, camera pixel indices and ray
    gaps, in pixel order.

    ``cam`` (3, H*W): unit camera ray per pixel; ``proj`` (Hp*Wp, 4): unit projector ray
    d2 and d2 . C per integer pixel; ``proj_rays`` (Hp, Wp, 3) for sub-pixel codes;
    ``planes`` (4, Wp): plane of each projector column; ``center`` C, the projector
    centre; ``u, v, valid, texture`` flat, per camera pixel."""
    gap2 = np.float32(max_gap_mm**2)
    size = valid.shape[0]
    with _LOCK:
        if size not in _scratch:  # per-pixel work planes, kept for the next view
            _scratch.clear()
            _scratch[size] = (np.empty(size, np.bool_), np.empty(size, np.float32),
                              np.empty(size, np.float32))
        keep, dist, gap = _scratch[size]
        counts = _meet(width, method, cam, proj, proj_rays, planes, center, u, v, valid, gap2,
                       subpixel, keep, dist, gap)
        offsets = np.zeros(len(counts) + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        n = int(offsets[-1])
        points = np.empty((n, 3), np.float32)
        colors = np.empty((n, 3), np.uint8)
        pixels = np.empty(n, np.int64)
        gaps = np.empty(n, np.float32)
        _compact(width, offsets, keep, dist, gap, cam, texture, points, colors, pixels, gaps)
    return points, colors, pixels, gaps


def thread_count() -> int:
    """Threads the kernels run on."""
    return int(numba.get_num_threads())
