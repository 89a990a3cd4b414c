"""``kind: moderngl``: the projector as a fullscreen OpenGL window (glfw + moderngl).

The window covers the chosen monitor at the monitor's current video mode (which must be
the projector's native resolution: a mode switch or scaling would blur the patterns),
or is an ordinary window on a single-monitor desk (``fullscreen: false``). Patterns are
uploaded once per sequence; ``show`` draws one, swaps buffers with vsync and waits for
the swap to finish. The capture loop then waits the rig's measured display latency
(calibration ``display_latency_s``) before it exposes, so every projector kind, the
sim's and third-party ones included, is synchronised the same way.

An X error (the window destroyed behind its back, a bad drawable) raises DeviceError
from the call that caused it, instead of libX11's exit (drivers.x11_errors).

Esc (or closing the window) stops the scan: the next ``show`` raises ScanAborted, and
the views already captured stay in the session folder.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import moderngl

from scanner.config import RigConfig
from scanner.device_config import ModernGLProjectorConfig
from scanner.errors import ConfigError, DeviceError, DeviceTimeoutError, ScanAborted

from . import glfw_session, x11_errors
from .gl_renderer import PatternRenderer, RendererProjector, compensation_gamma, response_lut


def monitor_name(glfw: Any, monitor: Any) -> str:
    name = glfw.get_monitor_name(monitor)
    return name.decode() if isinstance(name, bytes) else str(name)


def pick_monitor(glfw: Any, wanted: str | int) -> Any:
    """The monitor with index ``wanted``, or whose name is or contains ``wanted``."""
    monitors = list(glfw.get_monitors() or [])
    names = [monitor_name(glfw, m) for m in monitors]
    listing = ", ".join(f"{i} {n!r}" for i, n in enumerate(names)) or "none"
    if isinstance(wanted, int):
        if 0 <= wanted < len(monitors):
            return monitors[wanted]
        raise ConfigError(f"projector.monitor: there is no monitor {wanted} (monitors: {listing}; "
                          "'scanner devices' lists them)")
    exact = [m for m, n in zip(monitors, names) if n == wanted]
    partial = [m for m, n in zip(monitors, names) if wanted.lower() in n.lower()]
    found = exact or partial
    if len(found) == 1:
        return found[0]
    why = "several monitors match" if found else "no monitor is named"
    raise ConfigError(f"projector.monitor: {why} {wanted!r} (monitors: {listing})")


class ModernGLProjector(RendererProjector):
    """Fullscreen or windowed pattern display; see the module docstring."""

    def __init__(self, config: ModernGLProjectorConfig, rig: RigConfig | None = None,
                 backend: None = None) -> None:
        self.config = config
        self.size_wh = (int(config.size_wh[0]), int(config.size_wh[1]))
        self.gamma = compensation_gamma(config, rig)
        self.aborted = False
        self._x_failed = False  # an X error was raised: close does not raise its echoes
        self._glfw: Any = None
        self._window: Any = None
        self._ctx: moderngl.Context | None = None
        self._renderer: PatternRenderer | None = None

    def describe(self) -> str:
        mode = "fullscreen" if self.config.fullscreen else "windowed"
        return f"moderngl projector {self.size_wh[0]}x{self.size_wh[1]} {mode} on monitor {self.config.monitor!r}"

    # -- life cycle (the device base closes what a failed open took)
    def _do_open(self) -> None:
        try:
            glfw = glfw_session.acquire("projector")
        except DeviceError as exc:
            raise DeviceError(f"{exc}; use kind: offscreen when no projector is attached") from None
        self._glfw = glfw
        self._window = self._create_window(glfw)
        glfw.make_context_current(self._window)
        glfw.swap_interval(1 if self.config.vsync else 0)
        glfw.set_key_callback(self._window, self._on_key)
        glfw.set_input_mode(self._window, glfw.CURSOR, glfw.CURSOR_HIDDEN)
        fb = tuple(glfw.get_framebuffer_size(self._window))
        if fb != self.size_wh:
            raise DeviceError(f"projector: the window's framebuffer is {fb[0]}x{fb[1]}, not "
                              f"{self.size_wh[0]}x{self.size_wh[1]} (display scaling?)")
        self._ctx = moderngl.create_context(require=330)
        self._renderer = PatternRenderer(self._ctx, self.size_wh)
        self._renderer.set_lut(response_lut(self.gamma))
        self._clear()
        self._check_x()

    def _create_window(self, glfw: Any) -> Any:
        c = self.config
        w, h = self.size_wh
        glfw.default_window_hints()  # hints outlive a window: start from glfw's defaults
        for hint, value in ((glfw.CONTEXT_VERSION_MAJOR, 3), (glfw.CONTEXT_VERSION_MINOR, 3),
                            (glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE),
                            (glfw.OPENGL_FORWARD_COMPAT, True), (glfw.RESIZABLE, False),
                            (glfw.AUTO_ICONIFY, False), (glfw.SCALE_TO_MONITOR, False)):
            glfw.window_hint(hint, value)
        monitor = pick_monitor(glfw, c.monitor)
        title = "scanner projector"
        if c.fullscreen:
            mode = glfw.get_video_mode(monitor)
            size = (mode.size.width, mode.size.height)
            if size != self.size_wh:
                raise ConfigError(f"projector.size_wh: monitor {c.monitor!r} "
                                  f"({monitor_name(glfw, monitor)}) runs at {size[0]}x{size[1]}, "
                                  f"not {w}x{h}: set size_wh to the projector's native "
                                  "resolution and the display to that mode")
            for hint, value in ((glfw.RED_BITS, mode.bits.red), (glfw.GREEN_BITS, mode.bits.green),
                                (glfw.BLUE_BITS, mode.bits.blue), (glfw.REFRESH_RATE, mode.refresh_rate)):
                glfw.window_hint(hint, value)  # the current mode: no mode switch
            window = glfw.create_window(w, h, title, monitor, None)
        else:
            window = glfw.create_window(w, h, title, None, None)
            if window:
                x, y = glfw.get_monitor_pos(monitor)
                glfw.set_window_pos(window, x, y)
        if not window:
            raise DeviceError("projector: could not create an OpenGL 3.3 window "
                              f"{w}x{h} on monitor {c.monitor!r}")
        return window

    def _do_close(self) -> None:
        glfw = self._glfw
        if glfw is None:
            return
        try:
            if self._window is not None:
                glfw.make_context_current(self._window)  # the GL objects to free are its own
            if self._renderer is not None:
                self._renderer.release()
            if self._ctx is not None:
                self._ctx.release()
            if self._window is not None:
                glfw.destroy_window(self._window)
            self._check_x(closing=True)
        finally:
            glfw_session.release()
            self._glfw = self._window = self._ctx = self._renderer = None
            self._x_failed = False

    # -- patterns
    def _do_show(self, index: int, timeout_s: float) -> float:
        """Draw pattern ``index``, swap (vsync) and return the time the swap finished.

        GL calls cannot be interrupted: a swap that takes longer than ``timeout_s`` (a
        display that stopped refreshing) raises DeviceTimeoutError once it returns."""
        renderer = self._renderer
        self._check_abort()
        t0 = time.monotonic()
        self._glfw.make_context_current(self._window)
        self._ctx.screen.use()
        renderer.draw(index)
        self._glfw.swap_buffers(self._window)
        self._ctx.finish()  # returns once the swap has happened
        t = time.monotonic()
        self._check_x()
        if t - t0 > timeout_s:
            raise DeviceTimeoutError(f"projector: the buffer swap took {t - t0:.3f} s "
                                     f"(timeout {timeout_s} s)")
        self._check_abort()
        return t

    def _check_x(self, closing: bool = False) -> None:
        """An X error since the last check (a destroyed window, a lost display) as DeviceError;
        at close, the errors that follow one already raised are not raised again."""
        display = x11_errors.glfw_display(self._glfw)
        if closing and self._x_failed:
            x11_errors.sync(display)
            x11_errors.take()
            return
        try:
            x11_errors.check("projector", display)
        except DeviceError:
            self._x_failed = True
            raise

    # -- Esc
    def _on_key(self, window: Any, key: int, scancode: int, action: int, mods: int) -> None:
        if key == self._glfw.KEY_ESCAPE and action == self._glfw.PRESS:
            self.aborted = True

    def _check_abort(self) -> None:
        self._glfw.poll_events()
        if self.aborted or self._glfw.window_should_close(self._window):
            self.aborted = True
            raise ScanAborted("scan stopped: Esc in the projector window; the views captured "
                              "so far are kept")

    def _clear(self) -> None:
        self._ctx.screen.use()
        self._ctx.clear(0.0, 0.0, 0.0, 1.0)
        self._glfw.swap_buffers(self._window)

    @contextmanager
    def _active(self) -> Iterator[None]:
        """This window's GL context on this thread (a preview window may have had it)."""
        self._glfw.make_context_current(self._window)
        yield
