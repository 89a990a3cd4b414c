"""Compiled unmixing pass of the colour Gray code (scanner.codecs.colorgray): colour
pattern pairs, three Gray code bits each (one per primary), to the grey pattern pairs of
plain Gray code, one per bit, which ``GrayCodeDecoder`` then decodes.

Per pixel and pair: each channel's (positive - negative) / (white - black) is
(D^-1 M s)_c with s_p = +-1 the bit of primary p (``colour_mix``), so s = unmixing @ d
whatever the surface's colour and the projector's crosstalk. Bit p's grey pair is
written as mid +- half s_p with mid and half the grey white and black's mean and half
difference: its pattern - inverse is (white - black) s_p, as a grey Gray code pair's
would be, so plain Gray code's thresholds, robust rule and stripe-edge refinement apply
unchanged. Where a channel's white - black is under ``min_contrast`` the pixel's bits are
unknown (s = 0: pattern equals inverse, every bit unreliable)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..kernels import PARALLEL_LOCK


@njit(cache=True, nogil=True, parallel=True)
def _unmix(frames, white, black, scale, grey_white, grey_black, unmix, min_contrast, pos, neg,
           slot, out):
    n_rows, n_cols = white.shape[0], white.shape[1]
    n_pairs = pos.shape[0]
    for y in prange(n_rows):
        inv_d = np.empty(3, np.float64)
        d = np.empty(3, np.float64)
        for x in range(n_cols):
            ok = True
            for c in range(3):
                con = (np.float64(white[y, x, c]) - np.float64(black[y, x, c])) * scale
                if con < min_contrast:
                    ok = False
                inv_d[c] = 1.0 / con if con > 0 else 0.0
            mid = 0.5 * (np.float64(grey_white[y, x]) + np.float64(grey_black[y, x]))
            half = 0.5 * (np.float64(grey_white[y, x]) - np.float64(grey_black[y, x]))
            for i in range(n_pairs):
                for c in range(3):
                    d[c] = (np.float64(frames[pos[i], y, x, c]) - np.float64(frames[neg[i], y, x, c])) \
                        * scale * inv_d[c]
                for p in range(3):
                    k = slot[i, p]
                    if k < 0:
                        continue
                    s = 0.0
                    if ok:
                        s = unmix[p, 0] * d[0] + unmix[p, 1] * d[1] + unmix[p, 2] * d[2]
                    a = mid + half * s
                    b = mid - half * s
                    out[k, y, x] = np.uint8(min(255.0, max(0.0, a + 0.5)))
                    out[k + 1, y, x] = np.uint8(min(255.0, max(0.0, b + 0.5)))


def unmix_pairs(frames: np.ndarray, white: np.ndarray, black: np.ndarray, scale: float,
                grey_white: np.ndarray, grey_black: np.ndarray, unmix: np.ndarray,
                min_contrast: float, pos: np.ndarray, neg: np.ndarray, slot: np.ndarray,
                out: np.ndarray) -> None:
    """Write into ``out`` (M, H, W) uint8 the grey pattern and inverse of each bit of the
    colour pairs ``frames[pos[i]]``, ``frames[neg[i]]`` ((N, H, W, 3), levels times
    ``scale`` on an 8-bit scale): bit of primary p at ``out[slot[i, p]]`` and the next
    frame (-1: the channel carries no bit)."""
    with PARALLEL_LOCK:
        _unmix(frames, white, black, np.float64(scale), grey_white, grey_black, unmix,
               np.float64(min_contrast), pos, neg, slot, out)
