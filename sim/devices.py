"""Sim camera, projector and turntable: the Protocols implemented over one SimWorld, on
the device bases (scanner.device).

The devices of one rig share a world: each declares SimWorld as its ``backend_class``,
so the rig factory builds one per rig and passes it to each, and what the sim projector
shows is what the sim camera photographs. Time is the world's SimClock: ``show`` returns
the sim time of the swap, ``grab`` moves the clock to ``not_before`` and on by the
exposure, ``move_to`` by the table's travel time; nothing sleeps.
"""

from __future__ import annotations

import numpy as np

from scanner.clock import SimClock
from scanner.config import RigConfig
from scanner.device import CameraBase, ProjectorBase, TurntableBase
from scanner.device_config import SimCameraConfig, SimProjectorConfig, SimTurntableConfig
from scanner.errors import DeviceTimeoutError
from scanner.frames import FrameFormat
from scanner.types import Frame, PatternSequence

from .world import SimWorld, TableMove


class _InWorld:
    """A device of a SimWorld: the world passed in (the rig's shared one), else its own."""

    backend_class = SimWorld
    role: str  # from the device base that comes next in the class's bases

    def __init__(self, rig: RigConfig | None, world: SimWorld | None) -> None:
        if world is None:
            if rig is None:
                raise ValueError(f"a sim {self.role} needs its rig's SimWorld or the rig config")
            world = SimWorld(rig)
        self.world = world
        self.clock: SimClock = world.clock

    def describe(self) -> str:
        return f"sim {self.role}"


class SimProjector(_InWorld, ProjectorBase):
    """Lights the world with the shown pattern (grey or RGB, through the config's
    ``color_mixing``), ``latency_s`` after the swap at the next refresh of
    ``frame_period_s`` (so stale frames can be produced on purpose)."""

    def __init__(self, config: SimProjectorConfig, rig: RigConfig | None = None,
                 world: SimWorld | None = None) -> None:
        super().__init__(rig, world)
        self.config = config
        self.size_wh = tuple(config.lens.size_wh)
        self._sequence: PatternSequence | None = None

    def _do_load(self, sequence: PatternSequence) -> None:
        self._sequence = sequence

    def _do_show(self, index: int, timeout_s: float) -> float:
        t_swap = self.clock.now()
        visible = None
        if self.config.latency_s > 0:  # on screen at the first refresh after the latency
            period = self.config.frame_period_s
            visible = float(np.ceil((t_swap + self.config.latency_s) / period) * period)
        self.world.set_pattern(self._sequence.images[index], visible_at=visible)
        return t_swap

    def _do_close(self) -> None:
        self.world.set_pattern(None)
        self._sequence = None  # as a real projector frees its textures


def camera_name(rig: RigConfig, config: SimCameraConfig) -> str:
    """The name the rig gives camera section ``config`` (the same object, else an equal
    one; the reference camera when neither: a camera built outside its rig)."""
    for name, section in rig.cameras.items():
        if section is config:
            return name
    for name, section in rig.cameras.items():
        if section == config:
            return name
    return rig.camera_name


class SimCamera(_InWorld, CameraBase):
    """Renders the world when the exposure starts (moving bodies at their poses then);
    exposure and gain as set."""

    def __init__(self, config: SimCameraConfig, rig: RigConfig | None = None,
                 world: SimWorld | None = None) -> None:
        super().__init__(rig, world)
        self.config = config
        self.name = camera_name(self.world.rig, config)
        self._eye = self.world.eye(self.name)
        self.size_wh = tuple(config.lens.size_wh)
        self.exposure_us = float(config.exposure_us)
        self.frame_format = FrameFormat(3 if config.color else 1,
                                        "uint16" if config.bit_depth > 8 else "uint8")
        self._frames = 0

    def set_exposure(self, exposure_us: float) -> float:
        """Exposure time; the signal scales with it (noise follows from the signal)."""
        self._require_open()
        us = float(min(max(exposure_us, 10.0), self.config.max_exposure_us))
        self._eye.exposure_scale = us / self.config.exposure_us
        self.exposure_us = us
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
        self._eye.analog_gain = g
        return g

    def _do_grab(self, not_before: float, timeout_s: float) -> Frame:
        now = self.clock.now()
        if not_before - now > timeout_s:
            raise DeviceTimeoutError(f"sim camera: no frame after {not_before:.3f} within {timeout_s} s "
                                     f"(sim time is {now:.3f})")
        t0 = self.clock.advance_to(not_before)
        rng = np.random.default_rng([self.config.seed, self._frames])
        self._frames += 1
        image = self.world.render(rng, t0, self.name)  # what the projector showed when the exposure began
        t1 = self.clock.advance_to(t0 + 1e-6 * self.exposure_us)
        return Frame(image, t0, t1)


class SimTurntable(_InWorld, TurntableBase):
    """Turns the world's objects on the table at ``speed_deg_s``, on the sim clock. With
    ``angle_error`` the table reaches the commanded angle only up to backlash and a seeded
    random error per move, and reports the commanded angle; every move is logged in the
    world (``SimWorld.moves``) with the truth. It also plays the hand that turns the
    object over between scan sets (``begin_set``)."""

    def __init__(self, config: SimTurntableConfig, rig: RigConfig | None = None,
                 world: SimWorld | None = None) -> None:
        super().__init__(rig, world)
        self.config = config
        self._motor = 0.0  # where the motor is (commanded); the table lags it by backlash
        self._direction = 0.0  # sign of the last move that went somewhere
        self._count = 0

    def begin_set(self, name: str, prompt: str = "") -> None:
        """Place the object for scan set ``name`` (the scene's ``set_poses``)."""
        self._require_open()
        self.world.place_set(name)

    def _true_angle(self, angle_rad: float) -> float:
        """The angle the table reaches when the motor goes to ``angle_rad``."""
        err = self.config.angle_error
        if err is None:
            return angle_rad
        if angle_rad != self._motor:
            self._direction = float(np.sign(angle_rad - self._motor))
        self._motor = angle_rad
        rng = np.random.default_rng([err.seed, self._count])
        self._count += 1
        lag = -0.5 * err.backlash_deg * self._direction
        return angle_rad + float(np.radians(lag + err.random_deg * rng.standard_normal()))

    def _do_move_to(self, angle_rad: float, timeout_s: float) -> float:
        travel_s = abs(angle_rad - self.world.turntable_angle) / np.radians(self.config.speed_deg_s)
        if travel_s > timeout_s:
            raise DeviceTimeoutError(f"sim turntable: move needs {travel_s:.1f} s, timeout is {timeout_s} s")
        self.clock.sleep(travel_s)
        true = self._true_angle(float(angle_rad))
        self.world.set_turntable_angle(true)
        self.world.moves.append(TableMove(float(angle_rad), true, self.world.scan_set,
                                          self.world.body_poses()))
        return float(angle_rad)
