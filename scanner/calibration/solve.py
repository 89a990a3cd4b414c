"""Camera, projector and camera-projector calibration from board poses.

The projector is calibrated as an inverse camera. At each board pose the decoded
camera pixels on the board are back-projected onto the board plane (known from the
camera's pose), and grouped by the projector pixel they decoded to: the centroid of
each group is where that projector pixel's centre lands on the board. Sub-pixel
decodes instead give each projector pixel centre a local affine fit, board point
against (u, v), of the samples within one projector pixel of it. Each projector pixel
is thus paired with a board point without quantisation, and without local homographies
around corners (the patented Moreno-Taubin method is not used).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from ..errors import CalibrationError
from ..frames import to_grey8
from ..types import CorrespondenceMap
from .detection import BoardDetection
from .model import LensParams, RigidTransform

# the projector's principal point starts at the image centre and, with lens shift, has far
# to go along a shallow valley: allow many Levenberg-Marquardt iterations
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-15)


INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class QualityGate:
    """What a lens calibration must meet to be kept: reprojection RMS, pixel aspect
    (fx / fy), the principal point's place (within ``principal_margin`` image sizes of
    the image: 0 a camera, inside it; a projector's lens shift puts it near or beyond the
    bottom edge), and the share of corners that had to be dropped as outliers. A wrong
    board file (inner corners or square size) fails here instead of being saved."""

    max_rms_px: float = 1.0
    max_aspect: float = 1.25
    principal_margin: float = 1.0
    max_dropped_corners: float = 0.1
    advice: str = ("check the board file's inner_corners and square_mm against the printed "
                   "board, that the board is flat, evenly lit and in focus, and that the poses "
                   "tilt it and cover the image")

    def check(self, what: str, lens: LensParams, rms_px: float, dropped: int = 0, total: int = 1) -> None:
        """CalibrationError naming every threshold the result misses, and what to check."""
        w, h = lens.size_wh
        m = self.principal_margin
        faults = []
        if not np.isfinite(rms_px) or rms_px > self.max_rms_px:
            faults.append(f"reprojection RMS {rms_px:.2f} px (at most {self.max_rms_px:g})")
        aspect = lens.fx / lens.fy
        if not 1 / self.max_aspect <= aspect <= self.max_aspect:
            faults.append(f"fx / fy = {lens.fx:.0f} / {lens.fy:.0f} = {aspect:.3g} (expected "
                          f"{1 / self.max_aspect:.2f} to {self.max_aspect:.2f})")
        if not (-m * w <= lens.cx <= (1 + m) * w and -m * h <= lens.cy <= (1 + m) * h):
            where = "inside the image" if m == 0 else f"within {m:g} image size(s) of the image"
            faults.append(f"principal point ({lens.cx:.0f}, {lens.cy:.0f}) not {where} "
                          f"({w}x{h})")
        if total and dropped > self.max_dropped_corners * total:
            faults.append(f"{dropped} of {total} corners far from the fit")
        if faults:
            raise CalibrationError(f"{what} calibration refused: {'; '.join(faults)}: {self.advice}")


CAMERA_GATE = QualityGate(principal_margin=0.0)
PROJECTOR_GATE = QualityGate(advice="check that the projector is in focus, that the exposure "
                             "decodes the board well (no saturation), and that the poses tilt "
                             "the board and move it across the projector's image")


@dataclass
class LensCalibration:
    """One lens's result: intrinsics, RMS and per-view reprojection errors, board poses,
    the views used, the corners left out per view (outliers) and each intrinsic's
    standard deviation (``std``, by name: fx fy cx cy k1 k2 p1 p2 k3)."""

    lens: LensParams
    rms_px: float
    view_errors_px: list[float]
    rvecs: list[np.ndarray]
    tvecs: list[np.ndarray]
    used_views: list[int] = field(default_factory=list)
    dropped_corners: dict[int, int] = field(default_factory=dict)
    std: dict[str, float] = field(default_factory=dict)


def _residuals(obj, img, rvecs, tvecs, K, dist) -> list[np.ndarray]:
    """Per view, each point's reprojection error (px)."""
    out = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, r, t, K, dist)
        out.append(np.linalg.norm(proj.reshape(-1, 2) - i.reshape(-1, 2), axis=1))
    return out


