"""OpenCVCamera against a recorded video through OpenCV's file backend, and against an
injected capture object that misbehaves."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from drivers.opencv_camera import OpenCVCamera
from scanner.config import OpenCVCameraConfig
from scanner.errors import DeviceError, DeviceTimeoutError
from scanner.protocols import Camera, ExposureControl


def config(device, **kw) -> OpenCVCameraConfig:
    return OpenCVCameraConfig(kind="opencv", device=device, size_wh=(160, 120), **kw)


def test_recorded_video_through_the_file_backend(tmp_path):
    path = tmp_path / "rec.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    assert writer.isOpened()
    for k in range(12):
        writer.write(np.full((120, 160, 3), 20 * k, np.uint8))
    writer.release()
    cam = OpenCVCamera(config(str(path), flush_frames=0))
    assert isinstance(cam, Camera) and isinstance(cam, ExposureControl)
    with pytest.warns(UserWarning, match="refused"):  # a file has no exposure or focus
        cam.open()
    try:
        levels = [float(cam.grab(time.monotonic(), 2.0).image.mean()) for _ in range(4)]
        frame = cam.grab(time.monotonic(), 2.0)
    finally:
        cam.close()
    assert frame.image.shape == (120, 160) and frame.image.dtype == np.uint8
    assert levels == pytest.approx([0, 20, 40, 60], abs=3)  # in order, converted to grey


class BadCapture:
    """A capture object that refuses controls, queues stale frames, fails reads, dies."""

    def __init__(self, refuse=(), fail_reads=0, die_after=None):
        self.refuse, self.fail_reads, self.die_after = set(refuse), fail_reads, die_after
        self.frames, self.queued, self.open = 0, [], True

    def isOpened(self):
        return self.open

    def set(self, prop, value):
        return prop not in self.refuse

    def grab(self):
        if self.queued:
            self.queued.pop(0)
        return True

    def read(self):
        if self.die_after is not None and self.frames >= self.die_after:
            self.open = False
            return False, None
        if self.fail_reads > 0:
            self.fail_reads -= 1
            return False, None
        self.frames += 1
        if self.queued:  # a stale frame from before not_before
            return True, self.queued.pop(0)
        return True, np.full((120, 160), self.frames % 256, np.uint8)

    def release(self):
        self.open = False


def make(cap, **kw):
    return OpenCVCamera(config(0, **kw), capture_factory=lambda *a: cap)


def test_refused_controls_are_named():
    cap = BadCapture(refuse={cv2.CAP_PROP_AUTOFOCUS, cv2.CAP_PROP_EXPOSURE})
    cam = make(cap, exposure_us=20000)
    with pytest.warns(UserWarning, match="autofocus, exposure"):
        cam.open()
    assert cam.refused == ["autofocus", "exposure"]
    cam.close()


def test_stale_frames_are_flushed():
    cap = BadCapture()
    cam = make(cap, flush_frames=2)
    cam.open()
    cap.queued = [np.zeros((120, 160), np.uint8), np.zeros((120, 160), np.uint8)]
    frame = cam.grab(time.monotonic(), 1.0)
    assert frame.image.mean() > 0  # the two queued (stale, black) frames were dropped
    cam.close()


def test_read_failures_are_retried_then_reported():
    cam = make(BadCapture(fail_reads=2))
    cam.open()
    assert cam.grab(time.monotonic(), 1.0).image.shape == (120, 160)  # two failures, then a frame
    cam.close()
    dead = make(BadCapture(die_after=1))
    dead.open()
    dead.grab(time.monotonic(), 1.0)
    with pytest.raises(DeviceError, match="stopped delivering frames"):
        dead.grab(time.monotonic(), 1.0)
    dead.close()


def test_timeouts_and_bad_devices():
    cam = make(BadCapture())
    cam.open()
    with pytest.raises(DeviceTimeoutError):
        cam.grab(time.monotonic() + 10, 0.1)
    cam.close()
    with pytest.raises(DeviceError, match="no camera with USB identity"):
        OpenCVCamera(config("1234:abcd")).open()
    with pytest.raises(DeviceError, match="cannot open"):
        OpenCVCamera(config(0), capture_factory=lambda *a: None).open()


class HungCapture(BadCapture):
    """A capture object whose read (or release, or construction) blocks until ``unblock``:
    a V4L2 device that stopped answering."""

    def __init__(self, hang_read=True, hang_release=False):
        super().__init__()
        self.hang_read, self.hang_release = hang_read, hang_release
        self.unblocked, self.released = threading.Event(), False

    def read(self):
        if self.hang_read:
            self.unblocked.wait()
        return super().read()

    def release(self):
        if self.hang_release:
            self.unblocked.wait()
        self.released = True
        super().release()


def device_threads():
    return [t for t in threading.enumerate() if t.name.startswith("device camera")]


def test_a_hung_grab_times_out_without_leaking_and_the_camera_reopens():
    hung, good = HungCapture(), BadCapture()
    caps = iter([hung, good])
    cam = OpenCVCamera(config(0), capture_factory=lambda *a: next(caps))
    before = len(device_threads())
    cam.open()
    try:
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeoutError, match=r"camera 0: no frame within 0.3 s"):
            cam.grab(time.monotonic(), 0.3)
        assert 0.29 < time.monotonic() - t0 < 0.6  # the timeout, enforced
        t0 = time.monotonic()
        for _ in range(5):  # later grabs fail at once: no thread and no wait per frame
            with pytest.raises(DeviceError, match="still blocked in reading a frame"):
                cam.grab(time.monotonic(), 0.3)
        assert time.monotonic() - t0 < 0.1
        assert len(device_threads()) == before + 1
    finally:
        t0 = time.monotonic()
        cam.close()  # the hang was reported: close lets the blocked thread go, quietly
        assert time.monotonic() - t0 < 0.2
    cam.open()  # a new capture object on a new thread
    try:
        assert cam.grab(time.monotonic(), 1.0).image.shape == (120, 160)
    finally:
        cam.close()
    hung.unblocked.set()  # the driver call returns at last: its thread releases it and ends
    for t in device_threads():
        t.join(2.0)
    assert hung.released and not good.open and len(device_threads()) == before


def test_a_hung_release_or_open_is_bounded(monkeypatch):
    import drivers.opencv_camera as mod

    monkeypatch.setattr(mod, "CLOSE_TIMEOUT_S", 0.2)
    monkeypatch.setattr(mod, "OPEN_TIMEOUT_S", 0.3)
    cap = HungCapture(hang_read=False, hang_release=True)
    cam = make(cap)
    cam.open()
    cam.grab(time.monotonic(), 1.0)
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match=r"camera 0: releasing it did not finish within 0.2 s"):
        cam.close()
    assert time.monotonic() - t0 < 0.5 and not cam.is_open
    cap.unblocked.set()

    gate = threading.Event()
    stuck = OpenCVCamera(config(0), capture_factory=lambda *a: gate.wait() and BadCapture())
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeoutError, match=r"camera 0: opening did not finish within 0.3 s"):
        stuck.open()
    assert time.monotonic() - t0 < 0.6 and not stuck.is_open
    gate.set()
