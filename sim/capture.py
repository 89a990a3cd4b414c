"""One view captured through a sim rig's devices as a scan captures it (sync flashes
included), with what only the sim knows: each frame's sim time, the world and the true
calibration. Shared by the tests and the benches that measure a codec against the truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanner.calibration.model import Calibration
from scanner.codecs.base import Codec
from scanner.config import RigConfig
from scanner.controller import capture_frames
from scanner.rig import build_rig
from scanner.sync import capture_sequence
from scanner.types import CaptureStack

from .world import SimWorld


@dataclass
class SimView:
    """A captured view: its frames, each frame's sim time (its exposure's start, s), the
    sim world after the capture and the rig's (true) calibration."""

    stack: CaptureStack
    times: np.ndarray
    world: SimWorld
    calibration: Calibration


def capture_view(config: RigConfig, codec: Codec) -> SimView:
    """``codec``'s patterns through the sim devices of ``config``, once."""
    with build_rig(config) as rig:
        seq = codec.generate(rig.projector.size_wh)
        rig.projector.load(capture_sequence(seq))
        world = rig.backend(SimWorld)
        times: list[float] = []
        stack = capture_frames(rig, seq, config.scan.timeouts,
                               on_frame=lambda i, name, image: times.append(world.time))
        calibration = rig.calibration()
    return SimView(stack, np.array(times), world, calibration)
