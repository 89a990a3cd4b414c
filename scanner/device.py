"""Device bases (python-microscope's pattern): each public verb checks the device's state
and its arguments once, here, and calls the driver's ``_do_*`` hook, so drivers
implement only what their hardware does.

What the bases do for every driver built on them:

- ``is_open``; ``open()`` and ``close()`` are idempotent;
- a failed ``_do_open`` is followed by ``_do_close`` (which must therefore cope with a
  partial open) and leaves the device closed; the open's error is the one raised;
- ``close()`` marks the device closed even when ``_do_close`` raises;
- ``with device:`` opens and closes it;
- a verb on a closed device, a timeout that is not a finite number of seconds > 0, a
  non-finite time or angle, patterns that are not a PatternSequence (grey or RGB) or of
  the wrong size, or a pattern that is not loaded raise DeviceError before the driver
  is called.

The Protocols in scanner.protocols remain the contract: a driver need not use these
bases (duck-typed plugins work as before); the built-in drivers do.

A driver may also declare ``backend_class``: a class built once per rig from the rig
config (``backend_class(rig_config)``) and handed to every device of that rig whose
class declares it, as the third constructor argument (the sim devices share one
SimWorld this way). Drivers that declare none get None there."""

from __future__ import annotations

import math
import numbers
import operator
from abc import ABC, abstractmethod
from typing import Any, ClassVar

from .clock import MONOTONIC, Clock
from .errors import DeviceError
from .types import Frame, PatternSequence


def _real(value: Any) -> float:
    """A real number (numpy's included) as a float; NaN for anything else (str, bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return math.nan
    return float(value)


def check_timeout(timeout_s: Any, what: str) -> float:
    """``timeout_s`` as a float: a finite number of seconds > 0, else DeviceError."""
    t = _real(timeout_s)
    if not math.isfinite(t) or t <= 0:
        raise DeviceError(f"{what}: timeout_s must be a finite number of seconds > 0, "
                          f"not {timeout_s!r}")
    return t


def check_finite(value: Any, name: str, what: str) -> float:
    """``value`` as a finite float, else DeviceError naming ``name``."""
    v = _real(value)
    if not math.isfinite(v):
        raise DeviceError(f"{what}: {name} must be a finite number, not {value!r}")
    return v


class DeviceBase(ABC):
    """Open state, idempotent open/close with close in ``finally``, context manager.
    Subclasses implement ``_do_open`` / ``_do_close`` (both optional)."""

    role: ClassVar[str] = "device"
    backend_class: ClassVar[type | None] = None  # shared per rig; see the module docstring
    clock: Clock = MONOTONIC  # the time base of this device's timestamps
    _is_open: bool = False

    @property
    def is_open(self) -> bool:
        return self._is_open

    def describe(self) -> str:
        """The device in a line (``scanner check`` prints it)."""
        return f"{type(self).__name__} {self.role}"

    def open(self) -> None:
        """Open the device; nothing happens if it is open already."""
        if self._is_open:
            return
        try:
            self._do_open()
        except BaseException:
            try:
                self._do_close()  # free what the partial open took
            except Exception:  # noqa: BLE001 - the open's error is the one to report
                pass
            raise
        self._is_open = True

    def close(self) -> None:
        """Close the device; nothing happens if it is closed. It is closed afterwards even
        when closing fails (the failure is raised)."""
        if not self._is_open:
            return
        try:
            self._do_close()
        finally:
            self._is_open = False

    def __enter__(self) -> "DeviceBase":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _do_open(self) -> None:
        """Connect to the hardware. On an exception the base calls ``_do_close``."""

    def _do_close(self) -> None:
        """Release the hardware; also called after a failed ``_do_open``."""

    def _require_open(self) -> None:
        if not self._is_open:
            raise DeviceError(f"{self.describe()} is not open (open() it, or use the rig as a "
                              "context manager)")


class CameraBase(DeviceBase):
    """A camera (scanner.protocols.Camera); subclasses implement ``_do_grab``."""

    role: ClassVar[str] = "camera"
    size_wh: tuple[int, int]

    def grab(self, not_before: float, timeout_s: float) -> Frame:
        """A frame whose exposure started at or after ``not_before`` (on ``self.clock``);
        DeviceTimeoutError when none can arrive within ``timeout_s``."""
        self._require_open()
        t = check_finite(not_before, "not_before", f"{self.role} grab")
        return self._do_grab(t, check_timeout(timeout_s, f"{self.role} grab"))

    @abstractmethod
    def _do_grab(self, not_before: float, timeout_s: float) -> Frame:
        """Called open, with a finite ``not_before`` and a valid timeout."""


class ProjectorBase(DeviceBase):
    """A projector (scanner.protocols.Projector); subclasses implement ``_do_load`` and
    ``_do_show``. The base refuses patterns of another size than ``size_wh`` and a
    ``show`` of a pattern that is not loaded; closing forgets the loaded sequence (as a
    real projector frees its textures)."""

    role: ClassVar[str] = "projector"
    size_wh: tuple[int, int]
    _loaded: int = 0  # patterns of the loaded sequence

    def load(self, sequence: PatternSequence) -> None:
        """Upload every pattern of ``sequence`` (replacing an earlier one): grey
        (N, H, W) or RGB (N, H, W, 3) patterns, which every built-in projector takes."""
        self._require_open()
        if not isinstance(sequence, PatternSequence):
            raise DeviceError(f"{self.role}: load takes a PatternSequence (grey or RGB uint8 "
                              f"patterns), not {type(sequence).__name__}")
        (w, h), (pw, ph) = sequence.size_wh, tuple(self.size_wh)
        if (w, h) != (pw, ph):
            kind = "RGB patterns" if sequence.is_rgb else "patterns"
            raise DeviceError(f"{self.role}: the {kind} are {w}x{h} but the projector is "
                              f"{pw}x{ph}")
        self._loaded = 0
        self._do_load(sequence)
        self._loaded = len(sequence)

    def show(self, index: int, timeout_s: float) -> float:
        """Put pattern ``index`` on screen; the time of the buffer swap on ``self.clock``."""
        self._require_open()
        timeout = check_timeout(timeout_s, f"{self.role} show")
        try:
            i = operator.index(index)
        except TypeError:
            raise DeviceError(f"{self.role}: a pattern index is an integer, not {index!r}") from None
        if not 0 <= i < self._loaded:
            loaded = f"{self._loaded} are" if self._loaded else "none are: load() a sequence first"
            raise DeviceError(f"{self.role}: pattern {i} is not loaded ({loaded})")
        return float(self._do_show(i, timeout))

    def close(self) -> None:
        try:
            super().close()
        finally:
            self._loaded = 0

    @abstractmethod
    def _do_load(self, sequence: PatternSequence) -> None:
        """Called open, with a sequence of the projector's size."""

    @abstractmethod
    def _do_show(self, index: int, timeout_s: float) -> float:
        """Called open, with a loaded pattern's index and a valid timeout."""


class TurntableBase(DeviceBase):
    """A turntable (scanner.protocols.Turntable); subclasses implement ``_do_move_to``."""

    role: ClassVar[str] = "turntable"

    def move_to(self, angle_rad: float, timeout_s: float) -> float:
        """Rotate to ``angle_rad``; the angle reached (radians)."""
        self._require_open()
        angle = check_finite(angle_rad, "angle_rad", f"{self.role} move_to")
        return float(self._do_move_to(angle, check_timeout(timeout_s, f"{self.role} move_to")))

    @abstractmethod
    def _do_move_to(self, angle_rad: float, timeout_s: float) -> float:
        """Called open, with a finite angle and a valid timeout."""
