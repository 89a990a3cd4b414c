"""Whether a window system is reachable (X11 or Wayland), for choosing window or file."""

from __future__ import annotations

import os


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
