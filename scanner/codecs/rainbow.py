"""The rainbow pattern: one frame whose hue ramps across the projector's columns, plus a
white and a black reference frame (Tajima and Iwakawa's rainbow range finder, as the
lecture's taxonomy has it: one colour frame codes every column).

Patterns: ``white``, ``black``, ``rainbow``. Column x shows the fully saturated hue
5 (x + 0.5) / W in HSV sectors: red (0) through yellow, green, cyan and blue to magenta
(5), stopping a sector short of the circle so both ends differ. Each primary's level is
pre-compensated for the projector's ``gamma``, so the light it sends is linear in the
hue (at 1280 columns about one 8-bit level a column).

Decoding (``rainbow_kernels``): per camera channel (ramp - black) / (white - black)
cancels the surface's albedo and colour, the ambient light and the projector's black
(``colour_mix``: exact as long as each channel sees some of each frame's light, i.e. no
Bayer mosaic mixing neighbours and no channel that the surface does not reflect), the
projector's ``color_mixing`` is undone, and the hue of what is left gives the column
through the pattern's own table of hue by column (its 8-bit levels included), so the
column is sub-pixel but its noise is that of one frame's colour (about a column RMS on
the sim rig). Columns only: ray-plane triangulation (ray-ray is refused).

Assumptions: a colour camera; the codec is told the projector's response (``gamma``,
the calibration's response step measures it; 1 for a projector whose patterns are
gamma compensated) and its colour mixing (``color_mixing``, as the sim projector's
parameter); the scene does not move during the three frames.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import cv2
import numpy as np
from pydantic import Field, model_validator

from ..codec_config import CodecConfig
from ..types import CaptureStack, CorrespondenceMap, PatternSequence
from . import rainbow_kernels
from .base import Codec
from .colour_mix import IDENTITY3, Mix3, check_colour_frame, unmixing

SECTORS = 5.0  # hue span of the ramp: red (0) to magenta (5) of the 6 sectors
WRAP = 5.5  # a decoded hue above this is red's other side (a little below 0)
_KERNEL_3X3 = np.ones((3, 3), np.uint8)


def hue_colours(h: np.ndarray) -> np.ndarray:
    """(..., 3) linear RGB of fully saturated hues ``h`` (HSV sectors, 0..6)."""
    k = np.floor(h).astype(np.int64) % 6
    f = h - np.floor(h)
    one, zero = np.ones_like(f), np.zeros_like(f)
    table = [(one, f, zero), (1 - f, one, zero), (zero, one, f), (zero, 1 - f, one),
             (f, zero, one), (one, zero, 1 - f)]
    out = np.zeros(h.shape + (3,))
    for s, (r, g, b) in enumerate(table):
        sel = k == s
        out[sel] = np.stack([r[sel], g[sel], b[sel]], axis=-1)
    return out


def hues(rgb: np.ndarray) -> np.ndarray:
    """HSV hue in sectors (0..6) of (..., 3) colours (numpy twin of the kernel's)."""
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    ext = np.where(mx > mn, mx - mn, 1.0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    h = np.where(mx == r, ((g - b) / ext) % 6.0,
                 np.where(mx == g, 2.0 + (b - r) / ext, 4.0 + (r - g) / ext))
    return np.where(h > WRAP, h - 6.0, h)


class RainbowConfig(CodecConfig):
    """Rainbow parameters (the scan plan's ``codec`` section with ``kind: rainbow``)."""

    kind: Literal["rainbow"] = "rainbow"
    colour_only: ClassVar[bool] = True
    rows: ClassVar[bool] = False  # columns only (the wizard's projector step refuses it)
    gamma: float = Field(2.2, gt=0.1, le=5.0, description="the projector's response exponent "
                         "as the camera sees it (the sim projector's gamma; 1: patterns gamma "
                         "compensated)")
    color_mixing: tuple[Mix3, Mix3, Mix3] = Field(
        IDENTITY3, description="the projector's primaries as the camera sees them (row = camera "
        "channel, column = primary), undone before the hue is taken")
    min_contrast: float = Field(10.0, ge=0, le=255, description="white - black (grey levels) "
                                "every channel needs")
    shadow_threshold_rel: float = Field(0.5, ge=0, le=1, description="white - black (all "
                                        "channels) at least this fraction of the brightest 3x3 "
                                        "neighbour's (camera blur spills light into shadows)")
    tolerance: float = Field(0.25, gt=0, le=1, description="the unmixed colour's brightest "
                             "primary may miss 1, and its darkest 0, by this much together")
    smooth_px: float = Field(3.0, ge=0, le=20, description="Gaussian sigma (camera pixels) "
                             "the frames are smoothed by before the hue is taken (0: none); "
                             "one frame's colour is noisy, and the hue's noise falls with it")
    edge_px: float = Field(6.0, ge=0, le=4096, description="a pixel whose 3x3 neighbours' "
                           "columns span more than this is dropped (a depth edge)")

    @model_validator(mode="after")
    def _unmixable(self) -> "RainbowConfig":
        unmixing(self.color_mixing)  # ValueError for a matrix it cannot undo
        return self

    def check_triangulation(self, method: str) -> None:
        if method == "ray-ray":
            raise ValueError("scan.triangulation.method ray-ray: the rainbow codec codes "
                             "projector columns only (use ray-plane)")


class RainbowCodec(Codec):
    """A hue ramp across the columns, with white and black references: 3 frames."""

    Config = RainbowConfig
    config: RainbowConfig

    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        return ("white", "black", "rainbow")

    def ramp_levels(self, width: int) -> np.ndarray:
        """(width, 3) uint8: each column's primary levels (gamma pre-compensated)."""
        h = SECTORS * (np.arange(width) + 0.5) / width
        lin = hue_colours(h)
        return np.round(255.0 * lin ** (1.0 / self.config.gamma)).astype(np.uint8)

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        w, h = projector_size_wh
        images = np.zeros((3, h, w, 3), np.uint8)
        images[0] = 255
        images[2] = self.ramp_levels(w)[None]
        return PatternSequence(images, self.pattern_names(projector_size_wh))

    def table(self, width: int) -> tuple[np.ndarray, np.ndarray]:
        """(hues, columns), hues increasing: the hue the decoder sees at each column of the
        8-bit pattern (columns of one colour merged into their mean column)."""
        lin = (self.ramp_levels(width) / 255.0) ** self.config.gamma
        h = hues(lin)
        uniq, inverse, counts = np.unique(h, return_inverse=True, return_counts=True)
        cols = np.bincount(inverse, weights=np.arange(width, dtype=np.float64)) / counts
        return uniq.astype(np.float64), cols

    def decoder(self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]
                ) -> "RainbowDecoder":
        return RainbowDecoder(self, projector_size_wh, camera_shape)

    def decode(self, stack: CaptureStack, projector_size_wh: tuple[int, int]) -> CorrespondenceMap:
        """The whole stack in one pass (the frames as they came, no copies)."""
        self.check_stack(stack, projector_size_wh)
        dec = RainbowDecoder(self, projector_size_wh, stack.shape)
        for i in range(3):
            dec.check(i, stack.frames[i])
        return dec.decode(stack.frames)


class RainbowDecoder:
    """Frame-by-frame rainbow decoder: keeps the three frames, decodes at ``result``."""

    def __init__(self, codec: RainbowCodec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        self.codec = codec
        self.config = codec.config
        self.size_wh = (int(projector_size_wh[0]), int(projector_size_wh[1]))
        self.shape = tuple(camera_shape)
        self.names = codec.pattern_names(projector_size_wh)
        self._frames: dict[int, np.ndarray] = {}
        self._dtype: np.dtype | None = None

    def check(self, index: int, image: np.ndarray) -> None:
        """ValueError unless ``image`` can be frame ``index`` of this view."""
        self._dtype = check_colour_frame(index, image, "rainbow", self.shape, len(self.names),
                                         self._dtype)

    def feed(self, index: int, image: np.ndarray) -> None:
        """Take the RGB frame of pattern ``index`` (8 or 16 bit; any order)."""
        self.check(index, image)
        if index in self._frames:
            raise ValueError(f"frame {index} was fed twice")
        self._frames[index] = image

    def result(self) -> CorrespondenceMap:
        missing = [self.names[i] for i in range(3) if i not in self._frames]
        if missing:
            raise ValueError(f"decoder is missing frames: {', '.join(missing)}")
        return self.decode(np.stack([self._frames[i] for i in range(3)]))

    def decode(self, frames: np.ndarray) -> CorrespondenceMap:
        """The map of a (3, H, W, 3) white, black, rainbow stack."""
        c = self.config
        scale = 255.0 / 65535.0 if frames.dtype == np.uint16 else 1.0
        table_h, table_x = self.codec.table(self.size_wh[0])
        n, mask, contrast = rainbow_kernels.normalise(np.ascontiguousarray(frames), scale,
                                                      c.min_contrast)
        if c.shadow_threshold_rel > 0:
            drop_spill(mask, contrast, c.shadow_threshold_rel)
        if c.smooth_px > 0:
            n, mask = smooth_ratios(n, mask, c.smooth_px)
        u, valid, conf = rainbow_kernels.decode(n, mask, unmixing(c.color_mixing), table_h,
                                                table_x, c.tolerance, WRAP)
        if c.edge_px > 0:
            drop_depth_edges(u, valid, conf, c.edge_px)
        return CorrespondenceMap(u, None, valid, conf, frames[0], frames[1], subpixel=True,
                                 projector_size_wh=self.size_wh)


def drop_spill(mask: np.ndarray, contrast: np.ndarray, rel: float) -> None:
    """In place: clear ``mask`` where ``contrast`` (white - black summed over the channels)
    is under ``rel`` of its brightest 3x3 neighbour's: a shadowed pixel lit only by blur."""
    brightest = cv2.dilate(contrast, _KERNEL_3X3, borderType=cv2.BORDER_REPLICATE)
    mask[contrast < rel * brightest] = 0.0


def smooth_ratios(n: np.ndarray, mask: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """The ratios ``n`` averaged over a Gaussian of ``sigma`` pixels among the pixels of
    ``mask`` (normalised convolution: unlit pixels do not count), each pixel with the same
    weight (smoothing white - black and ramp - black apart would weight the average by
    brightness, and on a shaded sphere pull each pixel's column toward its brighter side).
    Pixels outside ``mask`` stay out."""
    weight = cv2.GaussianBlur(mask, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    blurred = cv2.GaussianBlur(n, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)  # n is 0 off mask
    out = blurred / np.maximum(weight, 1e-6)[:, :, None]
    return out, mask


def drop_depth_edges(u: np.ndarray, valid: np.ndarray, conf: np.ndarray, edge_px: float) -> None:
    """In place: invalidate pixels whose valid 3x3 neighbours' columns span more than
    ``edge_px`` (pixels over a depth edge mix two surfaces' colours)."""
    hi = cv2.dilate(np.where(valid, u, -np.inf).astype(np.float32), _KERNEL_3X3,
                    borderType=cv2.BORDER_REPLICATE)
    lo = cv2.erode(np.where(valid, u, np.inf).astype(np.float32), _KERNEL_3X3,
                   borderType=cv2.BORDER_REPLICATE)
    bad = valid & (hi - lo > edge_px)
    valid[bad] = False
    u[bad] = np.nan
    conf[bad] = 0.0
