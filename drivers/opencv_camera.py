"""OpenCVCamera: a UVC / V4L2 camera (or a recorded video) through OpenCV's VideoCapture.

The device is chosen by index, by path, or by USB identity (vendor:product[:serial],
found in sysfs, so it survives index changes after a reboot). Manual exposure and gain,
autofocus and auto white balance off where the device allows it; every control the
device refuses is named in a warning. ``grab(not_before)`` waits, then drops the frames
the driver may still have queued, so the frame returned was exposed after that time."""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from scanner.config import RigConfig
from scanner.device import CameraBase
from scanner.device_config import OpenCVCameraConfig
from scanner.frames import FrameFormat
from scanner.errors import DeviceError, DeviceTimeoutError
from scanner.types import Frame

from .device_thread import DeviceThread

READ_RETRIES = 3
OPEN_TIMEOUT_S = 10.0  # opening a V4L2 device and setting its controls
CONTROL_TIMEOUT_S = 2.0  # one control (exposure) after open
CLOSE_TIMEOUT_S = 2.0  # releasing the capture object


def resolve_device(device: str | int) -> tuple[str | int, int]:
    """(what VideoCapture opens, its API preference) for an index, a path, a USB identity
    or a video file."""
    v4l2 = cv2.CAP_V4L2 if sys.platform.startswith("linux") else cv2.CAP_ANY
    if isinstance(device, int) or (isinstance(device, str) and device.isdigit()):
        return int(device), v4l2
    if Path(device).exists():
        return device, v4l2 if device.startswith("/dev/") else cv2.CAP_ANY
    if ":" in device and all(len(p) == 4 for p in device.split(":")[:2]):
        from .discovery import cameras

        for cam in cameras():
            if cam.usb_id == device or cam.usb_id.startswith(device + ":") or cam.usb_id[:9] == device:
                return cam.path, v4l2
        raise DeviceError(f"camera: no camera with USB identity {device} (see 'scanner devices')")
    raise DeviceError(f"camera: {device} is neither an index, a device path, a USB identity nor a file")


