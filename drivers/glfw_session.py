"""One glfw library session per process, shared by the projector and preview windows:
glfw.init() on the first acquire, glfw.terminate() when the last window is closed (a
terminate would destroy every other window too). The X error handler of
drivers.x11_errors is installed with it, so an X error becomes a DeviceError."""

from __future__ import annotations

import threading
from typing import Any

from scanner.display import has_display
from scanner.errors import DeviceError

from . import x11_errors

_lock = threading.Lock()
_users = 0


def acquire(what: str) -> Any:
    """The initialised glfw module; DeviceError naming ``what`` when there is no display."""
    global _users
    try:
        import glfw
    except ImportError as exc:
        raise DeviceError(f"{what}: glfw is not available ({exc})") from None
    if not has_display():
        raise DeviceError(f"{what}: no display (DISPLAY is not set)")
    with _lock:
        if _users == 0:
            x11_errors.install()  # before glfw opens its X connection
            if not glfw.init():
                raise DeviceError(f"{what}: the window system did not start")
        _users += 1
    return glfw


def release() -> None:
    global _users
    import glfw

    with _lock:
        _users = max(0, _users - 1)
        if _users == 0:
            glfw.terminate()  # closes glfw's X connection
            x11_errors.take()  # errors of the teardown: no window is left to blame
