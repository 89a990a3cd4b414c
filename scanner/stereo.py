"""Two-camera stereo: camera pixels matched through their decoded projector codes, and
the two cameras' rays intersected. The projector only labels the surface; its lens and
pose are never used, so it needs no calibration.

Matching, by the kind of codes the codec gives:
- sub-pixel codes (Gray code with ``edges``, phase shifting): each decoded pixel of the
  reference camera A is looked up in camera B by interpolating B's projector coordinate
  maps (Newton steps on the bilinear maps, scanner.stereo_kernels): one point per A pixel,
  on A's pixel grid.
- integer codes (plain Gray code): each projector pixel seen by both cameras is placed in
  each at the centroid of the pixels that decoded it: one point per shared code, at the
  A pixel of the group nearest its centroid.
The rays meet at the midpoint of their closest approach; the gap between them rejects
bad matches (``max_gap_mm``), as the projector ray does in single-camera triangulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .calibration.model import Calibration, LensParams
from .errors import CalibrationError, ConfigError
from .frames import color_rows
from .geometry import invert_transform
from .stereo_kernels import match_subpixel
from .types import CorrespondenceMap, PointCloud

SEED_CELL_PX = 4.0  # projector pixels per cell of the table that starts B's search
MAX_JUMP_PX = 8.0  # a 2x2 block of B whose codes spread wider is a depth edge


@dataclass(frozen=True)
class StereoPair:
    """The two cameras of a stereo calibration: A is the reference (its frame is the
    cloud's), B the other, with its pose from A (``b_from_a``)."""

    name_a: str
    name_b: str
    lens_a: LensParams
    lens_b: LensParams
    b_from_a: np.ndarray

    @classmethod
    def of(cls, calibration: Calibration) -> "StereoPair":
        """The pair of a two-camera calibration; CalibrationError (one line, what to do)
        when it has one camera or its second camera's pose is not calibrated."""
        names = list(calibration.cameras)
        if len(names) != 2:
            raise CalibrationError(
                f"stereo: the calibration holds {len(names)} camera(s) ({', '.join(names)}); "
                "two-camera stereo needs both cameras and their pose: calibrate the stereo rig "
                "(scanner calibrate --rig RIG, steps camera and stereo)")
        b = calibration.cameras[names[1]]
        if b.cam_from_reference is None:
            raise CalibrationError(
                f"stereo: camera {names[1]!r} has no pose from camera {names[0]!r} "
                "(cam_from_reference): the stereo pair is not calibrated; run "
                "'scanner calibrate --rig RIG --step stereo', or import a stereo calibration")
        return cls(names[0], names[1], calibration.cameras[names[0]].lens, b.lens,
                   b.cam_from_reference.matrix())

    def check(self, corr_a: CorrespondenceMap, corr_b: CorrespondenceMap) -> None:
        """Refuse maps that do not fit the calibration (another camera size, maps decoded
        for different projectors, codes without rows)."""
        for name, lens, corr in ((self.name_a, self.lens_a, corr_a), (self.name_b, self.lens_b, corr_b)):
            w, h = lens.size_wh
            if corr.shape != (h, w):
                raise ConfigError(f"calibration: camera {name!r} is {w}x{h} but its frames are "
                                  f"{corr.shape[1]}x{corr.shape[0]}: use the calibration of these cameras")
            if corr.v is None:
                raise ConfigError("stereo: matching the cameras needs codes of columns and rows "
                                  "(codec rows: true)")
        pa, pb = corr_a.projector_size_wh, corr_b.projector_size_wh
        if pa is not None and pb is not None and tuple(pa) != tuple(pb):
            raise ConfigError(f"stereo: the cameras' codes were decoded for different projectors "
                              f"({pa[0]}x{pa[1]} and {pb[0]}x{pb[1]})")


def _finite(corr: CorrespondenceMap) -> np.ndarray:
    """Pixels with both coordinates decoded."""
    return corr.valid & np.isfinite(corr.u) & np.isfinite(corr.v)


def match_subpixel_codes(corr_a: CorrespondenceMap, corr_b: CorrespondenceMap
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A pixel indices (n,), A points (n, 2), B points (n, 2)) for every decoded A pixel
    whose code B's interpolated maps reach."""
    ok_a, ok_b = _finite(corr_a), _finite(corr_b)
    h, w = corr_a.shape
    pix = np.flatnonzero(ok_a)
    ub = np.where(ok_b, corr_b.u, 0).astype(np.float64)
    vb = np.where(ok_b, corr_b.v, 0).astype(np.float64)
    seed = _seed_table(ub, vb, ok_b)
    xy_b, found = match_subpixel(corr_a.u.ravel()[pix], corr_a.v.ravel()[pix], ub, vb, ok_b,
                                 seed, SEED_CELL_PX, MAX_JUMP_PX)
    pix = pix[found]
    xy_a = np.stack([pix % w, pix // w], axis=1).astype(np.float64)
    return pix, xy_a, xy_b[found]


def _seed_table(ub: np.ndarray, vb: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """A B pixel index per ``SEED_CELL_PX`` cell of projector coordinates (-1: none)."""
    idx = np.flatnonzero(ok)
    cx = np.floor(ub.ravel()[idx] / SEED_CELL_PX).astype(np.int64)
    cy = np.floor(vb.ravel()[idx] / SEED_CELL_PX).astype(np.int64)
    keep = (cx >= 0) & (cy >= 0)
    cx, cy, idx = cx[keep], cy[keep], idx[keep]
    table = np.full((int(cy.max(initial=0)) + 2, int(cx.max(initial=0)) + 2), -1, np.int64)
    table[cy, cx] = idx  # any pixel of the cell will do: Newton goes on from there
    return table


def match_integer_codes(corr_a: CorrespondenceMap, corr_b: CorrespondenceMap
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A pixel indices (n,), A centroids (n, 2), B centroids (n, 2)): one per projector
    pixel decoded in both cameras, each camera's point the centroid of its pixels that
    decoded it, the A pixel the one of them nearest A's centroid."""
    ok_a, ok_b = _finite(corr_a), _finite(corr_b)
    ua, va = np.rint(corr_a.u[ok_a]).astype(np.int64), np.rint(corr_a.v[ok_a]).astype(np.int64)
    ub, vb = np.rint(corr_b.u[ok_b]).astype(np.int64), np.rint(corr_b.v[ok_b]).astype(np.int64)
    wp = int(max(ua.max(initial=0), ub.max(initial=0))) + 1
    key_a, key_b = va * wp + ua, vb * wp + ub
    n = int(max(key_a.max(initial=0), key_b.max(initial=0))) + 1
    pix_a = np.flatnonzero(ok_a)
    ca, xa, ya = _centroids(key_a, pix_a, corr_a.shape[1], n)
    cb, xb, yb = _centroids(key_b, np.flatnonzero(ok_b), corr_b.shape[1], n)
    shared = (ca > 0) & (cb > 0)
    # the A pixel of each shared code nearest its centroid (the cloud's pixel of the point)
    sel = shared[key_a]
    keys, pix = key_a[sel], pix_a[sel]
    w = corr_a.shape[1]
    dist = (pix % w - xa[keys]) ** 2 + (pix // w - ya[keys]) ** 2
    order = np.lexsort((dist, keys))
    first = order[np.r_[True, keys[order][1:] != keys[order][:-1]]]
    keys, pix = keys[first], pix[first]
    return pix, np.stack([xa[keys], ya[keys]], axis=1), np.stack([xb[keys], yb[keys]], axis=1)


def _centroids(keys: np.ndarray, pix: np.ndarray, width: int, n: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per code (n bins): pixel count and centroid (x, y) of the pixels ``pix`` with it."""
    count = np.bincount(keys, minlength=n).astype(np.float64)
    safe = np.maximum(count, 1)
    x = np.bincount(keys, weights=(pix % width).astype(np.float64), minlength=n) / safe
    y = np.bincount(keys, weights=(pix // width).astype(np.float64), minlength=n) / safe
    return count, x, y


def ray_midpoints(d_a: np.ndarray, d_b: np.ndarray, c_b: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest approach of rays from the origin along ``d_a`` and from ``c_b`` along
    ``d_b`` (unit, (n, 3), one frame): midpoints (n, 3), gaps (n,) and whether both
    points lie in front of their cameras."""
    b = np.einsum("ij,ij->i", d_a, d_b)
    w0 = -np.asarray(c_b, np.float64)[None, :]  # origin A - origin B
    d = d_a @ w0[0]
    e = d_b @ w0[0]
    den = 1.0 - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (b * e - d) / den
        t = (e - b * d) / den
    p = s[:, None] * d_a
    q = c_b[None, :] + t[:, None] * d_b
    gap = np.linalg.norm(p - q, axis=1)
    return 0.5 * (p + q), gap, (s > 0) & (t > 0) & np.isfinite(gap)


def triangulate_stereo(corr_a: CorrespondenceMap, corr_b: CorrespondenceMap, pair: StereoPair,
                       max_gap_mm: float = 1.5) -> PointCloud:
    """The points of two cameras' correspondence maps, in camera A's frame (mm), with
    A's pixel of each point, colour from A's texture, the rays' gap and the mean of the
    two cameras' confidences."""
    pair.check(corr_a, corr_b)
    subpixel = corr_a.subpixel and corr_b.subpixel
    match = match_subpixel_codes if subpixel else match_integer_codes
    pix, xy_a, xy_b = match(corr_a, corr_b)
    if len(pix) == 0:
        return PointCloud(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), None,
                          np.zeros(0, np.int64), np.zeros(0, np.float32), np.zeros(0, np.float32))
    a_from_b = invert_transform(pair.b_from_a)
    d_a = pair.lens_a.lens().rays(xy_a)
    d_b = pair.lens_b.lens().rays(xy_b) @ a_from_b[:3, :3].T
    points, gap, ahead = ray_midpoints(d_a, d_b, a_from_b[:3, 3])
    keep = ahead & (gap <= max_gap_mm)
    pix, points, gap, xy_b = pix[keep], points[keep], gap[keep], xy_b[keep]
    hb, wb = corr_b.shape
    pix_b = (np.clip(np.rint(xy_b[:, 1]), 0, hb - 1) * wb + np.clip(np.rint(xy_b[:, 0]), 0, wb - 1)
             ).astype(np.int64)
    confidence = 0.5 * (np.asarray(corr_a.confidence, np.float32).ravel()[pix]
                        + np.asarray(corr_b.confidence, np.float32).ravel()[pix_b])
    colors = color_rows(corr_a.texture)[pix]
    return PointCloud(points.astype(np.float32), colors, None, pix, gap.astype(np.float32),
                      confidence.astype(np.float32))