class OpenCVCamera(CameraBase):
    """A camera (or video file) through ``cv2.VideoCapture``; see the module docstring."""

    def __init__(self, config: OpenCVCameraConfig, rig: RigConfig | None = None, backend: None = None,
                 capture_factory: Callable[..., Any] = cv2.VideoCapture) -> None:
        self.config = config
        self.size_wh = tuple(config.size_wh)
        self.frame_format = FrameFormat(3 if config.color else 1, "uint8")
        self._factory = capture_factory
        self._thread: DeviceThread | None = None  # owns the capture object while open
        self.refused: list[str] = []

    def describe(self) -> str:
        return f"OpenCV camera {self.config.device}"

    def _do_open(self) -> None:
        target, api = resolve_device(self.config.device)
        self._thread = thread = DeviceThread(f"camera {self.config.device}")
        thread.call(lambda: self._open_on_thread(thread, target, api), OPEN_TIMEOUT_S, "opening")
        if self.refused:
            warnings.warn(f"camera {self.config.device} refused: {', '.join(self.refused)}", stacklevel=3)

    def _open_on_thread(self, thread: DeviceThread, target: str | int, api: int) -> None:
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # we say it in one line
        try:
            cap = self._factory(target, api)
        finally:
            cv2.utils.logging.setLogLevel(level)
        thread.handle = cap  # released by close, even when the open fails below
        if cap is None or not cap.isOpened():
            raise DeviceError(f"camera: cannot open {self.config.device}")
        c = self.config
        w, h = self.size_wh
        wanted = [("frame width", cv2.CAP_PROP_FRAME_WIDTH, w), ("frame height", cv2.CAP_PROP_FRAME_HEIGHT, h),
                  ("pixel format", cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*c.pixel_format)),
                  ("buffer size", cv2.CAP_PROP_BUFFERSIZE, 1), ("autofocus", cv2.CAP_PROP_AUTOFOCUS, 0),
                  ("auto white balance", cv2.CAP_PROP_AUTO_WB, 0)]
        if c.fps:
            wanted.append(("frame rate", cv2.CAP_PROP_FPS, c.fps))
        if c.gain is not None:
            wanted.append(("gain", cv2.CAP_PROP_GAIN, c.gain))
        for name, prop, value in wanted:
            self._set(cap, name, prop, value)
        if c.exposure_us:
            self._set_exposure(cap, c.exposure_us)

    def _set(self, cap: Any, name: str, prop: int, value: float) -> bool:
        ok = bool(cap.set(prop, value))
        if not ok and name not in self.refused:
            self.refused.append(name)
        return ok

    def _set_exposure(self, cap: Any, exposure_us: float) -> None:
        self._set(cap, "manual exposure", cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2: 1 = manual
        self._set(cap, "exposure", cv2.CAP_PROP_EXPOSURE, exposure_us / 100.0)  # units of 100 us

    def set_exposure(self, exposure_us: float) -> float:
        """Manual exposure (V4L2 counts exposure in units of 100 us)."""
        self._require_open()
        thread = self._thread
        thread.call(lambda: self._set_exposure(thread.handle, exposure_us), CONTROL_TIMEOUT_S,
                    "setting the exposure")
        return exposure_us

    def _do_close(self) -> None:
        thread, self._thread = self._thread, None
        if thread is None:
            return
        if thread.blocked:  # already reported by the call that timed out: let it go
            thread.stop(lambda cap: cap.release(), 0.0)
            return
        if not thread.stop(lambda cap: cap.release(), CLOSE_TIMEOUT_S):
            raise DeviceError(f"camera {self.config.device}: releasing it did not finish within "
                              f"{CLOSE_TIMEOUT_S:g} s (the device stopped answering; unplug it or "
                              "restart the program if it stays busy)")

    def _do_grab(self, not_before: float, timeout_s: float) -> Frame:
        deadline = time.monotonic() + timeout_s
        wait = not_before - time.monotonic()
        if wait > timeout_s:
            raise DeviceTimeoutError(f"camera {self.config.device}: no frame after {not_before:.3f} "
                                     f"within {timeout_s} s")
        if wait > 0:
            time.sleep(wait)
        thread = self._thread
        try:
            t0, image = thread.call(lambda: self._read_on_thread(thread.handle, deadline, timeout_s),
                                    deadline - time.monotonic(), "reading a frame")
        except DeviceTimeoutError:
            raise DeviceTimeoutError(f"camera {self.config.device}: no frame within {timeout_s:g} s "
                                     "(the device stopped answering; close and reopen it)") from None
        if image.ndim == 2 and self.config.color:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)  # a mono device in a colour rig
        elif image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB if self.config.color else cv2.COLOR_BGR2GRAY)
        if image.shape[:2] != (self.size_wh[1], self.size_wh[0]):
            raise DeviceError(f"camera {self.config.device} delivers {image.shape[1]}x{image.shape[0]}, "
                              f"the rig file says {self.size_wh[0]}x{self.size_wh[1]}")
        return Frame(np.ascontiguousarray(image, np.uint8), t0, time.monotonic())

    def _read_on_thread(self, cap: Any, deadline: float, timeout_s: float) -> tuple[float, np.ndarray]:
        """Drop the queued frames, then read one (bounded retries); on the device thread."""
        for _ in range(self.config.flush_frames):  # frames queued before not_before
            cap.grab()
        failures = 0
        while True:
            if time.monotonic() > deadline:
                raise DeviceTimeoutError(f"camera {self.config.device}: no frame within {timeout_s:g} s")
            t0 = time.monotonic()
            ok, image = cap.read()
            if ok and image is not None:
                return t0, image
            failures += 1
            if failures >= READ_RETRIES or not cap.isOpened():
                raise DeviceError(f"camera {self.config.device} stopped delivering frames "
                                  "(disconnected?); the views already captured are saved")
