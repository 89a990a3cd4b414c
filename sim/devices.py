"""Sim camera, projector and turntable: the Protocols implemented over one SimWorld.

The devices of one rig share a world (the factory passes them one ``shared`` dict), so
what the sim projector shows is what the sim camera photographs.
"""

from __future__ import annotations

import time

import numpy as np

from scanner.config import RigConfig
from scanner.device_config import SimCameraConfig, SimProjectorConfig, SimTurntableConfig
from scanner.errors import DeviceError, DeviceTimeoutError
from scanner.frames import FrameFormat
from scanner.types import Frame, PatternSequence

from .world import SimWorld


def shared_world(rig: RigConfig, shared: dict) -> SimWorld:
    """The one SimWorld of a rig, built on first use."""
    world = shared.get("sim_world")
    if world is None:
        world = shared["sim_world"] = SimWorld(rig)
    return world


class _SimDevice:
    role = "device"

    def __init__(self) -> None:
        self.is_open = False

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def _require_open(self) -> None:
        if not self.is_open:
            raise DeviceError(f"sim {self.role} is not open")

    def describe(self) -> str:
        return f"sim {self.role}"


class SimProjector(_SimDevice):
    role = "projector"

    def __init__(self, config: SimProjectorConfig, rig: RigConfig, shared: dict) -> None:
        super().__init__()
        self.world = shared_world(rig, shared)
        self.config = config
        self.size_wh = tuple(config.lens.size_wh)
        self._sequence: PatternSequence | None = None

    def load(self, sequence: PatternSequence) -> None:
        self._require_open()
        if sequence.size_wh != self.size_wh:
            raise DeviceError(f"patterns are {sequence.size_wh}, projector is {self.size_wh}")
        self._sequence = sequence

    def show(self, index: int, timeout_s: float = 2.0) -> float:
        self._require_open()
        if self._sequence is None:
            raise DeviceError("sim projector: show() before load()")
        t_swap = time.monotonic()
        visible = 0.0
        if self.config.latency_s > 0:  # on screen at the first refresh after the latency
            period = self.config.frame_period_s
            visible = np.ceil((t_swap + self.config.latency_s) / period) * period
        self.world.set_pattern(self._sequence.images[index], visible_at=visible)
        return t_swap

    def close(self) -> None:
        if self.is_open:
            self.world.set_pattern(None)
        self._sequence = None  # as a real projector frees its textures
        super().close()


class SimCamera(_SimDevice):
    role = "camera"

    def __init__(self, config: SimCameraConfig, rig: RigConfig, shared: dict) -> None:
        super().__init__()
        self.world = shared_world(rig, shared)
        self.config = config
        self.size_wh = tuple(config.lens.size_wh)
        self.frame_format = FrameFormat(3 if config.color else 1,
                                        "uint16" if config.bit_depth > 8 else "uint8")
        self._frames = 0

    def set_exposure(self, exposure_us: float) -> float:
        """Exposure time; the signal scales with it (noise follows from the signal)."""
        self._require_open()
        us = float(min(max(exposure_us, 10.0), self.config.max_exposure_us))
        self.world.exposure_scale = us / self.config.exposure_us
        return us

    @property
    def max_exposure_us(self) -> float:
        return self.config.max_exposure_us

    @property
    def max_gain(self) -> float:
        return self.config.max_gain

    def set_gain(self, gain: float) -> float:
        """Analogue gain: signal and sensor noise amplified alike (SNR does not improve)."""
        self._require_open()
        g = float(min(max(gain, 1.0), self.config.max_gain))
        self.world.analog_gain = g
        return g

    def grab(self, not_before: float, timeout_s: float = 5.0) -> Frame:
        self._require_open()
        wait = not_before - time.monotonic()
        if wait > timeout_s:
            raise DeviceTimeoutError(f"sim camera: no frame after {not_before:.3f} within {timeout_s} s")
        if wait > 0:
            time.sleep(wait)
        t0 = time.monotonic()
        rng = np.random.default_rng([self.config.seed, self._frames])
        self._frames += 1
        image = self.world.render(rng, t0)  # what the projector showed when the exposure began
        return Frame(image, t0, time.monotonic())


class SimTurntable(_SimDevice):
    role = "turntable"

    def __init__(self, config: SimTurntableConfig, rig: RigConfig, shared: dict) -> None:
        super().__init__()
        self.world = shared_world(rig, shared)
        self.config = config

    def move_to(self, angle_rad: float, timeout_s: float = 60.0) -> float:
        self._require_open()
        travel_s = abs(angle_rad - self.world.turntable_angle) / np.radians(self.config.speed_deg_s)
        if travel_s > timeout_s:
            raise DeviceTimeoutError(f"sim turntable: move needs {travel_s:.1f} s, timeout is {timeout_s} s")
        self.world.set_turntable_angle(angle_rad)
        return float(angle_rad)
