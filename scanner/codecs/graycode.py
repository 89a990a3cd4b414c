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
from dataclasses import replace
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np
from pydantic import Field

from .. import kernels, point_buffers
from ..codec_config import CodecConfig
from ..frames import check_image, color_rows, to_grey8
from ..types import CaptureStack, CorrespondenceMap, DecodedCloud, PatternSequence, PointCloud
from . import gray_edges, motion
from .base import Codec

if TYPE_CHECKING:
    from ..triangulation import Triangulator

Rule = Literal["robust", "opencv"]


def gray_bits(n: int) -> int:
    """Bits needed to give each of ``n`` projector columns (or rows) its own code."""
    return max(1, math.ceil(math.log2(n)))


def gray_to_binary(gray: np.ndarray) -> np.ndarray:
    """Binary value of each Gray code in a uint16 array (prefix XOR by doubling shifts)."""
    b = gray.copy()
    for shift in (1, 2, 4, 8):
        b ^= b >> shift
    return b


_KERNEL_3X3 = np.ones((3, 3), np.uint8)


class GrayCodeConfig(CodecConfig):
    """Gray code parameters (the scan plan's ``codec`` section with ``kind: graycode``)."""

    kind: Literal["graycode"] = "graycode"
    shadow_threshold: float = Field(15.0, ge=0, le=255, description="minimum white - black "
                                    "(grey levels) of a lit pixel")
    shadow_threshold_rel: float = Field(0.5, ge=0, le=1, description="robust rule: also this "
                                        "fraction of the brightest 3x3 neighbour's white - black")
    bit_threshold: float = Field(5.0, ge=0, le=255, description="|pattern - inverse| below "
                                 "which a bit is unreliable, grey levels")
    bit_threshold_rel: float = Field(0.08, ge=0, le=1, description="robust rule: raised to this "
                                     "fraction of white - black")
    rule: Rule = "robust"
    rows: bool = Field(True, description="code projector rows too (ray-ray needs them)")
    edges: bool = Field(False, description="sub-pixel codes from the stripe edges, where each "
                        "pattern and its inverse cross (scanner.codecs.gray_edges)")
    motion_limit: float = Field(0.005, ge=0, le=1, description="a view whose lit pixels are "
                                "more than this fraction inconsistent with any still scene "
                                "(pattern + inverse != white + black) is refused: the scene "
                                "moved (scanner.codecs.motion); 1 turns the check off")

    def check_triangulation(self, method: str) -> None:
        if method == "ray-ray" and not self.rows:
            raise ValueError("scan.triangulation.method ray-ray needs scan.codec.rows: true "
                             "(or use ray-plane)")


class GrayCodeCodec(Codec):
    """Gray code columns and rows with inverse frames (44 patterns at 1280x800).

    ``shadow_threshold``: minimum white - black (grey levels) of a lit pixel;
    ``shadow_threshold_rel`` (robust rule only) also asks for that fraction of the largest
    white - black among the 3x3 neighbours: camera blur spills light into shadowed pixels
    next to lit ones, and such a pixel has well under half its neighbour's contrast.
    ``bit_threshold``: |pattern - inverse| below which a bit is unreliable, in grey levels;
    ``bit_threshold_rel`` (robust rule only) raises it to that fraction of white - black.
    """

    Config = GrayCodeConfig
    config: GrayCodeConfig

    # ---------------------------------------------------------------- patterns
    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        w, h = projector_size_wh
        names = ["white", "black"]
        axes = [("col", gray_bits(w))] + ([("row", gray_bits(h))] if self.config.rows else [])
        for axis, nbits in axes:
            for k in range(nbits):  # most significant bit first, as OpenCV
                names += [f"{axis}-bit{k:02d}", f"{axis}-bit{k:02d}-inv"]
        return tuple(names)

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        w, h = projector_size_wh
        names, images = self.blank_sequence(projector_size_wh)  # white, black, ...
        i = 2
        for length, axis in ((w, 1), (h, 0)):
            if axis == 0 and not self.config.rows:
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
        """Decode a whole stack in one pass over its frames (row by row, all bit pairs)."""
        self.check_stack(stack, projector_size_wh)
        dec = GrayCodeDecoder(self, projector_size_wh, stack.shape)
        out = dec.decode_stack(stack.grey8().frames)  # decoded on the luminance
        if stack.frames.dtype != np.uint8 or stack.frames.ndim == 4:
            out = replace(out, texture=stack.frames[0], ambient=stack.frames[1])  # colour kept
        return out


    def decode_points(self, stack: CaptureStack, projector_size_wh: tuple[int, int],
                      triangulator: "Triangulator") -> DecodedCloud | None:
        """Plain Gray code (no stripe edges), either triangulation method: decode and
        triangulate in one compiled pass over the stack (``kernels.gray_points``), the
        points equal to ``decode`` then ``triangulator``'s. None with stripe edges."""
        if self.config.edges:
            return None
        self.check_stack(stack, projector_size_wh)
        triangulator.check_view(stack.shape, projector_size_wh, self.config.rows)
        dec = GrayCodeDecoder(self, projector_size_wh, stack.shape)
        return dec.decode_points(stack.grey8().frames, stack.frames[0], triangulator)


    def stillness(self, stack: CaptureStack, projector_size_wh: tuple[int, int]
                  ) -> motion.StillnessReport | None:
        """The still-scene test over every bit pair against white and black (frames 0
        and 1), on the luminance; None with ``motion_limit`` 1 (the check off)."""
        if self.config.motion_limit >= 1:
            return None
        self.check_stack(stack, projector_size_wh)
        n = len(stack.pattern_names)
        return motion.pair_test(stack.grey8().frames, 0, 1, [(i, i + 1) for i in range(2, n, 2)],
                                self.config.shadow_threshold, self.config.motion_limit)


