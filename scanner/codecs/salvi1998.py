"""The single-shot colour grid of Salvi, Batlle and Mouaddib (1998): one RGB frame of 29
horizontal red/green/blue and 29 vertical cyan/magenta/yellow slits whose colour triplets
occur once per axis (``grid_pattern``), decoded by ``grid_decode``: slit centres and their
hue, cross-points, and each slit's row or column from the windows of colours along the
slits that cross it.

The correspondence map holds the pixels along the vertical slits (one per camera row and
slit: the pixel nearest the slit's sub-pixel centre): ``u`` is the slit's projector column
there (moved from the centre to the pixel by the local du/dx), exact to the centre's
precision. ``v`` is known only at the cross-points (there from the cross-point's
centroid, moved to the pixel likewise) and NaN elsewhere on the slits: ray-plane
triangulates every slit pixel on its column's plane, ray-ray the cross-points alone (the
triangulator drops a pixel whose v is NaN). Horizontal slits identify rows; their
pixels give no point (a point along one needs its row's plane, which the triangulator
does not have). No reference frame: the map's ``texture`` is the surface's colour
recovered from the slits against the projected colours (``grid_colour``: the light a
full-white projection would add, as white minus black; ``gamma`` and ``color_mixing``
say how the projector's slits reach the camera), its ``ambient`` the unlit level.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from ..codec_config import CodecConfig
from ..device_config import IDENTITY3, Mix3
from ..frames import check_image
from ..types import CorrespondenceMap, PatternSequence
from . import grid_colour, grid_decode, grid_kernels
from .base import Codec
from .grid_pattern import GridLayout, layout, render

PATTERN = "grid"


class Salvi1998Config(CodecConfig):
    """Parameters of the single-shot grid (the scan plan's ``codec`` with ``kind: salvi1998``)."""

    kind: Literal["salvi1998"] = "salvi1998"
    colour_only: ClassVar[bool] = True
    dense: ClassVar[bool] = False  # slit pixels and cross-points only
    pitch_px: tuple[int, int] | None = Field(None, description="projector pixels between "
                                             "neighbouring vertical slits and between horizontal "
                                             "ones; default: the widest that fits")
    width_px: int = Field(3, ge=1, le=32, description="slit width, projector pixels")
    level: int = Field(186, ge=32, le=255, description="a slit's primaries' level (a "
                       "primary both slits light at a crossing is at 255)")
    line_px: int = Field(4, ge=2, le=16, description="camera pixels from a slit's centre "
                         "to the flanks its line response compares it with")
    threshold: float = Field(6.0, ge=0, le=765, description="minimum line response (sum of "
                             "the three channels, 8-bit levels) of a slit centre")
    threshold_rel: float = Field(0.08, ge=0, le=1, description="minimum line response as a "
                                 "fraction of the centre's own level")
    flank_ratio: float = Field(0.25, ge=0, le=1, description="a slit centre whose darker "
                               "flank is below this fraction of the other is dropped (the slit "
                               "runs off a surface's edge)")
    min_saturation: float = Field(0.25, ge=0, le=1, description="colour margin a centre "
                                  "needs for its hue to count")
    min_pixels: int = Field(6, ge=1, description="shortest slit piece kept, camera pixels")
    min_votes: float = Field(1.0, ge=0, description="weight of the window votes a piece "
                             "needs (one window of three slits: 1; one in a run of four: 3)")
    min_share: float = Field(0.6, gt=0, le=1, description="share of its votes its slit "
                             "index needs")
    gamma: float = Field(1.0, gt=0.2, le=5.0, description="the projector's response "
                         "exponent (the wizard's measured gamma; 1: linear or pre-compensated), "
                         "for the surface colour")
    color_mixing: tuple[Mix3, Mix3, Mix3] = Field(
        IDENTITY3, description="the projector's primaries as the camera sees them (row = camera "
        "channel, column = primary), for the surface colour")

    def check_triangulation(self, method: str) -> None:
        """Both methods take its map: ray-plane the slit pixels, ray-ray the cross-points."""


class Salvi1998Codec(Codec):
    """Salvi, Batlle and Mouaddib's 1998 single-shot colour grid."""

    Config = Salvi1998Config
    config: Salvi1998Config

    def layout(self, projector_size_wh: tuple[int, int]) -> GridLayout:
        c = self.config
        return layout(projector_size_wh, c.pitch_px, c.width_px)

    def pattern_names(self, projector_size_wh: tuple[int, int]) -> tuple[str, ...]:
        return (PATTERN,)

    def generate(self, projector_size_wh: tuple[int, int]) -> PatternSequence:
        image = render(self.layout(projector_size_wh), self.config.level)
        return PatternSequence(image[None], (PATTERN,))

    def decoder(self, projector_size_wh: tuple[int, int], camera_shape: tuple[int, int]
                ) -> "Salvi1998Decoder":
        return Salvi1998Decoder(self, projector_size_wh, camera_shape)


def _as_float_rgb(image: np.ndarray) -> np.ndarray:
    scale = 255.0 / 65535.0 if image.dtype == np.uint16 else 1.0
    return np.ascontiguousarray(image, np.float32) * np.float32(scale)


def _as_frame_dtype(image: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """An 8-bit-scale float image as the frames' dtype (uint8 or uint16), rounded."""
    full = 65535.0 if np.dtype(dtype) == np.uint16 else 255.0
    return np.clip(np.rint(image * (full / 255.0)), 0, full).astype(dtype)


class Salvi1998Decoder:
    """Decoder of the one grid frame (RGB, 8 or 16 bit)."""

    def __init__(self, codec: Salvi1998Codec, projector_size_wh: tuple[int, int],
                 camera_shape: tuple[int, int]) -> None:
        self.codec = codec
        self.config = codec.config
        self.size_wh = (int(projector_size_wh[0]), int(projector_size_wh[1]))
        self.grid = codec.layout(self.size_wh)
        self.shape = (int(camera_shape[0]), int(camera_shape[1]))
        self._frame: np.ndarray | None = None
        self.crossings: grid_decode.Crossings | None = None  # after result(): for tests, reports

    def feed(self, index: int, image: np.ndarray) -> None:
        check_image(image, f"frame {index}")
        if index != 0:
            raise ValueError(f"frame {index}: the salvi1998 codec has one pattern")
        if image.ndim != 3:
            raise ValueError("the salvi1998 codec decodes colour frames: the camera must "
                             "deliver RGB (camera.color: true)")
        if image.shape[:2] != self.shape:
            raise ValueError(f"frame {index}: expected {self.shape[1]}x{self.shape[0]}, got "
                             f"{image.shape[1]}x{image.shape[0]}")
        if self._frame is not None:
            raise ValueError(f"frame {index} was fed twice")
        self._frame = image

    def result(self) -> CorrespondenceMap:
        if self._frame is None:
            raise ValueError("the salvi1998 codec's grid frame was not fed")
        c, grid = self.config, self.grid
        frame = _as_float_rgb(self._frame)
        vert, horz, intensity = grid_decode.detect_slits(
            frame, c.line_px, max(1, c.line_px - 1), c.threshold, c.threshold_rel, c.flank_ratio,
            c.min_saturation, c.min_pixels)
        cross = grid_decode.find_crossings(vert, horz, intensity, c.line_px)
        col, col_share, row, row_share = grid_decode.identify(
            vert, horz, cross, 1.6, c.min_votes, c.min_share)
        self.crossings = cross
        h, w = self.shape
        column = np.where(vert.mask, col[vert.labels], -1)
        slopes = grid_decode.fallback_slopes(vert, col, grid)
        u_at = np.zeros((h, w), np.float32)
        pix_x = np.zeros((h, w), np.int64)
        grid_kernels.column_codes(vert.mask, vert.centre, column, grid.col_centre.astype(np.float64),
                                  slopes, vert.labels, 3.0 * grid.pitch_px[0], u_at, pix_x)
        ys, xs = np.nonzero(pix_x >= 0)
        px = pix_x[ys, xs]
        u = np.full((h, w), np.nan, np.float32)
        v = np.full((h, w), np.nan, np.float32)
        valid = np.zeros((h, w), np.bool_)
        conf = np.zeros((h, w), np.float32)
        u[ys, px] = u_at[ys, xs]
        valid[ys, px] = True
        conf[ys, px] = col_share[vert.labels[ys, xs]]
        self._cross_rows(cross, vert, pix_x, column, v, conf, row_share, col_share)
        r, amb, _ = grid_colour.surface_colour(frame, vert, horz, column, slopes, grid, c.level,
                                               c.gamma, np.asarray(c.color_mixing), c.line_px)
        r[ys, px] = r[ys, xs]  # a slit pixel's colour from its slit's centre on the row
        return CorrespondenceMap(u, v, valid, conf, _as_frame_dtype(r, self._frame.dtype),
                                 _as_frame_dtype(amb, self._frame.dtype), subpixel=True,
                                 projector_size_wh=self.size_wh)

    def _cross_rows(self, cross: grid_decode.Crossings, vert: grid_decode.Slits, pix_x: np.ndarray,
                    column: np.ndarray, v: np.ndarray, conf: np.ndarray, row_share: np.ndarray,
                    col_share: np.ndarray) -> None:
        """v at each identified cross-point's pixel on its vertical slit: the row's centre
        moved from the centroid to that pixel by dv/dy (from the cross-points above and
        below on the same slit) across the horizontal slit's slope (from those left and
        right on it)."""
        grid = self.grid
        ok = (cross.col >= 0) & (cross.row >= 0)
        if not ok.any():
            return
        vert_id, horz_id, xy = cross.vert[ok], cross.horz[ok], cross.xy[ok]
        rows, cols = cross.row[ok], cross.col[ok]
        v_row = grid.row_centre[rows]
        dvdy = _neighbour_slope(vert_id, rows, xy[:, 1], v_row)
        slope = _neighbour_slope(horz_id, cols, xy[:, 0], xy[:, 1], default=0.0)  # dy/dx of the slit
        h, w = v.shape
        yr = np.floor(xy[:, 1] + 0.5).astype(np.int64)
        inside = (yr >= 0) & (yr < h)
        for k in np.nonzero(inside)[0]:  # one per cross-point (at most 29 x 29)
            y = yr[k]
            xs = np.nonzero((vert.labels[y] == vert_id[k]) & (pix_x[y] >= 0))[0]
            if len(xs) == 0 or not np.isfinite(dvdy[k]):
                continue
            x = pix_x[y, xs[0]]
            v[y, x] = v_row[k] + dvdy[k] * ((y - xy[k, 1]) - slope[k] * (x - xy[k, 0]))
            conf[y, x] = min(col_share[vert_id[k]], row_share[horz_id[k]])


def _neighbour_slope(line: np.ndarray, index: np.ndarray, pos: np.ndarray, value: np.ndarray,
                     default: float = np.nan) -> np.ndarray:
    """d(value)/d(pos) at each cross-point (per-point arrays) from the cross-points on the
    same ``line`` whose slit ``index`` is one less and one more (or itself and the one
    found, where only one is); ``default`` where neither is."""
    n = len(line)
    key = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(line, index))}
    out = np.full(n, default, np.float64)
    for i in range(n):  # per cross-point (at most 29 x 29)
        lo = key.get((int(line[i]), int(index[i]) - 1), i)
        hi = key.get((int(line[i]), int(index[i]) + 1), i)
        if lo != hi and abs(pos[hi] - pos[lo]) > 1e-6:
            out[i] = (value[hi] - value[lo]) / (pos[hi] - pos[lo])
    return out
