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

READ_RETRIES = 3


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
        self._cap = None
        self.refused: list[str] = []

    def describe(self) -> str:
        return f"OpenCV camera {self.config.device}"

    def _do_open(self) -> None:
        target, api = resolve_device(self.config.device)
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # we say it in one line
        try:
            cap = self._factory(target, api)
        finally:
            cv2.utils.logging.setLogLevel(level)
        if cap is None or not cap.isOpened():
            raise DeviceError(f"camera: cannot open {self.config.device}")
        self._cap = cap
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
            self._set(name, prop, value)
        if c.exposure_us:
            self.set_exposure(c.exposure_us)
        if self.refused:
            warnings.warn(f"camera {c.device} refused: {', '.join(self.refused)}", stacklevel=3)

    def _set(self, name: str, prop: int, value: float) -> bool:
        ok = bool(self._cap.set(prop, value))
        if not ok and name not in self.refused:
            self.refused.append(name)
        return ok

    def set_exposure(self, exposure_us: float) -> float:
        """Manual exposure (V4L2 counts exposure in units of 100 us)."""
        if self._cap is None:  # open() calls this before the device base marks it open
            self._require_open()
        self._set("manual exposure", cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2: 1 = manual
        self._set("exposure", cv2.CAP_PROP_EXPOSURE, exposure_us / 100.0)
        return exposure_us

    def _do_close(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()

    def _do_grab(self, not_before: float, timeout_s: float) -> Frame:
        deadline = time.monotonic() + timeout_s
        wait = not_before - time.monotonic()
        if wait > timeout_s:
            raise DeviceTimeoutError(f"camera: no frame after {not_before:.3f} within {timeout_s} s")
        if wait > 0:
            time.sleep(wait)
        for _ in range(self.config.flush_frames):  # frames queued before not_before
            self._cap.grab()
        failures = 0
        while True:
            if time.monotonic() > deadline:
                raise DeviceTimeoutError(f"camera {self.config.device}: no frame within {timeout_s} s")
            t0 = time.monotonic()
            ok, image = self._cap.read()
            if ok and image is not None:
                break
            failures += 1
            if failures >= READ_RETRIES or not self._cap.isOpened():
                raise DeviceError(f"camera {self.config.device} stopped delivering frames "
                                  "(disconnected?); the views already captured are saved")
        if image.ndim == 2 and self.config.color:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)  # a mono device in a colour rig
        elif image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB if self.config.color else cv2.COLOR_BGR2GRAY)
        if image.shape[:2] != (self.size_wh[1], self.size_wh[0]):
            raise DeviceError(f"camera {self.config.device} delivers {image.shape[1]}x{image.shape[0]}, "
                              f"the rig file says {self.size_wh[0]}x{self.size_wh[1]}")
        return Frame(np.ascontiguousarray(image, np.uint8), t0, time.monotonic())
