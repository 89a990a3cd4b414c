"""Was a multi-frame stack captured from a still scene? The test of codecs that project
each pattern with its inverse, plus a fully lit and an unlit frame (Gray code).

Light adds: a camera pixel sees the sum of what each projector pixel sends it, scaled by
the scene, whatever blur, defocus, gloss or texture does on the way. A pattern and its
inverse light each projector pixel once between them, so for a still scene
``pattern + inverse = white + black`` at every pixel, for every pair, whatever the code
(up to noise and clipping). A scene that moves between the frames breaks that wherever
the image changes: a body's edge, shading, texture, or stripes that slide over it
between a pattern and its inverse. A pixel is *inconsistent* where some pair's sum
strays from white + black by more than ``max(TOLERANCE_DN, TOLERANCE_REL x (white -
black))``; the view *moved* where more than the codec's ``motion_limit`` of the pixels
tested (lit: white - black above the shadow threshold; white not clipped) are.

The tolerances were calibrated on the sim's still configurations (the default rig, HDR
single and fused exposures, defocus and stripe edges, the turntable's eight views) and on
the five real captures of ../shared/data: none has a single inconsistent pixel at these
tolerances, while the sphere of scenes/vdi2634-moving.yaml (100 mm/s) makes 6 % of the
lit pixels inconsistent (docs/codecs.md, "Moving scenes").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .motion_kernels import INCONSISTENT, pair_residuals

TOLERANCE_DN = 25.0  # grey levels a pair's sum may stray from white + black ...
TOLERANCE_REL = 0.4  # ... or this fraction of the pixel's white - black, whichever is more
SATURATED = 250  # a pixel whose white frame reaches this (8-bit) is clipped: not tested
ROW_STEP = 2  # every other image row is tested: half the memory traffic, same verdict


@dataclass(frozen=True)
class StillnessReport:
    """The still-scene test of one view: pixels tested and inconsistent, the limit on
    their ratio, and per pixel the kernel's state (UNTESTED, CONSISTENT, INCONSISTENT)."""

    tested: int
    inconsistent: int
    limit: float
    state: np.ndarray

    @property
    def fraction(self) -> float:
        return self.inconsistent / self.tested if self.tested else 0.0

    @property
    def moved(self) -> bool:
        return self.fraction > self.limit

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: the inconsistent pixels."""
        return self.state == INCONSISTENT

    def message(self, view: int, codec: str) -> str:
        """The one line that refuses the view."""
        return (f"view {view}: the scene moved during the {codec} stack ({100 * self.fraction:.1f} % "
                f"of lit pixels inconsistent with a still scene; limit {100 * self.limit:.2f} %): "
                "hold it still, or use a single-shot codec (salvi1998); the codec setting "
                "motion_limit: 1 turns the check off")


def pair_test(frames: np.ndarray, white: int, black: int, pairs: list[tuple[int, int]],
              shadow_threshold: float, limit: float, step: int = ROW_STEP) -> StillnessReport:
    """The still-scene test of an (N, H, W) uint8 stack whose frames ``white`` and
    ``black`` are fully lit and unlit and whose ``pairs`` are (pattern, inverse) indices."""
    state, tested, bad = pair_residuals(frames, white, black, np.asarray(pairs, np.int64),
                                        shadow_threshold, SATURATED, TOLERANCE_DN, TOLERANCE_REL,
                                        step)
    return StillnessReport(tested, bad, float(limit), state)
