"""Compiled per-pixel passes of the line-sweep decoder (scanner.codecs.linesweep).

Per camera pixel the decoder keeps the ``K`` brightest samples of its temporal profile
(the grey level under each swept line) with their line indices, sorted brightest first:
that is independent of the order frames arrive in and bounded in memory however many
lines are swept. ``finish`` then finds the peak, its sub-pixel position and whether it
is a single clear peak. numba compiles both (no interpreter in any pixel loop); one
thread each, without the GIL, as the sim's sensor passes: they are bound by memory.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

GAUSSIAN, CENTROID = 0, 1
NO_INDEX = -1


@njit(cache=True, nogil=True, parallel=True)
def _insert(image, scale, index, vals, idx):
    h, w, k = vals.shape
    for y in prange(h):
        for x in range(w):
            v = np.float32(image[y, x]) * scale
            if v <= vals[y, x, k - 1]:
                continue
            j = k - 1
            while j > 0 and vals[y, x, j - 1] < v:
                vals[y, x, j] = vals[y, x, j - 1]
                idx[y, x, j] = idx[y, x, j - 1]
                j -= 1
            vals[y, x, j] = v
            idx[y, x, j] = index


def new_state(shape: tuple[int, int], k: int) -> tuple[np.ndarray, np.ndarray]:
    """Empty top-``k`` planes for an (H, W) camera: values (-inf) and line indices."""
    vals = np.full((*shape, k), -np.inf, np.float32)
    idx = np.full((*shape, k), NO_INDEX, np.int32)
    return vals, idx


def insert(image: np.ndarray, scale: float, index: int, vals: np.ndarray, idx: np.ndarray) -> None:
    """Fold the (H, W) grey frame of line ``index`` (levels times ``scale``) into the
    top-K planes ``vals`` (H, W, K) float32 and ``idx`` (H, W, K) int32."""
    _insert(np.ascontiguousarray(image), np.float32(scale), np.int32(index), vals, idx)


@njit(cache=True, inline="always")
def _value_at(vals, idx, y, x, want, k):
    """The sample of line ``want`` among a pixel's top K; where it is not among them, the
    K-th brightest (it is no brighter than that: the profile is flat down there)."""
    for j in range(k):
        if idx[y, x, j] == want:
            return vals[y, x, j]
    return vals[y, x, k - 1]


@njit(cache=True, inline="always")
def _dist(a, b, period, circular):
    d = abs(a - b)
    if circular:
        d = min(d, period - d)
    return d


@njit(cache=True, nogil=True, parallel=True)
def _finish(vals, idx, black, white, period, circular, method, min_contrast, min_rel,
            second_ratio, pos, ok, conf):
    h, w, k = vals.shape
    tiny = np.float32(0.05)  # grey levels: a flank at or below black counts as this
    for y in prange(h):
        for x in range(w):
            pos[y, x] = np.nan
            ok[y, x] = False
            conf[y, x] = 0.0
            i0 = idx[y, x, 0]
            if i0 == NO_INDEX:
                continue
            b = black[y, x]
            span = max(white[y, x] - b, np.float32(1.0))
            peak = vals[y, x, 0] - b
            if peak < min_contrast or peak < min_rel * span:
                continue
            # a single clear peak: nothing bright more than two lines from the brightest
            clear = True
            for j in range(1, k):
                if idx[y, x, j] != NO_INDEX and _dist(idx[y, x, j], i0, period, circular) > 2 \
                        and vals[y, x, j] - b > second_ratio * peak:
                    clear = False
            if not clear:
                continue
            lo, hi = i0 - 1, i0 + 1
            if circular:
                lo, hi = lo % period, hi % period
            elif lo < 0 or hi >= period:
                continue  # the peak is on the outermost line: no flank to fit
            a_lo = _value_at(vals, idx, y, x, lo, k) - b
            a_hi = _value_at(vals, idx, y, x, hi, k) - b
            if method == GAUSSIAN:  # parabola through the logarithms: exact for a Gaussian
                l0 = np.log(peak)
                l_lo = np.log(max(a_lo, tiny))
                l_hi = np.log(max(a_hi, tiny))
                den = l_lo - 2 * l0 + l_hi
                d = np.float32(0.0) if den >= 0 else np.float32(0.5) * (l_lo - l_hi) / den
            else:  # centre of mass of the five samples around the peak (above black)
                s0 = peak
                s1 = np.float32(0.0)
                for off in (-2, -1, 1, 2):
                    j = i0 + off
                    if circular:
                        j = j % period
                    elif j < 0 or j >= period:
                        continue
                    a = _value_at(vals, idx, y, x, j, k) - b
                    if a <= 0:
                        continue
                    s0 += a
                    s1 += off * a
                d = s1 / s0
            d = min(max(d, np.float32(-0.5)), np.float32(0.5))
            pos[y, x] = np.float32(i0) + d
            ok[y, x] = True
            conf[y, x] = min(peak / span, np.float32(1.0))


def finish(vals: np.ndarray, idx: np.ndarray, black: np.ndarray, white: np.ndarray, period: int,
           circular: bool, method: int, min_contrast: float, min_rel: float, second_ratio: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel: sub-pixel line position of the profile's peak (line units, in
    [-0.5, period - 0.5) when ``circular``), whether it is valid (peak minus ``black`` at
    least ``min_contrast`` and ``min_rel`` of white - black; no sample more than two lines
    away above ``second_ratio`` of the peak; not on the outermost line of a sweep), and a
    confidence (peak over white - black)."""
    h, w = black.shape
    pos = np.empty((h, w), np.float32)
    ok = np.empty((h, w), bool)
    conf = np.empty((h, w), np.float32)
    _finish(vals, idx, np.ascontiguousarray(black, np.float32), np.ascontiguousarray(white, np.float32),
            np.int32(period), bool(circular), np.int32(method), np.float32(min_contrast),
            np.float32(min_rel), np.float32(second_ratio), pos, ok, conf)
    return pos, ok, conf
