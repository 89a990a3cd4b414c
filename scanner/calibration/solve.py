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

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import CalibrationError
from ..types import CorrespondenceMap
from .detection import BoardDetection
from .model import LensParams, RigidTransform

# the projector's principal point starts at the image centre and, with lens shift, has far
# to go along a shallow valley: allow many Levenberg-Marquardt iterations
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-15)


@dataclass
class LensCalibration:
    """One lens's result: intrinsics, RMS and per-view reprojection errors, board poses."""

    lens: LensParams
    rms_px: float
    view_errors_px: list[float]
    rvecs: list[np.ndarray]
    tvecs: list[np.ndarray]
    used_views: list[int] = field(default_factory=list)


def _view_errors(obj, img, rvecs, tvecs, K, dist) -> list[float]:
    out = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, r, t, K, dist)
        out.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - i.reshape(-1, 2)) ** 2, axis=1)))))
    return out


def calibrate_lens(
    object_points: list[np.ndarray],
    image_points: list[np.ndarray],
    size_wh: tuple[int, int],
    reject_factor: float = 3.0,
    min_views: int = 3,
    fix_k3: bool = False,
) -> LensCalibration:
    """OpenCV calibration of one lens; views whose error exceeds ``reject_factor`` times
    the median are dropped once and the calibration repeated. ``fix_k3`` keeps the sixth-
    order radial term at zero: few poses cannot pin it down (projectors: use it)."""
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    views = list(range(len(object_points)))
    if len(views) < min_views:
        raise CalibrationError(f"{len(views)} usable board pose(s); at least {min_views} are needed: "
                               "add poses with the board tilted and moved across the image")
    for attempt in range(2):
        obj = [np.asarray(object_points[i], np.float32) for i in views]
        img = [np.asarray(image_points[i], np.float32).reshape(-1, 1, 2) for i in views]
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, tuple(size_wh), None, None,
                                                         flags=flags, criteria=CRITERIA)
        errors = _view_errors(obj, img, rvecs, tvecs, K, dist)
        median = float(np.median(errors))
        bad = [v for v, e in zip(views, errors) if e > reject_factor * max(median, 0.05)]
        if attempt == 1 or not bad or len(views) - len(bad) < min_views:
            break
        views = [v for v in views if v not in bad]
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0:
        raise CalibrationError("calibration diverged: add poses that tilt the board more")
    return LensCalibration(LensParams.from_matrix(size_wh, K, dist), float(rms), errors,
                           list(rvecs), list(tvecs), views)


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
    evaluated at the centre: exact wherever the board is locally affine in (u, v)."""
    lens = camera.lens()
    sel = corr.valid & detection.region(corr.shape)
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
) -> StereoCalibration:
    """Camera-to-projector pose from the shared board points, optionally refining both
    lenses jointly with it (``fix_k3``: keep each lens's k3 as given)."""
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
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, t.ravel()
    return StereoCalibration(LensParams.from_matrix(camera.size_wh, kc, dc),
                             LensParams.from_matrix(projector.size_wh, kp, dp),
                             RigidTransform.from_matrix(m), float(rms))
