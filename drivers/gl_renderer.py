"""Pattern renderer shared by the window and off-screen projectors (moderngl).

Every pattern of a sequence is uploaded once as an 8-bit texture (one channel for grey
patterns, three for RGB); drawing one is a single full-screen triangle whose fragment
shader fetches the pattern's texel for each screen pixel (no filtering, one projector
pixel per screen pixel) and maps each channel through the projector's response look-up
table (the same for the three primaries), so gamma pre-compensation happens on the GPU.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

import moderngl
import numpy as np

from scanner.calibration.model import Calibration
from scanner.calibration.response import precompensation_lut
from scanner.device import ProjectorBase
from scanner.types import PatternSequence

_VERTEX = """
#version 330
void main() {
    // one triangle covering the viewport: (-1,-1), (3,-1), (-1,3)
    vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
    gl_Position = vec4(p, 0.0, 1.0);
}
"""

_FRAGMENT = """
#version 330
uniform sampler2D pattern;
uniform sampler2D response;  // 256 x 1: value to send for each pattern level
uniform int height;
uniform bool rgb;  // a three-channel pattern; else grey: one level for all primaries
out vec4 color;

float sent(float level) {
    return texelFetch(response, ivec2(int(level * 255.0 + 0.5), 0), 0).r;
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    // pattern row 0 is the top of the screen; window coordinates start at the bottom
    vec3 level = texelFetch(pattern, ivec2(p.x, height - 1 - p.y), 0).rgb;
    if (!rgb) {
        level = vec3(level.r);
    }
    color = vec4(sent(level.r), sent(level.g), sent(level.b), 1.0);
}
"""


def identity_lut() -> np.ndarray:
    return np.arange(256, dtype=np.uint8)


def response_lut(gamma: float | None) -> np.ndarray:
    """What to send per pattern level: pre-compensated for ``gamma``, identity for None."""
    return identity_lut() if gamma is None else precompensation_lut(gamma)


def compensation_gamma(section, rig) -> float | None:
    """The gamma to pre-compensate for: the rig calibration's measured projector gamma
    where the projector section asks for compensation (and the response step ran)."""
    if rig is None or not getattr(section, "gamma_compensation", False):
        return None
    cal = rig.calibration
    return cal.projector_gamma if isinstance(cal, Calibration) else None


class RendererProjector(ProjectorBase):
    """What the window and off-screen projectors share: gamma and loading (the device
    base checks the open state, the sequence's size and the pattern index). Subclasses
    set ``_renderer`` when open and make their GL context current in ``_active()``."""

    gamma: float | None
    _renderer: "PatternRenderer | None" = None

    def _active(self) -> AbstractContextManager:
        raise NotImplementedError

    def set_gamma(self, gamma: float | None) -> None:
        """Pre-compensate for ``gamma`` from now on (None: send pattern levels as they are)."""
        self.gamma = gamma
        if self._renderer is not None:
            with self._active():
                self._renderer.set_lut(response_lut(gamma))

    def _do_load(self, sequence: PatternSequence) -> None:
        with self._active():
            self._renderer.load(sequence)


class PatternRenderer:
    """Draws patterns of the loaded sequence into the context's bound framebuffer."""

    def __init__(self, ctx: moderngl.Context, size_wh: tuple[int, int]) -> None:
        self.ctx = ctx
        self.size_wh = (int(size_wh[0]), int(size_wh[1]))
        self._program = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self._program["pattern"].value = 0
        self._program["response"].value = 1
        self._program["height"].value = self.size_wh[1]
        self._program["rgb"].value = False
        self._channels = 1  # of the loaded sequence
        self._vao = ctx.vertex_array(self._program, [])
        self._lut = ctx.texture((256, 1), 1, identity_lut().tobytes(), alignment=1)
        self._lut.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._textures: list[moderngl.Texture] = []

    def set_lut(self, lut: np.ndarray) -> None:
        """The 256 values to send for pattern levels 0..255 (gamma pre-compensation)."""
        lut = np.ascontiguousarray(lut, np.uint8)
        if lut.shape != (256,):
            raise ValueError("a response look-up table has 256 uint8 entries")
        self._lut.write(lut.tobytes())

    def load(self, sequence: PatternSequence) -> None:
        """Upload every pattern once (replacing an earlier sequence), grey as one channel,
        RGB as three; the projector's device base has checked that they are of the
        renderer's size."""
        self.release_patterns()
        w, h = self.size_wh
        self._channels = 3 if sequence.is_rgb else 1
        self._program["rgb"].value = sequence.is_rgb
        for image in sequence.images:
            tex = self.ctx.texture((w, h), self._channels, np.ascontiguousarray(image).tobytes(),
                                   alignment=1)
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._textures.append(tex)

    def draw(self, index: int) -> None:
        """Draw loaded pattern ``index`` (the device base has checked it is loaded)."""
        self.ctx.viewport = (0, 0, *self.size_wh)
        self._textures[index].use(0)
        self._lut.use(1)
        self._vao.render(moderngl.TRIANGLES, vertices=3)

    def read(self, framebuffer: moderngl.Framebuffer) -> np.ndarray:
        """What ``framebuffer`` holds, top row first: an (H, W) uint8 image after grey
        patterns (their red channel: all three are equal), (H, W, 3) RGB after RGB ones."""
        w, h = self.size_wh
        c = self._channels
        data = framebuffer.read(viewport=(0, 0, w, h), components=c, alignment=1)
        shape = (h, w) if c == 1 else (h, w, c)
        return np.frombuffer(data, np.uint8).reshape(shape)[::-1].copy()

    def release_patterns(self) -> None:
        for tex in self._textures:
            tex.release()
        self._textures.clear()

    def release(self) -> None:
        self.release_patterns()
        self._lut.release()
        self._vao.release()
        self._program.release()
