"""The surface's colour from the one grid frame of the Salvi 1998 code (the paper's
"further work"): per channel, the light a full-white projection would add at a pixel
(``r``, on the scale of white minus black, as the BCSL codec's texture) and the unlit
level (``u``: ambient light and the projector's black).

A camera pixel under a slit reads u + r g, per channel, where g is the slit's light
relative to full white: its primaries at the codec's level through the projector's
response ((level / 255) ** gamma) as the camera's channels see them (the colour
mixing). ``u`` comes from the dark cells between the slits (pixels away from every slit
centre, averaged over about one grid cell). ``r`` comes from each identified vertical
slit's profile summed across the slit on its camera row: the sum is r g times the
slit's width in camera pixels (its projector width over the local du/dx), whatever the
blur, so blur and defocus do not bias it; the sums are averaged over ``ALONG_PX`` rows along
the slit, against noise. A vertical slit lights two of the three
primaries; every other pixel and channel (the third channel on a slit, pixels near a
crossing, where a horizontal slit adds its light, and the dark cells) is interpolated
from the nearest samples of that channel along its row (up to 3.5 slit pitches away),
then, where a row has none (along a horizontal slit), along its column.
The colour is therefore sampled at the slits' spacing: finer texture than the grid's
pitch is not recovered.
"""

from __future__ import annotations

import cv2
import numpy as np

from . import grid_kernels
from .grid_decode import Slits
from .grid_pattern import GridLayout, sequence, vertical_rgb

MIN_GAIN = 0.5  # a channel counts as lit by a slit from this fraction of its full response
ALONG_PX = 7  # slit samples averaged along the slit (rows), against the sensor's noise


def _odd(n: float) -> int:
    k = max(3, int(round(n)))
    return k if k % 2 else k + 1


def _box_mean(values: np.ndarray, weight: np.ndarray, kw: int, kh: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean of ``values`` ((H, W) or (H, W, C)) over kw x kh windows, as (H, W, C),
    and the weight there."""
    weighted = values * (weight[..., None] if values.ndim == 3 else weight)
    num = cv2.boxFilter(weighted, -1, (kw, kh), normalize=False, borderType=cv2.BORDER_CONSTANT)
    den = cv2.boxFilter(weight, -1, (kw, kh), normalize=False, borderType=cv2.BORDER_CONSTANT)
    if num.ndim == 2:
        num = num[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den[..., None], den


def surface_colour(frame: np.ndarray, vert: Slits, horz: Slits, column: np.ndarray,
                   dudx: np.ndarray, grid: GridLayout, level: int, gamma: float,
                   mixing: np.ndarray, line_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r, u, sampled): r and u as (H, W, 3) float32 images on the frame's 8-bit scale,
    and the (H, W) mask of the vertical-slit centre pixels whose own profile gave r.

    ``frame`` (H, W, 3) float32 on an 8-bit scale; ``column`` (H, W) each slit centre
    pixel's identified projector slit (-1: none); ``dudx`` (pieces + 1,) each vertical
    piece's du/dx (0: unknown); ``mixing`` (3, 3): row = camera channel, column =
    projector primary."""
    h, w, _ = frame.shape
    reach = int(line_px)
    near = cv2.dilate((vert.mask | horz.mask).astype(np.uint8),
                      np.ones((2 * reach + 3, 2 * reach + 3), np.uint8))
    ys, xs = np.nonzero(vert.mask & (column >= 0))
    slope = dudx[vert.labels[ys, xs]]
    ok = slope > 0
    ys, xs, slope = ys[ok], xs[ok], slope[ok]
    pitch_cam = grid.pitch_px[0] / float(np.median(slope)) if len(slope) else 8.0 * reach
    cell = _odd(1.5 * pitch_cam)

    dark = (near == 0).astype(np.float32)
    u, weight = _box_mean(frame, dark, cell, cell)
    fallback = np.median(frame[dark > 0], axis=0) if dark.any() else np.zeros(3, np.float32)
    u = np.where((weight > 0)[..., None], u, fallback).astype(np.float32)

    # each slit's profile summed across it on its row, less the unlit level
    lit = frame - u
    cum = np.zeros((h, w + 1, 3), np.float64)
    np.cumsum(lit, axis=1, out=cum[:, 1:])
    lo = np.clip(xs - reach, 0, w)
    hi = np.clip(xs + reach + 1, 0, w)
    total = cum[ys, hi] - cum[ys, lo]  # (n, 3)
    primaries = vertical_rgb(sequence()[column[ys, xs]]).astype(np.float64)  # (n, 3)
    mix = np.asarray(mixing, np.float64)
    full = (float(level) / 255.0) ** float(gamma)
    gain = primaries @ mix.T / np.maximum(mix.sum(axis=1), 1e-12) * full  # (n, channel)
    width_cam = grid.width_px / slope
    with np.errstate(invalid="ignore", divide="ignore"):
        r_own = total / (gain * width_cam[:, None])
    good = (gain >= MIN_GAIN * full) & (near_crossing(horz, reach)[ys, xs] == 0)[:, None]

    r = np.zeros((h, w, 3), np.float32)
    for c in range(3):  # each channel from its own samples: along the rows, then the columns
        values = np.zeros((h, w), np.float32)
        have = np.zeros((h, w), np.bool_)
        values[ys[good[:, c]], xs[good[:, c]]] = r_own[good[:, c], c]
        have[ys[good[:, c]], xs[good[:, c]]] = True
        along, _ = _box_mean(values, have.astype(np.float32), 3, ALONG_PX)  # less noise
        values = np.where(have, along[..., 0], 0.0).astype(np.float32)
        row_fill = np.empty((h, w), np.float32)
        row_got = np.empty((h, w), np.bool_)
        grid_kernels.fill_rows(values, have, 3.5 * pitch_cam, row_fill, row_got)
        col_fill = np.empty((w, h), np.float32)
        col_got = np.empty((w, h), np.bool_)
        grid_kernels.fill_rows(np.ascontiguousarray(row_fill.T), np.ascontiguousarray(row_got.T),
                               2.0 * pitch_cam, col_fill, col_got)
        r[..., c] = col_fill.T
    own = np.zeros((h, w), np.bool_)
    own[ys, xs] = good.any(axis=1)
    return np.maximum(r, 0.0), u, own


def near_crossing(horz: Slits, reach: int) -> np.ndarray:
    """(H, W) uint8: 1 within ``reach`` + 1 pixels of a horizontal slit's centre (its light
    adds to a vertical slit's profile there)."""
    return cv2.dilate(horz.mask.astype(np.uint8), np.ones((2 * reach + 3, 2 * reach + 3), np.uint8))
