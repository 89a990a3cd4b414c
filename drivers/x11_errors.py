"""X errors from the window drivers as a DeviceError instead of a silent exit.

libX11's default error handler prints "X Error of failed request" and exits the process
(status 1): no finally block runs, no device is closed, the CLI prints no error line.
``install`` replaces it (ctypes, ``XSetErrorHandler``) with one that only records the
error; ``check`` (called by the projector and preview windows after their window-system
calls) waits for the server to answer what was sent so far (``XSync``) and raises
DeviceError naming the failed request. The handler is process-wide; glfw's own handler,
which it installs around some of its calls, restores the previous one, and ``check``
installs ours again in case a library reset it. Without libX11 (Wayland only, macOS)
both are no-ops."""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
from typing import Any

from scanner.errors import DeviceError


class _XErrorEvent(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("display", ctypes.c_void_p), ("resourceid", ctypes.c_ulong),
                ("serial", ctypes.c_ulong), ("error_code", ctypes.c_ubyte),
                ("request_code", ctypes.c_ubyte), ("minor_code", ctypes.c_ubyte)]


_HANDLER_TYPE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(_XErrorEvent))
_lock = threading.Lock()
_errors: list[str] = []  # described errors not yet raised
_state: dict[str, Any] = {}  # "lib": libX11 (or None: none here), "handler": our callback


def _lib() -> Any:
    if "lib" not in _state:
        name = ctypes.util.find_library("X11") or "libX11.so.6"
        try:
            lib = ctypes.CDLL(name)  # the same libX11 glfw and GLX use (one per process)
        except OSError:
            lib = None
        if lib is not None:
            lib.XSetErrorHandler.restype = ctypes.c_void_p
            lib.XSetErrorHandler.argtypes = [ctypes.c_void_p]
            lib.XSync.argtypes = [ctypes.c_void_p, ctypes.c_int]
            lib.XGetErrorText.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
            lib.XGetErrorDatabaseText.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p,
                                                  ctypes.c_char_p, ctypes.c_char_p, ctypes.c_int]
        _state["lib"] = lib
    return _state["lib"]


def _describe(lib: Any, display: int, event: _XErrorEvent) -> str:
    text = ctypes.create_string_buffer(256)
    lib.XGetErrorText(display, event.error_code, text, len(text))
    request = ctypes.create_string_buffer(128)
    code = str(event.request_code).encode()
    lib.XGetErrorDatabaseText(display, b"XRequest", code, b"request " + code, request, len(request))
    return (f"X error {text.value.decode(errors='replace')} in {request.value.decode(errors='replace')} "
            f"(resource 0x{event.resourceid:x})")


def _on_error(display: int, event_p: Any) -> int:
    """Called by libX11 on whatever thread read the error; records it, never raises."""
    try:
        message = _describe(_state["lib"], display, event_p.contents)
    except Exception:  # noqa: BLE001 - a C callback must not raise
        message = "X error"
    with _lock:
        _errors.append(message)
    return 0


def install() -> bool:
    """Record X errors instead of exiting; whether libX11 is there to do it."""
    lib = _lib()
    if lib is None:
        return False
    with _lock:
        if "handler" not in _state:
            _state["handler"] = _HANDLER_TYPE(_on_error)  # kept: libX11 holds a bare pointer
        lib.XSetErrorHandler(ctypes.cast(_state["handler"], ctypes.c_void_p))
    return True


def take() -> list[str]:
    """The X errors recorded since the last call (and forget them)."""
    with _lock:
        out, _errors[:] = list(_errors), []
    return out


def sync(display: int | None) -> None:
    """Wait until the server has answered every request sent on ``display`` (its errors,
    if any, are then recorded)."""
    lib = _lib()
    if lib is not None and display:
        lib.XSync(display, 0)


def check(what: str, display: int | None = None) -> None:
    """Raise DeviceError for any X error recorded so far; with ``display`` (an Xlib
    ``Display*``) first wait until the server has answered every request sent on it."""
    lib = _lib()
    if lib is None:
        return
    install()
    sync(display)
    errors = take()
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise DeviceError(f"{what}: {errors[0]}{more}: the window system refused a request "
                          "(was the window closed, or the display lost?)")


def glfw_display(glfw: Any) -> int | None:
    """glfw's Xlib ``Display*`` where glfw runs on X11; None elsewhere."""
    try:
        if hasattr(glfw, "get_platform") and glfw.get_platform() != glfw.PLATFORM_X11:
            return None
        return glfw.get_x11_display() or None
    except Exception:  # noqa: BLE001 - Wayland or macOS glfw, or an older pyglfw
        return None
