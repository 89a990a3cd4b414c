"""Ambient light and reflectance factor per pixel and channel from every frame of a view,
and albedo from them.

Under a projected level p a camera pixel reads I = u + r p (the lecture's model of the
positive and negative slides), u the ambient light (with the projector's black level),
r the surface's transfer factor: albedo times the projector's irradiance there. p is
the light the projector sends for a pattern level g, (g / 255) ** gamma (its response;
the black level lands in u). Each frame whose pattern is uniform within ``margin_px``
projector pixels around the pixel's projector point (found by projecting the
triangulated point: no codec's decode map is needed) is one equation; the least squares
solution over all of them (white and black, every Gray code bit and its inverse wide
enough: 20 to 24 of the 44 frames at 1280 x 800) is u and r. Frames on a stripe edge,
where blur mixes the two levels, are the ones left out. Saturated samples too.

albedo = r / (reference_dn * E), E the irradiance relative to a surface facing the
projector at the reference distance (scanner.appearance.irradiance): a matte surface of
albedo 1 facing the projector at ``reference_distance_mm`` reads 1."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit, prange

from ..kernels import PARALLEL_LOCK
from ..types import CaptureStack, PatternSequence

MIN_SPREAD = 0.1  # the frames' levels must spread this much (std of p) for a fit


@dataclass(frozen=True)
class AmbientReflectance:
    """The fit at each of M pixels, per channel (C): ambient u and reflectance factor r
    (grey levels, 8-bit scale, r per unit of projector light), the frames used and the
    fit's RMS residual (grey levels); u and r NaN where the frames do not pin them."""

    ambient: np.ndarray  # (M, C) float32
    reflectance: np.ndarray  # (M, C) float32
    frames_used: np.ndarray  # (M,) int16
    residual: np.ndarray  # (M, C) float32


def response_lut(gamma: float) -> np.ndarray:
    """Projector light (0-1) per pattern level 0-255 for a response of exponent ``gamma``."""
    return ((np.arange(256) / 255.0) ** float(gamma)).astype(np.float64)


@dataclass(frozen=True)
class PatternLevels:
    """Per pattern and projector pixel: the level there (N, Hp*Wp) uint8, and whether the
    pattern is uniform (one grey level, every primary) over the (2 margin + 1)^2 square
    around it (N, Hp*Wp) bool; made once per codec and projector (``of``)."""

    levels: np.ndarray
    uniform: np.ndarray
    size_wh: tuple[int, int]

    def __len__(self) -> int:
        return int(self.levels.shape[0])

    @classmethod
    def of(cls, patterns: PatternSequence, margin_px: int) -> "PatternLevels":
        images = patterns.images
        k = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
        n = len(patterns)
        hp, wp = images.shape[1:3]
        levels = np.empty((n, hp * wp), np.uint8)
        uniform = np.empty((n, hp * wp), bool)
        for i in range(n):  # whole projector images, one per pattern
            img = images[i]
            lo = cv2.erode(img, k, borderType=cv2.BORDER_REPLICATE)
            hi = cv2.dilate(img, k, borderType=cv2.BORDER_REPLICATE)
            flat = lo == hi
            if img.ndim == 3:  # RGB: uniform and grey (the same level on all three primaries)
                flat = flat.all(axis=2) & (lo[:, :, 0] == lo[:, :, 1]) & (lo[:, :, 1] == lo[:, :, 2])
                img = img[:, :, 0]
            levels[i] = img.reshape(-1)
            uniform[i] = flat.reshape(-1)
        return cls(levels, uniform, patterns.size_wh)


