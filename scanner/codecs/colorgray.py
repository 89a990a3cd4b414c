"""Colour Gray code: Gray code with three bits a frame, one in each primary, each frame
followed by its inverse (positive and negative slides), plus white and black.

Patterns: ``white``, ``black``, then per axis (columns, and rows unless ``rows: false``)
ceil(bits / 3) pairs ``col-rgbNN`` / ``col-rgbNN-inv``: pair j shows Gray code bit 3j in
red, 3j + 1 in green and 3j + 2 in blue (most significant first, as ``graycode``); a
primary left over in the last pair repeats the red one's bit, so every primary changes
between a pattern and its inverse. 18 patterns at 1280x800 (Gray code: 44).

Decoding (``colorgray_kernels``): per channel (positive - negative) / (white - black)
and the projector's ``color_mixing`` undone give each primary's bit as +-1 whatever the
surface's colour, the ambient light and the crosstalk (``colour_mix``); each bit becomes
a grey pattern pair with that sign and the grey white - black as its contrast, and plain
Gray code's decoder takes it from there (thresholds, the robust rule, ``edges``, the
one-pass decode and triangulation), so the two codecs differ only in the frames.

Assumptions: a colour camera whose channels each see some of every surface point's light
(a surface that reflects no blue leaves a third of the bits unknown: those pixels are
dropped); the codec is told the projector's colour mixing (``color_mixing``, as the sim
projector's parameter; identity: none); a Bayer mosaic mixes neighbouring pixels'
channels at the stripe edges. The scene does not move during the frames.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from ..frames import to_grey8
from ..types import CaptureStack, CorrespondenceMap, DecodedCloud, PatternSequence
from . import colorgray_kernels
from .base import Codec
from .colour_mix import IDENTITY3, Mix3, check_colour_frame, unmixing
from .graycode import GrayCodeCodec, GrayCodeConfig, GrayCodeDecoder, gray_bits

if TYPE_CHECKING:
    from ..triangulation import Triangulator

CHANNELS = 3


class ColorGrayConfig(GrayCodeConfig):
    """Colour Gray code parameters (``kind: colorgray``): plain Gray code's, and the
    projector's colour mixing."""

    kind: Literal["colorgray"] = "colorgray"  # type: ignore[assignment]
    colour_only: ClassVar[bool] = True
    color_mixing: tuple[Mix3, Mix3, Mix3] = Field(
        IDENTITY3, description="the projector's primaries as the camera sees them (row = camera "
        "channel, column = primary), undone before the bits are read")
    min_contrast: float = Field(8.0, ge=0, le=255, description="white - black (grey levels) "
                                "every channel needs for a pixel's bits")

    @model_validator(mode="after")
    def _unmixable(self) -> "ColorGrayConfig":
        unmixing(self.color_mixing)  # ValueError for a matrix it cannot undo
        return self


class ColorGrayCodec(Codec):
    """Gray code, three bits a frame in the primaries, each frame with its inverse."""

    Config = ColorGrayConfig
    config: ColorGrayConfig

    @property
    def grey(self) -> GrayCodeCodec:
        """The plain Gray code whose patterns the colour pairs are unmixed into."""
        data = self.config.model_dump()
        for name in ("kind", "color_mixing", "min_contrast"):
            data.pop(name)
        return GrayCodeCodec(**data)

    def axes(self, projector_size_wh: tuple[int, int]) -> list[tuple[str, int]]:
        """(axis name, Gray code bits) of each coded axis."""
        w, h = projector_size_wh
        return [("col", gray_bits(w))] + ([("row", gray_bits(h))] if self.config.rows else [])

    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        names = ["white", "black"]
        for axis, nbits in self.axes(projector_size_wh):
            for j in range(math.ceil(nbits / CHANNELS)):
                names += [f"{axis}-rgb{j:02d}", f"{axis}-rgb{j:02d}-inv"]
        return tuple(names)

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        w, h = projector_size_wh
        names = self.pattern_names(projector_size_wh)
        images = np.zeros((len(names), h, w, 3), np.uint8)
        images[0] = 255
        i = 2
        for axis, nbits in self.axes(projector_size_wh):
            length = w if axis == "col" else h
            idx = np.arange(length)
            gray = idx ^ (idx >> 1)
            for j in range(math.ceil(nbits / CHANNELS)):
                line = np.empty((length, 3), np.uint8)
                for c in range(CHANNELS):
                    k = CHANNELS * j + c if CHANNELS * j + c < nbits else CHANNELS * j
                    line[:, c] = ((gray >> (nbits - 1 - k)) & 1) * 255
                plane = line[None, :, :] if axis == "col" else line[:, None, :]
                images[i] = plane
                images[i + 1] = 255 - images[i]
                i += 2
        return PatternSequence(images, names)

    def slots(self, projector_size_wh: tuple[int, int]) -> np.ndarray:
        """(pairs, 3) int64: the grey Gray code pattern (index in ``grey``'s sequence) that
        each colour pair's primary carries, -1 for a repeated one."""
        out = []
        first = 2
        for _, nbits in self.axes(projector_size_wh):
            for j in range(math.ceil(nbits / CHANNELS)):
                out.append([first + 2 * (CHANNELS * j + c) if CHANNELS * j + c < nbits else -1
                            for c in range(CHANNELS)])
            first += 2 * nbits
        return np.array(out, np.int64)

    def decoder(self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]
                ) -> "ColorGrayDecoder":
        return ColorGrayDecoder(self, projector_size_wh, camera_shape)

    def decode(self, stack: CaptureStack, projector_size_wh: tuple[int, int]) -> CorrespondenceMap:
        """The whole stack: unmixed into grey Gray code pairs in one pass, then decoded."""
        self.check_stack(stack, projector_size_wh)
        dec = ColorGrayDecoder(self, projector_size_wh, stack.shape)
        grey = dec.grey_stack(stack.frames)
        out = dec.grey_decoder().decode_stack(grey)
        return replace(out, texture=stack.frames[0], ambient=stack.frames[1])

    def decode_points(self, stack: CaptureStack, projector_size_wh: tuple[int, int],
                      triangulator: "Triangulator") -> DecodedCloud | None:
        """Without stripe edges: unmixed, then plain Gray code's one-pass decode and
        triangulation (the points equal to ``decode`` then ``triangulator``'s)."""
        if self.config.edges:
            return None
        self.check_stack(stack, projector_size_wh)
        triangulator.check_view(stack.shape, projector_size_wh, self.config.rows)
        dec = ColorGrayDecoder(self, projector_size_wh, stack.shape)
        grey = dec.grey_stack(stack.frames)
        return dec.grey_decoder().decode_points(grey, stack.frames[0], triangulator)


