"""``kind: offscreen``: the window projector's renderer drawing into an off-screen
framebuffer of a standalone (EGL) OpenGL context. It needs no display and records what
it showed, so it stands in for a projector that is not attached, and tests check the
real shader path pixel for pixel through it."""

from __future__ import annotations

import time

import moderngl
import numpy as np

from scanner.config import RigConfig
from scanner.device_config import OffscreenProjectorConfig
from scanner.errors import DeviceTimeoutError

from .gl_context import standalone_context
from .gl_renderer import PatternRenderer, RendererProjector, compensation_gamma, response_lut


class OffscreenProjector(RendererProjector):
    """Renders each shown pattern off screen; ``shown`` lists (pattern index, time) and
    ``last_image`` is the frame buffer read back after the latest ``show``."""

    def __init__(self, config: OffscreenProjectorConfig, rig: RigConfig | None = None,
                 backend: None = None) -> None:
        self.config = config
        self.size_wh = (int(config.size_wh[0]), int(config.size_wh[1]))
        self.gamma = compensation_gamma(config, rig)
        self.shown: list[tuple[int, float]] = []
        self.last_image: np.ndarray | None = None
        self._ctx: moderngl.Context | None = None
        self._fbo: moderngl.Framebuffer | None = None
        self._renderer: PatternRenderer | None = None

    def describe(self) -> str:
        return f"off-screen projector {self.size_wh[0]}x{self.size_wh[1]} ({self.config.backend})"

    def _do_open(self) -> None:
        self._ctx = ctx = standalone_context(self.config.backend)
        with ctx:  # current only while in use: a thread may hold one GL context at a
            # time across EGL and GLX, and a window projector may come next
            self._fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer(self.size_wh, 4)])
            self._renderer = PatternRenderer(ctx, self.size_wh)
            self._renderer.set_lut(response_lut(self.gamma))

    def _do_close(self) -> None:
        """Also after a failed open: frees what it took."""
        ctx = self._ctx
        if ctx is None:
            return
        try:
            with ctx:
                if self._renderer is not None:
                    self._renderer.release()
                if self._fbo is not None:
                    self._fbo.release()
        finally:
            ctx.release()
            self._ctx = self._fbo = self._renderer = None

    def _active(self) -> moderngl.Context:
        return self._ctx  # as a context manager: current while in use, released after

    def _do_show(self, index: int, timeout_s: float) -> float:
        renderer = self._renderer
        t0 = time.monotonic()
        with self._active():
            self._fbo.use()
            renderer.draw(index)
            self.last_image = renderer.read(self._fbo)  # waits for the draw to finish
        t = time.monotonic()
        if t - t0 > timeout_s:
            raise DeviceTimeoutError(f"projector: drawing pattern {index} took {t - t0:.3f} s "
                              f"(timeout {timeout_s} s)")
        self.shown.append((index, t))
        return t

