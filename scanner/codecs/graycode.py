"""Gray code for columns and rows, each bit with its inverse, plus full white and black.

Decoding keeps per pixel a bit mask of the code and a bit mask of the *unreliable* bits
(|pattern - inverse| below a threshold). OpenCV's rule rejects a pixel with any
unreliable bit. The default ``robust`` rule also keeps a pixel whose only unreliable bit
is the one that changes at the stripe boundary next to its decoded code: such a pixel
straddles two adjacent projector pixels, and either value of that bit gives one of them
(the Gray code property), so it is within one projector pixel either way.

Confidence is the weakest bit's |pattern - inverse| over white - black: near 1 for a
clean pixel, low on a stripe edge (where the code is only known to one pixel) or where
the contrast is poor.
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


_GRAY_TO_BINARY = gray_to_binary(np.arange(1 << 16, dtype=np.uint16))
_KERNEL_3X3 = np.ones((3, 3), np.uint8)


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
        dec.set_reference(frames[0], frames[1])
        for r0 in range(0, stack.shape[0], ROW_TILE):
            rows = slice(r0, min(r0 + ROW_TILE, stack.shape[0]))
            dec.process_rows(rows, frames[:, rows])
        return dec.finish_batch()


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
        self._pairs = [self._pair_info(i) for i in range(2, len(self.names), 2)]
        h, w = camera_shape
        # per axis: code and unreliable-bit masks as low and high bytes (uint8 ops are fastest)
        self._code = np.zeros((2, 2, h, w), np.uint8)  # [axis, byte]
        self._unrel = np.zeros((2, 2, h, w), np.uint8)
        self._min_contrast = np.full((h, w), 255, np.uint8)
        self._white = np.empty((h, w), np.uint8)
        self._black = np.empty((h, w), np.uint8)
        self._thr = np.empty((h, w), np.uint8)
        self._have_reference = False
        self._pending: dict[int, np.ndarray] = {}
        self._done: set[int] = set()
        self._out: CorrespondenceMap | None = None

    def _pair_info(self, index: int) -> tuple[int, int, int]:
        """(axis, byte, bit value) of the pattern pair starting at ``index``."""
        axis = 0 if self.names[index].startswith("col") else 1
        k = int(self.names[index][7:9])
        byte, bit = divmod(self.nbits[axis] - 1 - k, 8)  # position from the least significant
        return axis, byte, 1 << bit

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
        every = slice(None)
        if not self._have_reference and 0 in p and 1 in p:
            self._set_reference(every, p.pop(0), p.pop(1))
            self._have_reference = True
            self._done.update((0, 1))
        if not self._have_reference:
            return
        scratch = _Scratch(self.shape)
        for i in sorted(k for k in p if k % 2 == 0 and k + 1 in p):
            self._accumulate(every, self._pairs[i // 2 - 1], p.pop(i), p.pop(i + 1), scratch)
            self._done.update((i, i + 1))

    # -- batch interface over a band of rows
    def set_reference(self, white: np.ndarray, black: np.ndarray) -> None:
        """White and black frames for the batch interface (before ``process_rows``)."""
        self._set_reference(slice(None), white, black)
        self._have_reference = True

    def process_rows(self, rows: slice, frames: np.ndarray) -> None:
        """Decode one band of rows from all of its frames and finish it (cache-friendly)."""
        scratch = _Scratch(frames.shape[1:])
        for j, info in enumerate(self._pairs):
            self._accumulate(rows, info, frames[2 + 2 * j], frames[3 + 2 * j], scratch)
        self._finish_rows(rows)

    def finish_batch(self) -> CorrespondenceMap:
        self._done.update(range(len(self.names)))
        return self._output()

    # -- kernels
    def _set_reference(self, rows: slice, white: np.ndarray, black: np.ndarray) -> None:
        c = self.codec
        self._white[rows] = white
        self._black[rows] = black
        if c.rule == "opencv":
            self._thr[rows] = min(255, math.ceil(c.bit_threshold))
        else:
            contrast = cv2.subtract(white, black)
            rel = cv2.multiply(contrast, c.bit_threshold_rel, dtype=cv2.CV_8U)  # rounds
            self._thr[rows] = cv2.max(rel, min(255, math.ceil(c.bit_threshold)))

    def _accumulate(self, rows: slice, info, pat: np.ndarray, inv: np.ndarray, s: "_Scratch") -> None:
        """Fold one (pattern, inverse) pair into the code, unreliable-bit and contrast planes.
        In-place numpy uint8 ops (faster here than OpenCV's for these)."""
        axis, byte, one = info
        one = np.uint8(one)
        code = self._code[axis, byte, rows]
        mask = self._unrel[axis, byte, rows]
        np.greater(pat, inv, out=s.flag)
        np.multiply(s.flag.view(np.uint8), one, out=s.tmp)
        np.bitwise_or(code, s.tmp, out=code)
        np.maximum(pat, inv, out=s.tmp)
        np.minimum(pat, inv, out=s.absdiff)
        np.subtract(s.tmp, s.absdiff, out=s.absdiff)
        np.less(s.absdiff, self._thr[rows], out=s.flag)
        np.multiply(s.flag.view(np.uint8), one, out=s.tmp)
        np.bitwise_or(mask, s.tmp, out=mask)
        np.minimum(self._min_contrast[rows], s.absdiff, out=self._min_contrast[rows])

    def _finish_rows(self, rows: slice) -> None:
        c = self.codec
        if self._out is None:
            h, w = self.shape
            v = np.empty((h, w), np.float32) if c.rows else None
            self._out = CorrespondenceMap(np.empty((h, w), np.float32), v, np.empty((h, w), bool),
                                          np.empty((h, w), np.float32), self._white, self._black)
        out = self._out
        white, black = self._white[rows], self._black[rows]
        valid = out.valid[rows]
        if c.rule == "opencv":
            contrast = cv2.absdiff(white, black)
            np.greater(contrast, c.shadow_threshold, out=valid)
        else:
            contrast = cv2.subtract(white, black)
            np.greater(contrast, c.shadow_threshold, out=valid)
            if c.shadow_threshold_rel > 0:
                brightest = self._brightest_neighbour(rows)
                valid &= contrast >= cv2.multiply(brightest, c.shadow_threshold_rel, dtype=cv2.CV_8U)
        codes = []
        for axis in range(2 if c.rows else 1):
            code = np.take(_GRAY_TO_BINARY, self._combine(self._code[axis, :, rows]))
            unrel = self._combine(self._unrel[axis, :, rows])
            ok = self._boundary_rule(code, unrel) if c.rule == "robust" else unrel == 0
            valid &= ok
            valid &= code < self.size_wh[axis]
            codes.append(code)
        invalid = np.logical_not(valid).view(np.uint8)
        nan = np.full(valid.shape, np.nan, np.float32)
        for dst, code in zip((out.u, out.v), codes):
            band = dst[rows]
            band[...] = code
            cv2.copyTo(nan, invalid, dst=band)
        conf = out.confidence[rows]
        np.maximum(contrast, 1, out=contrast)
        conf[...] = cv2.divide(self._min_contrast[rows], contrast, dtype=cv2.CV_32F)
        np.minimum(conf, 1.0, out=conf)
        conf *= valid

    @staticmethod
    def _boundary_rule(code: np.ndarray, unrel: np.ndarray) -> np.ndarray:
        """True where no bit is unreliable, or the only unreliable bit is the one that
        flips between the decoded code and its neighbour (a stripe-boundary pixel)."""
        ok = unrel == 0
        sel = np.flatnonzero(~ok)
        m = unrel.ravel()[sel]
        low = code.ravel()[sel] & (2 * m - 1)
        single = (m & (m - 1)) == 0
        ok.ravel()[sel] = single & ((low == m - 1) | (low == m))
        return ok

    def _brightest_neighbour(self, rows: slice) -> np.ndarray:
        """Max of white - black over each pixel's 3x3 neighbourhood; the rows just outside
        the band are read too, so bands agree exactly with a whole-image pass."""
        h = self.shape[0]
        start, stop, _ = rows.indices(h)
        lo, hi = max(0, start - 1), min(h, stop + 1)
        contrast = cv2.subtract(self._white[lo:hi], self._black[lo:hi])
        grown = cv2.dilate(contrast, _KERNEL_3X3, borderType=cv2.BORDER_REPLICATE)
        return grown[start - lo:start - lo + (stop - start)]

    def finish(self) -> CorrespondenceMap:
        self._finish_rows(slice(0, self.shape[0]))
        return self._output()

    def _output(self) -> CorrespondenceMap:
        out = self._out
        return CorrespondenceMap(out.u, out.v, out.valid, out.confidence, self._white, self._black)

    @staticmethod
    def _combine(pair: np.ndarray) -> np.ndarray:
        """One uint16 from the low and high byte planes."""
        out = pair[1].astype(np.uint16)
        out <<= 8
        out |= pair[0]
        return out


class _Scratch:
    """Work buffers of one band, reused for every bit pair."""

    def __init__(self, shape: tuple[int, int]) -> None:
        self.absdiff = np.empty(shape, np.uint8)
        self.tmp = np.empty(shape, np.uint8)
        self.flag = np.empty(shape, bool)