class ColorGrayDecoder:
    """Colour Gray code decoder for one view, batch or frame by frame: white and black
    first, then each colour pair, once both its frames are in, is unmixed into its grey
    pairs and fed to a plain Gray code decoder."""

    def __init__(self, codec: ColorGrayCodec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        self.codec = codec
        self.config = codec.config
        self.size_wh = (int(projector_size_wh[0]), int(projector_size_wh[1]))
        self.shape = tuple(camera_shape)
        self.names = codec.pattern_names(projector_size_wh)
        self.slots = codec.slots(projector_size_wh)
        self.unmix = unmixing(self.config.color_mixing)
        self._grey_codec = codec.grey
        self._grey_names = self._grey_codec.pattern_names(projector_size_wh)
        self._live: GrayCodeDecoder | None = None
        self._frames: dict[int, np.ndarray] = {}
        self._refs: tuple[np.ndarray, ...] | None = None  # white, black, their grey levels
        self._done: set[int] = set()
        self._dtype: np.dtype | None = None

    def grey_decoder(self) -> GrayCodeDecoder:
        return GrayCodeDecoder(self._grey_codec, self.size_wh, self.shape)

    def grey_stack(self, frames: np.ndarray) -> np.ndarray:
        """The (2 + 2 bits, H, W) uint8 grey Gray code stack of an (N, H, W, 3) colour one."""
        for i in range(frames.shape[0]):
            self.check(i, frames[i])
        self._dtype = None
        frames = np.ascontiguousarray(frames)
        out = np.empty((len(self._grey_names),) + self.shape, np.uint8)
        out[0], out[1] = to_grey8(frames[0]), to_grey8(frames[1])
        pairs = np.arange(2, len(self.names), 2, dtype=np.int64)
        colorgray_kernels.unmix_pairs(frames, frames[0], frames[1], self._scale(frames.dtype),
                                      out[0], out[1], self.unmix, self.config.min_contrast,
                                      pairs, pairs + 1, self.slots, out)
        return out

    @staticmethod
    def _scale(dtype: np.dtype) -> float:
        return 255.0 / 65535.0 if dtype == np.uint16 else 1.0

    def check(self, index: int, image: np.ndarray) -> None:
        """ValueError unless ``image`` can be frame ``index`` of this view."""
        self._dtype = check_colour_frame(index, image, "colorgray", self.shape, len(self.names),
                                         self._dtype)

    def feed(self, index: int, image: np.ndarray) -> None:
        """Take the RGB frame of pattern ``index`` (8 or 16 bit; any order)."""
        self.check(index, image)
        if index in self._frames or index in self._done:
            raise ValueError(f"frame {index} was fed twice")
        self._frames[index] = image
        self._drain()

    def _drain(self) -> None:
        f = self._frames
        if self._refs is None and 0 in f and 1 in f:
            white, black = np.ascontiguousarray(f.pop(0)), np.ascontiguousarray(f.pop(1))
            self._refs = (white, black, to_grey8(white), to_grey8(black))
            self._live = self.grey_decoder()
            self._live.feed(0, self._refs[2])
            self._live.feed(1, self._refs[3])
            self._done.update((0, 1))
        if self._refs is None:
            return
        white, black, gw, gb = self._refs
        out = np.empty((2 * CHANNELS,) + self.shape, np.uint8)
        for i in sorted(k for k in f if k % 2 == 0 and k + 1 in f):
            pair = np.stack([f.pop(i), f.pop(i + 1)])
            slots = self.slots[i // 2 - 1]
            local = np.array([[2 * c if s >= 0 else -1 for c, s in enumerate(slots)]], np.int64)
            colorgray_kernels.unmix_pairs(pair, white, black, self._scale(pair.dtype), gw, gb,
                                          self.unmix, self.config.min_contrast,
                                          np.array([0], np.int64), np.array([1], np.int64), local, out)
            for c, s in enumerate(slots):
                if s >= 0:
                    self._live.feed(int(s), out[2 * c])
                    self._live.feed(int(s) + 1, out[2 * c + 1])
            self._done.update((i, i + 1))

    def result(self) -> CorrespondenceMap:
        missing = [self.names[i] for i in range(len(self.names)) if i not in self._done]
        if missing:
            raise ValueError(f"decoder is missing frames: {', '.join(missing)}")
        out = self._live.result()
        return replace(out, texture=self._refs[0], ambient=self._refs[1])
