"""pyserial URL handler ``simturntable://NAME[?OPTIONS]``: the turntable firmware
emulator in-process, so a rig file can name a serial turntable with no hardware and no
pseudo-terminal (any OS). pyserial finds this module as ``sim.protocol_simturntable``
once ``sim`` is in ``serial.protocol_handler_packages`` (the serial turntable driver
adds it).

OPTIONS (``&``-separated; commands are counted from 0 and the driver's open sends
M115, M17, G90, so its first move is command 3; N,N means a comma-separated list):

- ``speed=DEG_PER_S``  how fast the table turns (> 0; default 720): a move's reply
  comes when the move is done;
- ``garbage=N,N``  noise bytes on the line before the reply to these commands;
- ``lose=N,N``  these commands get no reply at all;
- ``stall=N:S,N:S``  the reply to command N comes S seconds late (later replies wait);
- ``error=N,N``  these commands get ``error: motor stalled``;
- ``disconnect=N``  the line goes dead at command N (unplugged);
- ``deaf=N``  the firmware stops reading at command N: writes time out;
- ``delay=S``  every reply comes S seconds late (slow firmware).

An unknown option or a bad value (``speed=0``, ``lose=x``) fails the open with one line
naming it. Each NAME is one emulator that lives as long as the process, as firmware
outlives a connection: the options configure it when a URL first creates it.
``register`` installs a prepared one (faults, a hook to the sim world)."""

from __future__ import annotations

import math
import threading
import time
import urllib.parse

import serial

from .turntable_emulator import Faults, TurntableEmulator

_EMULATORS: dict[str, TurntableEmulator] = {}
_LOCK = threading.Lock()


def register(name: str, emulator: TurntableEmulator) -> str:
    """Serve ``emulator`` at ``simturntable://name``; returns that URL."""
    with _LOCK:
        _EMULATORS[name] = emulator
    return f"simturntable://{name}"


def forget(name: str) -> None:
    with _LOCK:
        _EMULATORS.pop(name, None)


OPTIONS = ("speed", "garbage", "lose", "stall", "error", "disconnect", "deaf", "delay")


def _count(name: str, text: str) -> int:
    if not text.isdigit():
        raise serial.SerialException(f"{name} takes command numbers (0, 1, ...), not {text!r}")
    return int(text)


def _seconds(name: str, text: str, positive: bool = False) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        bound = "> 0" if positive else ">= 0"
        raise serial.SerialException(f"{name} must be a number {bound}, not {text!r}")
    return value


def parse_options(query: str) -> tuple[float, Faults]:
    """(speed in degrees per second, faults) from a URL's query; SerialException naming
    the option that is unknown, repeated or malformed."""
    try:
        pairs = urllib.parse.parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise serial.SerialException(f"options are NAME=VALUE joined by '&', not {query!r}") from None
    given: dict[str, str] = {}
    for key, value in pairs:
        if key not in OPTIONS:
            raise serial.SerialException(f"unknown option {key!r} (known: {', '.join(OPTIONS)})")
        if key in given:
            raise serial.SerialException(f"option {key!r} is given twice")
        given[key] = value

    def counts(key: str) -> list[int]:
        return [_count(key, v) for v in given[key].split(",")] if key in given else []

    stall = {}
    for item in given["stall"].split(",") if "stall" in given else []:
        n, sep, late = item.partition(":")
        if not sep:
            raise serial.SerialException(f"stall takes COMMAND:SECONDS pairs, not {item!r}")
        stall[_count("stall", n)] = _seconds("stall", late)
    faults = Faults(garbage_before=set(counts("garbage")), lose_reply=set(counts("lose")), stall=stall,
                    error=set(counts("error")),
                    disconnect_at=_count("disconnect", given["disconnect"]) if "disconnect" in given else None,
                    deaf_at=_count("deaf", given["deaf"]) if "deaf" in given else None,
                    delay_s=_seconds("delay", given["delay"]) if "delay" in given else 0.0)
    speed = _seconds("speed (degrees per second)", given["speed"], positive=True) if "speed" in given else 720.0
    return speed, faults


class Serial(serial.SerialBase):
    """The emulator behind pyserial's Serial interface (read with timeouts, write)."""

    def open(self) -> None:
        if self._port is None:
            raise serial.SerialException("port must be configured before it can be used")
        if self.is_open:
            raise serial.SerialException("port already open")
        url = urllib.parse.urlsplit(self.portstr)
        if url.scheme != "simturntable" or not url.netloc:
            raise serial.SerialException(f"expected simturntable://NAME[?OPTIONS], got {self.portstr!r}")
        speed, faults = parse_options(url.query)
        with _LOCK:
            emu = _EMULATORS.setdefault(url.netloc, TurntableEmulator(speed_deg_s=speed, faults=faults))
        if emu.disconnected:
            raise serial.SerialException(f"{self.portstr}: the device is gone")
        self._emu = emu
        self._rx = bytearray()
        self._pending: list[tuple[float, bytes]] = []  # (monotonic time it arrives, bytes)
        self._tx = b""
        self.is_open = True

    def _reconfigure_port(self) -> None:
        """Baud rate and framing mean nothing to an in-process line."""

    def close(self) -> None:
        self.is_open = False

    def _arrive(self) -> float | None:
        """Move replies whose time has come into the receive buffer; when the next comes."""
        now = time.monotonic()
        due = [p for p in self._pending if p[0] <= now]
        for p in due:
            self._rx += p[1]
            self._pending.remove(p)
        return min((t for t, _ in self._pending), default=None)

    def _check(self) -> None:
        if not self.is_open:
            raise serial.PortNotOpenError()
        if self._emu.disconnected:
            raise serial.SerialException("device reports readiness to read but returned no data "
                                         "(device disconnected or multiple access on port?)")

    @property
    def in_waiting(self) -> int:
        self._check()
        self._arrive()
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        self._check()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        while True:
            nxt = self._arrive()
            if len(self._rx) >= size:
                break
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            waits = [t - now for t in (nxt, deadline) if t is not None]
            time.sleep(min([0.05] + [max(0.0, w) for w in waits]))
            self._check()
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def write(self, data: bytes) -> int:
        self._check()
        if self._emu.deaf():  # nobody reads the line: the write blocks until its timeout
            deadline = None if self._write_timeout is None else time.monotonic() + self._write_timeout
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.01 if deadline is None else max(0.0, min(0.05, deadline - time.monotonic())))
                self._check()
            raise serial.SerialTimeoutException("Write timeout")
        self._tx += bytes(data)
        while b"\n" in self._tx:
            raw, self._tx = self._tx.split(b"\n", 1)
            out, delay = self._emu.respond(raw.decode("ascii", "replace"))
            self._check()
            if out is not None:  # firmware answers in order: a late reply holds up the next
                last = self._pending[-1][0] if self._pending else 0.0
                self._pending.append((max(time.monotonic() + delay, last), out))
        return len(data)

    def reset_input_buffer(self) -> None:
        self._check()
        self._rx.clear()

    def reset_output_buffer(self) -> None:
        self._check()
        self._tx = b""
