"""Line sweep: laser-stripe emulation with one lit projector column (or row) at a time,
and its coarse-to-fine form that shifts a line within Gray-coded bands.

Each camera pixel sees a line pass over it: its grey level over the swept lines (its
temporal profile) peaks at the projector column it looks at. The sub-pixel position of
that peak (a Gaussian fit through the peak and its two flanks, or the centre of mass of
five samples) is the pixel's projector coordinate. A per-pixel temporal peak, rather
than a spatial one along each camera row, gives every camera pixel its own coordinate
and does not depend on the albedo or shading across the row.

``full``: one frame per projector column (1280 frames at 1280x800), plus white and black.
``coarse-to-fine``: a Gray code of half-bands of ``band_width / 2`` columns, then
``band_width`` frames, frame j lighting columns j, j + B, j + 2B, ... (B = band_width).
The profile over those B frames is circular and gives u mod B to a fraction of a column;
the half-band code gives which band. Half-bands, not bands: near the ends of a band
(where u mod B wraps) the half-band code's band estimate changes half a band away, and in
the middle of a band the plain band code does, so the band is always read a quarter of a
band from any Gray code transition (at B = 8, 28 frames at 1280 columns).

Valid pixels: lit (white - black above ``shadow_threshold``), peak above black by at least
``contrast_threshold`` and ``contrast_threshold_rel`` of white - black, and a single clear
peak (no sample brighter than ``second_peak_ratio`` of the peak more than two lines away:
an interreflection or a pixel over a depth edge sees two lines). Columns only unless ``rows``: then ray-plane only.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
from pydantic import Field

from ..codec_config import CodecConfig
from ..frames import check_image
from ..types import CorrespondenceMap, PatternSequence
from . import sweep_kernels
from .base import Codec
from .graycode import GrayCodeCodec, GrayCodeDecoder

Mode = Literal["coarse-to-fine", "full"]
Peak = Literal["gaussian", "centroid"]
TOP_K = 7  # brightest samples kept per pixel and axis: the peak, its flanks, and spares


class LineSweepConfig(CodecConfig):
    """Line-sweep parameters (the scan plan's ``codec`` section with ``kind: linesweep``)."""

    kind: Literal["linesweep"] = "linesweep"
    mode: Mode = Field("coarse-to-fine", description="coarse-to-fine (Gray-coded bands and a "
                       "shifted line, tens of frames) or full (one frame per projector column)")
    band_width: int = Field(8, ge=4, le=64, multiple_of=2, description="coarse-to-fine: "
                            "columns per band, as many shifted-line frames")
    rows: bool = Field(False, description="sweep projector rows too (ray-ray needs them)")
    peak: Peak = Field("gaussian", description="sub-pixel peak: gaussian (three-point fit "
                       "of the logarithms) or centroid (five samples)")
    shadow_threshold: float = Field(15.0, ge=0, le=255, description="minimum white - black "
                                    "(grey levels) of a lit pixel")
    contrast_threshold: float = Field(8.0, ge=0, le=255, description="minimum peak - black, "
                                      "grey levels")
    contrast_threshold_rel: float = Field(0.15, ge=0, le=1, description="minimum peak - black "
                                          "as a fraction of white - black")
    second_peak_ratio: float = Field(0.5, gt=0, le=1, description="a sample more than two "
                                     "lines from the peak above this fraction of it rejects "
                                     "the pixel")
    bit_threshold: float = Field(5.0, ge=0, le=255, description="coarse-to-fine: |pattern - "
                                 "inverse| below which a band code bit is unreliable")

    def check_triangulation(self, method: str) -> None:
        if method == "ray-ray" and not self.rows:
            raise ValueError("scan.triangulation.method ray-ray needs scan.codec.rows: true "
                             "(a line sweep of columns only triangulates ray-plane)")


def _half_bands(length: int, band_width: int) -> int:
    return -(-length // (band_width // 2))


class LineSweepCodec(Codec):
    """Line sweep of projector columns (and rows), plain or coarse-to-fine."""

    Config = LineSweepConfig
    config: LineSweepConfig

    # ---------------------------------------------------------------- layout
    def axes(self) -> tuple[str, ...]:
        return ("col", "row") if self.config.rows else ("col",)

    def band_code(self, projector_size_wh: tuple[int, int]) -> GrayCodeCodec:
        """The Gray code of half-bands (coarse-to-fine), on a virtual projector of one
        pixel per half-band."""
        c = self.config
        return GrayCodeCodec(rows=c.rows, shadow_threshold=c.shadow_threshold,
                             bit_threshold=c.bit_threshold)

    def band_size(self, projector_size_wh: tuple[int, int]) -> tuple[int, int]:
        w, h = projector_size_wh
        b = self.config.band_width
        return _half_bands(w, b), _half_bands(h, b) if self.config.rows else 1

    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        w, h = projector_size_wh
        if self.config.mode == "full":
            names = ["white", "black"] + [f"col-line{c:04d}" for c in range(w)]
            if self.config.rows:
                names += [f"row-line{r:04d}" for r in range(h)]
            return tuple(names)
        gray = self.band_code(projector_size_wh).pattern_names(self.band_size(projector_size_wh))
        names = list(gray[:2]) + [n.replace("-bit", "-band-bit") for n in gray[2:]]
        for axis in self.axes():
            names += [f"{axis}-shift{j:02d}" for j in range(self.config.band_width)]
        return tuple(names)

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        w, h = projector_size_wh
        names, images = self.blank_sequence(projector_size_wh)  # white, black, ...
        if self.config.mode == "full":
            cols = np.arange(w)
            images[2 + cols, :, cols] = 255
            if self.config.rows:
                rows = np.arange(h)
                images[2 + w + rows, rows, :] = 255
            return PatternSequence(images, names)
        half = self.config.band_width // 2
        gray = self.band_code(projector_size_wh).generate(self.band_size(projector_size_wh))
        n_gray = len(gray)
        images[:n_gray] = gray.images[:, np.arange(h)[:, None] // half if self.config.rows else
                                      np.zeros((h, 1), np.intp), np.arange(w)[None, :] // half]
        b = self.config.band_width
        for a, axis in enumerate(self.axes()):
            for j in range(b):
                i = n_gray + a * b + j
                if axis == "col":
                    images[i, :, j::b] = 255
                else:
                    images[i, j::b, :] = 255
        return PatternSequence(images, names)

    # ---------------------------------------------------------------- decoding
    def decoder(self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]
                ) -> "LineSweepDecoder":
        return LineSweepDecoder(self, projector_size_wh, camera_shape)


def _luminance(image: np.ndarray) -> tuple[np.ndarray, float]:
    """Grey levels of a frame and the factor to an 8-bit scale (no rounding to 8 bits)."""
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return image, (255.0 / 65535.0 if image.dtype == np.uint16 else 1.0)


class LineSweepDecoder:
    """Frame-by-frame line-sweep decoder for one projector and camera size.

    Frames may come in any order: each line frame is folded into per-pixel top-K planes
    at once (scanner.codecs.sweep_kernels), the band code frames go to a Gray code
    decoder, white and black are kept; ``result`` finds the peaks. Memory: K values and
    indices per pixel and axis, however many lines."""

    def __init__(self, codec: LineSweepCodec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        self.codec = codec
        self.config = codec.config
        self.size_wh = tuple(projector_size_wh)
        self.shape = tuple(camera_shape)
        self.names = codec.pattern_names(projector_size_wh)
        self._coarse = self.config.mode == "coarse-to-fine"
        axes = codec.axes()
        self._n_head = 2  # white, black (and the band code, coarse-to-fine)
        self._gray: GrayCodeDecoder | None = None
        if self._coarse:
            band = codec.band_code(projector_size_wh)
            bsize = codec.band_size(projector_size_wh)
            self._n_head = len(band.pattern_names(bsize))
            self._gray = band.decoder(bsize, self.shape)
        self._lines = [self.config.band_width if self._coarse else n
                       for n in (projector_size_wh[0], projector_size_wh[1])[:len(axes)]]
        self._k = [min(TOP_K, n) for n in self._lines]
        self._state = [sweep_kernels.new_state(self.shape, k) for k in self._k]
        self._ref: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # white, black: frame, levels
        self._done: set[int] = set()

    def _line_of(self, index: int) -> tuple[int, int]:
        """(axis, line) of line frame ``index``."""
        i = index - self._n_head
        if i < self._lines[0]:
            return 0, i
        return 1, i - self._lines[0]

    def feed(self, index: int, image: np.ndarray) -> None:
        """Take the frame of pattern ``index``: grey or RGB, 8 or 16 bit (peaks are found
        on its luminance at full depth; white and black are kept as they came)."""
        check_image(image, f"frame {index}")
        if image.shape[:2] != self.shape:
            raise ValueError(f"frame {index}: expected {self.shape[1]}x{self.shape[0]}, got "
                             f"{image.shape[1]}x{image.shape[0]}")
        if not 0 <= index < len(self.names):
            raise ValueError(f"frame {index}: the {self.codec.name} codec has {len(self.names)} patterns")
        if index in self._done:
            raise ValueError(f"frame {index} was fed twice")
        if index < 2:
            grey, scale = _luminance(image)
            self._ref[index] = (image, grey.astype(np.float32) * np.float32(scale))
        if index < self._n_head:
            if self._gray is not None:
                self._gray.feed(index, image)
        else:
            axis, line = self._line_of(index)
            grey, scale = _luminance(image)
            sweep_kernels.insert(grey, scale, line, *self._state[axis])
        self._done.add(index)

    def result(self) -> CorrespondenceMap:
        missing = [self.names[i] for i in range(len(self.names)) if i not in self._done]
        if missing:
            more = f" and {len(missing) - 8} more" if len(missing) > 8 else ""
            raise ValueError(f"decoder is missing frames: {', '.join(missing[:8])}{more}")
        c = self.config
        (white, white_f), (black, black_f) = self._ref[0], self._ref[1]
        lit = white_f - black_f > c.shadow_threshold
        method = sweep_kernels.GAUSSIAN if c.peak == "gaussian" else sweep_kernels.CENTROID
        bands = self._gray.result() if self._gray is not None else None
        valid = lit if bands is None else lit & bands.valid
        coords, confidence = [], None
        for a, size in enumerate(self.size_wh[:len(self._state)]):
            pos, ok, conf = sweep_kernels.finish(
                *self._state[a], black_f, white_f, self._lines[a], self._coarse, method,
                c.contrast_threshold, c.contrast_threshold_rel, c.second_peak_ratio)
            if bands is not None:
                pos = self._unwrap(pos, bands.u if a == 0 else bands.v)
            ok &= (pos >= -0.5) & (pos <= size - 0.5)
            valid = valid & ok
            coords.append(pos)
            confidence = conf if confidence is None else np.minimum(confidence, conf)
        for pos in coords:
            pos[~valid] = np.nan
        confidence[~valid] = 0.0
        return CorrespondenceMap(coords[0], coords[1] if len(coords) > 1 else None, valid,
                                 confidence, white, black, subpixel=True)

    def _unwrap(self, phase: np.ndarray, half_band: np.ndarray) -> np.ndarray:
        """Projector coordinate from the position within a band (``phase`` in
        [-0.5, B - 0.5]) and the half-band code: the band whose copy of that position is
        nearest the centre of the decoded half-band (a quarter band away at most, so a
        Gray code error of up to B/4 lines does no harm)."""
        b = self.config.band_width
        centre = half_band * (b / 2) + (b / 4 - 0.5)
        k = np.rint((centre - phase) / b)
        return (phase + k * b).astype(np.float32)
