"""The 4-frame stripe boundary code of Rusinkiewicz, Hall-Holt and Levoy (2002): black
and white stripes whose boundaries are told apart by their on/off history over four
frames, decoded by tracking each boundary from frame to frame, so slowly moving objects
scan too; and a real-time mode that decodes every new frame with the three before it.

Patterns: the stripes of ``sequences.stripe_boundary_code(frames)`` side by side across
the projector (113 stripes of 11 columns at 1280 columns, the code centred, its outer
stripes widened to the edges); pattern k shows stripe i white where bit k of its code is
set. A boundary between two stripes may be a ghost in a frame (the same colour on both
sides: no edge to see), but never in two frames running, the last frame and the first
included: the patterns repeat, and a real-time projector shows them over and over.

Decoding (``stripe_kernels``): each frame's edges along each camera row (sub-pixel, with
their polarity); each boundary is tracked through the window by nearest-edge matching
along the row (within ``max_shift_px`` per frame), its colours on both sides in every
frame read from its edges' polarity or, in a frame where it is a ghost, from the run of
that frame around it; the two 4-bit stripe codes name it through the code's table. A
boundary is kept when a neighbour along the row is the next boundary of the code. Only
pixels at boundaries get a projector column (``CorrespondenceMap.v`` is None: ray-plane).

No white or black frame: the map's ``texture`` is each pixel's brightest frame and its
``ambient`` the darkest (a stripe lit in every frame, or in none, gives both alike).
"""

from __future__ import annotations

import functools
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from ..codec_config import CodecConfig
from ..frames import check_image, to_grey8
from ..types import CaptureStack, CorrespondenceMap, PatternSequence
from . import stripe_kernels
from . import stripe_layout
from .base import Codec
from .sequences import BoundaryCode, stripe_boundary_code

MIN_STRIPE_PX = stripe_layout.MIN_STRIPE_PX


@functools.lru_cache(maxsize=8)
def _code(frames: int, start: int) -> BoundaryCode:
    return stripe_boundary_code(frames, start)


class StripeBoundaryConfig(CodecConfig):
    """Stripe boundary code parameters (the scan plan's ``codec`` section with
    ``kind: stripe-boundary``)."""

    kind: Literal["stripe-boundary"] = "stripe-boundary"
    dense: ClassVar[bool] = False  # pixels at the stripe boundaries only
    frames: int = Field(4, ge=3, le=6, description="frames of the code (4 in the paper: 112 "
                        "boundaries)")
    start: int = Field(0, ge=0, description="stripe code the Eulerian circuit starts from")
    stripe_width: int | None = Field(None, ge=MIN_STRIPE_PX, description="projector columns "
                                     "per stripe; default: the projector's width over the stripes")
    min_step: float = Field(12.0, ge=0, le=255, description="grey levels between the two "
                            "sides of an edge")
    min_contrast: float = Field(0.25, ge=0, le=1, description="an edge's step over the sum of "
                                "its two sides (independent of the albedo)")
    max_shift_px: float = Field(3.0, gt=0, le=20, description="camera pixels a boundary may "
                                "move from one frame to the next")
    max_step: float = Field(0.3, gt=0, le=2, description="the bright level either side of a "
                            "boundary may differ by this fraction of their mean (more: a depth "
                            "edge, dropped)")
    average_frames: bool = Field(True, description="a boundary's position: the mean over the "
                                 "frames it is seen in (static scenes), else its newest")

    realtime_ghosts: bool = Field(True, description="real-time mode: also the boundaries that "
                                  "are ghosts in the newest frame, moved on from their edges "
                                  "before it (else only those seen in it)")

    @model_validator(mode="after")
    def _code_exists(self) -> "StripeBoundaryConfig":
        try:
            _code(self.frames, self.start)
        except ValueError as exc:
            raise ValueError(str(exc)) from None
        return self

    def check_triangulation(self, method: str) -> None:
        if method == "ray-ray":
            raise ValueError("scan.triangulation.method ray-ray: the stripe-boundary codec codes "
                             "projector columns only (use ray-plane)")


