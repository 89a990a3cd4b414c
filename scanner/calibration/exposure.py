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
    gain: float  # 1: the camera's lowest; raised only where the longest exposure is too dark
    bright_dn: float  # 99.9th percentile of white where lit
    saturated: float  # fraction of lit pixels saturated
    contrast_dn: float  # median white - black where lit
    tries: int


def choose_exposure(
    capture: Callable[[float], tuple[np.ndarray, np.ndarray]],
    start_us: float,
    max_tries: int = 12,
    max_exposure_us: float | None = None,
    set_gain: Callable[[float], float] | None = None,
    max_gain: float = 1.0,
    start_gain: float = 1.0,
) -> ExposureResult:
    """``capture(exposure_us)`` returns (white, black) frames at that exposure; the
    exposure is scaled until the brightest lit pixels read about TARGET_DN.

    Gain amplifies noise with the signal, so it stays at 1 unless the light needs more
    than ``max_exposure_us``: then the exposure stays at that and ``set_gain`` (gain as a
    linear factor, up to ``max_gain``) makes up the rest; too bright, gain comes down
    before the exposure does."""
    exposure, gain = start_us, start_gain if set_gain is not None else 1.0
    if set_gain is not None:
        gain = set_gain(gain)

    def scaled(factor: float) -> None:
        """Scale the image brightness by ``factor``: exposure first, gain beyond it."""
        nonlocal exposure, gain
        want = exposure * gain * factor
        if factor < 1 and gain > 1:
            gain = max(1.0, want / exposure)
        exposure = want / gain
        if max_exposure_us is not None and exposure > max_exposure_us:
            exposure = max_exposure_us
            if set_gain is not None:
                gain = min(max_gain, want / exposure)
        if set_gain is not None:
            gain = set_gain(gain)

    for tries in range(1, max_tries + 1):
        white, black = capture(exposure)
        contrast = white.astype(np.float32) - black
        lit = contrast > 10
        at_limit = (max_exposure_us is not None and exposure >= max_exposure_us
                    and (set_gain is None or gain >= max_gain))
        if lit.sum() < 1000:
            if at_limit:
                break
            scaled(4.0)  # nothing visibly lit yet: much brighter
            continue
        bright = float(np.percentile(white[lit], 99.9))
        saturated = float(np.mean(white[lit] >= SATURATED_DN))
        median_contrast = float(np.median(contrast[lit]))
        if saturated > MAX_SATURATED:
            scaled(0.5)
            continue
        if abs(bright - TARGET_DN) <= 12 or (bright < TARGET_DN and at_limit):
            if median_contrast < MIN_CONTRAST_DN:
                raise CalibrationError(
                    f"white and black differ by only {median_contrast:.0f} grey levels at the best "
                    f"exposure ({exposure:.0f} us, gain {gain:.2f}): darken the room, use a lighter "
                    "target or bring the projector closer")
            return ExposureResult(exposure, gain, bright, saturated, median_contrast, tries)
        scaled(TARGET_DN / max(bright, 1.0))
    raise CalibrationError(f"no good exposure found in {max_tries} tries (last {exposure:.0f} us, "
                           f"gain {gain:.2f}): check that the projector lights the target and the "
                           "lens cap is off")
