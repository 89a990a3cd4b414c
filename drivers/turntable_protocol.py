"""The turntable line protocol (docs/turntable-protocol.md): encode commands, parse
replies. No I/O, so every exchange can be tested exactly."""

from __future__ import annotations

import re
from dataclasses import dataclass

_ANGLE = re.compile(r"\bA(-?\d+(?:\.\d*)?)", re.IGNORECASE)


@dataclass(frozen=True)
class Reply:
    ok: bool
    angle_deg: float | None = None
    message: str = ""


class ProtocolError(ValueError):
    """A line that is not a reply of this protocol."""


def identify() -> str:
    return "M115"


def enable() -> str:
    return "M17"


def disable() -> str:
    return "M18"


def absolute() -> str:
    return "G90"


def relative() -> str:
    return "G91"


def home() -> str:
    return "G28"


def position() -> str:
    return "M114"


def move(angle_deg: float, speed_deg_s: float | None = None) -> str:
    cmd = f"G1 A{angle_deg:.4f}"
    return cmd + (f" F{speed_deg_s:.3f}" if speed_deg_s else "")


def parse_reply(line: str) -> Reply:
    """``ok [A<deg>] [...]`` or ``error: <message>``; anything else is a ProtocolError."""
    text = line.strip()
    low = text.lower()
    if low == "ok" or low.startswith("ok "):
        m = _ANGLE.search(text[2:])
        return Reply(True, float(m.group(1)) if m else None, text[2:].strip())
    if low.startswith("error:"):
        return Reply(False, None, text[6:].strip())
    raise ProtocolError(f"not a reply: {text[:40]!r}")
