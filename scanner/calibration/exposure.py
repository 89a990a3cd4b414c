"""Choose a camera exposure: the projector's white as bright as it can be without
saturating where it lights the scene, and its black still clearly darker."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import CalibrationError

TARGET_DN = 230.0  # the brightest lit pixels (99.9th percentile) should read about this
SATURATED_DN = 250
MAX_SATURATED = 0.001  # fraction of lit pixels allowed at or above SATURATED_DN
MIN_CONTRAST_DN = 30.0  # median white - black of lit pixels


@dataclass(frozen=True)
class ExposureResult:
    exposure_us: float
    bright_dn: float  # 99.9th percentile of white where lit
    saturated: float  # fraction of lit pixels saturated
    contrast_dn: float  # median white - black where lit
    tries: int


def choose_exposure(
    capture: Callable[[float], tuple[np.ndarray, np.ndarray]],
    start_us: float,
    max_tries: int = 10,
) -> ExposureResult:
    """``capture(exposure_us)`` returns (white, black) frames at that exposure; the
    exposure is scaled until the brightest lit pixels read about TARGET_DN."""
    exposure = start_us
    for tries in range(1, max_tries + 1):
        white, black = capture(exposure)
        contrast = white.astype(np.float32) - black
        lit = contrast > 10
        if lit.sum() < 1000:
            exposure *= 4  # nothing visibly lit yet: much longer
            continue
        bright = float(np.percentile(white[lit], 99.9))
        saturated = float(np.mean(white[lit] >= SATURATED_DN))
        median_contrast = float(np.median(contrast[lit]))
        if saturated > MAX_SATURATED:
            exposure /= 2
            continue
        if abs(bright - TARGET_DN) <= 12:
            if median_contrast < MIN_CONTRAST_DN:
                raise CalibrationError(
                    f"white and black differ by only {median_contrast:.0f} grey levels at the best "
                    "exposure: darken the room or use a lighter target")
            return ExposureResult(exposure, bright, saturated, median_contrast, tries)
        exposure *= TARGET_DN / max(bright, 1.0)
    raise CalibrationError(f"no good exposure found in {max_tries} tries (last {exposure:.0f} us): "
                           "check that the projector lights the target and the lens cap is off")
