"""(b,s)-BCSL: boundary-coded colour stripes, b colours in s slides (Sá, Carvalho and
Velho 2002), each slide projected with its complement.

Patterns: the stripes of ``sequences.boundary_code(b, s, start)`` side by side across the
projector, ``stripe_width`` columns each (default: the projector's width over the
number of stripes, the code centred, its outer stripes widened to the edges); slide k
shows stripe i in colour ``stripes[i, k]``. Colours are corners of the RGB cube, full
level or off per primary: b = 3 is red, green, blue; then white, yellow, cyan, magenta
and black are added in that order (up to 8). Each slide is followed by its negative
(255 - level per primary), so 2s frames in all (4 for b = 3, s = 2; Gray code needs 44)
and no white or black frame.

Decoding: per channel a pixel sees I = u + r p (u: ambient light and the projector's
black, r: the light full white adds, p: the primary on or off), so positive - negative
is r (2p - 1), positive + negative is 2u + r. The signs of positive - negative in the
three channels give each pixel's colour in each slide whatever the surface's colour
(as long as it reflects some of every primary), so its stripe code; along a camera row,
between two runs of stripe codes whose pair is a boundary of the code (``table``), each
channel that changes sign crosses zero where the boundary lies (albedo, gamma and blur
act alike on both frames of a slide): the crossings, interpolated between pixels and
averaged over channels and slides, give the boundary's sub-pixel position. Only pixels
at boundaries get a projector column (``CorrespondenceMap.v`` is None: ray-plane).

The Eulerian circuit is Hierholzer's from stripe code ``start`` with neighbours in
increasing order: for b = 3, s = 2 from vertex 00 the boundaries on whose left stripe 00
lies are 0, 2, 4, 6 (the lecture's table, V(00) = 0, 3, 6, 9, follows another circuit;
any circuit decodes the same way).

Texture: r (the surface colour as full white would show it, less the unlit level) and u
(the unlit level) per pixel and channel, from the slides where no stripe edge is near
the pixel; the map's ``texture`` is r, its ``ambient`` u. ``color_mixing`` (the
projector's primaries as the camera's channels see them, as the sim projector's
parameter of that name) corrects r for crosstalk between the channels; identity: none.
"""

from __future__ import annotations

import functools
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from ..codec_config import CodecConfig
from ..frames import check_image
from ..types import CaptureStack, CorrespondenceMap, PatternSequence
from . import bcsl_kernels
from . import stripe_layout
from .base import Codec
from .sequences import BoundaryCode, boundary_code

# palette: bit c set where primary c (R, G, B) is on
PALETTE_BITS = (0b001, 0b010, 0b100, 0b111, 0b011, 0b110, 0b101, 0b000)
PALETTE_NAMES = ("red", "green", "blue", "white", "yellow", "cyan", "magenta", "black")
MIN_STRIPE_PX = stripe_layout.MIN_STRIPE_PX
IDENTITY3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
Mix3 = tuple[float, float, float]


@functools.lru_cache(maxsize=16)
def _code(b: int, s: int, start: int) -> BoundaryCode:
    return boundary_code(b, s, start)


def palette(b: int) -> np.ndarray:
    """(b, 3) uint8 0/1: which primaries each of the b colours has on."""
    bits = np.array(PALETTE_BITS[:b])
    return ((bits[:, None] >> np.arange(3)) & 1).astype(np.uint8)


