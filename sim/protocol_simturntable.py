"""pyserial URL handler ``simturntable://NAME[?speed=DEG_PER_S]``: the turntable firmware
emulator in-process, so a rig file can name a serial turntable with no hardware and no
pseudo-terminal (any OS). pyserial finds this module as ``sim.protocol_simturntable``
once ``sim`` is in ``serial.protocol_handler_packages`` (the serial turntable driver
adds it).

Each NAME is one emulator that lives as long as the process, as firmware outlives a
connection; ``register`` installs a prepared one (faults, a hook to the sim world)."""

from __future__ import annotations

import threading
import time
import urllib.parse

import serial

from .turntable_emulator import TurntableEmulator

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


class Serial(serial.SerialBase):
    """The emulator behind pyserial's Serial interface (read with timeouts, write)."""

    def open(self) -> None:
        if self._port is None:
            raise serial.SerialException("port must be configured before it can be used")
        if self.is_open:
            raise serial.SerialException("port already open")
        url = urllib.parse.urlsplit(self.portstr)
        if url.scheme != "simturntable" or not url.netloc:
            raise serial.SerialException(f"expected simturntable://NAME[?speed=DEG_PER_S], got {self.portstr!r}")
        query = urllib.parse.parse_qs(url.query)
        unknown = set(query) - {"speed"}
        if unknown:
            raise serial.SerialException(f"{self.portstr}: unknown option {sorted(unknown)[0]!r} (known: speed)")
        try:
            speed = float(query.get("speed", ["720"])[0])
        except ValueError:
            raise serial.SerialException(f"{self.portstr}: speed must be a number of degrees per second") from None
        with _LOCK:
            emu = _EMULATORS.setdefault(url.netloc, TurntableEmulator(speed_deg_s=speed))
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
