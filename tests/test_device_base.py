"""The device bases (scanner.device): open state, idempotent open/close, close in
finally, argument checks; and the sim clock (scanner.clock)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from scanner.clock import MONOTONIC, SimClock, device_clock
from scanner.device import CameraBase, ProjectorBase, TurntableBase
from scanner.errors import DeviceError
from scanner.protocols import Camera, Projector, Turntable
from scanner.types import Frame, PatternSequence


class Recorder(CameraBase):
    """A camera that records the hooks called and fails where told."""

    size_wh = (4, 3)

    def __init__(self, fail_open: bool = False, fail_close: bool = False) -> None:
        self.calls: list[str] = []
        self.fail_open, self.fail_close = fail_open, fail_close

    def _do_open(self) -> None:
        self.calls.append("open")
        if self.fail_open:
            raise DeviceError("no such camera")

    def _do_close(self) -> None:
        self.calls.append("close")
        if self.fail_close:
            raise DeviceError("stuck")

    def _do_grab(self, not_before: float, timeout_s: float) -> Frame:
        self.calls.append(f"grab {not_before} {timeout_s}")
        return Frame(np.zeros((3, 4), np.uint8), not_before, not_before)


def test_open_and_close_are_idempotent_and_a_context_manager():
    cam = Recorder()
    assert isinstance(cam, Camera) and not cam.is_open
    cam.close()  # closing a closed device does nothing
    with cam:
        cam.open()
        assert cam.is_open
        cam.grab(1.0, 2)
    cam.close()
    assert not cam.is_open and cam.calls == ["open", "grab 1.0 2.0", "close"]


def test_a_failed_open_is_cleaned_up_and_a_failed_close_still_closes():
    cam = Recorder(fail_open=True)
    with pytest.raises(DeviceError, match="no such camera"):
        cam.open()
    assert not cam.is_open and cam.calls == ["open", "close"]
    cam = Recorder(fail_close=True)
    cam.open()
    with pytest.raises(DeviceError, match="stuck"):
        cam.close()
    assert not cam.is_open
    cam.close()  # closed: not tried again
    assert cam.calls == ["open", "close"]


@pytest.mark.parametrize("timeout", [0, -1.0, float("nan"), float("inf"), "5", None, True])
def test_verbs_refuse_a_closed_device_and_bad_arguments(timeout):
    cam = Recorder()
    with pytest.raises(DeviceError, match="Recorder camera is not open"):
        cam.grab(0.0, 1.0)
    cam.open()
    with pytest.raises(DeviceError, match="timeout_s must be a finite number of seconds > 0"):
        cam.grab(0.0, timeout)
    with pytest.raises(DeviceError, match="not_before must be a finite number"):
        cam.grab(float("nan"), 1.0)
    assert cam.calls == ["open"]  # the driver was never asked


def test_projector_base_checks_size_and_loaded_patterns():
    class Screen(ProjectorBase):
        size_wh = (8, 4)

        def __init__(self) -> None:
            self.shown: list[int] = []

        def _do_load(self, sequence: PatternSequence) -> None:
            pass

        def _do_show(self, index: int, timeout_s: float) -> float:
            self.shown.append(index)
            return time.monotonic()

    p = Screen()
    assert isinstance(p, Projector) and device_clock(p) is MONOTONIC
    with p:
        with pytest.raises(DeviceError, match="pattern 0 is not loaded .none are"):
            p.show(0, 1.0)
        with pytest.raises(DeviceError, match="the patterns are 2x2 but the projector is 8x4"):
            p.load(PatternSequence(np.zeros((1, 2, 2), np.uint8), ("a",)))
        with pytest.raises(DeviceError, match="the RGB patterns are 4x8 but the projector is 8x4"):
            p.load(PatternSequence(np.zeros((1, 8, 4, 3), np.uint8), ("a",)))
        with pytest.raises(DeviceError, match="load takes a PatternSequence .* not ndarray"):
            p.load(np.zeros((1, 4, 8), np.uint8))
        with pytest.raises(ValueError, match=r"\(N, H, W, 3\) RGB uint8 array, got \(1, 4, 8, 4\)"):
            PatternSequence(np.zeros((1, 4, 8, 4), np.uint8), ("a",))
        p.load(PatternSequence(np.zeros((2, 4, 8, 3), np.uint8), ("a", "b")))  # RGB
        p.show(1, 1.0)
        p.load(PatternSequence(np.zeros((3, 4, 8), np.uint8), ("a", "b", "c")))
        p.show(np.int64(2), 1.0)
        with pytest.raises(DeviceError, match=r"pattern 3 is not loaded \(3 are\)"):
            p.show(3, 1.0)
        with pytest.raises(DeviceError, match="integer"):
            p.show(1.5, 1.0)
    p.open()
    with pytest.raises(DeviceError, match="not loaded"):  # closing forgot the patterns
        p.show(0, 1.0)
    p.close()
    assert p.shown == [1, 2]


def test_turntable_base_refuses_a_non_finite_angle():
    class Table(TurntableBase):
        def _do_move_to(self, angle_rad: float, timeout_s: float) -> float:
            return angle_rad

    t = Table()
    assert isinstance(t, Turntable)
    with t:
        assert t.move_to(np.float32(0.5), 1.0) == pytest.approx(0.5)
        with pytest.raises(DeviceError, match="angle_rad must be a finite number"):
            t.move_to(float("inf"), 1.0)


def test_sim_clock():
    c = SimClock(10.0)
    assert c.now() == 10.0
    c.sleep(0.5)
    assert c.advance_to(12.0) == 12.0 and c.advance_to(11.0) == 12.0  # never backwards
    c.sleep_until(12.5)
    c.sleep(-1)
    assert c.now() == 12.5
