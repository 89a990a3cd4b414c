"""The serial turntable: protocol, exact exchanges, the driver against the firmware
emulator over a pseudo-terminal (faults included), and a full 8-view scan through it."""

from __future__ import annotations

import math

import numpy as np
import yaml
import pytest

from drivers import turntable_protocol as proto
from drivers.serial_turntable import SerialTurntable
from scanner import ScanController, build_rig, load_rig
from scanner.config import SerialTurntableConfig
from scanner.errors import DeviceError, DeviceTimeoutError
from scanner.geometry import invert_transform
from scanner.pipeline import table_from_camera
from sim import protocol_simturntable
from sim.turntable_emulator import Faults, TurntableEmulator
from sim.world import SimWorld

from .conftest import CONFIGS
from .test_config_errors import broken_rig, run_cli


def test_protocol_encodes_and_parses():
    assert proto.move(45.0) == "G1 A45.0000"
    assert proto.move(-10.5, 90.0) == "G1 A-10.5000 F90.000"
    assert [proto.identify(), proto.enable(), proto.disable(), proto.absolute(), proto.position(),
            proto.home()] == ["M115", "M17", "M18", "G90", "M114", "G28"]
    assert proto.parse_reply("ok A12.500\r\n") == proto.Reply(True, 12.5, "A12.500")
    assert proto.parse_reply("OK") == proto.Reply(True, None, "")
    assert proto.parse_reply("error: motor disabled") == proto.Reply(False, None, "motor disabled")
    with pytest.raises(proto.ProtocolError):
        proto.parse_reply("\x00\xfe#!~")


class ScriptedPort:
    """A fake serial port: records what is written, answers from a script."""

    def __init__(self, replies: dict[str, str]):
        self.replies, self.written, self.pending, self.timeout, self.closed = replies, [], [], 1.0, False

    def reset_input_buffer(self):
        self.pending.clear()

    def write(self, data: bytes):
        self.written.append(data)
        cmd = data.decode().strip()
        key = next(k for k in self.replies if cmd.startswith(k))
        self.pending.append((self.replies[key] + "\n").encode())

    def readline(self):
        return self.pending.pop(0) if self.pending else b""

    def close(self):
        self.closed = True


def test_exact_ordered_exchange():
    port = ScriptedPort({"M115": "ok FIRMWARE:test 1.0", "M17": "ok", "G90": "ok", "G1": "ok A45.000",
                         "M18": "ok"})
    tt = SerialTurntable(SerialTurntableConfig(kind="serial", port="test://"), connect=lambda *a: port)
    tt.open()
    assert tt.firmware == "FIRMWARE:test 1.0"
    assert tt.move_to(math.radians(45), 5.0) == pytest.approx(math.radians(45))
    tt.close()
    assert port.written == [b"M115\n", b"M17\n", b"G90\n", b"G1 A45.0000\n", b"M18\n"]
    assert port.closed


def _emulators(transport: str):
    """Start emulators with given faults, behind a pty or the simturntable:// pyserial URL;
    yields a function making (emulator, driver), and stops them after the test."""
    started = []

    def make(faults=None, reply_timeout_s=0.5, on_move=None):
        # the emulator answers in real time: a fast table keeps the moves short (45 deg: 6 ms)
        emu = TurntableEmulator(speed_deg_s=7200.0, faults=faults, on_move=on_move)
        if transport == "pty":
            port = emu.start()
            started.append(emu.stop)
        else:
            name = f"test-{len(started)}-{id(emu)}"
            port = protocol_simturntable.register(name, emu)
            started.append(lambda: protocol_simturntable.forget(name))
        cfg = SerialTurntableConfig(kind="serial", port=port, reply_timeout_s=reply_timeout_s)
        return emu, SerialTurntable(cfg)

    yield make
    for stop in started:
        stop()


@pytest.fixture(params=["pty", "url"])
def emulated(request):
    """Each protocol and fault test runs over a pseudo-terminal and over the pyserial URL."""
    yield from _emulators(request.param)


@pytest.fixture
def emulated_pty():
    yield from _emulators("pty")


def test_driver_over_a_pty(emulated):
    emu, tt = emulated()
    tt.open()
    try:
        for deg in (45, 90, -30):
            assert math.degrees(tt.move_to(math.radians(deg), 5.0)) == pytest.approx(deg, abs=1e-3)
        assert math.degrees(tt.position()) == pytest.approx(-30, abs=1e-3)
    finally:
        tt.close()
    assert [c for c, _ in emu.log] == ["M115", "M17", "G90", "G1 A45.0000", "G1 A90.0000",
                                      "G1 A-30.0000", "M114", "M18"]
    assert not emu.motor  # disabled on close


