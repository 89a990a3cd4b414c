"""Issue 9's driver points: nothing hangs and nothing exits without a clear error.
A serial line that stops reading (write timeout), a turntable that does not answer at
close, the emulator's fault knobs in the ``simturntable://`` URL (through ``scanner
check``), and X errors from the window drivers turned into DeviceError."""

from __future__ import annotations

import math
import os
import time
import tty

import pytest
import serial
import yaml

from drivers.serial_turntable import SerialTurntable
from scanner.config import SerialTurntableConfig
from scanner.errors import DeviceError, DeviceTimeoutError
from sim import protocol_simturntable
from sim.protocol_simturntable import parse_options
from sim.turntable_emulator import Faults, TurntableEmulator

from .conftest import CONFIGS
from .test_config_errors import broken_rig, run_cli


def table(port: str, reply_timeout_s: float = 0.3) -> SerialTurntable:
    return SerialTurntable(SerialTurntableConfig(kind="serial", port=port, reply_timeout_s=reply_timeout_s))


# ------------------------------------------------------------------ write timeout
def test_a_line_nobody_reads_times_out_on_write():
    """A pty whose other end stops reading: once its buffer is full a write blocks."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    filler = os.open(path, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY)
    try:
        # fill the line's buffers to the last byte, as a turntable that stopped reading
        # does; the kernel moves data between its pty buffers after a write returns, so
        # fill again after a pause until nothing more goes in
        for _ in range(50):
            taken = 0
            for chunk in (b"x" * 4096, b"x"):
                while True:
                    try:
                        taken += os.write(filler, chunk)
                    except BlockingIOError:
                        break
            if taken == 0:
                break
            time.sleep(0.02)
        tt = table(path)
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeoutError, match=r"could not send M115 within 0.3 s .*power and cable"):
            tt.open()
        assert time.monotonic() - t0 < 1.0 and not tt.is_open
    finally:
        for fd in (filler, slave, master):
            os.close(fd)


def _url(name: str, faults: Faults) -> str:
    return protocol_simturntable.register(name, TurntableEmulator(speed_deg_s=7200.0, faults=faults))


def test_a_deaf_turntable_times_out_on_write_and_its_close_is_bounded_and_clear():
    url = _url("deaf-test", Faults(deaf_at=3))
    try:
        tt = table(url)
        tt.open()
        with pytest.raises(DeviceTimeoutError, match=r"could not send G1 A45.0000 within 0.3 s"):
            tt.move_to(math.radians(45), 1.0)
        t0 = time.monotonic()
        with pytest.raises(DeviceError, match=r"did not answer the motor-off command \(M18\) within "
                                              r"0.3 s: the motor may still be on; check the turntable's "
                                              r"power and cable"):
            tt.close()
        assert time.monotonic() - t0 < 0.6 and not tt.is_open
    finally:
        protocol_simturntable.forget("deaf-test")


@pytest.mark.parametrize("transport", ["pty", "url"])
def test_a_stalled_turntable_closes_quickly_with_one_clear_error(transport):
    emu = TurntableEmulator(speed_deg_s=7200.0, faults=Faults(stall={3: 30.0}))
    port = emu.start() if transport == "pty" else protocol_simturntable.register("stall-test", emu)
    try:
        tt = table(port)
        tt.open()
        with pytest.raises(DeviceTimeoutError, match="no reply to G1 A45.0000"):
            tt.move_to(math.radians(45), 0.3)
        t0 = time.monotonic()
        with pytest.raises(DeviceError) as err:
            tt.close()
        assert time.monotonic() - t0 < 0.6 and not tt.is_open
        assert str(err.value) == (f"turntable on {port} did not answer the motor-off command (M18) "
                                  "within 0.3 s: the motor may still be on; check the turntable's "
                                  "power and cable")
    finally:
        if transport == "pty":
            emu._stop.set()  # its thread sleeps out the stall: let it go without waiting
            emu._hang_up()
            os.close(emu._slave)
        else:
            protocol_simturntable.forget("stall-test")


# ------------------------------------------------------------------ URL fault knobs
def test_url_options_become_emulator_faults():
    speed, f = parse_options("speed=90&garbage=3,5&lose=4&stall=3:0.5,6:2&error=7&disconnect=9"
                             "&deaf=8&delay=0.01")
    assert speed == 90.0
    assert (f.garbage_before, f.lose_reply, f.stall, f.error) == ({3, 5}, {4}, {3: 0.5, 6: 2.0}, {7})
    assert (f.disconnect_at, f.deaf_at, f.delay_s) == (9, 8, 0.01)
    assert parse_options("") == (720.0, Faults())


@pytest.mark.parametrize("query, message", [
    ("speed=0", "speed (degrees per second) must be a number > 0, not '0'"),
    ("speed=-5", "speed (degrees per second) must be a number > 0, not '-5'"),
    ("speed=fast", "speed (degrees per second) must be a number > 0, not 'fast'"),
    ("speed=", "must be a number > 0, not ''"),
    ("speed=nan", "must be a number > 0, not 'nan'"),
    ("lose=x", "lose takes command numbers (0, 1, ...), not 'x'"),
    ("garbage=-1", "garbage takes command numbers"),
    ("stall=3", "stall takes COMMAND:SECONDS pairs, not '3'"),
    ("stall=3:-1", "stall must be a number >= 0, not '-1'"),
    ("delay=soon", "delay must be a number >= 0, not 'soon'"),
    ("speed=1&speed=2", "option 'speed' is given twice"),
    ("stal=3:1", "unknown option 'stal' (known: speed, garbage, lose, stall, error, disconnect, deaf, delay)"),
    ("speed", "options are NAME=VALUE joined by '&', not 'speed'"),
])
def test_bad_url_options_are_named(query, message):
    with pytest.raises(serial.SerialException) as err:
        parse_options(query)
    assert message in str(err.value)


def _check(tmp_path, port: str):
    example = yaml.safe_load((CONFIGS / "rig.example.yaml").read_text())

    def serial_table(data):
        data["turntable"] = {"kind": "serial", "port": port, "reply_timeout_s": 0.5}
        data["calibration"] = example["calibration"]  # sim-truth knows no serial table's axis

    t0 = time.monotonic()
    res = run_cli("check", "--rig", str(broken_rig(tmp_path, serial_table)))
    return res, time.monotonic() - t0


@pytest.mark.parametrize("port, line", [
    ("simturntable://desk?speed=0", "turntable: cannot open simturntable://desk?speed=0: speed (degrees "
                                    "per second) must be a number > 0, not '0'"),
    ("simturntable://desk?lose=0,1", "turntable: no reply to M115 within 0.5 s (2 tries)"),
    ("simturntable://desk?deaf=1", "turntable: could not send M17 within 0.5 s (the turntable does not "
                                   "read: check its power and cable)"),
    ("simturntable://desk?stall=3:30", "did not answer the motor-off command (M18) within 0.5 s"),
    ("simturntable://desk?error=1", "turntable: M17: motor stalled"),
])
def test_scanner_check_reports_each_url_fault_in_one_line(tmp_path, port, line):
    res, took = _check(tmp_path, port)
    assert res.returncode == 3, res.stdout + res.stderr
    assert line in res.stdout.replace("\n", " ") or line in res.stdout, res.stdout
    assert "Traceback" not in res.stdout + res.stderr
    assert "scanner: error: 1 device(s) failed" in res.stdout + res.stderr
    print(f"{port}: reported in {took:.2f} s")


# ------------------------------------------------------------------ X errors
_X_PROVOKE = r'''
import ctypes, json, sys
import numpy as np
from drivers import x11_errors
from scanner.errors import DeviceError

x11 = ctypes.CDLL("libX11.so.6")
x11.XOpenDisplay.restype = ctypes.c_void_p
x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
for f in ("XMapWindow", "XDestroyWindow"):
    getattr(x11, f).argtypes = [ctypes.c_void_p, ctypes.c_ulong]
x11.XSync.argtypes = [ctypes.c_void_p, ctypes.c_int]
caught = {}

def attempt(name, fn):
    try:
        fn()
        caught[name] = None
    except DeviceError as exc:
        caught[name] = str(exc)

if sys.argv[1] == "bare":  # libX11's own handler: the process ends here
    dpy = x11.XOpenDisplay(None)
    x11.XMapWindow(dpy, 0x1fffff0)
    x11.XSync(dpy, 0)
    print("still running")
    sys.exit(0)

x11_errors.install()
dpy = x11.XOpenDisplay(None)
x11.XMapWindow(dpy, 0x1fffff0)  # no such window
attempt("request", lambda: x11_errors.check("test", dpy))

from scanner.codecs import GrayCodeCodec
from scanner.config import ModernGLProjectorConfig
from drivers.window_projector import ModernGLProjector
from drivers.preview_window import PreviewWindow

proj = ModernGLProjector(ModernGLProjectorConfig(kind="moderngl", monitor=0, size_wh=(640, 480),
                                                 fullscreen=False))
proj.open()
proj.load(GrayCodeCodec().generate((640, 480)))
proj.show(0, 2.0)
glfw = proj._glfw
x11.XDestroyWindow(glfw.get_x11_display(), glfw.get_x11_window(proj._window))  # behind its back
attempt("projector", lambda: proj.show(1, 2.0))
attempt("projector close", proj.close)

preview = PreviewWindow()
image = np.zeros((60, 80), np.uint8)
preview.show(image)
x11.XDestroyWindow(glfw.get_x11_display(), glfw.get_x11_window(preview._window))
attempt("preview", lambda: preview.show(image))
try:
    preview.close()
except DeviceError:
    pass
print(json.dumps(caught))
'''


def _provoke(mode: str):
    import subprocess
    import sys

    from .conftest import ROOT

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", _X_PROVOKE, mode], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def test_x_errors_become_device_errors_not_an_exit(xvfb):
    import json

    bare = _provoke("bare")  # what happened before: libX11 ends the process, no Python error
    assert bare.returncode == 1 and "still running" not in bare.stdout
    assert "X Error of failed request" in bare.stderr
    res = _provoke("drivers")
    assert res.returncode == 0, res.stdout + res.stderr
    caught = json.loads(res.stdout.strip().splitlines()[-1])
    assert caught["request"].startswith("test: X error BadWindow (invalid Window parameter) in "
                                        "X_MapWindow (resource 0x1fffff0)")
    assert caught["projector"].startswith("projector: X error BadDrawable")
    assert "the window system refused a request" in caught["projector"]
    assert caught["projector close"] is None  # the echoes of a reported error are not raised again
    assert caught["preview"].startswith("preview window: X error Bad")