class BCSLConfig(CodecConfig):
    """(b,s)-BCSL parameters (the scan plan's ``codec`` section with ``kind: bcsl``)."""

    kind: Literal["bcsl"] = "bcsl"
    colour_only: ClassVar[bool] = True
    dense: ClassVar[bool] = False  # pixels at the stripe boundaries only
    colors: int = Field(3, ge=2, le=8, description="b: stripe colours (3: red, green, blue; "
                        "then white, yellow, cyan, magenta, black)")
    slides: int = Field(2, ge=1, le=4, description="s: slides, each with its negative (2s frames)")
    start: int = Field(0, ge=0, description="stripe code the Eulerian circuit starts from")
    stripe_width: int | None = Field(None, ge=MIN_STRIPE_PX, description="projector columns "
                                     "per stripe; default: the projector's width over the stripes")
    min_contrast: float = Field(4.0, ge=0, le=255, description="|positive - negative| (grey "
                                "levels) each channel needs for a pixel's colour to count")
    min_run: int = Field(3, ge=1, le=64, description="camera pixels of one stripe code on each "
                         "side of a boundary")
    max_gap: int = Field(3, ge=0, le=16, description="unclassified camera pixels allowed "
                         "between the two stripes of a boundary")
    max_step: float = Field(0.3, gt=0, le=2, description="positive + negative may change by "
                            "this fraction across a boundary (more: a depth edge, dropped)")
    color_mixing: tuple[Mix3, Mix3, Mix3] = Field(
        IDENTITY3, description="the projector's primaries as the camera sees them (row = camera "
        "channel, column = primary), for the texture's crosstalk correction")

    @model_validator(mode="after")
    def _code_exists(self) -> "BCSLConfig":
        try:
            code = _code(self.colors, self.slides, self.start)
        except ValueError as exc:
            raise ValueError(str(exc)) from None
        if code.boundaries > 4000:
            raise ValueError(f"({self.colors},{self.slides})-BCSL has {code.boundaries} boundaries, "
                             "more than any projector is wide: use fewer colours or slides")
        return self

    def check_triangulation(self, method: str) -> None:
        if method == "ray-ray":
            raise ValueError("scan.triangulation.method ray-ray: the bcsl codec codes projector "
                             "columns only (use ray-plane)")


class BCSLCodec(Codec):
    """(b,s)-BCSL colour stripe boundary code with positive and negative slides."""

    Config = BCSLConfig
    config: BCSLConfig

    @property
    def code(self) -> BoundaryCode:
        c = self.config
        return _code(c.colors, c.slides, c.start)

    def layout(self, projector_size_wh: tuple[int, int]) -> tuple[int, int]:
        """(stripe width, offset of the first stripe's left edge) in projector columns.
        ConfigError when the stripes do not fit the projector."""
        c = self.config
        return stripe_layout.layout(projector_size_wh[0], len(self.code.stripes), c.stripe_width,
                                    f"({c.colors},{c.slides})-BCSL", "use fewer colours or slides")

    def boundary_columns(self, projector_size_wh: tuple[int, int]) -> np.ndarray:
        """(boundaries,) float64: projector column of each boundary."""
        return stripe_layout.boundary_columns(*self.layout(projector_size_wh), self.code.boundaries)

    def stripe_of_column(self, projector_size_wh: tuple[int, int]) -> np.ndarray:
        """(Wp,) the stripe each projector column shows."""
        return stripe_layout.stripe_of_column(*self.layout(projector_size_wh), len(self.code.stripes),
                                              projector_size_wh[0])

    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        return tuple(f"slide{k}-{sign}" for k in range(self.config.slides) for sign in ("pos", "neg"))

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        w, h = projector_size_wh
        stripe = self.stripe_of_column(projector_size_wh)
        rgb = palette(self.config.colors) * np.uint8(255)  # (b, 3)
        images = np.empty((2 * self.config.slides, h, w, 3), np.uint8)
        for k in range(self.config.slides):
            line = rgb[self.code.stripes[stripe, k]]  # (Wp, 3)
            images[2 * k] = line[None]
            images[2 * k + 1] = 255 - line[None]
        return PatternSequence(images, self.pattern_names(projector_size_wh))

    def decoder(self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]
                ) -> "BCSLDecoder":
        return BCSLDecoder(self, projector_size_wh, camera_shape)

    def decode(self, stack: CaptureStack, projector_size_wh: tuple[int, int]) -> CorrespondenceMap:
        self.check_stack(stack, projector_size_wh)
        dec = self.decoder(projector_size_wh, stack.shape)
        for i in range(len(stack.pattern_names)):
            dec.feed(i, stack.frames[i])
        return dec.result()

    # ---------------------------------------------------------------- decoding tables
    def sign_classes(self) -> np.ndarray:
        """(8,) the palette colour of each sign pattern of positive - negative (bit c: channel
        c positive), -1 for patterns no colour gives."""
        out = np.full(8, -1, np.int64)
        out[list(PALETTE_BITS[:self.config.colors])] = np.arange(self.config.colors)
        return out

    def mixing_factors(self) -> np.ndarray:
        """(8, 3): r = |positive - negative| * factor[sign pattern, channel]: channel c's
        white-minus-black response over its response to (colour on) - (colour off)."""
        m = np.asarray(self.config.color_mixing, np.float64)
        bits = ((np.arange(8)[:, None] >> np.arange(3)) & 1) * 2.0 - 1.0  # (8, 3 primaries)
        resp = np.abs(bits @ m.T)  # (8, channel)
        rowsum = m.sum(axis=1)[None, :]
        return np.where(resp > 0.05 * np.maximum(rowsum, 1e-9), rowsum / np.maximum(resp, 1e-12), 1.0)


