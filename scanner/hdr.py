"""High dynamic range capture: the whole pattern sequence at several exposures, fused
before decoding by choosing for each pixel the longest exposure whose fully lit frame
is not saturated, and taking every pattern's value from that exposure.

Choosing one exposure per pixel (rather than averaging radiances) keeps each pixel's
frames mutually consistent, which is all that binary and phase codes compare, and the
fused stack has the camera's own format, so every decoder and ``scanner process`` read
it unchanged. Dark surfaces get the long exposures' contrast, bright and specular ones
the short exposures' unclipped levels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .types import CaptureStack


@dataclass(frozen=True)
class FusedStack:
    stack: CaptureStack  # one frame per pattern, the camera's format
    exposure_index: np.ndarray  # (H, W) uint8: which exposure each pixel came from
    exposures_us: tuple[float, ...]


def saturation_level(dtype: np.dtype, fraction: float) -> float:
    return fraction * (65535.0 if np.dtype(dtype) == np.uint16 else 255.0)


def fuse_exposures(stacks: list[CaptureStack], exposures_us: list[float], white_index: int,
                   saturation_fraction: float = 0.98) -> FusedStack:
    """Fuse stacks of one view taken at ``exposures_us`` (ascending): per pixel the longest
    exposure whose frame ``white_index`` stays below ``saturation_fraction`` of full scale
    in every channel (the shortest where all saturate)."""
    if len(stacks) != len(exposures_us) or len(stacks) < 2:
        raise ValueError("fuse_exposures: one stack per exposure, at least two")
    frames = [s.frames for s in stacks]
    limit = saturation_level(frames[0].dtype, saturation_fraction)
    chosen = np.zeros(frames[0].shape[1:3], np.uint8)
    for k, f in enumerate(frames[1:], start=1):  # later exposures are longer: they win
        white = f[white_index]
        ok = (white.max(axis=2) if white.ndim == 3 else white) < limit
        chosen[ok] = k
    fused = frames[0].copy()
    for k, f in enumerate(frames[1:], start=1):
        mask = chosen == k
        fused[:, mask] = f[:, mask]
    return FusedStack(CaptureStack(fused, stacks[0].pattern_names), chosen, tuple(exposures_us))
