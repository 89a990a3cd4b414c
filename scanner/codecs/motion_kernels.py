"""Compiled kernel of the still-scene test (scanner.codecs.motion): for every pixel, how far
each pattern/inverse pair's sum strays from white + black.

One pass over the frames the test reads (white, black and every pair), parallel over
bands of image rows; per pixel only integer adds and a running maximum, so it costs
about one read of the stack (bench/decode.py measures it beside the decode).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..kernels import PARALLEL_LOCK

UNTESTED, CONSISTENT, INCONSISTENT = 0, 1, 2  # the state plane's values
BAND = 16  # image rows a task takes


@njit(cache=True, nogil=True, parallel=True)
def _pair_residuals(frames, white, black, pat, inv, shadow_min, saturated, tol_min, tol_rel,
                    step, state, counts):
    n_img, h, w = frames.shape
    n_bands = (h + BAND - 1) // BAND
    for band in prange(n_bands):
        worst = np.empty(w, np.int16)
        ref = np.empty(w, np.int16)
        tested = 0
        bad = 0
        for y in range(band * BAND, min(h, (band + 1) * BAND)):
            if y % step:
                state[y, :] = UNTESTED
                continue
            wr = frames[white, y]
            br = frames[black, y]
            for x in range(w):
                ref[x] = np.int16(wr[x]) + np.int16(br[x])
                worst[x] = 0
            for k in range(pat.shape[0]):
                a = frames[pat[k], y]
                b = frames[inv[k], y]
                for x in range(w):  # integer adds and a maximum: vectorised by the compiler
                    worst[x] = max(worst[x], abs(np.int16(a[x]) + np.int16(b[x]) - ref[x]))
            for x in range(w):
                c = np.int32(wr[x]) - np.int32(br[x])
                if c <= shadow_min or wr[x] >= saturated:
                    state[y, x] = UNTESTED
                    continue
                tol = tol_rel * c
                if tol < tol_min:
                    tol = tol_min
                tested += 1
                if worst[x] > tol:
                    state[y, x] = INCONSISTENT
                    bad += 1
                else:
                    state[y, x] = CONSISTENT
        counts[band, 0] = tested
        counts[band, 1] = bad


def pair_residuals(frames: np.ndarray, white: int, black: int, pairs: np.ndarray,
                   shadow_min: float, saturated: int, tol_min: float, tol_rel: float,
                   step: int = 1) -> tuple[np.ndarray, int, int]:
    """Per pixel of an (N, H, W) uint8 stack: UNTESTED (contrast white - black at most
    ``shadow_min``, white at or above ``saturated``, or a row skipped by ``step``),
    INCONSISTENT where some pair (``pairs``: (k, 2) frame indices, pattern and inverse)
    has |pattern + inverse - white - black| above max(``tol_min``, ``tol_rel`` x
    contrast), else CONSISTENT; and the counts of tested and inconsistent pixels."""
    frames = np.ascontiguousarray(frames)
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    n_img, h, w = frames.shape
    if frames.dtype != np.uint8 or max(white, black, int(pairs.max(initial=0))) >= n_img or step < 1:
        raise ValueError(f"pair_residuals: a {frames.shape} {frames.dtype} stack and frames "
                         f"{white}, {black}, {pairs.tolist()} do not fit")
    state = np.empty((h, w), np.uint8)
    counts = np.zeros(((h + BAND - 1) // BAND, 2), np.int64)
    with PARALLEL_LOCK:
        _pair_residuals(frames, int(white), int(black), np.ascontiguousarray(pairs[:, 0]),
                        np.ascontiguousarray(pairs[:, 1]), np.int32(math.floor(shadow_min)), np.uint8(saturated),
                        float(tol_min), float(tol_rel), int(step), state, counts)
    tested, bad = counts.sum(axis=0)
    return state, int(tested), int(bad)
