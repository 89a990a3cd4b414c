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


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _write_pair(out_a, out_b, mid, c0, c1, c2, d0, d1, d2):
    """One bit's grey pattern and inverse along a row: mid +- (c0 d0 + c1 d1 + c2 d2)."""
    for x in range(mid.shape[0]):
        h = c0[x] * d0[x] + c1[x] * d1[x] + c2[x] * d2[x]
        out_a[x] = np.uint8(min(np.float32(255.0), max(np.float32(0.0), mid[x] + h)))
        out_b[x] = np.uint8(min(np.float32(255.0), max(np.float32(0.0), mid[x] - h)))


@njit(cache=True, nogil=True, parallel=True)
def _unmix(frames, white, black, scale, grey_white, grey_black, unmix, min_contrast, pos, neg,
           slot, out):
    n_rows, n_cols = white.shape[0], white.shape[1]
    n_pairs = pos.shape[0]
    for y in prange(n_rows):  # a row at a time, pair by pair: a few sequential streams
        # per pixel: half-contrast x unmixing / (white - black), so that each bit's grey
        # pair is mid +- coef[p] @ (positive - negative)
        coef = np.zeros((3, 3, n_cols), np.float32)
        mid = np.empty(n_cols, np.float32)
        d = np.empty((3, n_cols), np.float32)
        inv = np.zeros(3, np.float64)
        for x in range(n_cols):
            good = True
            for c in range(3):
                con = (np.float64(white[y, x, c]) - np.float64(black[y, x, c])) * scale
                if con < min_contrast:
                    good = False
                inv[c] = scale / con if con > 0 else 0.0
            gw, gb = np.float64(grey_white[y, x]), np.float64(grey_black[y, x])
            mid[x] = np.float32(0.5 * (gw + gb) + 0.5)  # + 0.5: the conversion rounds down
            if good:
                half = 0.5 * (gw - gb)
                for p in range(3):
                    for c in range(3):
                        coef[p, c, x] = np.float32(half * unmix[p, c] * inv[c])
        for i in range(n_pairs):
            pi, ni = pos[i], neg[i]
            for x in range(n_cols):
                for c in range(3):
                    d[c, x] = np.float32(np.int32(frames[pi, y, x, c]) - np.int32(frames[ni, y, x, c]))
            for p in range(3):
                k = slot[i, p]
                if k >= 0:
                    _write_pair(out[k, y], out[k + 1, y], mid, coef[p, 0], coef[p, 1], coef[p, 2],
                                d[0], d[1], d[2])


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