class BCSLDecoder:
    """Frame-by-frame (b,s)-BCSL decoder: keeps each slide's difference and sum (two
    float planes per slide and channel), decodes when all 2s frames are in."""

    def __init__(self, codec: BCSLCodec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        self.codec = codec
        self.config = codec.config
        self.size_wh = (int(projector_size_wh[0]), int(projector_size_wh[1]))
        self.shape = tuple(camera_shape)
        self.names = codec.pattern_names(projector_size_wh)
        self.boundary_u = codec.boundary_columns(projector_size_wh)
        s = self.config.slides
        h, w = self.shape
        self._diff = np.zeros((s, h, w, 3), np.float32)
        self._total = np.zeros((s, h, w, 3), np.float32)
        self._dtype: np.dtype | None = None
        self._done: set[int] = set()

    def feed(self, index: int, image: np.ndarray) -> None:
        """Take the RGB frame of pattern ``index`` (8 or 16 bit; any order)."""
        check_image(image, f"frame {index}")
        if image.ndim != 3:
            raise ValueError(f"frame {index}: the bcsl codec decodes colour frames (H, W, 3); "
                             "this one is grey (set the camera's color: true)")
        if image.shape[:2] != self.shape:
            raise ValueError(f"frame {index}: expected {self.shape[1]}x{self.shape[0]}, got "
                             f"{image.shape[1]}x{image.shape[0]}")
        if not 0 <= index < len(self.names):
            raise ValueError(f"frame {index}: the bcsl codec has {len(self.names)} patterns")
        if index in self._done:
            raise ValueError(f"frame {index} was fed twice")
        if self._dtype is not None and image.dtype != self._dtype:
            raise ValueError(f"frame {index}: {image.dtype}, the earlier frames are {self._dtype}")
        self._dtype = image.dtype
        scale = 255.0 / 65535.0 if image.dtype == np.uint16 else 1.0
        k = index // 2
        bcsl_kernels.accumulate(image, scale, index % 2 == 0, self._diff[k], self._total[k])
        self._done.add(index)

    def result(self) -> CorrespondenceMap:
        missing = [self.names[i] for i in range(len(self.names)) if i not in self._done]
        if missing:
            raise ValueError(f"decoder is missing frames: {', '.join(missing)}")
        c, code = self.config, self.codec.code
        u, valid, conf = bcsl_kernels.boundaries(
            self._diff, self._total, self.codec.sign_classes(), palette(c.colors), code.table,
            c.min_contrast, c.min_run, c.max_gap, c.max_step, self.boundary_u, self.codec.layout(self.size_wh)[0])
        r, amb = bcsl_kernels.texture(self._diff, self._total, self.codec.mixing_factors(), self._dtype)
        return CorrespondenceMap(u, None, valid, conf, r, amb, subpixel=True,
                                 projector_size_wh=self.size_wh)
