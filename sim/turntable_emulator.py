"""Turntable firmware emulator: the line protocol of docs/turntable-protocol.md behind a
pseudo-terminal (``start``) or the pyserial URL ``simturntable://NAME`` (see
sim/protocol_simturntable.py), so the production SerialTurntable driver is what the
tests exercise. Fault knobs make it misbehave on chosen commands (counted from 0: the
driver's open sends M115, M17, G90, so its first move is command 3)."""

from __future__ import annotations

import os
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Callable


@dataclass
class Faults:
    garbage_before: set[int] = field(default_factory=set)  # noise bytes before the reply
    lose_reply: set[int] = field(default_factory=set)  # the reply never comes
    stall: dict[int, float] = field(default_factory=dict)  # the reply comes this late (s)
    error: set[int] = field(default_factory=set)  # 'error: motor stalled' instead
    disconnect_at: int | None = None  # the line goes dead at this command
    deaf_at: int | None = None  # the firmware stops reading at this command (writes time out)
    delay_s: float = 0.0  # every reply comes this late (slow firmware)


class TurntableEmulator:
    """Firmware state (motor, mode, angle) and its replies; ``on_move`` hears each move."""

    def __init__(self, speed_deg_s: float = 720.0, faults: Faults | None = None,
                 on_move: Callable[[float], None] | None = None) -> None:
        if not speed_deg_s > 0:  # a table that never arrives: a division by zero below
            raise ValueError(f"turntable emulator: speed must be > 0 degrees per second, not {speed_deg_s}")
        self.speed = speed_deg_s
        self.faults = faults or Faults()
        self.on_move = on_move
        self.angle = 0.0
        self.motor = False
        self.absolute = True
        self.count = 0
        self.log: list[tuple[str, str | None]] = []  # (command, reply) in order
        self.disconnected = False
        self._busy_s = 0.0  # how long the command being answered keeps the firmware busy
        self._master: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # ------------------------------------------------------------ the firmware
    def handle(self, line: str) -> str:
        words = line.strip().upper().split()
        if not words:
            return "error: garbled"
        cmd, args = words[0], {w[0]: w[1:] for w in words[1:] if w}
        if cmd == "M115":
            return "ok FIRMWARE:scanner-turntable-emulator 1.0"
        if cmd == "M17":
            self.motor = True
            return "ok"
        if cmd == "M18":
            self.motor = False
            return "ok"
        if cmd in ("G90", "G91"):
            self.absolute = cmd == "G90"
            return "ok"
        if cmd == "M114":
            return f"ok A{self.angle:.3f}"
        if cmd == "G28":
            self._turn_to(0.0)
            return "ok A0.000"
        if cmd == "G1":
            if not self.motor:
                return "error: motor disabled"
            try:
                target = float(args["A"])
            except (KeyError, ValueError):
                return "error: G1 needs A<degrees>"
            self._turn_to(target if self.absolute else self.angle + target)
            return f"ok A{self.angle:.3f}"
        return f"error: unknown command {cmd}"

    def _turn_to(self, target: float) -> None:
        self._busy_s += abs(target - self.angle) / self.speed  # the reply comes after the move
        self.angle = target
        if self.on_move is not None:
            self.on_move(self.angle)

    # ------------------------------------------------------------ the serial line
    def start(self) -> str:
        """Serve on a new pseudo-terminal; returns the path a driver opens."""
        master, slave = os.openpty()
        tty.setraw(slave)
        self._master, self._slave = master, slave
        self._thread = threading.Thread(target=self._serve, name="turntable-emulator", daemon=True)
        self._thread.start()
        return os.ttyname(slave)

    def stop(self) -> None:
        self._stop.set()
        self._hang_up()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if getattr(self, "_slave", None) is not None:
            os.close(self._slave)
            self._slave = None

    def _hang_up(self) -> None:
        if self._master is not None:
            try:
                os.close(self._master)
            except OSError:
                pass
            self._master = None

    def _serve(self) -> None:
        import select

        buf = b""
        while not self._stop.is_set():
            fd = self._master
            if fd is None:
                return
            if self.deaf():  # the line's buffer fills; the driver's writes time out
                time.sleep(0.05)
                continue
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
                if not ready:
                    continue
                chunk = os.read(fd, 1024)
            except (OSError, ValueError):  # hung up meanwhile
                return
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                self._answer(raw.decode("ascii", "replace"))

    def deaf(self) -> bool:
        """Whether the firmware has stopped reading its line."""
        return self.faults.deaf_at is not None and self.count >= self.faults.deaf_at

    def respond(self, line: str) -> tuple[bytes | None, float]:
        """The bytes the firmware sends back for one command line (None: no reply) and
        how long after the command they come. Sets ``disconnected`` when the line dies."""
        n = self.count
        self.count += 1
        f = self.faults
        if self.disconnected or (f.disconnect_at is not None and n >= f.disconnect_at):
            self.log.append((line.strip(), None))
            self.disconnected = True
            return None, 0.0
        self._busy_s = 0.0
        reply = "error: motor stalled" if n in f.error else self.handle(line)
        if n in f.lose_reply:
            self.log.append((line.strip(), None))
            return None, 0.0
        delay = self._busy_s + f.stall.get(n, 0.0) + f.delay_s
        out = (b"\x00\xfe#!~garbage\n" if n in f.garbage_before else b"") + reply.encode() + b"\n"
        self.log.append((line.strip(), reply))
        return out, delay

    def _answer(self, line: str) -> None:
        out, delay = self.respond(line)
        if self.disconnected:
            self._hang_up()
            return
        if out is None:
            return
        time.sleep(delay)
        fd = self._master
        if fd is not None:
            try:
                os.write(fd, out)
            except OSError:
                pass