def projector_index(uv: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
    """Flat index of the projector pixel nearest each (u, v) (M, 2); -1 off the image."""
    w, h = size_wh
    col = np.rint(uv[:, 0])
    row = np.rint(uv[:, 1])
    inside = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.full(len(uv), -1, np.int64)
    out[inside] = row[inside].astype(np.int64) * w + col[inside].astype(np.int64)
    return out


def frame_scale(stack: CaptureStack) -> float:
    """Factor from the stack's samples to grey levels of an 8-bit scale."""
    return 255.0 / float(np.iinfo(stack.frames.dtype).max)


BLOCK = 2048  # pixels a task takes through every frame (its sums stay in cache)


@njit(cache=True, parallel=True, error_model="numpy")
def _fit(frames, pixels, proj, levels, uniform, lut, scale, clip, min_spread, ambient,
         reflectance, residual, used):
    """Per pixel ``pixels[i]`` (flat camera index) and channel: least squares u, r of
    I = u + r p over the frames whose pattern is uniform at projector pixel ``proj[i]``
    (-1: none), samples at or above ``clip`` (grey levels) left out; NaN where the
    frames' levels spread too little. ``frames``: (N, H*W, C). Blocks of ``BLOCK``
    pixels in parallel, each through the frames one after another (raster-ordered
    pixels read each frame's rows in order)."""
    n, c_n = frames.shape[0], frames.shape[2]
    m = pixels.shape[0]
    for b in prange((m + BLOCK - 1) // BLOCK):
        lo = b * BLOCK
        hi = min(m, lo + BLOCK)
        sums = np.zeros((hi - lo, c_n, 6))
        count = np.zeros(hi - lo, np.int16)
        for k in range(n):
            for i in range(lo, hi):
                j = proj[i]
                if j < 0 or not uniform[k, j]:
                    continue
                count[i - lo] += 1
                p = lut[levels[k, j]]
                for c in range(c_n):
                    sample = np.float64(frames[k, pixels[i], c]) * scale
                    if sample >= clip:
                        continue
                    acc = sums[i - lo, c]
                    acc[0] += 1.0
                    acc[1] += p
                    acc[2] += p * p
                    acc[3] += sample
                    acc[4] += p * sample
                    acc[5] += sample * sample
        for i in range(lo, hi):
            used[i] = count[i - lo]
            for c in range(c_n):
                s0, s1, s2, t0, t1, q = sums[i - lo, c]
                det = s0 * s2 - s1 * s1
                if det > min_spread * min_spread * max(s0, 1.0) * max(s0, 1.0):
                    r = (s0 * t1 - s1 * t0) / det
                    u = (s2 * t0 - s1 * t1) / det
                    sse = q - 2 * u * t0 - 2 * r * t1 + u * u * s0 + 2 * u * r * s1 + r * r * s2
                    ambient[i, c] = u
                    reflectance[i, c] = r
                    residual[i, c] = np.sqrt(max(sse, 0.0) / max(s0 - 2.0, 1.0))
                else:
                    ambient[i, c] = reflectance[i, c] = residual[i, c] = np.nan


def fit_ambient_reflectance(stack: CaptureStack, patterns: PatternLevels, pixels: np.ndarray,
                            uv: np.ndarray, gamma: float,
                            saturation: float = 0.98) -> AmbientReflectance:
    """Least squares u, r of I = u + r p at camera ``pixels`` (M,) flat indices, whose
    projector points are ``uv`` (M, 2), over every frame of ``stack`` whose pattern is
    uniform there (``PatternLevels``); samples at or above ``saturation`` of full scale
    are left out. One compiled pass over the pixels (``_fit``)."""
    if len(patterns) != stack.frames.shape[0]:
        raise ValueError(f"{len(patterns)} patterns for {stack.frames.shape[0]} frames")
    pixels = np.ascontiguousarray(pixels, np.int64)
    m = len(pixels)
    frames = stack.frames
    n = frames.shape[0]
    channels = 1 if frames.ndim == 3 else 3
    levels, uniform = patterns.levels, patterns.uniform
    proj = projector_index(np.asarray(uv, np.float64), patterns.size_wh)
    u = np.empty((m, channels))
    r = np.empty((m, channels))
    res = np.empty((m, channels))
    used = np.empty(m, np.int16)
    with PARALLEL_LOCK:
        _fit(np.ascontiguousarray(frames).reshape(n, -1, channels), pixels, proj, levels, uniform,
             response_lut(gamma), frame_scale(stack), saturation * 255.0, MIN_SPREAD, u, r, res, used)
    return AmbientReflectance(u.astype(np.float32), r.astype(np.float32), used,
                              res.astype(np.float32))


def albedo_from_reflectance(reflectance: np.ndarray, irradiance: np.ndarray,
                            reference_dn: np.ndarray) -> np.ndarray:
    """Albedo (M, C) of reflectance factors (M, C) under relative ``irradiance`` (M,),
    ``reference_dn`` (C,) the reference's white minus black: NaN where the irradiance is
    not positive."""
    e = np.asarray(irradiance, np.float64)
    ref = np.asarray(reference_dn, np.float64).reshape(1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.asarray(reflectance, np.float64) / (e[:, None] * ref)
    return np.where((e > 0)[:, None], out, np.nan).astype(np.float32)
