"""One contract per Protocol, run on every implementation available here. Times are on
each device's clock (scanner.clock.device_clock): monotonic for real devices, the sim
world's SimClock for the sim ones."""

from __future__ import annotations

import numpy as np
import pytest

from scanner import DeviceError, build_rig, load_rig
from scanner.codecs import GrayCodeCodec
from scanner.config import (
    OffscreenProjectorConfig,
    OpenCVCameraConfig,
    SerialTurntableConfig,
    ModernGLProjectorConfig,
)
from scanner.clock import device_clock
from scanner.errors import DeviceTimeoutError
from scanner.controller import camera_format
from scanner.protocols import Camera, Projector, Turntable

from .conftest import CONFIGS


@pytest.fixture(scope="module")
def sim_rig():
    rig = build_rig(load_rig(CONFIGS / "sim-turntable.yaml"))
    yield rig


CAMERAS = ["sim", "sim-rgb16", "opencv", "opencv-rgb"]
PROJECTORS = ["sim", "offscreen", "moderngl"]
TURNTABLES = ["sim", "serial"]


@pytest.fixture(scope="module")
def sim_rgb16_rig():
    """The sim rig with a colour 16-bit camera (its own world)."""
    config = load_rig(CONFIGS / "sim-turntable.yaml")
    return build_rig(config.with_camera(config.camera.model_copy(update={"color": True, "bit_depth": 16})))


@pytest.fixture(params=CAMERAS)
def camera(request, sim_rig, tmp_path_factory):
    if request.param == "sim-rgb16":
        return request.getfixturevalue("sim_rgb16_rig").camera
    if request.param.startswith("opencv"):  # the production driver on OpenCV's file backend
        import cv2

        from drivers.opencv_camera import OpenCVCamera

        path = tmp_path_factory.mktemp("video") / "recorded.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
        for k in range(60):
            writer.write(np.full((120, 160, 3), 4 * k, np.uint8))
        writer.release()
        return OpenCVCamera(OpenCVCameraConfig(kind="opencv", device=str(path), size_wh=(160, 120),
                                               flush_frames=0, color=request.param == "opencv-rgb"))
    return sim_rig.camera


@pytest.fixture(params=PROJECTORS)
def projector(request, sim_rig):
    size = tuple(sim_rig.projector.size_wh)
    if request.param == "offscreen":
        from drivers.offscreen_projector import OffscreenProjector

        return OffscreenProjector(OffscreenProjectorConfig(kind="offscreen", size_wh=size))
    if request.param == "moderngl":
        request.getfixturevalue("xvfb")  # a 1280x800 screen
        from drivers.window_projector import ModernGLProjector

        return ModernGLProjector(ModernGLProjectorConfig(kind="moderngl", monitor=0, size_wh=size))
    return sim_rig.projector


@pytest.fixture(params=TURNTABLES)
def turntable(request, sim_rig):
    if request.param == "serial":  # the production driver, the firmware emulator behind a URL
        from drivers.serial_turntable import SerialTurntable

        # a fast table: the timeout move below and the way back take real time
        return SerialTurntable(SerialTurntableConfig(kind="serial", reply_timeout_s=2.0,
                                                     port="simturntable://contract?speed=36000"))
    return sim_rig.turntable


@pytest.mark.filterwarnings("ignore:camera .* refused")  # a video file has no camera controls
def test_camera_contract(camera, projector):
    assert isinstance(camera, Camera)
    now = device_clock(camera).now
    with pytest.raises(DeviceError):
        camera.grab(now(), 1.0)  # not open
    camera.open()
    projector.open()
    try:
        projector.load(GrayCodeCodec().generate(projector.size_wh))
        t = projector.show(0, 1.0)
        if device_clock(projector) is not device_clock(camera):
            t = now()  # another time base: this projector does not light what the camera sees
        frame = camera.grab(t, 5.0)
        w, h = camera.size_wh
        fmt = camera_format(camera)  # what the camera says it delivers, it delivers
        assert frame.image.shape == fmt.shape(h, w) and frame.image.dtype == fmt.dtype
        assert frame.t_start >= t and frame.t_end >= frame.t_start
        with pytest.raises(DeviceTimeoutError):
            camera.grab(now() + 60.0, 0.1)  # nothing can arrive in time
        with pytest.raises(TimeoutError):  # timeouts are also the built-in TimeoutError
            camera.grab(now() + 60.0, 0.1)
        for bad in (0.0, -1.0, float("nan"), float("inf")):
            with pytest.raises(DeviceError, match="timeout_s"):
                camera.grab(now(), bad)
    finally:
        camera.close()
        projector.close()


def test_projector_contract(projector):
    assert isinstance(projector, Projector)
    with pytest.raises(DeviceError):
        projector.show(0, 1.0)
    projector.open()
    try:
        with pytest.raises(DeviceError):
            projector.show(0, 1.0)  # nothing loaded
        with pytest.raises(DeviceError):
            projector.load(GrayCodeCodec().generate((64, 32)))  # wrong size
        seq = GrayCodeCodec().generate(projector.size_wh)
        projector.load(seq)
        t0 = device_clock(projector).now()
        assert projector.show(len(seq) - 1, 1.0) >= t0
        with pytest.raises(DeviceError, match="not loaded"):
            projector.show(len(seq), 1.0)
        with pytest.raises(DeviceError, match="timeout_s"):
            projector.show(0, 0.0)
    finally:
        projector.close()


def test_turntable_contract(turntable):
    assert isinstance(turntable, Turntable)
    with pytest.raises(DeviceError):
        turntable.move_to(0.5, 10.0)
    turntable.open()
    try:
        assert turntable.move_to(np.radians(45), 10.0) == pytest.approx(np.radians(45))
        with pytest.raises(DeviceTimeoutError):
            turntable.move_to(np.radians(3600), 0.01)  # too far for the timeout
        with pytest.raises(DeviceError, match="timeout_s"):
            turntable.move_to(0.0, float("nan"))
    finally:
        turntable.move_to(0.0, 10.0)
        turntable.close()


def test_rig_closes_devices_when_the_block_fails():
    rig = build_rig(load_rig(CONFIGS / "sim-rig.yaml"))
    with pytest.raises(RuntimeError):
        with rig:
            assert rig.camera.is_open and rig.projector.is_open
            raise RuntimeError("boom")
    assert not rig.camera.is_open and not rig.projector.is_open
