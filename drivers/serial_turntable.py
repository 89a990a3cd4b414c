"""SerialTurntable: a turntable on a serial line (docs/turntable-protocol.md).

The device *has* a connection (any pyserial port path or URL). Every reply has a
timeout; commands that are safe to repeat are retried a bounded number of times; noise
lines are skipped a bounded number of times; an error reply raises at once. Writes have
a timeout too (a turntable that stops reading fills the line's buffer): one that does
not finish raises DeviceTimeoutError. The motor is disabled on close, bounded by the
reply timeout: a turntable that does not answer then is one clear DeviceError (check
its power and cable), and the port is closed in ``finally`` either way."""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import serial

from scanner.config import RigConfig
from scanner.device import TurntableBase
from scanner.device_config import SerialTurntableConfig
from scanner.errors import DeviceError, DeviceTimeoutError
from scanner.plugins import SERIAL_URL_HANDLERS

from . import turntable_protocol as proto

MAX_NOISE_LINES = 5


def _connect(url: str, baudrate: int, timeout: float) -> Any:
    """The pyserial port for ``url``; reads and writes time out after ``timeout`` s."""
    for package in SERIAL_URL_HANDLERS:  # simturntable://NAME: the firmware emulator
        if package not in serial.protocol_handler_packages:
            serial.protocol_handler_packages.append(package)
    return serial.serial_for_url(url, baudrate=baudrate, timeout=timeout, write_timeout=timeout)


class SerialTurntable(TurntableBase):
    """The turntable firmware on a serial line; see the module docstring."""

    def __init__(self, config: SerialTurntableConfig, rig: RigConfig | None = None,
                 backend: None = None, connect: Callable[..., Any] = _connect) -> None:
        self.config = config
        self._connect = connect
        self._port = None
        self.firmware = ""

    def describe(self) -> str:
        firmware = f" ({self.firmware})" if self.firmware else ""
        return f"serial turntable on {self.config.port}{firmware}"

    def _do_open(self) -> None:
        try:
            self._port = self._connect(self.config.port, self.config.baudrate, self.config.reply_timeout_s)
        except Exception as exc:  # noqa: BLE001 - pyserial raises several kinds
            raise DeviceError(f"turntable: cannot open {self.config.port}: {exc}") from None
        try:
            self.firmware = self._exchange(proto.identify(), retries=1).message
            self._exchange(proto.enable())
            self._exchange(proto.absolute())
        except BaseException:
            self._close_port()  # no motor to disable: close() finds the line closed
            raise

    def _do_close(self) -> None:
        if self._port is None:  # never opened, or the line died
            return
        try:
            self._exchange(proto.disable())  # the table turns freely, the motor cools
        except DeviceTimeoutError:
            raise DeviceError(f"turntable on {self.config.port} did not answer the motor-off command "
                              f"({proto.disable()}) within {self.config.reply_timeout_s:g} s: the motor "
                              "may still be on; check the turntable's power and cable") from None
        finally:
            self._close_port()

    def _do_move_to(self, angle_rad: float, timeout_s: float) -> float:
        target = math.degrees(angle_rad)

        def for_this_move(r: proto.Reply) -> bool:  # a late reply to an earlier move is not
            return r.angle_deg is None or abs(r.angle_deg - target) < 0.5

        reply = self._exchange(proto.move(target), timeout_s=timeout_s, retries=1, accept=for_this_move)
        if reply.angle_deg is None:
            reply = self._exchange(proto.position(), retries=1)
        if reply.angle_deg is None:
            raise DeviceError("turntable: the firmware does not report its angle")
        return math.radians(reply.angle_deg)

    def position(self) -> float:
        """The angle the firmware reports (radians)."""
        self._require_open()
        return math.radians(self._exchange(proto.position(), retries=1).angle_deg)

    # ------------------------------------------------------------ the line
    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 - closing a dead line
                pass

    def _drop_unsent(self) -> None:
        """Forget the part of a command still queued, so no later one is glued to it."""
        try:
            self._port.reset_output_buffer()
        except Exception:  # noqa: BLE001 - the line may be dead as well
            pass

    def _exchange(self, command: str, timeout_s: float | None = None, retries: int = 0,
                  accept: Callable[[proto.Reply], bool] = lambda r: True) -> proto.Reply:
        """Send one command and wait for its reply; ``retries`` more tries on a timeout.
        Replies that ``accept`` refuses (late ones to an earlier command) are skipped."""
        if self._port is None:  # open, but an earlier exchange found the line dead
            raise DeviceError(f"turntable: the line to {self.config.port} is closed (it was "
                              "disconnected); close the rig and open it again")
        timeout_s = timeout_s or self.config.reply_timeout_s
        for attempt in range(retries + 1):
            try:
                self._port.reset_input_buffer()  # no stray late reply is read as this one's
                self._port.write((command + "\n").encode("ascii"))
                reply = self._read_reply(command, timeout_s, accept)
            except DeviceError:
                raise
            except serial.SerialTimeoutException:  # the turntable stopped reading
                self._drop_unsent()
                raise DeviceTimeoutError(f"turntable: could not send {command} within "
                                         f"{self.config.reply_timeout_s:g} s (the turntable does not "
                                         "read: check its power and cable)") from None
            except Exception as exc:  # noqa: BLE001 - OSError, serial.SerialException and kin
                self._close_port()  # the line is dead: close() has nothing left to say to it
                raise DeviceError(f"turntable disconnected ({command}): {exc}") from None
            if reply is not None:
                return reply
        raise DeviceTimeoutError(f"turntable: no reply to {command} within {timeout_s:.1f} s "
                                 f"({retries + 1} tries)")

    def _read_reply(self, command: str, timeout_s: float, accept) -> proto.Reply | None:
        deadline = time.monotonic() + timeout_s
        noise = 0
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._port.timeout = left
            raw = self._port.readline()
            if not raw:
                return None
            if not raw.endswith(b"\n"):
                return None  # a partial line: the reply did not finish in time
            try:
                reply = proto.parse_reply(raw.decode("ascii", "replace"))
            except proto.ProtocolError:
                noise += 1
                if noise > MAX_NOISE_LINES:
                    raise DeviceError(f"turntable: only noise in reply to {command}: check baud "
                                      "rate and cable") from None
                continue
            if not reply.ok:
                raise DeviceError(f"turntable: {command}: {reply.message}")
            if not accept(reply):
                noise += 1
                continue
            return reply