def _view_errors(obj, img, rvecs, tvecs, K, dist) -> list[float]:
    return [float(np.sqrt(np.mean(r**2))) for r in _residuals(obj, img, rvecs, tvecs, K, dist)]


def _fit(object_points, image_points, views, keep, size_wh, flags):
    obj = [np.asarray(object_points[v], np.float32)[keep[v]] for v in views]
    img = [np.asarray(image_points[v], np.float32).reshape(-1, 2)[keep[v]].reshape(-1, 1, 2) for v in views]
    try:
        rms, K, dist, rvecs, tvecs, std, *_ = cv2.calibrateCameraExtended(
            obj, img, tuple(size_wh), None, None, flags=flags, criteria=CRITERIA)
    except cv2.error as exc:
        raise CalibrationError(f"calibration failed ({str(exc).strip().splitlines()[-1]}): add "
                               "poses with the board tilted and moved across the image") from None
    return obj, img, float(rms), K, dist, list(rvecs), list(tvecs), std.ravel()


def calibrate_lens(
    object_points: list[np.ndarray],
    image_points: list[np.ndarray],
    size_wh: tuple[int, int],
    reject_factor: float = 3.0,
    min_views: int = 3,
    fix_k3: bool = False,
    gate: QualityGate | None = QualityGate(),
    what: str = "lens",
    corner_outlier_px: float = 4.0,
    outliers: bool = True,
) -> LensCalibration:
    """OpenCV calibration of one lens, refused by ``gate`` (None: kept whatever it is).

    Outlier corners go first: a corner whose reprojection error exceeds both
    ``corner_outlier_px`` and five times the median is left out and the fit repeated
    (up to three rounds), and a view that loses more than a fifth of its corners is left
    out whole. Only then are views whose error exceeds ``reject_factor`` times the median
    dropped, once. So a few corners found far off (where a shadow or the projector's edge
    crosses the board) cost those corners, not good poses. ``fix_k3`` keeps the sixth-
    order radial term at zero: few poses cannot pin it down (projectors: use it).
    ``outliers=False``: one plain fit (the wizard's running RMS)."""
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    views = list(range(len(object_points)))
    if len(views) < min_views:
        raise CalibrationError(f"{len(views)} usable board pose(s); at least {min_views} are needed: "
                               "add poses with the board tilted and moved across the image")
    keep = {v: np.ones(len(object_points[v]), bool) for v in views}
    total = sum(len(object_points[v]) for v in views)
    for _ in range(3):  # outlier corners
        obj, img, rms, K, dist, rvecs, tvecs, std = _fit(object_points, image_points, views, keep,
                                                         size_wh, flags)
        if not outliers:
            break
        res = _residuals(obj, img, rvecs, tvecs, K, dist)
        limit = max(corner_outlier_px, 5.0 * float(np.median(np.concatenate(res))))
        changed = False
        for v, r in zip(views, res):
            bad = r > limit
            if bad.any():
                keep[v][np.flatnonzero(keep[v])[bad]] = False
                changed = True
        if not changed:
            break
        lost = [v for v in views if keep[v].sum() < max(6, 0.8 * len(keep[v]))]
        views = [v for v in views if v not in lost] if len(views) - len(lost) >= min_views else views
    else:
        obj, img, rms, K, dist, rvecs, tvecs, std = _fit(object_points, image_points, views, keep,
                                                         size_wh, flags)
    errors = _view_errors(obj, img, rvecs, tvecs, K, dist)
    median = float(np.median(errors))
    bad = [v for v, e in zip(views, errors) if e > reject_factor * max(median, 0.05)]
    if outliers and bad and len(views) - len(bad) >= min_views:
        views = [v for v in views if v not in bad]
        obj, img, rms, K, dist, rvecs, tvecs, std = _fit(object_points, image_points, views, keep,
                                                         size_wh, flags)
        errors = _view_errors(obj, img, rvecs, tvecs, K, dist)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(f"{what} calibration diverged: add poses that tilt the board more")
    lens = LensParams.from_matrix(size_wh, K, dist)
    dropped = {v: int((~keep[v]).sum()) for v in views if not keep[v].all()}
    if gate is not None:
        gate.check(what, lens, rms, sum(int((~k).sum()) for k in keep.values()), total)
    return LensCalibration(lens, rms, errors, rvecs, tvecs, views, dropped,
                           {n: float(s) for n, s in zip(INTRINSIC_NAMES, std)})


