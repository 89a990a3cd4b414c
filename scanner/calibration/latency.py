"""Display-to-capture latency: how long after the projector's buffer swap a camera
exposure first sees the new pattern. Black and white are flashed and the delay of the
grab is searched (doubling, then bisection) until the frame just turns white."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import TimeoutConfig
from ..errors import CalibrationError
from ..frames import to_grey8
from ..types import PatternSequence
from .response import grey_patterns

MARGIN_S = 0.01  # added to the slowest measurement: the safe wait


@dataclass(frozen=True)
class LatencyResult:
    latency_s: float  # slowest measured
    safe_wait_s: float  # what the capture loop should wait
    samples_s: tuple[float, ...]


def measure_latency(rig, timeouts: TimeoutConfig, trials: int = 2, max_s: float = 1.0,
                    resolution_s: float = 0.004) -> LatencyResult:
    """Latency of the open rig's projector and camera (the projector is loaded here)."""
    proj, cam = rig.projector, rig.camera
    proj.load(PatternSequence(grey_patterns(proj.size_wh, (0, 255)), ("black", "white")))

    def frame(index: int, delay: float) -> np.ndarray:
        t = proj.show(index, timeouts.show_s)
        return to_grey8(cam.grab(t + delay, timeouts.frame_s + delay).image).astype(np.float32)

    black, white = frame(0, max_s), frame(1, max_s)
    lit = (white - black) > 30
    if lit.sum() < 1000:
        raise CalibrationError("latency: the projector's white lights too little of the image: aim "
                               "it at a light surface in the camera's view")
    mid = float((white[lit].mean() + black[lit].mean()) / 2)

    def is_white(delay: float, settle: float) -> bool:
        frame(0, settle)  # black, settled
        return float(frame(1, delay)[lit].mean()) > mid

    samples = []
    for _ in range(trials):
        hi = 2 * resolution_s
        while not is_white(hi, 2 * hi + 0.05):
            hi *= 2
            if hi > max_s:
                raise CalibrationError(f"latency: the camera never saw the white frame within {max_s} s")
        lo = hi / 2 if hi > 2 * resolution_s else 0.0
        while hi - lo > resolution_s:
            d = (lo + hi) / 2
            if is_white(d, 2 * hi + 0.05):
                hi = d
            else:
                lo = d
        samples.append(hi)
    worst = max(samples)
    return LatencyResult(worst, worst + MARGIN_S, tuple(samples))


def exposure_warning(exposure_s: float | None, frame_period_s: float | None) -> str | None:
    """A warning when a short exposure is no whole number of projector refreshes (DLP and
    PWM-dimmed projectors then light frames unevenly)."""
    if not exposure_s or not frame_period_s or exposure_s >= 10 * frame_period_s:
        return None
    ratio = exposure_s / frame_period_s
    if abs(ratio - round(ratio)) <= 0.1 and round(ratio) >= 1:
        return None
    good = ", ".join(f"{1e3 * k * frame_period_s:.1f}" for k in (1, 2, 3))
    return (f"exposure {1e3 * exposure_s:.1f} ms is not a whole number of the projector's "
            f"{1e3 * frame_period_s:.1f} ms refresh; DLP projectors flicker in such frames: use {good} ms")
