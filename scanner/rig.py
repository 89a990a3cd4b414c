"""The rig factory: turns a RigConfig into open devices, importing each ``kind`` lazily,
so ``import scanner`` never pulls in a window system, OpenGL or a simulator."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .calibration.model import Calibration
from .config import RigConfig
from .device_config import PluginDeviceConfig
from .errors import ConfigError, DeviceError
from .plugins import driver_class
from .protocols import Camera, Projector, Turntable


@dataclass
class Rig:
    """The devices of one rig. Use as a context manager: devices close in ``finally``."""

    config: RigConfig
    camera: Camera
    projector: Projector
    turntable: Turntable | None
    shared: dict[str, Any] = field(default_factory=dict)
    opened: list[str] = field(default_factory=list)

    def devices(self) -> list[tuple[str, Any]]:
        out = [("camera", self.camera), ("projector", self.projector)]
        if self.turntable is not None:
            out.append(("turntable", self.turntable))
        return out

    def open(self) -> None:
        """Open every device; on failure close those opened and name every one that failed."""
        failures = []
        for role, dev in self.devices():
            try:
                dev.open()
                self.opened.append(role)
            except Exception as exc:  # noqa: BLE001 - collected and reported together
                failures.append(f"{role}: {exc}")
        if failures:
            self.close()
            raise DeviceError("could not open " + "; ".join(failures))

    def close(self) -> None:
        errors = []
        for role, dev in reversed(self.devices()):
            if role in self.opened:
                try:
                    dev.close()
                except Exception as exc:  # noqa: BLE001
                    errors.append(f"{role}: {exc}")
        self.opened.clear()
        if errors:
            raise DeviceError("could not close " + "; ".join(errors))

    def __enter__(self) -> "Rig":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def calibration(self) -> Calibration:
        """The calibration to triangulate with: the rig file's, or the sim's truth."""
        cal = self.config.calibration
        if isinstance(cal, Calibration):
            return cal
        world = self.shared.get("sim_world")
        if world is None:
            raise ConfigError("calibration 'sim-truth' needs a simulated camera and projector")
        return world.true_calibration()


def device_sections(config: RigConfig) -> list[tuple[str, Any]]:
    """(role, config section) of every device the rig file names."""
    if len(config.cameras) > 1:
        raise ConfigError(f"cameras: the rig names {len(config.cameras)} cameras "
                          f"({', '.join(config.cameras)}); scans use one camera with the projector "
                          "today (two-camera stereo is not built yet): keep one")
    out = [("camera", config.camera), ("projector", config.projector)]
    if config.turntable is not None:
        out.append(("turntable", config.turntable))
    return out


def build_device(role: str, section: Any, config: RigConfig, shared: dict[str, Any]) -> Any:
    """One device (not yet open); devices built with the same ``shared`` share a sim world.
    A third-party driver gets its own validated settings (``PluginDeviceConfig.settings``)."""
    settings = section.settings if isinstance(section, PluginDeviceConfig) else section
    return driver_class(role, section.kind)(settings, config, shared)


def build_rig(config: RigConfig) -> Rig:
    """Devices for every section of ``config`` (not yet open)."""
    shared: dict[str, Any] = {}
    devs = {role: build_device(role, sec, config, shared) for role, sec in device_sections(config)}
    return Rig(config, devs["camera"], devs["projector"], devs.get("turntable"), shared)
