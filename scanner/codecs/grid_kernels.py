"""Compiled per-pixel passes of the single-shot grid decoder (``salvi1998``).

- ``ridges``: the centre lines of slits that cross each image row (vertical slits; the
  caller passes the transposed frame for horizontal ones): local maxima of the line
  response I(x) - (I(x - d) + I(x + d)) / 2, which a slit running across the row has and a
  slit running along it (flat in x) has not, also where the two cross. For each centre:
  its sub-pixel position (an iterated centroid over a window centred on it), its colour
  (the frame there minus the same two flanks per channel: ambient light and the crossing
  slit cancel) and its response.
- ``cross_centroids``: the paper's cross-point: pixels near where a vertical and a
  horizontal slit meet that are brighter than a threshold of about both slits' light
  together, and their centroid (weighted by the excess) as the sub-pixel position.
- ``column_codes``: per vertical-slit centre pixel with a known column, the projector
  column at the nearest camera pixel, through the local slope du/dx from the
  neighbouring slits on the same row.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True)
def ridges(intensity: np.ndarray, smooth: np.ndarray, frame: np.ndarray, d: int, half: int,
           threshold: float, threshold_rel: float, flank_ratio: float, is_ridge: np.ndarray, centre: np.ndarray,
           colour: np.ndarray, strength: np.ndarray) -> None:
    """Slit centres across each row of ``intensity`` (H, W) float32 (detected on
    ``smooth``, its slightly blurred copy, located on ``intensity`` itself). A centre is
    a local maximum of the line response that exceeds ``threshold`` and
    ``threshold_rel`` of the pixel's own level, and whose darker flank is at least
    ``flank_ratio`` of the other (a flank that sees nothing: the slit is cut by a
    surface's edge, and its centroid would be biased). Writes ``is_ridge`` (H, W) bool,
    ``centre`` (H, W) float32 sub-pixel column, ``colour`` (H, W, 3) float32 and
    ``strength`` (H, W) float32 (the line response) at each centre."""
    h, w = intensity.shape
    for y in prange(h):
        resp = np.zeros(w, np.float32)
        for x in range(d, w - d):
            resp[x] = smooth[y, x] - 0.5 * (smooth[y, x - d] + smooth[y, x + d])
        for x in range(w):
            is_ridge[y, x] = False
        for x in range(d + 1, w - d - 1):
            r = resp[x]
            if r <= threshold or r <= threshold_rel * smooth[y, x]:
                continue
            if r < resp[x - 1] or r <= resp[x + 1]:
                continue
            fl, fr = smooth[y, x - d], smooth[y, x + d]
            if min(fl, fr) < flank_ratio * max(fl, fr):
                continue  # one flank (nearly) black: the slit runs off a surface's edge
            # sub-pixel centre: centroid above the flanks' level over a window centred on
            # the estimate (edge pixels weighted by their overlap), three times
            base = 0.5 * (intensity[y, x - d] + intensity[y, x + d])
            c = np.float64(x)
            for _ in range(3):
                lo = int(np.floor(c - half - 0.5))
                s0 = 0.0
                s1 = 0.0
                for k in range(lo, lo + 2 * half + 3):
                    if k < 0 or k >= w:
                        continue
                    # overlap of pixel k (k - 0.5 .. k + 0.5) with c - half - 0.5 .. c + half + 0.5
                    a = max(k - 0.5, c - half - 0.5)
                    b = min(k + 0.5, c + half + 0.5)
                    if b <= a:
                        continue
                    val = intensity[y, k] - base
                    if val <= 0.0:
                        continue
                    wgt = (b - a) * val
                    s0 += wgt
                    s1 += wgt * k
                if s0 <= 0.0:
                    break
                c = s1 / s0
            if abs(c - x) > 1.5:
                continue
            is_ridge[y, x] = True
            centre[y, x] = np.float32(c)
            strength[y, x] = r
            for ch in range(3):
                colour[y, x, ch] = frame[y, x, ch] - 0.5 * (frame[y, x - d, ch] + frame[y, x + d, ch])


@njit(cache=True)
def _slit_level(labels: np.ndarray, strength: np.ndarray, label: int, x0: int, y0: int,
                along_y: bool, near: int, far: int, across: int) -> float:
    """Mean line response of slit ``label`` between ``near`` and ``far`` pixels from
    (x0, y0) along the slit (up and down for a vertical one, ``along_y``)."""
    h, w = labels.shape
    s = 0.0
    n = 0
    for t in range(near, far + 1):
        for sign in (-1, 1):
            for a in range(-across, across + 1):
                if along_y:
                    y, x = y0 + sign * t, x0 + a
                else:
                    y, x = y0 + a, x0 + sign * t
                if 0 <= y < h and 0 <= x < w and labels[y, x] == label:
                    s += strength[y, x]
                    n += 1
    return s / n if n else 0.0


@njit(cache=True)
def cross_centroids(intensity: np.ndarray, seeds: np.ndarray, pairs: np.ndarray,
                    vert_labels: np.ndarray, vert_strength: np.ndarray, horz_labels: np.ndarray,
                    horz_strength: np.ndarray, radius: int, out: np.ndarray) -> None:
    """Sub-pixel cross-points (n, 2) x, y into ``out`` from ``seeds`` (n, 2) (where the
    centre lines of the vertical slit ``pairs[i, 0]`` and the horizontal slit
    ``pairs[i, 1]`` meet, to a pixel). Each slit's own level is its line response a
    little away from the crossing; the window of ``radius`` around the seed has the dark
    background at its corners. A pixel belongs to the cross-point where it exceeds that
    background by more than the brighter slit plus half the other (where both slits add
    up: the paper's dynamic threshold of about their sum); the cross-point is those
    pixels' centroid weighted by the excess. NaN where no pixel is."""
    h, w = intensity.shape
    for i in range(seeds.shape[0]):
        x0 = int(np.rint(seeds[i, 0]))
        y0 = int(np.rint(seeds[i, 1]))
        out[i, 0] = np.nan
        out[i, 1] = np.nan
        if x0 - radius < 0 or y0 - radius < 0 or x0 + radius >= w or y0 + radius >= h:
            continue
        a = _slit_level(vert_labels, vert_strength, pairs[i, 0], x0, y0, True, radius, 2 * radius, 2)
        b = _slit_level(horz_labels, horz_strength, pairs[i, 1], x0, y0, False, radius, 2 * radius, 2)
        if a <= 0.0 or b <= 0.0:
            continue
        bg = min(min(intensity[y0 - radius, x0 - radius], intensity[y0 - radius, x0 + radius]),
                 min(intensity[y0 + radius, x0 - radius], intensity[y0 + radius, x0 + radius]))
        thr = bg + max(a, b) + 0.5 * min(a, b)
        s0 = 0.0
        sx = 0.0
        sy = 0.0
        for y in range(y0 - radius + 1, y0 + radius):
            for x in range(x0 - radius + 1, x0 + radius):
                val = intensity[y, x] - thr
                if val > 0.0:
                    s0 += val
                    sx += val * x
                    sy += val * y
        if s0 > 0.0:
            out[i, 0] = sx / s0
            out[i, 1] = sy / s0


@njit(cache=True, parallel=True)
def column_codes(is_ridge: np.ndarray, centre: np.ndarray, column: np.ndarray,
                 col_u: np.ndarray, fallback_dudx: np.ndarray, comp: np.ndarray,
                 max_gap_px: float, u: np.ndarray, pix_x: np.ndarray) -> None:
    """For each vertical-slit centre pixel (y, x) whose slit has a known projector column
    (``column`` (H, W) int, -1 where none; its centre line at ``col_u[column]``): the
    camera pixel nearest its sub-pixel centre, ``pix_x`` (H, W) int (-1: none), and that
    pixel's projector column ``u`` = col_u + (pixel - centre) du/dx, with du/dx from the
    centres of the slits beside it on the row (columns c - 1 and c + 1, at most
    ``max_gap_px`` away), else its slit's ``fallback_dudx[comp]``."""
    h, w = is_ridge.shape
    for y in prange(h):
        for x in range(w):
            pix_x[y, x] = -1
            u[y, x] = np.nan
        xs = np.empty(w, np.int64)
        n = 0
        for x in range(w):
            if is_ridge[y, x] and column[y, x] >= 0:
                xs[n] = x
                n += 1
        for k in range(n):
            x = xs[k]
            c = column[y, x]
            xc = np.float64(centre[y, x])
            num = 0.0
            den = 0.0
            if k > 0:
                xp = xs[k - 1]
                if column[y, xp] == c - 1 and xc - centre[y, xp] < max_gap_px:
                    num += col_u[c] - col_u[c - 1]
                    den += xc - centre[y, xp]
            if k + 1 < n:
                xn = xs[k + 1]
                if column[y, xn] == c + 1 and centre[y, xn] - xc < max_gap_px:
                    num += col_u[c + 1] - col_u[c]
                    den += centre[y, xn] - xc
            slope = num / den if den > 0.5 else fallback_dudx[comp[y, x]]
            xr = int(np.floor(xc + 0.5))
            if xr < 0 or xr >= w:
                continue
            pix_x[y, x] = xr
            u[y, x] = np.float32(col_u[c] + (xr - xc) * slope)


@njit(cache=True, parallel=True)
def fill_rows(values: np.ndarray, have: np.ndarray, max_gap: float, out: np.ndarray,
              got: np.ndarray) -> None:
    """Each pixel of ``values`` (H, W) float32 where ``have`` (H, W) bool is False gets,
    from the nearest pixels on its row that have a value (at most ``max_gap`` pixels
    away), their linear interpolation (or the one there is, where only one side has
    one); ``got`` says which have a value after, ``out`` holds it (0 where none)."""
    h, w = values.shape
    for y in prange(h):
        left = np.empty(w, np.int64)
        last = -1
        for x in range(w):
            if have[y, x]:
                last = x
            left[x] = last
        nxt = -1
        for x in range(w - 1, -1, -1):
            if have[y, x]:
                nxt = x
                out[y, x] = values[y, x]
                got[y, x] = True
                continue
            a, b = left[x], nxt
            use_a = a >= 0 and x - a <= max_gap
            use_b = b >= 0 and b - x <= max_gap
            got[y, x] = use_a or use_b
            if use_a and use_b:
                f = (x - a) / (b - a)
                out[y, x] = values[y, a] * (1.0 - f) + values[y, b] * f
            elif use_a:
                out[y, x] = values[y, a]
            elif use_b:
                out[y, x] = values[y, b]
            else:
                out[y, x] = 0.0
