"""Depth-dependent defocus of the sim's lenses: a thin-lens blur circle per sample, and a
small bank of Gaussian blurs blended per sample (vectorised; no per-pixel Python).

Thin lens, sensor (or panel) focused at depth z_f, entrance pupil of diameter A: a point
at depth z images to a disc of diameter A * v * |1/z - 1/z_f| on the sensor, v the
sensor's distance behind the lens; in pixels v is the pinhole focal length f_px, so the
disc is A * f_px * |1/z - 1/z_f| pixels across (exact for a thin lens, no small-angle
step). It is rendered as a Gaussian of the same second moment (a disc of radius R has
variance R^2 / 4 per axis: sigma = diameter / 4), added in variance to the device's
fixed ``blur_sigma_px``.

A bank holds a few blur levels (sigma ratio ``LEVEL_RATIO`` or ``LEVEL_STEP_PX`` apart,
whichever is larger) spanning the sigmas a view needs; each sample blends its two
neighbouring levels with weights chosen in variance, so the blend's second moment is
exactly the sample's sigma squared.

- Camera: the frame is blurred at every level and each pixel takes its blend (a gather:
  at a depth edge a pixel blurs with its own depth, not its neighbour's).
- Projector: the emission is blurred at every level and each camera sub-sample looks
  its blend up bilinearly at its projector (u, v), with the sigma of the depth of the
  surface it lies on, which is what a thin-lens projector's cone does (occlusion inside
  the cone aside).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from scanner.device_config import Defocus

LEVEL_RATIO = 1.25  # neighbouring levels' sigma ratio (blend of two: close to a Gaussian)
LEVEL_STEP_PX = 0.2  # and at least this far apart (small sigmas)
MAX_LEVELS = 48


def blur_circle_px(inverse_depth: np.ndarray, defocus: Defocus, f_px: float) -> np.ndarray:
    """Blur-circle diameter (pixels) at inverse depths 1/z (1/mm; 0: infinitely far)."""
    return defocus.aperture_mm * f_px * np.abs(inverse_depth - 1.0 / defocus.focus_mm)


def sigma_px(inverse_depth: np.ndarray, defocus: Defocus, f_px: float, base_sigma: float) -> np.ndarray:
    """Gaussian sigma (pixels) of the lens at inverse depths: the fixed blur and the
    defocus disc's second moment, added in variance."""
    c = blur_circle_px(inverse_depth, defocus, f_px)
    return np.sqrt(base_sigma**2 + (c / 4) ** 2)


@dataclass(frozen=True)
class BlurBank:
    """Blur levels and, per sample, the lower of its two levels and the upper's weight."""

    levels: np.ndarray  # (K,) float64 ascending sigmas (pixels)
    index: np.ndarray  # int16, shape of the samples: lower level
    weight: np.ndarray  # float32: weight of level index + 1 (0 when K == 1)


def levels_for(lo: float, hi: float) -> np.ndarray:
    """Ascending sigmas from ``lo`` to at least ``hi``, ``LEVEL_RATIO`` or
    ``LEVEL_STEP_PX`` apart (coarser when that would need more than ``MAX_LEVELS``)."""
    ratio, step = LEVEL_RATIO, LEVEL_STEP_PX
    while True:
        out = [lo]
        while out[-1] < hi and len(out) <= MAX_LEVELS:
            out.append(max(out[-1] * ratio, out[-1] + step))
        if out[-1] >= hi or len(out) <= 1:
            return np.array(out, np.float64)
        ratio, step = ratio**1.5, step * 1.5