@pytest.mark.parametrize("fault, tries", [
    (Faults(garbage_before={3}), 1),          # noise before the reply: skipped
    (Faults(lose_reply={3}), 2),              # lost reply: one bounded retry
    (Faults(stall={3: 0.8}), 2),              # late reply: retried, the late one not mistaken
])
def test_recoverable_faults(emulated, fault, tries):
    emu, tt = emulated(fault)
    tt.open()
    try:
        assert math.degrees(tt.move_to(math.radians(45), 0.5)) == pytest.approx(45, abs=1e-3)
        assert math.degrees(tt.move_to(math.radians(90), 2.0)) == pytest.approx(90, abs=1e-3)
    finally:
        tt.close()
    assert [c for c, _ in emu.log].count("G1 A45.0000") == tries


def test_error_reply_raises_at_once(emulated):
    emu, tt = emulated(Faults(error={3}))
    tt.open()
    with pytest.raises(DeviceError, match="G1 A45.0000: motor stalled"):
        tt.move_to(math.radians(45), 2.0)
    tt.close()
    assert [c for c, _ in emu.log].count("G1 A45.0000") == 1


def test_no_reply_at_all_times_out_after_bounded_retries(emulated):
    emu, tt = emulated(Faults(lose_reply={3, 4}))
    tt.open()
    with pytest.raises(DeviceTimeoutError, match="no reply to G1 A45.0000 within 0.5 s .2 tries."):
        tt.move_to(math.radians(45), 0.5)
    tt.close()


def test_disconnect_is_a_clear_device_error(emulated):
    emu, tt = emulated(Faults(disconnect_at=3))
    tt.open()
    with pytest.raises(DeviceError, match="turntable"):
        tt.move_to(math.radians(45), 1.0)
    tt.close()  # closing a dead line raises nothing more


def test_missing_port_is_named():
    tt = SerialTurntable(SerialTurntableConfig(kind="serial", port="/dev/does-not-exist"))
    with pytest.raises(DeviceError, match="cannot open /dev/does-not-exist"):
        tt.open()


@pytest.mark.slow
def test_three_view_scan_through_the_serial_driver(emulated_pty, tmp_path):
    """Views at 0, 120 and 240 degrees (the eight-view merge is tests/test_turntable_scan.py's)."""
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    angles = [0.0, 120.0, 240.0]
    cfg = cfg.model_copy(update={"scan": cfg.scan.model_copy(update={"angles_deg": angles, "stages": []})})
    rig = build_rig(cfg)
    world = rig.backend(SimWorld)
    emu, tt = emulated_pty(reply_timeout_s=2.0, on_move=lambda deg: world.set_turntable_angle(math.radians(deg)))
    rig.turntable = tt  # the production driver, talking to the firmware emulator
    with rig:
        ctl = ScanController(rig, out_dir=tmp_path / "scan", save_frames=False)
        result = ctl.run()
    assert result.status == "complete" and len(result.views) == 3
    assert [c for c, _ in emu.log if c.startswith("G1")] == [proto.move(a) for a in angles]
    world.set_turntable_angle(0.0)
    cam0 = result.cloud.transformed(invert_transform(table_from_camera(ctl.calibration, 0.0)))
    rms = float(np.sqrt(np.mean(world.distance_to_surface(cam0.points) ** 2)))
    print(f"3 views over the serial line: {len(result.cloud)} points, RMS {rms:.3f} mm")
    assert rms < 0.5 and not emu.motor


def test_rig_file_with_the_emulator_url_checks(tmp_path):
    """A rig file can name the emulator as its serial port: `scanner check` opens it."""
    example = yaml.safe_load((CONFIGS / "rig.example.yaml").read_text())

    def serial_table(data):
        data["turntable"] = {"kind": "serial", "port": "simturntable://desk?speed=360",
                             "reply_timeout_s": 1.0}
        data["calibration"] = example["calibration"]  # sim-truth knows no serial table's axis

    res = run_cli("check", "--rig", str(broken_rig(tmp_path, serial_table)))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "turntable" in res.stdout and "scanner-turntable-emulator" in res.stdout
    def misspelt(data):
        serial_table(data)
        data["turntable"]["port"] = "simturntable://desk?sped=1"

    res = run_cli("check", "--rig", str(broken_rig(tmp_path, misspelt)))
    assert res.returncode == 3 and "unknown option 'sped'" in res.stdout
