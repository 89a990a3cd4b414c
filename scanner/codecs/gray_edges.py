"""Stripe-edge refinement of a Gray code map: sub-pixel projector coordinates from where
each pattern and its inverse cross.

Neighbouring projector columns c and c + 1 differ in exactly one Gray code bit, so their
boundary (projector u = c + 0.5) is an edge of exactly one pattern pair. Along a camera
row, between two pixels decoded as c and c + 1, that pair's difference pattern - inverse
(over white - black, so albedo cancels) changes sign; the zero crossing, interpolated
between the two pixels, is where the boundary lies in the camera image. Gamma and blur
leave the crossing in place: both frames of the pair see them alike. Each pixel between
two such edges then gets its u by linear interpolation between them; rows likewise,
along camera columns. Pixels with no edge on both sides keep their integer code.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

MAX_EDGE_GAP_PX = 6.0  # edges farther apart along the row are not one surface


@njit(cache=True, inline="always")
def _lowest_bit_index(x):
    n = 0
    while (x & 1) == 0:
        x >>= 1
        n += 1
    return n


@njit(cache=True, nogil=True, parallel=True)
def _refine_rows(code, diffs, contrast, nbits, out, refined):
    """``code`` (H, W) float32 integer codes along the rows' direction (NaN: none),
    ``diffs`` (nbits, H, W) int16 pattern - inverse, most significant bit first,
    ``contrast`` (H, W) white - black; ``out`` the refined codes, ``refined`` where set."""
    h, w = code.shape
    for y in prange(h):
        pos = np.empty(w, np.float64)
        val = np.empty(w, np.float64)
        n = 0
        for x in range(w - 1):
            a, b = code[y, x], code[y, x + 1]
            if not (a == a and b == b):  # NaN
                continue
            ca, cb = int(a), int(b)
            if abs(cb - ca) != 1:
                continue
            lo = min(ca, cb)
            boundary_gray = (lo ^ (lo >> 1)) ^ ((lo + 1) ^ ((lo + 1) >> 1))
            k = nbits - 1 - _lowest_bit_index(boundary_gray)
            # the crossing lies between these two pixels, or (when the boundary falls
            # near a pixel centre and noise moved the sign) one pixel to either side
            found = False
            for s in (0, -1, 1):
                x0 = x + s
                if x0 < 0 or x0 + 1 >= w:
                    continue
                ka, kb = contrast[y, x0], contrast[y, x0 + 1]
                if ka <= 0 or kb <= 0:
                    continue
                da = diffs[k, y, x0] / ka
                db = diffs[k, y, x0 + 1] / kb
                if da * db < 0.0 or (da == 0.0 and db != 0.0):
                    found = True
                    break
            if not found:
                continue  # no crossing near them (a noisy bit): no edge here
            p = x0 + da / (da - db)
            if n > 0 and p <= pos[n - 1]:
                continue  # out of order: not one clean edge
            pos[n] = p
            val[n] = lo + 0.5
            n += 1
        j = 0
        for x in range(w):
            out[y, x] = code[y, x]
            refined[y, x] = False
            if not (code[y, x] == code[y, x]):
                continue
            while j < n and pos[j] <= x:
                j += 1
            if j == 0 or j == n:
                continue
            p0, p1 = pos[j - 1], pos[j]
            v0, v1 = val[j - 1], val[j]
            if abs(v1 - v0) != 1.0 or p1 - p0 > MAX_EDGE_GAP_PX:
                continue
            u = v0 + (x - p0) * (v1 - v0) / (p1 - p0)
            if abs(u - code[y, x]) <= 1.0:
                out[y, x] = u
                refined[y, x] = True


def refine_axis(code: np.ndarray, diffs: np.ndarray, contrast: np.ndarray,
                along_rows: bool) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel codes of one axis: (refined codes float32, where refined). ``along_rows``
    for projector columns (their edges cross camera rows); False for projector rows,
    whose edges are found along camera columns."""
    c = contrast.astype(np.float32)
    if along_rows:
        code_, diffs_, c_ = code, diffs, c
    else:
        code_ = np.ascontiguousarray(code.T)
        diffs_ = np.ascontiguousarray(diffs.transpose(0, 2, 1))
        c_ = np.ascontiguousarray(c.T)
    out = np.empty_like(code_)
    refined = np.empty(code_.shape, bool)
    _refine_rows(np.ascontiguousarray(code_), diffs_, c_, diffs.shape[0], out, refined)
    if not along_rows:
        out, refined = np.ascontiguousarray(out.T), np.ascontiguousarray(refined.T)
    return out, refined