class StripeBoundaryCodec(Codec):
    """Hall-Holt and Rusinkiewicz's binary stripe boundary code, tracked across frames."""

    Config = StripeBoundaryConfig
    config: StripeBoundaryConfig

    @property
    def code(self) -> BoundaryCode:
        return _code(self.config.frames, self.config.start)

    def layout(self, projector_size_wh: tuple[int, int]) -> tuple[int, int]:
        """(stripe width, offset of the first stripe's left edge) in projector columns.
        ConfigError when the stripes do not fit the projector."""
        c = self.config
        return stripe_layout.layout(projector_size_wh[0], len(self.code.stripes), c.stripe_width,
                                    f"the {c.frames}-frame stripe boundary code", "use fewer frames")

    def boundary_columns(self, projector_size_wh: tuple[int, int]) -> np.ndarray:
        """(boundaries,) float64: projector column of each boundary."""
        return stripe_layout.boundary_columns(*self.layout(projector_size_wh), self.code.boundaries)

    def stripe_of_column(self, projector_size_wh: tuple[int, int]) -> np.ndarray:
        """(Wp,) the stripe each projector column shows."""
        return stripe_layout.stripe_of_column(*self.layout(projector_size_wh), len(self.code.stripes),
                                              projector_size_wh[0])

    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        return tuple(f"stripes{k}" for k in range(self.config.frames))

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        w, h = projector_size_wh
        stripe = self.stripe_of_column(projector_size_wh)
        lines = (self.code.stripes[stripe].T * np.uint8(255)).astype(np.uint8)  # (frames, Wp)
        images = np.ascontiguousarray(np.broadcast_to(lines[:, None, :], (self.config.frames, h, w)))
        return PatternSequence(images, self.pattern_names(projector_size_wh))

    def decoder(self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]
                ) -> "StripeBoundaryDecoder":
        return StripeBoundaryDecoder(self, projector_size_wh, camera_shape)

    def realtime(self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]
                 ) -> "RealtimeStripeDecoder":
        """A decoder that takes an endless stream of frames (the patterns shown over and
        over) and gives a map for each new frame once it holds one of every pattern."""
        return RealtimeStripeDecoder(self, projector_size_wh, camera_shape)

    def decode(self, stack: CaptureStack, projector_size_wh: tuple[int, int]) -> CorrespondenceMap:
        self.check_stack(stack, projector_size_wh)
        dec = self.decoder(projector_size_wh, stack.shape)
        for i in range(len(stack.pattern_names)):
            dec.feed(i, stack.frames[i])
        return dec.result()


class _Edges:
    """One frame's edge lists per camera row (reused frame after frame)."""

    def __init__(self, frames: int, camera_shape: tuple[int, int]) -> None:
        h, w = camera_shape
        m = w // 3 + 1  # edges are at least 3 pixels apart (non-maximum suppression)
        self.pos = np.zeros((frames, h, m), np.float32)
        self.pol = np.zeros((frames, h, m), np.int8)
        self.con = np.zeros((frames, h, m), np.float32)
        self.lev = np.zeros((frames, h, m), np.float32)
        self.cnt = np.zeros((frames, h), np.int32)
        self.grey: np.ndarray | None = None  # (frames, H, W) the frames' luminance

    def detect(self, slot: int, grey: np.ndarray, config: StripeBoundaryConfig) -> None:
        if self.grey is None:
            self.grey = np.empty((len(self.pos), *grey.shape), grey.dtype)
        self.grey[slot] = grey
        stripe_kernels.find_edges(grey, self.scale, config.min_step, config.min_contrast,
                                  self.pos[slot], self.pol[slot], self.con[slot], self.lev[slot],
                                  self.cnt[slot])

    @property
    def scale(self) -> float:
        """8-bit grey levels per level of the frames."""
        return 255.0 / 65535.0 if self.grey is not None and self.grey.dtype == np.uint16 else 1.0