def bank(sigma: np.ndarray, use: np.ndarray | None = None) -> BlurBank:
    """The bank of per-sample sigmas (those where ``use`` is False take the lowest level
    and do not widen the range)."""
    sigma = np.asarray(sigma, np.float64)
    chosen = sigma if use is None else sigma[use]
    if chosen.size == 0:
        chosen = np.zeros(1)
    levels = levels_for(float(chosen.min()), float(chosen.max()))
    if len(levels) == 1:
        return BlurBank(levels, np.zeros(sigma.shape, np.int16), np.zeros(sigma.shape, np.float32))
    s = np.clip(sigma, levels[0], levels[-1])
    k = np.clip(np.searchsorted(levels, s, side="right") - 1, 0, len(levels) - 2)
    lo2, hi2 = levels[k] ** 2, levels[k + 1] ** 2
    w = (s * s - lo2) / (hi2 - lo2)
    if use is not None:
        k = np.where(use, k, 0)
        w = np.where(use, w, 0.0)
    return BlurBank(levels, k.astype(np.int16), w.astype(np.float32))


def blurred(image: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """(K, H, W) float32: ``image`` blurred at each level (0: unblurred)."""
    out = np.empty((len(levels), *image.shape), np.float32)
    for i, s in enumerate(levels):
        if s > 0:
            cv2.GaussianBlur(image, (0, 0), float(s), dst=out[i], borderType=cv2.BORDER_REPLICATE)
        else:
            out[i] = image
    return out


@njit(cache=True, nogil=True)
def _blend(stack, index, weight, out):
    last = stack.shape[0] - 1
    for y in range(out.shape[0]):
        for x in range(out.shape[1]):
            k = index[y, x]
            w = weight[y, x]
            a = stack[k, y, x]
            b = stack[min(k + 1, last), y, x]
            out[y, x] = a + (b - a) * w


@njit(cache=True, nogil=True)
def _remap_blend(stack, map_u, map_v, index, weight, out):
    """Bilinear lookup of the two levels at (u, v), taps outside the image 0 (as
    cv2.remap with BORDER_CONSTANT 0), blended."""
    last = stack.shape[0] - 1
    hp, wp = stack.shape[1], stack.shape[2]
    for y in range(out.shape[0]):
        for x in range(out.shape[1]):
            u = map_u[y, x]
            v = map_v[y, x]
            if u < -1.0 or v < -1.0 or u > wp or v > hp:
                out[y, x] = 0.0
                continue
            x0 = np.int64(np.floor(u))
            y0 = np.int64(np.floor(v))
            ax = u - x0
            ay = v - y0
            k = index[y, x]
            w = weight[y, x]
            acc = np.float32(0.0)
            for j in range(2):
                for i in range(2):
                    xx = x0 + i
                    yy = y0 + j
                    if xx < 0 or yy < 0 or xx >= wp or yy >= hp:
                        continue
                    tap = (ax if i else 1 - ax) * (ay if j else 1 - ay)
                    a = stack[k, yy, xx]
                    b = stack[min(k + 1, last), yy, xx]
                    acc += tap * (a + (b - a) * w)
            out[y, x] = acc


def blur_per_pixel(image: np.ndarray, bank_: BlurBank) -> np.ndarray:
    """float32 ``image`` (H, W) with each pixel blurred at its own sigma."""
    img = np.ascontiguousarray(image, np.float32)
    out = np.empty(img.shape, np.float32)
    _blend(blurred(img, bank_.levels), bank_.index, bank_.weight, out)
    return out


def remap_per_sample(emission: np.ndarray, map_u: np.ndarray, map_v: np.ndarray,
                     bank_: BlurBank) -> np.ndarray:
    """float32 light at each sample's projector (u, v), the emission blurred at the
    sample's own sigma (the shape of ``map_u``)."""
    out = np.empty(map_u.shape, np.float32)
    _remap_blend(blurred(np.ascontiguousarray(emission, np.float32), bank_.levels), map_u, map_v,
                 bank_.index, bank_.weight, out)
    return out


def fill_from_nearest(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``values`` (H, W) where ``known``, elsewhere the value of the nearest known pixel
    (the background beside an object blurs as the object does)."""
    if known.all() or not known.any():
        return values
    _, labels = cv2.distanceTransformWithLabels((~known).astype(np.uint8), cv2.DIST_L2, 5,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    return np.where(known, values, values[known][labels - 1])