@dataclass(frozen=True)
class ProjectorSamples:
    """Board points paired with the projector pixel centre that lands on them (one pose)."""

    board_points: np.ndarray  # (N, 3) float32, z = 0
    camera_pixels: np.ndarray  # (N, 2) float32, where the camera sees them
    projector_pixels: np.ndarray  # (N, 2) float32, integer projector pixel centres


def projector_samples(
    corr: CorrespondenceMap,
    detection: BoardDetection,
    camera: LensParams,
    board_rvec: np.ndarray,
    board_tvec: np.ndarray,
    projector_size_wh: tuple[int, int],
    min_pixels: int = 3,
    step: int = 3,
) -> ProjectorSamples:
    """Board points (and camera pixels) of projector pixel centres, every ``step``-th
    projector row and column, from the decoded camera pixels on the board.

    Integer maps: the centroid, on the board plane, of the camera pixels that decoded to
    each projector pixel (seen by at least ``min_pixels``). Sub-pixel maps
    (``corr.subpixel``): the camera pixels whose (u, v) fall within one projector pixel
    of each centre (at least ``min_pixels`` of them, spread over both axes) give a
    weighted least-squares affine fit of board (x, y) and camera (x, y) against (u, v),
    evaluated at the centre: exact wherever the board is locally affine in (u, v). Pixels
    at the print's edges (``albedo_edges``) are left out of the fit: there the camera's
    blur mixes a dark and a light square's light, which biases sub-pixel codes by a
    tenth of a pixel (six times the error inside the squares, on the sim); a fit needs no
    particular pixels, where a centroid would shift if some were left out."""
    lens = camera.lens()
    sel = corr.valid & detection.region(corr.shape)
    if corr.subpixel:
        sel &= ~albedo_edges(corr)
    ys, xs = np.nonzero(sel)
    if len(xs) < 100:
        raise CalibrationError("the projector lights almost nothing on the board: check that it "
                               "is on, aimed at the board, and that the exposure is not too low")
    pix = np.stack([xs, ys], axis=1).astype(np.float64)
    rays = lens.rays(pix)
    rot, _ = cv2.Rodrigues(np.asarray(board_rvec, np.float64))
    t = np.asarray(board_tvec, np.float64).ravel()
    normal = rot[:, 2]
    points = rays * ((normal @ t) / (rays @ normal))[:, None]
    board = (points - t) @ rot  # camera frame -> board frame (z ~ 0)
    if corr.subpixel:
        uv = np.stack([corr.u[sel], corr.v[sel]], axis=1).astype(np.float64)
        keep, fitted = _affine_at_centres(uv, np.concatenate([board[:, :2], pix], axis=1),
                                          projector_size_wh, min_pixels, step)
        pw = projector_size_wh[0]
        proj_pts = np.stack([keep % pw, keep // pw], axis=1)
        board_pts = np.concatenate([fitted[:, :2], np.zeros((len(keep), 1))], axis=1)
        return ProjectorSamples(board_pts.astype(np.float32), fitted[:, 2:].astype(np.float32),
                                proj_pts.astype(np.float32))
    pw, ph = projector_size_wh
    k = corr.v[sel].astype(np.int64) * pw + corr.u[sel].astype(np.int64)
    n = pw * ph
    count = np.bincount(k, minlength=n)
    keep = np.flatnonzero(count >= min_pixels)
    keep = keep[((keep % pw) % step == 0) & ((keep // pw) % step == 0)]
    c = count[keep].astype(np.float64)

    def centroid(values: np.ndarray) -> np.ndarray:
        return np.bincount(k, values, minlength=n)[keep] / c

    board_pts = np.stack([centroid(board[:, 0]), centroid(board[:, 1]), np.zeros(len(keep))], axis=1)
    cam_pts = np.stack([centroid(pix[:, 0]), centroid(pix[:, 1])], axis=1)
    proj_pts = np.stack([keep % pw, keep // pw], axis=1)
    return ProjectorSamples(board_pts.astype(np.float32), cam_pts.astype(np.float32),
                            proj_pts.astype(np.float32))


ALBEDO_EDGE_WINDOW = 5  # camera pixels: wider than the camera's blur
ALBEDO_EDGE_FRACTION = 0.2  # of the brightest projector light in the window


def albedo_edges(corr: CorrespondenceMap, window: int = ALBEDO_EDGE_WINDOW,
                 fraction: float = ALBEDO_EDGE_FRACTION) -> np.ndarray:
    """(H, W) bool: pixels near an edge of the surface's albedo, where the projector's
    light on the surface (texture - ambient, in luminance) varies within ``window``
    pixels by more than ``fraction`` of its brightest there. What is left is the
    interiors of the squares (of the dark ones, less: noise on their little light is a
    large fraction of it)."""
    texture, ambient = corr.texture, corr.ambient
    if texture is None or np.ndim(texture) < 2:
        return np.zeros(corr.shape, bool)
    lit = to_grey8(np.asarray(texture)).astype(np.float32)
    if ambient is not None and np.ndim(ambient) >= 2:
        lit = np.maximum(lit - to_grey8(np.asarray(ambient)).astype(np.float32), 0)
    kernel = np.ones((window, window), np.uint8)
    brightest = cv2.dilate(lit, kernel)
    spread = brightest - cv2.erode(lit, kernel)
    return spread > fraction * brightest


def _affine_at_centres(uv: np.ndarray, values: np.ndarray, projector_size_wh: tuple[int, int],
                       min_pixels: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Projector pixel indices (row-major) of the centres kept, and ``values`` (N, m) at
    each, from samples at sub-pixel projector coordinates ``uv`` (N, 2).

    Each sample lies within one pixel of the four centres around it (floor and floor + 1
    on each axis) and joins those on the ``step`` grid, with bilinear weights (1 - |du|)
    (1 - |dv|), so nearer samples count more. Per centre the weighted normal equations
    of values ~ a + b du + c dv are summed with ``np.bincount`` and solved at once;
    a centre needs ``min_pixels`` samples whose (du, dv) spread at least a tenth of a
    pixel along both principal axes (else its fit is not determined)."""
    pw, ph = projector_size_wh
    base = np.floor(uv).astype(np.int64)
    keys, wts, dus, dvs, idx = [], [], [], [], []
    for a in (0, 1):
        for b in (0, 1):
            cu, cv = base[:, 0] + a, base[:, 1] + b
            du, dv = uv[:, 0] - cu, uv[:, 1] - cv
            on = ((cu % step == 0) & (cv % step == 0) & (cu >= 0) & (cu < pw) & (cv >= 0) & (cv < ph)
                  & (np.abs(du) < 1) & (np.abs(dv) < 1))
            keys.append(cv[on] * pw + cu[on])
            wts.append((1 - np.abs(du[on])) * (1 - np.abs(dv[on])))
            dus.append(du[on])
            dvs.append(dv[on])
            idx.append(np.flatnonzero(on))
    key, wt = np.concatenate(keys), np.concatenate(wts)
    du, dv, src = np.concatenate(dus), np.concatenate(dvs), np.concatenate(idx)
    centres, group = np.unique(key, return_inverse=True)
    m = len(centres)

    def wsum(x: np.ndarray) -> np.ndarray:
        return np.bincount(group, wt * x, minlength=m)

    count = np.bincount(group, minlength=m)
    basis = (np.ones_like(du), du, dv)
    normal = np.empty((m, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            normal[:, i, j] = normal[:, j, i] = wsum(basis[i] * basis[j])
    rhs = np.stack([np.stack([wsum(basis[i] * values[src, c]) for i in range(3)], axis=1)
                    for c in range(values.shape[1])], axis=2)  # (m, 3, columns)
    # spread of (du, dv): the weighted covariance's smaller eigenvalue
    w0 = np.maximum(normal[:, 0, 0], 1e-300)
    mu, mv = normal[:, 0, 1] / w0, normal[:, 0, 2] / w0
    suu, suv, svv = normal[:, 1, 1] / w0 - mu**2, normal[:, 1, 2] / w0 - mu * mv, normal[:, 2, 2] / w0 - mv**2
    smallest = (suu + svv) / 2 - np.sqrt(((suu - svv) / 2) ** 2 + suv**2)
    good = (count >= min_pixels) & (smallest > 0.1**2)
    fitted = np.linalg.solve(normal[good], rhs[good])[:, 0, :]
    return centres[good], fitted


@dataclass
class StereoCalibration:
    camera: LensParams
    projector: LensParams
    proj_from_cam: RigidTransform
    rms_px: float


def calibrate_stereo(
    samples: list[ProjectorSamples],
    camera: LensParams,
    projector: LensParams,
    refine_intrinsics: bool = True,
    fix_k3: bool = True,
    max_rms_px: float | None = QualityGate.max_rms_px,
) -> StereoCalibration:
    """Camera-to-projector pose from the shared board points, optionally refining both
    lenses jointly with it (``fix_k3``: keep each lens's k3 as given); refused when its
    RMS exceeds ``max_rms_px`` or a refined lens leaves the lens gates (None: kept)."""
    obj = [s.board_points for s in samples]
    cam = [s.camera_pixels.reshape(-1, 1, 2) for s in samples]
    proj = [s.projector_pixels.reshape(-1, 1, 2) for s in samples]
    cl, pl = camera.lens(), projector.lens()
    flags = cv2.CALIB_USE_INTRINSIC_GUESS if refine_intrinsics else cv2.CALIB_FIX_INTRINSIC
    if refine_intrinsics and fix_k3:
        flags |= cv2.CALIB_FIX_K3
    rms, kc, dc, kp, dp, rot, t, *_ = cv2.stereoCalibrate(
        obj, cam, proj, cl.K.copy(), cl.dist.copy(), pl.K.copy(), pl.dist.copy(),
        tuple(camera.size_wh), flags=flags, criteria=CRITERIA)
    if not (np.all(np.isfinite(kc)) and np.all(np.isfinite(kp)) and kc[0, 0] > 0 and kc[1, 1] > 0
            and kp[0, 0] > 0 and kp[1, 1] > 0 and np.all(np.isfinite(t))):
        raise CalibrationError("camera-projector calibration diverged: add poses that tilt the "
                               "board more, lit by the projector over its whole image")
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, t.ravel()
    out = StereoCalibration(LensParams.from_matrix(camera.size_wh, kc, dc),
                            LensParams.from_matrix(projector.size_wh, kp, dp),
                            RigidTransform.from_matrix(m), float(rms))
    if max_rms_px is not None:
        gate = replace(PROJECTOR_GATE, max_rms_px=max_rms_px)
        gate.check("camera-projector", out.projector, out.rms_px)
        replace(CAMERA_GATE, max_rms_px=np.inf).check("camera (refined with the projector)", out.camera, 0.0)
    return out
