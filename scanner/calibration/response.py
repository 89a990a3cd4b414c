"""Projector response: how the light a projector emits grows with the grey level sent.

Uniform grey frames are shown and photographed. With ambient light A and black level b,
a pixel reads  k * (A + b + (1 - b) * (g / 255) ** gamma),  so
(I(g) - I(0)) / (I(255) - I(0)) = (g / 255) ** gamma  whatever A, b, k and albedo are:
each pixel gives the curve, and their median is robust to noise and saturation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..errors import CalibrationError

DEFAULT_LEVELS = (0, 32, 64, 96, 128, 160, 192, 224, 255)


@dataclass(frozen=True)
class ProjectorResponse:
    gamma: float
    levels: tuple[int, ...]
    measured: tuple[float, ...]  # normalised response at each level
    rms: float  # of the gamma curve's fit to the measured response

    def precompensate(self, pattern: np.ndarray) -> np.ndarray:
        """The uint8 values to send so that the emitted light is linear in ``pattern``."""
        return precompensation_lut(self.gamma)[pattern]


def precompensation_lut(gamma: float) -> np.ndarray:
    """The uint8 value to send for each pattern level 0..255 so that a projector with this
    gamma emits light linear in the level (the window projector applies it in its shader)."""
    lut = np.clip(np.rint(255.0 * (np.arange(256) / 255.0) ** (1.0 / gamma)), 0, 255)
    return lut.astype(np.uint8)


def grey_patterns(size_wh: tuple[int, int], levels=DEFAULT_LEVELS) -> np.ndarray:
    """(N, h, w) uint8 uniform frames at each grey level."""
    w, h = size_wh
    return np.broadcast_to(np.asarray(levels, np.uint8)[:, None, None], (len(levels), h, w)).copy()


def fit_response(frames: np.ndarray, levels=DEFAULT_LEVELS, min_contrast: float = 30.0) -> ProjectorResponse:
    """Gamma from camera frames (N, H, W) of the grey ``levels`` (first 0, last 255)."""
    levels = tuple(int(x) for x in levels)
    if levels[0] != 0 or levels[-1] != 255:
        raise CalibrationError("the grey levels must start at 0 and end at 255")
    f = frames.astype(np.float32)
    lo, hi = f[0], f[-1]
    use = ((hi - lo) > min_contrast) & (hi < 250)  # lit by the projector, not saturated
    if use.sum() < 1000:
        raise CalibrationError("the projector lights too few unsaturated pixels: aim it at a matte "
                               "light surface and lower the exposure if the image is saturated")
    norm = (f[:, use] - lo[use]) / (hi[use] - lo[use])
    measured = np.median(norm, axis=1)
    g = np.asarray(levels, np.float64) / 255.0
    inner = slice(1, -1)

    def resid(p):
        return g[inner] ** p[0] - measured[inner]

    sol = least_squares(resid, [2.0], bounds=([0.2], [5.0]))
    return ProjectorResponse(float(sol.x[0]), levels, tuple(float(m) for m in measured),
                             float(np.sqrt(np.mean(sol.fun**2))))
