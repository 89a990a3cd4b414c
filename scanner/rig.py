"""The rig factory: turns a RigConfig into devices, importing each ``kind`` lazily, so
``import scanner`` never pulls in a window system, OpenGL or a simulator.

A driver class may declare a ``backend_class``: what the devices of one rig share (the
sim devices share one SimWorld). The factory builds each such backend once per rig, as
``backend_class(rig_config)``, and passes it to every device whose class declares it;
a device whose class declares none gets None. The Rig keeps the backends."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, TypeVar

from .calibration.model import Calibration
from .config import RigConfig
from .device_config import PluginDeviceConfig
from .errors import ConfigError, DeviceError, ScannerError, add_note
from .plugins import driver_class
from .protocols import Camera, CalibrationTruth, Projector, Turntable

B = TypeVar("B")


@dataclass
class Rig:
    """The devices of one rig and the backends they share. Use as a context manager:
    devices close in ``finally``."""

    config: RigConfig
    camera: Camera
    projector: Projector
    turntable: Turntable | None
    backends: dict[type, Any] = field(default_factory=dict)
    opened: list[str] = field(default_factory=list)
    cameras: dict[str, Camera] = field(default_factory=dict)  # by name, the reference first

    def __post_init__(self) -> None:
        if not self.cameras:
            self.cameras = {self.config.camera_name: self.camera}

    def devices(self) -> list[tuple[str, Any]]:
        if len(self.cameras) > 1:
            out = [(f"camera {name}", cam) for name, cam in self.cameras.items()]
        else:
            out = [("camera", self.camera)]
        out.append(("projector", self.projector))
        if self.turntable is not None:
            out.append(("turntable", self.turntable))
        return out

    def backend(self, cls: type[B]) -> B:
        """The backend of class ``cls`` (or a subclass) that this rig's devices share,
        e.g. ``rig.backend(SimWorld)``; ConfigError when no device of the rig uses one."""
        for kind, backend in self.backends.items():
            if issubclass(kind, cls):
                return backend
        have = ", ".join(k.__name__ for k in self.backends) or "none"
        raise ConfigError(f"this rig has no {cls.__name__} (its devices share: {have})")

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
            error = DeviceError("could not open " + "; ".join(failures))
            try:
                self.close()
            except ScannerError as close_error:
                add_note(error, str(close_error))
            raise error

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

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        """Close every device; when an error is already on its way out, a failure to
        close is attached to it (the first error is the one reported)."""
        try:
            self.close()
        except ScannerError as close_error:
            if exc is None:
                raise
            add_note(exc, str(close_error))

    def calibration(self) -> Calibration:
        """The calibration to triangulate with: the rig file's, or (``sim-truth``) the true
        one of the backend that simulates the rig."""
        cal = self.config.calibration
        if isinstance(cal, Calibration):
            return cal
        for backend in self.backends.values():
            if isinstance(backend, CalibrationTruth):
                return backend.true_calibration()
        raise ConfigError("calibration 'sim-truth' needs a simulated camera and projector")


def device_sections(config: RigConfig) -> list[tuple[str, str, Any]]:
    """(label, role, config section) of every device the rig file names; the cameras of
    a two-camera rig are labelled ``camera NAME``."""
    if len(config.cameras) > 2:
        raise ConfigError(f"cameras: the rig names {len(config.cameras)} cameras "
                          f"({', '.join(config.cameras)}); a rig has one camera, or two for stereo")
    two = len(config.cameras) > 1
    out = [(f"camera {name}" if two else "camera", "camera", section)
           for name, section in config.cameras.items()]
    out.append(("projector", "projector", config.projector))
    if config.turntable is not None:
        out.append(("turntable", "turntable", config.turntable))
    return out


def rig_backend(cls: type, role: str, config: RigConfig, backends: dict[type, Any]) -> Any:
    """The backend that driver class ``cls`` declares (``backend_class``), built on first
    use and kept in ``backends``; None when it declares none."""
    kind = getattr(cls, "backend_class", None)
    if kind is None:
        return None
    if kind not in backends:
        try:
            backends[kind] = kind(config)
        except ValueError as exc:  # the rig's other devices do not fit the backend
            raise ConfigError(f"{role}: {exc}") from None
    return backends[kind]


def build_device(role: str, section: Any, config: RigConfig, backends: dict[type, Any]) -> Any:
    """One device (not yet open), as ``Driver(settings, rig_config, backend)``; devices
    built with the same ``backends`` share them. A third-party driver gets its own
    validated settings (``PluginDeviceConfig.settings``)."""
    settings = section.settings if isinstance(section, PluginDeviceConfig) else section
    cls = driver_class(role, section.kind)
    return cls(settings, config, rig_backend(cls, role, config, backends))


def build_rig(config: RigConfig) -> Rig:
    """Devices for every section of ``config`` (not yet open)."""
    backends: dict[type, Any] = {}
    devs = {label: build_device(role, sec, config, backends) for label, role, sec in device_sections(config)}
    cameras = {name: devs[f"camera {name}" if len(config.cameras) > 1 else "camera"]
               for name in config.cameras}
    return Rig(config, next(iter(cameras.values())), devs["projector"], devs.get("turntable"),
               backends, cameras=cameras)
