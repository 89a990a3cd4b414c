"""Clocks: the time base of a device's timestamps (``show`` returns one, ``grab`` takes
one). Real devices use the monotonic clock; the sim's devices share a SimClock that
advances only when they model time passing (an exposure, a wait, a turn of the table),
so a simulated scan never sleeps and its timing is a pure function of what it did."""

from __future__ import annotations

import threading
import time
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """Seconds on one time base: ``now`` and the two ways of letting time pass."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...

    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """The real clock (``time.monotonic``); sleeping blocks."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)

    def sleep_until(self, t: float) -> None:
        self.sleep(t - time.monotonic())

    def __repr__(self) -> str:
        return "MonotonicClock()"


MONOTONIC = MonotonicClock()


class SimClock:
    """Simulated seconds (from ``start``, default 0): time passes only when told to, at
    once, and never runs backwards. Thread-safe."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def advance_to(self, t: float) -> float:
        """Move to time ``t`` if it is later than now; returns the time now."""
        with self._lock:
            self._t = max(self._t, float(t))
            return self._t

    def sleep(self, seconds: float) -> None:
        with self._lock:
            self._t += max(0.0, float(seconds))

    def sleep_until(self, t: float) -> None:
        self.advance_to(t)

    def __repr__(self) -> str:
        return f"SimClock(now={self.now():.6f})"


def device_clock(device: Any) -> Clock:
    """The clock of ``device``'s timestamps: its ``clock`` attribute, else the monotonic
    clock (a duck-typed driver without one stamps with ``time.monotonic``)."""
    clock = getattr(device, "clock", None)
    return clock if isinstance(clock, Clock) else MONOTONIC