class _Base:
    def __init__(self, codec: StripeBoundaryCodec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        self.codec = codec
        self.config = codec.config
        self.size_wh = (int(projector_size_wh[0]), int(projector_size_wh[1]))
        self.shape = (int(camera_shape[0]), int(camera_shape[1]))
        self.n = self.config.frames
        self.boundary_u = codec.boundary_columns(projector_size_wh)
        self.table = codec.code.table
        self.edges = _Edges(self.n, self.shape)
        self._dtype: np.dtype | None = None

    def _grey(self, index: int, image: np.ndarray) -> np.ndarray:
        check_image(image, f"frame {index}")
        if image.shape[:2] != self.shape:
            raise ValueError(f"frame {index}: expected {self.shape[1]}x{self.shape[0]}, got "
                             f"{image.shape[1]}x{image.shape[0]}")
        if self._dtype is not None and image.dtype != self._dtype:
            raise ValueError(f"frame {index}: {image.dtype}, the earlier frames are {self._dtype}")
        self._dtype = image.dtype
        return to_grey8(image) if image.ndim == 3 else image

    def _map(self, order: np.ndarray, patterns: np.ndarray, anchors: list[int], average: bool,
             ghosts: bool, texture: np.ndarray, ambient: np.ndarray) -> CorrespondenceMap:
        e = self.edges
        u, valid, conf = stripe_kernels.identify(
            e.pos, e.pol, e.con, e.lev, e.cnt, e.grey, order, e.scale, patterns, np.asarray(anchors), self.table, self.config.max_shift_px,
            self.config.max_step, average, ghosts, self.boundary_u)
        return CorrespondenceMap(u, None, valid, conf, texture, ambient, subpixel=True,
                                 projector_size_wh=self.size_wh)


class StripeBoundaryDecoder(_Base):
    """One view of the code's frames (any order; grey or RGB, 8 or 16 bit): the
    boundaries of every frame, tracked through all of them."""

    def __init__(self, codec: StripeBoundaryCodec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        super().__init__(codec, projector_size_wh, camera_shape)
        self.names = codec.pattern_names(projector_size_wh)
        self._done: set[int] = set()
        self._max: np.ndarray | None = None
        self._min: np.ndarray | None = None

    def feed(self, index: int, image: np.ndarray) -> None:
        """Take the frame of pattern ``index``."""
        if not 0 <= index < self.n:
            raise ValueError(f"frame {index}: the stripe-boundary codec has {self.n} patterns")
        if index in self._done:
            raise ValueError(f"frame {index} was fed twice")
        grey = self._grey(index, image)
        self.edges.detect(index, grey, self.config)
        self._max = image.copy() if self._max is None else np.maximum(self._max, image)
        self._min = image.copy() if self._min is None else np.minimum(self._min, image)
        self._done.add(index)

    def result(self) -> CorrespondenceMap:
        missing = [self.names[i] for i in range(self.n) if i not in self._done]
        if missing:
            raise ValueError(f"decoder is missing frames: {', '.join(missing)}")
        order = np.arange(self.n)
        return self._map(order, order, list(range(self.n)), self.config.average_frames, True,
                         self._max, self._min)


class RealtimeStripeDecoder(_Base):
    """The real-time mode: ``push(pattern_index, image)`` for each new frame (the
    patterns over and over, in their order); from the ``frames``-th on, each push gives
    the map of the boundaries seen in that frame, at their positions in it, identified
    with the frames before it (tracked back through them); None before, or while the
    window does not hold every pattern once (a dropped frame)."""

    def __init__(self, codec: StripeBoundaryCodec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        super().__init__(codec, projector_size_wh, camera_shape)
        self._slots: list[int] = []  # ring slots, oldest first
        self._pattern = np.full(self.n, -1, np.int64)  # the pattern each slot holds

    def push(self, pattern_index: int, image: np.ndarray) -> CorrespondenceMap | None:
        if not 0 <= pattern_index < self.n:
            raise ValueError(f"frame of pattern {pattern_index}: the stripe-boundary codec has "
                             f"{self.n} patterns")
        grey = self._grey(pattern_index, image)
        slot = self._slots.pop(0) if len(self._slots) == self.n else len(self._slots)
        self._slots.append(slot)
        self.edges.detect(slot, grey, self.config)
        self._pattern[slot] = pattern_index
        if len(self._slots) < self.n:
            return None
        order = np.asarray(self._slots)
        patterns = self._pattern[order]
        if len(set(patterns.tolist())) != self.n:
            return None
        texture = self.edges.grey.max(axis=0)
        ambient = self.edges.grey.min(axis=0)
        # tracks start in the newest frame, and in the one before for the boundaries that
        # are ghosts in the newest (they are its neighbours along the row)
        return self._map(order, patterns, [self.n - 1, self.n - 2], False,
                         self.config.realtime_ghosts, texture, ambient)
