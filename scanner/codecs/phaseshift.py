"""Phase shifting: N-step sinusoidal fringes for columns (and rows), unwrapped by a
complementary Gray code of the fringe periods or by multi-frequency heterodyne beats.

Fringe ``n`` of ``N`` shows column ``x`` at ``0.5 + 0.5 cos(2 pi (x + 0.5) / P - 2 pi n / N)``,
so the wrapped phase, found per pixel by least squares over the N frames (``atan2`` of the
sine and cosine sums), is ``2 pi (x + 0.5) / P`` modulo ``2 pi``: it wraps at the left edge
of column ``k P`` (``x = k P - 0.5``), where the Gray code of the period changes too.

Unwrapping:

- ``graycode``: ``n`` Gray code frames give the period ``k1``; one more frame, the Gray
  code bit of half periods (its edges in the middle of each period), gives ``k2``, the
  period of ``x + P / 2``. Near a period's edges (wrapped phase in its first or last
  quarter), where ``k1``'s edge blurs, ``k2`` is used (Zhang et al. 2018, complementary
  Gray code), so no pixel jumps by a period at an edge. In the second and third eighths
  of a period ``k1`` and ``k2`` must agree, in the sixth and seventh ``k2 = k1 + 1``:
  a pixel where they do not (a pixel that mixes two surfaces) is dropped.
- ``multifrequency``: N steps for each of three or more periods; beats of neighbouring
  periods (``a b / |a - b|``) and beats of beats give one phase whose period spans the
  projector, which then unwraps the levels below it one by one (heterodyne temporal
  unwrapping). A pixel whose estimate at any level misses its wrapped phase by more
  than ``unwrap_tolerance`` of a period is dropped. ``u`` is the mean of the periods'
  unwrapped positions (weighted by 1 / period^2), less noisy than any one of them.

Confidence is the modulation, fringe amplitude ``B`` over mean level ``A`` (the weakest
fringe set's); the validity mask asks ``B / A >= min_modulation``, a peak-to-peak fringe
``2 B >= shadow_threshold`` grey levels and ``B >= shadow_threshold_rel`` of the largest
``B`` among the 3x3 neighbours (camera blur spills fringes into shadowed pixels); and a
pixel whose 3x3 neighbours' projector positions span more than ``edge_px`` is dropped
with them: the pixels on both sides of a depth edge mix two surfaces (on the sim scene
some of them decode a whole period off without this test).

Projector gamma: an uncompensated gamma adds harmonics ``m`` of the fringe; N steps cancel
every harmonic except ``m = N +- 1, 2N +- 1, ...``. With gamma 2.2 (the sim's) the phase
errs by 4.6 % of a period with N = 3 (the second harmonic) and 0.19 % with N = 4, and by
no more than the 8-bit patterns' own rounding (under 0.05 %) with N >= 5
(tests/test_phaseshift.py measures it). The default, 16 steps of 8 pixels, is chosen for
noise: on the sim rig it reaches 0.04 mm plane RMS where 8 steps give 0.056 mm.
Frames are decoded at their full depth, on an 8-bit scale (a 16-bit frame keeps its
fractions of a grey level). A grey stack is decoded in one compiled pass over its rows
(``phase_kernels.decode``: each frame read once, nothing whole-image but the results);
the frame-by-frame decoder (live scans, RGB stacks) folds frames into sums as they come
and finishes with the same row passes. ``complementary_unwrap`` and
``heterodyne_unwrap`` are the numpy references of the unwrapping; tests/test_phaseshift.py
holds one of the whole decoder.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from ..codec_config import CodecConfig
from ..errors import ConfigError
from ..frames import check_image
from ..types import CaptureStack, CorrespondenceMap, PatternSequence
from . import phase_kernels
from .base import Codec, with_projector_size
from .graycode import gray_bits, gray_to_binary

Unwrap = Literal["graycode", "multifrequency"]
_LUMA = np.array([0.299, 0.587, 0.114], np.float32)  # Rec. 601, as scanner.frames.to_grey8
TWO_PI = 2.0 * math.pi


def beat(a: float, b: float) -> float:
    """Period of the beat of fringes of periods ``a`` and ``b`` (projector pixels)."""
    return a * b / abs(b - a)


def beat_pyramid(periods: tuple[float, ...]) -> list[list[float]]:
    """Periods of each level of beats: level 0 the periods sorted, each next level the
    beats of neighbours of the one below; the last level has one period."""
    levels = [sorted(periods)]
    while len(levels[-1]) > 1:
        below = levels[-1]
        levels.append([beat(below[i], below[i + 1]) for i in range(len(below) - 1)])
    return levels


class PhaseShiftConfig(CodecConfig):
    """Phase-shifting parameters (the scan plan's ``codec`` section, ``kind: phaseshift``)."""

    kind: Literal["phaseshift"] = "phaseshift"
    steps: int = Field(16, ge=3, le=64, description="phase steps per fringe period (N)")
    unwrap: Unwrap = Field("graycode", description="graycode (complementary Gray code of the "
                           "periods) or multifrequency (heterodyne beats of periods_px)")
    period_px: float = Field(8.0, ge=4, le=4096, description="graycode: fringe period, "
                             "projector pixels")
    periods_px: tuple[float, ...] = Field((16.0, 17.3, 18.6), min_length=3, max_length=8,
                                          description="multifrequency: three or more fringe "
                                          "periods, projector pixels; their beats must span "
                                          "the projector")
    rows: bool = Field(True, description="code projector rows too (ray-ray needs them)")
    min_modulation: float = Field(0.25, ge=0, le=1, description="fringe amplitude over mean "
                                  "level below which a pixel is invalid")
    shadow_threshold: float = Field(8.0, ge=0, le=255, description="minimum peak-to-peak "
                                    "fringe (grey levels) of a lit pixel")
    shadow_threshold_rel: float = Field(0.5, ge=0, le=1, description="also this fraction of "
                                        "the largest fringe amplitude among the 3x3 neighbours")
    edge_px: float = Field(4.0, ge=0, le=4096, description="a pixel whose 3x3 neighbours' "
                           "projector positions span more than this is dropped (it mixes two "
                           "surfaces at a depth edge); 0: off")
    unwrap_tolerance: float = Field(0.35, gt=0, lt=0.5, description="multifrequency: largest "
                                    "miss, in periods, of a level's estimate")

    @field_validator("periods_px")
    @classmethod
    def _periods_usable(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if any(p < 4 or p > 4096 for p in value):
            raise ValueError("each period must be 4 to 4096 projector pixels")
        if len(set(value)) != len(value):
            raise ValueError("periods must differ from each other (equal periods do not beat)")
        return value

    def check_triangulation(self, method: str) -> None:
        if method == "ray-ray" and not self.rows:
            raise ValueError("scan.triangulation.method ray-ray needs scan.codec.rows: true "
                             "(or use ray-plane)")


class PhaseShiftCodec(Codec):
    """N-step phase shifting of columns and rows, with white and black frames
    (51 patterns at 1280x800 with the defaults: 2 + 16 steps + 9 Gray code frames for
    columns, 16 + 8 for rows)."""

    Config = PhaseShiftConfig
    config: PhaseShiftConfig

    # ---------------------------------------------------------------- layout
    def periods(self) -> tuple[float, ...]:
        """The fringe periods (projector pixels) of each axis, in pattern order."""
        c = self.config
        return (c.period_px,) if c.unwrap == "graycode" else tuple(c.periods_px)

    def axes(self, projector_size_wh: tuple[int, int]) -> list[tuple[str, int]]:
        w, h = projector_size_wh
        return [("col", int(w))] + ([("row", int(h))] if self.config.rows else [])

    def gray_frames(self, extent: int) -> int:
        """Gray code frames of an axis (the complementary one included); 0 for multifrequency."""
        if self.config.unwrap != "graycode":
            return 0
        return gray_bits(math.floor(2 * extent / self.config.period_px) + 1)

    def _check_size(self, projector_size_wh: tuple[int, int]) -> None:
        if self.config.unwrap != "multifrequency":
            return
        top = beat_pyramid(self.periods())[-1][0]
        for axis, extent in self.axes(projector_size_wh):
            if top < extent:
                raise ConfigError(f"scan.codec.periods_px: the beat of {list(self.periods())} "
                                  f"spans {top:.0f} projector pixels, less than the projector's "
                                  f"{extent} {'columns' if axis == 'col' else 'rows'} (use periods closer together)")

    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        self._check_size(projector_size_wh)
        names = ["white", "black"]
        for axis, extent in self.axes(projector_size_wh):
            for j in range(len(self.periods())):
                names += [f"{axis}-p{j}-step{n:02d}" for n in range(self.config.steps)]
            nbits = self.gray_frames(extent)
            names += [f"{axis}-gray{k:02d}" for k in range(nbits - 1)]
            if nbits:
                names.append(f"{axis}-gray-half")  # the complementary frame
        return tuple(names)

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        w, h = projector_size_wh
        names, images = self.blank_sequence(projector_size_wh)  # white, black, ...
        i = 2
        n_steps = self.config.steps
        for axis, extent in self.axes(projector_size_wh):
            x = np.arange(extent, dtype=np.float64) + 0.5
            lines = []
            for period in self.periods():
                for n in range(n_steps):
                    lines.append(np.rint(127.5 + 127.5 * np.cos(TWO_PI * (x / period - n / n_steps))))
            nbits = self.gray_frames(extent)
            if nbits:
                v2 = np.floor(2 * x / self.config.period_px).astype(np.int64)  # half periods
                gray = v2 ^ (v2 >> 1)
                lines += [((gray >> (nbits - 1 - k)) & 1) * 255.0 for k in range(nbits)]
            for line in lines:
                line8 = line.astype(np.uint8)
                images[i] = line8[None, :] if axis == "col" else line8[:, None]
                i += 1
        return PatternSequence(images, names)

    # ---------------------------------------------------------------- decoding
    def decoder(self, projector_size_wh: tuple[int, int],
                camera_shape: tuple[int, int]) -> "PhaseShiftDecoder":
        return PhaseShiftDecoder(self, projector_size_wh, camera_shape)

    def decode(self, stack: CaptureStack, projector_size_wh: tuple[int, int]) -> CorrespondenceMap:
        """The whole stack in one compiled pass (``phase_kernels.decode``); RGB stacks go
        frame by frame through the decoder (the same map)."""
        self.check_stack(stack, projector_size_wh)
        frames = stack.frames
        if frames.ndim == 4:
            return super().decode(stack, projector_size_wh)
        fidx, gidx, nbits = self.frame_layout(projector_size_wh)
        u, valid, conf = phase_kernels.decode(np.ascontiguousarray(frames), _scale(frames),
                                              fidx, gidx, nbits, self.plan(projector_size_wh))
        return with_projector_size(_correspondence(u, valid, conf, frames[0], frames[1]),
                                   projector_size_wh)

    def frame_layout(self, projector_size_wh: tuple[int, int]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(fidx, gidx, nbits): the frame of each step of each fringe set (sets, steps),
        set ``a * len(periods) + j`` being period ``j`` of axis ``a``; each axis's Gray code
        frames (axes, most bits), most significant first; how many each axis has."""
        axes = self.axes(projector_size_wh)
        n, k = self.config.steps, len(self.periods())
        nbits = np.array([self.gray_frames(extent) for _, extent in axes], np.int64)
        fidx = np.empty((len(axes) * k, n), np.int64)
        gidx = np.zeros((len(axes), max(1, int(nbits.max()))), np.int64)
        i = 2  # after white and black
        for a in range(len(axes)):
            for j in range(k):
                fidx[a * k + j] = np.arange(i, i + n)
                i += n
            gidx[a, :nbits[a]] = np.arange(i, i + nbits[a])
            i += nbits[a]
        return fidx, gidx, nbits

    def plan(self, projector_size_wh: tuple[int, int]) -> phase_kernels.Plan:
        """The compiled passes' view of this codec for a projector of this size."""
        c = self.config
        periods = self.periods()
        return phase_kernels.Plan(c.unwrap, c.steps, periods, beat_pyramid(periods),
                                  [extent for _, extent in self.axes(projector_size_wh)],
                                  c.min_modulation, c.shadow_threshold, c.shadow_threshold_rel,
                                  c.edge_px, c.unwrap_tolerance)


def to_float_grey(image: np.ndarray) -> np.ndarray:
    """Luminance as float32 on an 8-bit scale at the frame's full depth (a 16-bit frame's
    fractions of a grey level kept; RGB by Rec. 601 weights)."""
    img = image.astype(np.float32)
    if img.ndim == 3:
        img = img @ _LUMA
    if image.dtype == np.uint16:
        img *= np.float32(255.0 / 65535.0)
    return img


def _scale(image: np.ndarray) -> float:
    """Factor to an 8-bit scale of a grey frame's samples."""
    return 255.0 / 65535.0 if image.dtype == np.uint16 else 1.0


def complementary_unwrap(phi: np.ndarray, code: np.ndarray, period: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(u, consistent): projector positions from wrapped phase and the Gray code of half
    periods (``code``, all Gray frames' bits, the complementary one last), and whether the
    period code and its complementary agree where both are sure (numpy reference of
    ``phase_kernels.complementary``)."""
    v2 = gray_to_binary(code).astype(np.int32)  # half periods
    k1 = v2 >> 1
    k2 = (v2 + 1) >> 1  # period of x + P / 2
    frac = phi * np.float32(1 / TWO_PI)
    k = np.where(frac < 0.25, k2, np.where(frac > 0.75, k2 - 1, k1))
    d = k2 - k1
    consistent = ~(((frac > 0.125) & (frac < 0.375) & (d != 0))
                   | ((frac > 0.625) & (frac < 0.875) & (d != 1)))
    u = (k.astype(np.float32) + frac) * np.float32(period) - np.float32(0.5)
    return u, consistent


def heterodyne_unwrap(phases: list[np.ndarray], periods: tuple[float, ...], extent: int,
                      tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, consistent): projector positions from the wrapped phases of fringes of the
    given periods (heterodyne beats up to one phase that spans ``extent`` pixels), and
    whether every level's estimate met its wrapped phase within ``tolerance`` periods
    (numpy reference of ``phase_kernels.heterodyne``)."""
    two_pi = np.float32(TWO_PI)
    order = np.argsort(periods)
    levels = beat_pyramid(tuple(periods))
    wrapped = [[phases[i] for i in order]]
    for lv in range(1, len(levels)):
        prev, lam = wrapped[-1], levels[lv - 1]
        row = []
        for i in range(len(levels[lv])):
            d = prev[i] - prev[i + 1] if lam[i] < lam[i + 1] else prev[i + 1] - prev[i]
            d[d < 0] += two_pi  # in [0, 2 pi): both phases are
            row.append(d)
        wrapped.append(row)
    top = wrapped[-1][0]
    span = TWO_PI * extent / levels[-1][0]  # the phase that x + 0.5 in [0, extent] reaches
    absolute = np.where(top > np.float32(0.5 * (span + TWO_PI)), top - two_pi, top)  # noise below 0
    ok = np.ones(top.shape, bool)
    limit = np.float32(TWO_PI * tolerance)

    def unwrap(estimate: np.ndarray, phase: np.ndarray) -> np.ndarray:
        out = phase + two_pi * np.rint((estimate - phase) / two_pi)
        ok[:] &= np.abs(estimate - out) <= limit
        return out

    for lv in range(len(levels) - 2, -1, -1):  # down the pyramid to the finest period
        absolute = unwrap(absolute * np.float32(levels[lv + 1][0] / levels[lv][0]), wrapped[lv][0])
    lam = levels[0]
    weights = [1.0 / p**2 for p in lam]
    u = absolute * np.float32(weights[0] * lam[0] / TWO_PI)
    for i in range(1, len(lam)):  # the other periods, unwrapped from the finest
        abs_i = unwrap(absolute * np.float32(lam[0] / lam[i]), wrapped[0][i])
        u += abs_i * np.float32(weights[i] * lam[i] / TWO_PI)
    u *= np.float32(1 / sum(weights))
    u -= np.float32(0.5)
    return u, ok


class PhaseShiftDecoder:
    """Frame-by-frame phase-shift decoder for one projector and camera size.

    Fringe frames are folded into per-set sine, cosine and sum planes as they come, in
    any order; Gray code frames are thresholded at (white + black) / 2, so those that come
    before white and black wait for them. Memory: three float32 planes per fringe set and
    one code plane per axis. ``result`` runs the batch decoder's finishing pass on them."""

    def __init__(self, codec: PhaseShiftCodec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        self.codec = codec
        self.config = codec.config
        self.names = codec.pattern_names(projector_size_wh)
        self.shape = tuple(int(s) for s in camera_shape[:2])
        self.plan = codec.plan(projector_size_wh)
        fidx, gidx, nbits = codec.frame_layout(projector_size_wh)
        # what each frame is: (kind, set or axis, step or bit position)
        self._role: dict[int, tuple[str, int, int]] = {}
        for j, frames in enumerate(fidx):
            for step, i in enumerate(frames):
                self._role[int(i)] = ("fringe", j, step)
        for a, frames in enumerate(gidx):
            for k in range(nbits[a]):
                self._role[int(frames[k])] = ("gray", a, int(nbits[a]) - 1 - k)
        self._sums = phase_kernels.new_sums(self.shape, fidx.shape[0])
        self._codes = np.zeros((self.shape[0], len(gidx), self.shape[1]), np.uint16)
        self._white: np.ndarray | None = None
        self._black: np.ndarray | None = None
        self._thr: np.ndarray | None = None
        self._pending: dict[int, np.ndarray] = {}
        self._done: set[int] = set()

    def feed(self, index: int, image: np.ndarray) -> None:
        """Take the frame of pattern ``index``: grey or RGB, 8 or 16 bit."""
        check_image(image, f"frame {index}")
        if image.shape[:2] != self.shape:
            raise ValueError(f"frame {index}: expected {self.shape[1]}x{self.shape[0]}, got "
                             f"{image.shape[1]}x{image.shape[0]}")
        if not 0 <= index < len(self.names):
            raise ValueError(f"frame {index}: the codec has {len(self.names)} patterns")
        if index in self._done or index in self._pending:
            raise ValueError(f"frame {index} was fed twice")
        if index == 0:
            self._white = image
        elif index == 1:
            self._black = image
        else:
            kind, j, step = self._role[index]
            if kind == "fringe":
                self._fold(j, step, image)
            else:
                self._pending[index] = image
        self._done.add(index)
        self._drain()

    def _fold(self, set_index: int, step: int, image: np.ndarray) -> None:
        if image.ndim == 3:
            image = to_float_grey(image)
        phase_kernels.fold(np.ascontiguousarray(image), _scale(image), self._sums, set_index,
                           float(self.plan.sin[step]), float(self.plan.cos[step]))

    def _drain(self) -> None:
        if self._thr is None:
            if self._white is None or self._black is None:
                return
            self._thr = 0.5 * (to_float_grey(self._white) + to_float_grey(self._black))
        for index in sorted(self._pending):
            _, a, pos = self._role[index]
            image = self._pending.pop(index)
            if image.ndim == 3:
                image = to_float_grey(image)
            phase_kernels.gray_bit(np.ascontiguousarray(image), _scale(image), self._thr,
                                   self._codes, a, pos)

    def result(self) -> CorrespondenceMap:
        missing = [self.names[i] for i in range(len(self.names)) if i not in self._done]
        if missing:
            raise ValueError(f"decoder is missing frames: {', '.join(missing)}")
        u, valid, conf = phase_kernels.finish(self._sums, self._codes, self.plan)
        return _correspondence(u, valid, conf, self._white, self._black)


def _correspondence(u: np.ndarray, valid: np.ndarray, conf: np.ndarray, white: np.ndarray,
                    black: np.ndarray) -> CorrespondenceMap:
    return CorrespondenceMap(u[0], u[1] if len(u) > 1 else None, valid, conf, white, black,
                             subpixel=True)
