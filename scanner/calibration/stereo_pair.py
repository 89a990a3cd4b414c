"""The pose of a stereo rig's second camera from the reference camera: OpenCV's
stereoCalibrate on the board corners both cameras found at the same poses, with both
lenses as their own calibrations found them (fixed)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import CalibrationError
from .detection import BoardDetection
from .model import LensParams, RigidTransform
from .solve import CRITERIA

MAX_PAIR_RMS_PX = 1.0  # as the camera step's gate
MIN_PAIR_POSES = 3


@dataclass(frozen=True)
class PairCalibration:
    """Camera B's pose from camera A (``cam_from_reference``), the RMS reprojection
    error of the joint fit (pixels, both cameras), how many poses it used, and both
    lenses as the joint fit left them (refined, or as given)."""

    b_from_a: RigidTransform
    rms_px: float
    poses: int
    lens_a: LensParams
    lens_b: LensParams


def shared_corners(a: BoardDetection, b: BoardDetection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The board points both detections hold, and each camera's pixels of them (a
    ChArUco board may show different corners to the two cameras)."""
    key_a = {tuple(np.round(p, 6)): i for i, p in enumerate(a.object_points)}
    pairs = [(key_a[k], j) for j, k in enumerate(tuple(np.round(p, 6)) for p in b.object_points)
             if k in key_a]
    ia = np.array([i for i, _ in pairs], np.int64)
    ib = np.array([j for _, j in pairs], np.int64)
    return a.object_points[ia], a.image_points[ia], b.image_points[ib]


def calibrate_pair(detections: list[tuple[BoardDetection | None, BoardDetection | None]],
                   lens_a: LensParams, lens_b: LensParams, min_corners: int = 6,
                   refine: bool = True) -> PairCalibration:
    """B's pose from A from the poses where both cameras found the board (pairs of
    detections, None where a camera did not), the lenses refined with it (``refine``;
    k3 kept: the pair constrains each lens by the other's views of the same board)
    or fixed; refused with what to do when fewer than ``MIN_PAIR_POSES`` poses are
    shared or the fit's RMS exceeds ``MAX_PAIR_RMS_PX``."""
    obj, img_a, img_b = [], [], []
    for a, b in detections:
        if a is None or b is None:
            continue
        o, pa, pb = shared_corners(a, b)
        if len(o) >= min_corners:
            obj.append(o.astype(np.float32))
            img_a.append(pa.reshape(-1, 1, 2).astype(np.float32))
            img_b.append(pb.reshape(-1, 1, 2).astype(np.float32))
    if len(obj) < MIN_PAIR_POSES:
        raise CalibrationError(f"stereo: both cameras found the board at {len(obj)} pose(s); the pair "
                               f"needs {MIN_PAIR_POSES} or more: place the board where both cameras see "
                               "all of it (nearer the middle between them)")
    la, lb = lens_a.lens(), lens_b.lens()
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3 if refine else cv2.CALIB_FIX_INTRINSIC
    rms, ka, da, kb, db, rot, t, _, _ = cv2.stereoCalibrate(
        obj, img_a, img_b, la.K.copy(), la.dist.copy(), lb.K.copy(), lb.dist.copy(),
        tuple(lens_a.size_wh), flags=flags, criteria=CRITERIA)
    if not (np.isfinite(rms) and np.all(np.isfinite(t)) and ka[0, 0] > 0 and kb[0, 0] > 0):
        raise CalibrationError("stereo: the camera pair's fit diverged: add poses that tilt the board")
    if rms > MAX_PAIR_RMS_PX:
        raise CalibrationError(f"stereo: the camera pair's reprojection RMS is {rms:.2f} px (over "
                               f"{MAX_PAIR_RMS_PX} px): check that both cameras' calibrations are of "
                               "these cameras, and that the board did not move between their images")
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, np.asarray(t).ravel()
    return PairCalibration(RigidTransform.from_matrix(m), float(rms), len(obj),
                           LensParams.from_matrix(lens_a.size_wh, ka, da),
                           LensParams.from_matrix(lens_b.size_wh, kb, db))
