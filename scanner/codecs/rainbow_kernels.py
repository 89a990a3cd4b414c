"""Compiled per-pixel pass of the rainbow decoder (scanner.codecs.rainbow).

Per pixel: each channel's (ramp - black) / (white - black) (``normalise``; the codec may
smooth these ratios before decoding), unmixed into the primaries'
linear levels (``colour_mix.unmixing``), the hue of that colour (HSV's, on linear levels:
0 red, 1 yellow, 2 green, 3 cyan, 4 blue, 5 magenta), and the projector column where the
pattern has that hue (the codec's monotone table of hue by column, interpolated). The
pattern's colours are fully saturated (one primary at full level, one off), so a pixel
whose brightest primary is far from 1 or darkest far from 0 did not see one projector
column's colour (a depth edge, a shadow's rim, light from elsewhere) and is dropped."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..kernels import PARALLEL_LOCK


@njit(cache=True, inline="always")
def hue(r, g, b):
    """HSV hue in sectors (0..6, red 0) of a colour, and its max and min."""
    mx = max(r, max(g, b))
    mn = min(r, min(g, b))
    ext = mx - mn
    if ext <= 0:
        return -1.0, mx, mn
    if mx == r:
        h = (g - b) / ext
        if h < 0:
            h += 6.0
    elif mx == g:
        h = 2.0 + (b - r) / ext
    else:
        h = 4.0 + (r - g) / ext
    return h, mx, mn


@njit(cache=True, inline="always")
def _column(h, lut, h0, step):
    """Linear interpolation of the column at hue h in the uniform table ``lut`` (hues h0,
    h0 + step, ...; clamped to its ends)."""
    t = (h - h0) / step
    n = lut.shape[0]
    if t <= 0:
        return lut[0]
    if t >= n - 1:
        return lut[n - 1]
    i = int(t)
    f = t - i
    return lut[i] + f * (lut[i + 1] - lut[i])


@njit(cache=True, nogil=True, parallel=True)
def _normalise(frames, scale, min_contrast, n, mask, contrast):
    n_rows, n_cols = frames.shape[1], frames.shape[2]
    for y in prange(n_rows):
        for x in range(n_cols):
            ok = True
            total = 0.0
            for c in range(3):
                k = frames[1, y, x, c] * scale
                d = frames[0, y, x, c] * scale - k
                total += d
                if d < min_contrast:
                    ok = False
                n[y, x, c] = np.float32((frames[2, y, x, c] * scale - k) / d) if d > 0 else 0.0
            contrast[y, x] = np.float32(total)
            mask[y, x] = 1.0 if ok else 0.0
            if not ok:
                n[y, x, 0] = n[y, x, 1] = n[y, x, 2] = 0.0


@njit(cache=True, nogil=True, parallel=True)
def _decode(n, mask, unmix, lut, h0, step, h_lo, h_hi, tolerance, wrap, u, valid, conf):
    n_rows, n_cols = n.shape[0], n.shape[1]
    for y in prange(n_rows):
        for x in range(n_cols):
            ok = mask[y, x] > 0.5
            if ok:
                n0, n1, n2 = n[y, x, 0], n[y, x, 1], n[y, x, 2]
                e0 = unmix[0, 0] * n0 + unmix[0, 1] * n1 + unmix[0, 2] * n2
                e1 = unmix[1, 0] * n0 + unmix[1, 1] * n1 + unmix[1, 2] * n2
                e2 = unmix[2, 0] * n0 + unmix[2, 1] * n1 + unmix[2, 2] * n2
                h, mx, mn = hue(e0, e1, e2)
                if h > wrap:
                    h -= 6.0  # the red end's side of red (the ramp stops short of the circle)
                off = abs(mx - 1.0) + abs(mn)
                ok = h >= h_lo and h <= h_hi and off <= tolerance
            if ok:
                u[y, x] = np.float32(_column(h, lut, h0, step))
                valid[y, x] = True
                conf[y, x] = np.float32(1.0 - off / tolerance)
            else:
                u[y, x] = np.float32(np.nan)
                valid[y, x] = False
                conf[y, x] = np.float32(0.0)


def normalise(frames: np.ndarray, scale: float, min_contrast: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per channel (ramp - black) / (white - black) of a (3, H, W, 3) white, black, ramp
    stack (levels times ``scale`` on an 8-bit scale), (H, W, 3) float32; (H, W) float32 1
    where every channel's white - black is at least ``min_contrast``, else 0 (the ratios
    0 there); and white - black summed over the channels, (H, W) float32."""
    h, w = frames.shape[1:3]
    n = np.empty((h, w, 3), np.float32)
    mask = np.empty((h, w), np.float32)
    contrast = np.empty((h, w), np.float32)
    with PARALLEL_LOCK:
        _normalise(frames, np.float64(scale), np.float64(min_contrast), n, mask, contrast)
    return n, mask, contrast


LUT_PER_STEP = 16  # the uniform hue table's samples per step of the pattern's own table


def uniform_table(table_h: np.ndarray, table_x: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The table of column by hue resampled on a uniform grid of hues (a lookup instead of
    a search per pixel): (columns, first hue, hue step)."""
    n = LUT_PER_STEP * len(table_h)
    grid = np.linspace(table_h[0], table_h[-1], n)
    return np.interp(grid, table_h, table_x), float(table_h[0]), float(grid[1] - grid[0])


def decode(n: np.ndarray, mask: np.ndarray, unmix: np.ndarray, table_h: np.ndarray,
           table_x: np.ndarray, tolerance: float, wrap: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, valid, confidence) from the normalised channels ``n`` where ``mask`` is set:
    u float32, NaN where invalid."""
    h, w = mask.shape
    u = np.empty((h, w), np.float32)
    valid = np.empty((h, w), np.bool_)
    conf = np.empty((h, w), np.float32)
    lut, h0, step = uniform_table(table_h, table_x)
    with PARALLEL_LOCK:
        _decode(n, mask, unmix, lut, np.float64(h0), np.float64(step),
                np.float64(table_h[0] - tolerance), np.float64(table_h[-1] + tolerance),
                np.float64(tolerance), np.float64(wrap), u, valid, conf)
    return u, valid, conf
