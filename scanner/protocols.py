"""The roles a rig's parts play. Drivers and the sim implement these; nothing here
assumes either (DESIGN.md: tiny one-verb Protocols, implementations by technology).
scanner.device has bases that implement the common part of them once.

Times (``show``'s return value, ``grab``'s ``not_before``, frame times) are seconds on
the device's clock: its ``clock`` attribute (scanner.clock), else ``time.monotonic``.
The devices of one rig share a clock (real ones the monotonic clock, the sim's devices
their world's SimClock)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

from .types import Frame, PatternSequence

if TYPE_CHECKING:
    from .calibration.model import Calibration


@runtime_checkable
class Camera(Protocol):
    """A grey-level camera that delivers frames exposed after a given time."""

    size_wh: tuple[int, int]

    def open(self) -> None: ...

    def close(self) -> None: ...

    def grab(self, not_before: float, timeout_s: float) -> Frame:
        """A frame whose exposure started at or after ``not_before`` (device clock, s).

        Raises DeviceTimeoutError when none arrives within ``timeout_s``."""
        ...


@runtime_checkable
class ExposureControl(Protocol):
    """A camera whose exposure time can be set (most machine-vision and UVC cameras)."""

    def set_exposure(self, exposure_us: float) -> float:
        """Set the exposure time; return the value the device applied."""
        ...


@runtime_checkable
class GainControl(Protocol):
    """A camera whose analogue gain can be set, as a linear factor of its lowest gain."""

    max_gain: float

    def set_gain(self, gain: float) -> float:
        """Set the gain (1 = the lowest, least noise); return the value applied."""
        ...


@runtime_checkable
class Projector(Protocol):
    """A display that shows one pattern of an uploaded sequence at a time."""

    size_wh: tuple[int, int]

    def open(self) -> None: ...

    def close(self) -> None: ...

    def load(self, sequence: PatternSequence) -> None:
        """Upload every pattern of ``sequence`` once, before a view is captured."""
        ...

    def show(self, index: int, timeout_s: float) -> float:
        """Put pattern ``index`` on screen; return the time of the buffer swap (device clock).
        The pattern is visible one display latency later: the capture loop waits the
        rig's measured latency (calibration ``display_latency_s``) after it."""
        ...


@runtime_checkable
class ResponseCompensation(Protocol):
    """A projector that pre-compensates patterns for its response (the window and
    off-screen projectors, in their shader)."""

    def set_gamma(self, gamma: float | None) -> None:
        """Compensate for ``gamma`` from now on; None sends pattern levels as they are."""
        ...


@runtime_checkable
class Turntable(Protocol):
    """A rotary stage holding the object; angles in radians."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def move_to(self, angle_rad: float, timeout_s: float) -> float:
        """Rotate to ``angle_rad`` and return the angle actually reached."""
        ...


@runtime_checkable
class ObjectPlacer(Protocol):
    """A device that places the object for a scan set itself (the sim turntable plays the
    hand that turns it over); without one, the user is asked (``ScanProgress``)."""

    def begin_set(self, name: str, prompt: str = "") -> None: ...


@runtime_checkable
class CalibrationTruth(Protocol):
    """A rig backend that knows the rig's true calibration (the sim's SimWorld); the rig
    asks it for ``calibration: sim-truth``."""

    def true_calibration(self) -> "Calibration": ...