class GrayCodeDecoder:
    """Gray code decoder for one projector and camera size, batch or frame by frame.

    Frame by frame (``feed``), memory stays bounded: per axis a code plane and an
    unreliable-bit plane. White and black are needed before any bit pair (the bit
    threshold may depend on white - black); frames that arrive early wait until then.
    The per-pixel work runs in the compiled kernels of ``scanner.kernels``.
    """

    def __init__(
        self,
        codec: GrayCodeCodec,
        projector_size_wh: tuple[int, int],
        camera_shape: tuple[int, int],
    ) -> None:
        self.codec = codec
        self.config = codec.config
        self.names = codec.pattern_names(projector_size_wh)
        self.size_wh = projector_size_wh
        self.shape = camera_shape
        self.nbits = (gray_bits(projector_size_wh[0]), gray_bits(projector_size_wh[1]))
        self._naxes = 2 if codec.config.rows else 1
        pairs = [self._pair_info(i) for i in range(2, len(self.names), 2)]
        self._pair_frame = np.arange(2, len(self.names), 2, dtype=np.int64)
        self._pair_axis = np.array([a for a, _ in pairs], np.int64)
        self._pair_bit = np.array([b for _, b in pairs], np.int64)
        self._sizes = np.array(projector_size_wh[:self._naxes], np.int64)
        self._white: np.ndarray | None = None
        self._black: np.ndarray | None = None
        self._thr = self._lit = self._contrast = None
        self._pending: dict[int, np.ndarray] = {}
        self._as_captured: dict[int, np.ndarray] = {}
        self._done: set[int] = set()
        self._planes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._diffs: list[np.ndarray] | None = None  # per axis (nbits, H, W) pattern - inverse

    def _diff_planes(self) -> list[np.ndarray]:
        if self._diffs is None:
            h, w = self.shape
            self._diffs = [np.empty((self.nbits[a], h, w), np.int16) for a in range(self._naxes)]
        return self._diffs

    def _keep_diff(self, index: int, pat: np.ndarray, inv: np.ndarray) -> None:
        """Pattern - inverse of the pair at ``index``, for the stripe-edge refinement."""
        axis = 0 if self.names[index].startswith("col") else 1
        np.subtract(pat, inv, out=self._diff_planes()[axis][int(self.names[index][7:9])],
                    dtype=np.int16)

    def _refined(self, out: CorrespondenceMap) -> CorrespondenceMap:
        """``out`` with sub-pixel codes from the stripe edges (where found)."""
        if not self.config.edges:
            return out
        diffs = self._diff_planes()
        u, _ = gray_edges.refine_axis(out.u, diffs[0], self._contrast, along_rows=True)
        v = out.v
        if out.v is not None:
            v, _ = gray_edges.refine_axis(out.v, diffs[1], self._contrast, along_rows=False)
        return replace(out, u=u, v=v, subpixel=True)

    def _pair_info(self, index: int) -> tuple[int, int]:
        """(axis, bit value) of the pattern pair starting at ``index``."""
        axis = 0 if self.names[index].startswith("col") else 1
        k = int(self.names[index][7:9])
        return axis, 1 << (self.nbits[axis] - 1 - k)  # most significant bit first

    # -- batch
    def decode_stack(self, frames: np.ndarray) -> CorrespondenceMap:
        """Decode an (N, H, W) uint8 stack of this codec's patterns in order."""
        if frames.shape != (len(self.names),) + tuple(self.shape) or frames.dtype != np.uint8:
            raise ValueError(f"expected a ({len(self.names)}, {self.shape[0]}, {self.shape[1]}) "
                             f"uint8 stack, got {frames.shape} {frames.dtype}")
        self._set_reference(frames[0], frames[1])
        out = self._empty_output()
        kernels.gray_decode(np.ascontiguousarray(frames), self._pair_frame, self._pair_axis,
                            self._pair_bit, self._thr, self._lit, self._contrast, self._sizes,
                            self.config.rule == "robust", *self._kernel_outputs(out))
        self._done.update(range(len(self.names)))
        if self.config.edges:
            for i in range(2, len(self.names), 2):
                self._keep_diff(i, frames[i], frames[i + 1])
        return self._refined(out)

    def decode_points(self, frames: np.ndarray, texture: np.ndarray,
                      triangulator: "Triangulator",
                      outputs: point_buffers.PointBuffers | None = None) -> DecodedCloud:
        """Decode an (N, H, W) uint8 stack and triangulate it in one pass; ``texture`` (the
        white frame as captured: grey or colour) gives the point colours. The cloud's
        arrays are ``outputs`` (trimmed), else the process's prepared set where
        ``ScanPipeline.decode_view`` had one of this size mapped ahead
        (``point_buffers.POOL``), else fresh ones."""
        if frames.shape != (len(self.names),) + tuple(self.shape) or frames.dtype != np.uint8:
            raise ValueError(f"expected a ({len(self.names)}, {self.shape[0]}, {self.shape[1]}) "
                             f"uint8 stack, got {frames.shape} {frames.dtype}")
        t = triangulator.tables
        if outputs is None:
            outputs = point_buffers.POOL.take(self.shape[0] * self.shape[1])
        points, colors, pixels, gaps, confidence, valid = kernels.gray_points(
            np.ascontiguousarray(frames), self._pair_frame, self._pair_axis, self._pair_bit,
            self._sizes, self.config.rule == "robust", self._reference_rules(),
            triangulator.kernel_method, t.cam, t.proj, t.planes, t.center, t.lens,
            triangulator.max_gap_mm, t.curved, color_rows(texture), outputs)
        self._done.update(range(len(self.names)))
        cloud = PointCloud(points, colors, None, pixels, gaps, confidence)
        return DecodedCloud(cloud, tuple(self.shape), valid / (self.shape[0] * self.shape[1]))

    # -- frame by frame
    def feed(self, index: int, image: np.ndarray) -> None:
        """Take the frame of pattern ``index``: grey or RGB, 8 or 16 bit (decoded on its
        luminance; the white and black frames are kept as they came, for the texture)."""
        check_image(image, f"frame {index}")
        if image.shape[:2] != self.shape:
            raise ValueError(f"frame {index}: expected {self.shape[1]}x{self.shape[0]}, got "
                             f"{image.shape[1]}x{image.shape[0]}")
        if index in self._done or index in self._pending:
            raise ValueError(f"frame {index} was fed twice")
        if index in (0, 1):
            self._as_captured[index] = image
        self._pending[index] = to_grey8(image)
        self._drain()

    def result(self) -> CorrespondenceMap:
        missing = [self.names[i] for i in range(len(self.names)) if i not in self._done]
        if missing:
            raise ValueError(f"decoder is missing frames: {', '.join(missing)}")
        code, unrel, minc = self._accumulators()
        out = self._empty_output()
        kernels.gray_finish(code, unrel, minc, self._lit, self._contrast, self._sizes,
                            self.config.rule == "robust", *self._kernel_outputs(out))
        out = self._refined(out)
        white, black = self._as_captured.get(0), self._as_captured.get(1)
        if white is not None and (white.dtype != np.uint8 or white.ndim == 3):
            out = replace(out, texture=white, ambient=black)  # colour and depth kept
        return out

    def _drain(self) -> None:
        p = self._pending
        if self._white is None and 0 in p and 1 in p:
            self._set_reference(p.pop(0), p.pop(1))
            self._done.update((0, 1))
        if self._white is None:
            return
        code, unrel, minc = self._accumulators()
        for i in sorted(k for k in p if k % 2 == 0 and k + 1 in p):
            j = i // 2 - 1
            ax = int(self._pair_axis[j])
            pat, inv = np.ascontiguousarray(p.pop(i)), np.ascontiguousarray(p.pop(i + 1))
            if self.config.edges:
                self._keep_diff(i, pat, inv)
            kernels.gray_accumulate(pat, inv, self._thr, code[ax], unrel[ax], minc,
                                    int(self._pair_bit[j]))
            self._done.update((i, i + 1))

    def _accumulators(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._planes is None:
            h, w = self.shape
            self._planes = (np.zeros((self._naxes, h, w), np.uint16),
                            np.zeros((self._naxes, h, w), np.uint16),
                            np.full((h, w), 255, np.uint8))
        return self._planes

    # -- shared
    def _set_reference(self, white: np.ndarray, black: np.ndarray) -> None:
        """Shadow mask, contrast and per-pixel bit threshold from white and black."""
        c = self.config
        self._white = np.ascontiguousarray(white)
        self._black = np.ascontiguousarray(black)
        if c.rule == "opencv":
            contrast = cv2.absdiff(self._white, self._black)
            lit = contrast > c.shadow_threshold
            thr = np.full(self.shape, min(255, math.ceil(c.bit_threshold)), np.uint8)
        else:
            contrast = cv2.subtract(self._white, self._black)
            lit = contrast > c.shadow_threshold
            if c.shadow_threshold_rel > 0:
                # camera blur spills light into shadowed pixels next to lit ones
                brightest = cv2.dilate(contrast, _KERNEL_3X3, borderType=cv2.BORDER_REPLICATE)
                lit &= contrast >= cv2.multiply(brightest, c.shadow_threshold_rel, dtype=cv2.CV_8U)
            rel = cv2.multiply(contrast, c.bit_threshold_rel, dtype=cv2.CV_8U)  # rounds
            thr = cv2.max(rel, min(255, math.ceil(c.bit_threshold)))
        self._contrast, self._lit, self._thr = contrast, lit, thr

    def _reference_rules(self) -> tuple[bool, int, bool, float, np.ndarray, float, int, np.ndarray]:
        """``_set_reference`` as rules, for ``kernels.gray_points``: (contrast |white -
        black| (opencv) or white - black saturated; the shadow threshold as an integer
        (integer contrast above it); whether the 3x3 neighbours count; their factor and
        OpenCV's uint8 product of it with every level; the bit threshold's factor, its
        minimum and the products likewise), so the kernel rounds exactly as OpenCV does."""
        c = self.config
        bit_min = min(255, math.ceil(c.bit_threshold))
        shadow_min = min(255, math.floor(c.shadow_threshold))
        if c.rule == "opencv":
            zeros = np.zeros(256, np.uint8)
            return True, shadow_min, False, 0.0, zeros, 0.0, bit_min, zeros
        levels = np.arange(256, dtype=np.uint8)[None, :]
        lit = cv2.multiply(levels, c.shadow_threshold_rel, dtype=cv2.CV_8U)[0].copy()
        thr = cv2.multiply(levels, c.bit_threshold_rel, dtype=cv2.CV_8U)[0].copy()
        return (False, shadow_min, c.shadow_threshold_rel > 0, float(c.shadow_threshold_rel), lit,
                float(c.bit_threshold_rel), bit_min, thr)

    def _empty_output(self) -> CorrespondenceMap:
        h, w = self.shape
        v = np.empty((h, w), np.float32) if self._naxes > 1 else None
        return CorrespondenceMap(np.empty((h, w), np.float32), v, np.empty((h, w), bool),
                                 np.empty((h, w), np.float32), self._white, self._black,
                                 projector_size_wh=(int(self.size_wh[0]), int(self.size_wh[1])))

    @staticmethod
    def _kernel_outputs(out: CorrespondenceMap) -> tuple[np.ndarray, ...]:
        return out.u, out.v if out.v is not None else out.u, out.valid, out.confidence
