"""Camera, projector and camera-projector calibration from board poses.

The projector is calibrated as an inverse camera. At each board pose the decoded
camera pixels on the board are back-projected onto the board plane (known from the
camera's pose), and grouped by the projector pixel they decoded to: the centroid of
each group is where that projector pixel's centre lands on the board. Each projector
pixel is thus paired with a board point without quantisation, and without local
homographies around corners (the patented Moreno-Taubin method is not used).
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
    """Centroids, on the board plane, of the camera pixels that decoded to each projector
    pixel (every ``step``-th projector row and column, seen by at least ``min_pixels``)."""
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
