"""Gray code for columns and rows, each bit with its inverse, plus full white and black.

Decoding keeps per pixel a bit mask of the code and a bit mask of the *unreliable* bits
(|pattern - inverse| below a threshold). OpenCV's rule rejects a pixel with any
unreliable bit. The default ``robust`` rule also keeps a pixel whose only unreliable bit
is the one that changes at the stripe boundary next to its decoded code: such a pixel
straddles two adjacent projector pixels, and either value of that bit gives one of them
(the Gray code property), so it is within one projector pixel either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from ..types import CaptureStack, CorrespondenceMap, PatternSequence

Rule = Literal["robust", "opencv"]
ROW_TILE = 64  # rows per tile in batch decoding: keeps a tile's working set in cache


def gray_bits(n: int) -> int:
    """Bits needed to give each of ``n`` projector columns (or rows) its own code."""
    return max(1, math.ceil(math.log2(n)))


def gray_to_binary(gray: np.ndarray) -> np.ndarray:
    """Binary value of each Gray code in a uint16 array (prefix XOR by doubling shifts)."""
    b = gray.copy()
    for shift in (1, 2, 4, 8):
        b ^= b >> shift
    return b


@dataclass(frozen=True)
class GrayCodeCodec:
    """Gray code columns and rows with inverse frames (44 patterns at 1280x800).

    ``shadow_threshold``: minimum white - black (grey levels) of a lit pixel;
    ``shadow_threshold_rel`` (robust rule only) also asks for that fraction of the largest
    white - black among the 3x3 neighbours: camera blur spills light into shadowed pixels
    next to lit ones, and such a pixel has well under half its neighbour's contrast.
    ``bit_threshold``: |pattern - inverse| below which a bit is unreliable, in grey levels;
    ``bit_threshold_rel`` (robust rule only) raises it to that fraction of white - black.
    """

    shadow_threshold: float = 15.0
    shadow_threshold_rel: float = 0.5
    bit_threshold: float = 5.0
    bit_threshold_rel: float = 0.08
    rule: Rule = "robust"
    rows: bool = True
    name: str = "graycode"

    def params(self) -> dict:
        return {
            "kind": self.name,
            "shadow_threshold": self.shadow_threshold,
            "shadow_threshold_rel": self.shadow_threshold_rel,
            "bit_threshold": self.bit_threshold,
            "bit_threshold_rel": self.bit_threshold_rel,
            "rule": self.rule,
            "rows": self.rows,
        }

    # ---------------------------------------------------------------- patterns
    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        w, h = projector_size_wh
        names = ["white", "black"]
        axes = [("col", gray_bits(w))] + ([("row", gray_bits(h))] if self.rows else [])
        for axis, nbits in axes:
            for k in range(nbits):  # most significant bit first, as OpenCV
                names += [f"{axis}-bit{k:02d}", f"{axis}-bit{k:02d}-inv"]
        return tuple(names)

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        w, h = projector_size_wh
        names = self.pattern_names(projector_size_wh)
        images = np.empty((len(names), h, w), np.uint8)
        images[0] = 255
        images[1] = 0
        i = 2
        for length, axis in ((w, 1), (h, 0)):
            if axis == 0 and not self.rows:
                break
            nbits = gray_bits(length)
            idx = np.arange(length)
            gray = idx ^ (idx >> 1)
            for k in range(nbits):
                line = (((gray >> (nbits - 1 - k)) & 1) * 255).astype(np.uint8)
                plane = np.broadcast_to(line[None, :] if axis == 1 else line[:, None], (h, w))
                images[i] = plane
                images[i + 1] = 255 - plane
                i += 2
        return PatternSequence(images, names)

    # ---------------------------------------------------------------- decoding
    def decoder(
        self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]
    ) -> "GrayCodeDecoder":
        return GrayCodeDecoder(self, projector_size_wh, camera_shape)

    def decode(
        self, stack: CaptureStack, projector_size_wh: tuple[int, int]
    ) -> CorrespondenceMap:
        """Decode a whole stack, tile by tile over rows so each tile stays in cache."""
        names = self.pattern_names(projector_size_wh)
        if tuple(stack.pattern_names) != names:
            raise ValueError("capture stack does not hold this codec's patterns in order")
        dec = GrayCodeDecoder(self, projector_size_wh, stack.shape)
        frames = stack.frames
        for r0 in range(0, stack.shape[0], ROW_TILE):
            rows = slice(r0, min(r0 + ROW_TILE, stack.shape[0]))
            dec.process_rows(rows, frames[:, rows])
        return dec.finish()


class GrayCodeDecoder:
    """Incremental Gray code decoder: feed frames as they arrive, memory stays bounded.

    White and black are needed before any bit pair (the bit threshold may depend on
    white - black); frames that arrive early wait until they can be used.
    """

    def __init__(
        self,
        codec: GrayCodeCodec,
        projector_size_wh: tuple[int, int],
        camera_shape: tuple[int, int],
    ) -> None:
        self.codec = codec
        self.names = codec.pattern_names(projector_size_wh)
        self.size_wh = projector_size_wh
        self.shape = camera_shape
        self.nbits = (gray_bits(projector_size_wh[0]), gray_bits(projector_size_wh[1]))
        h, w = camera_shape
        # per axis: code and unreliable-bit masks as low and high bytes (uint8 ops are fastest)
        self._code = np.zeros((2, 2, h, w), np.uint8)  # [axis, byte]
        self._unrel = np.zeros((2, 2, h, w), np.uint8)
        self._min_contrast = np.full((h, w), 255, np.uint8)
        self._white: np.ndarray | None = None
        self._black: np.ndarray | None = None
        self._thr: np.ndarray | None = None
        self._pending: dict[int, np.ndarray] = {}
        self._done: set[int] = set()

    # -- frame-by-frame interface
    def feed(self, index: int, image: np.ndarray) -> None:
        if image.shape != self.shape or image.dtype != np.uint8:
            raise ValueError(f"frame {index}: expected {self.shape} uint8, got {image.shape} {image.dtype}")
        if index in self._done or index in self._pending:
            raise ValueError(f"frame {index} was fed twice")
        self._pending[index] = image
        self._drain()

    def result(self) -> CorrespondenceMap:
        missing = [self.names[i] for i in range(len(self.names)) if i not in self._done]
        if missing:
            raise ValueError(f"decoder is missing frames: {', '.join(missing)}")
        return self.finish()

    def _drain(self) -> None:
        p = self._pending
        if self._white is None and 0 in p and 1 in p:
            self._set_reference(slice(None), p.pop(0), p.pop(1))
            self._done.update((0, 1))
        if self._white is None:
            return
        for i in sorted(k for k in p if k % 2 == 0 and k + 1 in p):
            self._accumulate(slice(None), i, p.pop(i), p.pop(i + 1))
            self._done.update((i, i + 1))

    # -- batch interface over a band of rows
    def process_rows(self, rows: slice, frames: np.ndarray) -> None:
        self._set_reference(rows, frames[0], frames[1])
        for i in range(2, len(self.names), 2):
            self._accumulate(rows, i, frames[i], frames[i + 1])
        self._done.update(range(len(self.names)))

    # -- kernels
    def _set_reference(self, rows: slice, white: np.ndarray, black: np.ndarray) -> None:
        c = self.codec
        if self._white is None:
            self._white = np.empty(self.shape, np.uint8)
            self._black = np.empty(self.shape, np.uint8)
            self._thr = np.empty(self.shape, np.uint8)
        self._white[rows] = white
        self._black[rows] = black
        if c.rule == "opencv":
            self._thr[rows] = min(255, math.ceil(c.bit_threshold))
        else:
            contrast = np.subtract(white, black, dtype=np.float32)
            thr = np.maximum(contrast * c.bit_threshold_rel, c.bit_threshold)
            self._thr[rows] = np.clip(np.ceil(thr), 0, 255)

    def _accumulate(self, rows: slice, index: int, pat: np.ndarray, inv: np.ndarray) -> None:
        axis = 0 if self.names[index].startswith("col") else 1
        k = int(self.names[index][7:9])
        pos = self.nbits[axis] - 1 - k  # bit position from the least significant
        byte, bit = divmod(pos, 8)
        one = np.uint8(1 << bit)
        absdiff = np.maximum(pat, inv) - np.minimum(pat, inv)
        unrel = absdiff < self._thr[rows]
        code = self._code[axis, byte, rows]
        code |= np.greater(pat, inv).view(np.uint8) * one
        mask = self._unrel[axis, byte, rows]
        mask |= unrel.view(np.uint8) * one
        absdiff[unrel] = 255
        np.minimum(self._min_contrast[rows], absdiff, out=self._min_contrast[rows])

    def finish(self) -> CorrespondenceMap:
        c = self.codec
        white, black = self._white, self._black
        contrast = white.astype(np.float32) - black
        if c.rule == "opencv":
            lit = np.abs(contrast) > c.shadow_threshold
        else:
            lit = contrast > c.shadow_threshold
            if c.shadow_threshold_rel > 0:
                brightest = cv2.dilate(contrast, np.ones((3, 3), np.uint8))
                lit &= contrast >= c.shadow_threshold_rel * brightest
        valid = lit
        coords = []
        for axis in range(2 if c.rows else 1):
            code = gray_to_binary(self._combine(self._code[axis]))
            unrel = self._combine(self._unrel[axis])
            ok = unrel == 0
            if c.rule == "robust":
                single = (unrel & (unrel - 1)) == 0  # exactly one bit (zero handled above)
                low = code & (2 * unrel - 1)
                ok |= single & ((low == unrel - 1) | (low == unrel))
            ok &= code < self.size_wh[axis]
            valid = valid & ok
            coords.append(code)
        u = np.where(valid, coords[0], np.nan).astype(np.float32)
        v = np.where(valid, coords[1], np.nan).astype(np.float32) if c.rows else None
        conf = np.clip(self._min_contrast / np.maximum(contrast, 1.0), 0.0, 1.0)
        conf[~valid] = 0.0
        return CorrespondenceMap(u, v, valid, conf.astype(np.float32), white.copy(), black.copy())

    @staticmethod
    def _combine(pair: np.ndarray) -> np.ndarray:
        return (pair[1].astype(np.uint16) << 8) | pair[0]
