"""A preview window (glfw + moderngl, the projector's window stack) that shows an image
scaled to fit: what the camera saw at a calibration pose, with the detected board and
the coverage so far. An X error raises DeviceError (drivers.x11_errors), not an exit."""

from __future__ import annotations

from typing import Any

import moderngl
import numpy as np

from scanner.errors import DeviceError

from . import glfw_session, x11_errors

_VERTEX = """
#version 330
out vec2 uv;
void main() {
    vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
    uv = vec2((p.x + 1.0) * 0.5, (1.0 - p.y) * 0.5);  // image row 0 at the top
    gl_Position = vec4(p, 0.0, 1.0);
}
"""

_FRAGMENT = """
#version 330
uniform sampler2D image;
in vec2 uv;
out vec4 color;
void main() { color = vec4(texture(image, uv).rgb, 1.0); }
"""


def fit(size_wh: tuple[int, int], limit_wh: tuple[int, int]) -> tuple[int, int]:
    """``size_wh`` scaled down (never up) to fit ``limit_wh``, aspect kept."""
    s = min(1.0, limit_wh[0] / size_wh[0], limit_wh[1] / size_wh[1])
    return max(1, round(size_wh[0] * s)), max(1, round(size_wh[1] * s))


class PreviewWindow:
    """Opens on the first ``show``, sized to the image (scaled down to fit the monitor);
    the user may resize it, the image keeps its aspect."""

    def __init__(self, title: str = "scanner calibration preview") -> None:
        self.title = title
        self.size_wh: tuple[int, int] | None = None
        self._glfw: Any = None
        self._window: Any = None
        self._ctx: moderngl.Context | None = None
        self._program = self._vao = self._texture = None

    def _open(self, image_wh: tuple[int, int]) -> None:
        glfw = glfw_session.acquire("preview window")
        self._glfw = glfw
        try:
            glfw.default_window_hints()  # not the projector window's hints
            for hint, value in ((glfw.CONTEXT_VERSION_MAJOR, 3), (glfw.CONTEXT_VERSION_MINOR, 3),
                                (glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE),
                                (glfw.OPENGL_FORWARD_COMPAT, True), (glfw.RESIZABLE, True),
                                (glfw.SCALE_TO_MONITOR, False), (glfw.FOCUSED, False)):
                glfw.window_hint(hint, value)
            monitor = glfw.get_primary_monitor()
            mode = glfw.get_video_mode(monitor) if monitor else None
            limit = (mode.size.width, mode.size.height) if mode else (1280, 800)
            self.size_wh = fit(image_wh, limit)
            self._window = glfw.create_window(*self.size_wh, self.title, None, None)
            if not self._window:
                raise DeviceError("preview window: could not create an OpenGL 3.3 window")
            glfw.set_window_pos(self._window, 0, 0)
            glfw.make_context_current(self._window)
            self._ctx = moderngl.create_context(require=330)
            self._program = self._ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
            self._vao = self._ctx.vertex_array(self._program, [])
            x11_errors.check("preview window", x11_errors.glfw_display(glfw))
        except BaseException:
            self.close()
            raise

    def show(self, image: np.ndarray) -> None:
        """Show an (H, W, 3) BGR or (H, W) grey uint8 image."""
        img = np.ascontiguousarray(image, np.uint8)
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        rgb = np.ascontiguousarray(img[:, :, 2::-1])
        h, w = rgb.shape[:2]
        if self._window is None:
            self._open((w, h))
        glfw = self._glfw
        glfw.make_context_current(self._window)
        if self._texture is None or self._texture.size != (w, h):
            if self._texture is not None:
                self._texture.release()
            self._texture = self._ctx.texture((w, h), 3, alignment=1)
            self._texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self._texture.write(rgb.tobytes(), alignment=1)
        fw, fh = glfw.get_framebuffer_size(self._window)
        s = min(fw / w, fh / h)  # fill the window (the user may have resized it), aspect kept
        vw, vh = max(1, round(w * s)), max(1, round(h * s))
        self._ctx.screen.use()
        self._ctx.viewport = (0, 0, fw, fh)
        self._ctx.clear(0.0, 0.0, 0.0, 1.0)
        self._ctx.viewport = ((fw - vw) // 2, fh - vh - (fh - vh) // 2, vw, vh)  # centred
        self._texture.use(0)
        self._vao.render(moderngl.TRIANGLES, vertices=3)
        glfw.swap_buffers(self._window)
        self._ctx.finish()
        glfw.poll_events()
        x11_errors.check("preview window", x11_errors.glfw_display(glfw))  # not an exit

    def close(self) -> None:
        if self._glfw is None:
            return
        try:
            if self._window is not None:
                self._glfw.make_context_current(self._window)
            for obj in (self._texture, self._vao, self._program, self._ctx):
                if obj is not None:
                    obj.release()
            if self._window is not None:
                self._glfw.destroy_window(self._window)
            x11_errors.check("preview window", x11_errors.glfw_display(self._glfw))
        finally:
            glfw_session.release()
            self._glfw = self._window = self._ctx = None
            self._program = self._vao = self._texture = None
