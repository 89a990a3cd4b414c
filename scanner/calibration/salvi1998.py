"""The calibration model of Salvi, Batlle and Mouaddib (1998): a pinhole camera with one
radial distortion term, from 3D-2D correspondences on a two-plane calibration object.

Initial solution: the linear method of Toscani (the 3x4 projection matrix from the
non-coplanar points, decomposed into intrinsics and pose). Then Gauss-Newton
(Levenberg-Marquardt) minimisation of the discrepancy with the focal length f held
fixed: the parameters are the pixel scales ku, kv (px per mm), the principal point
u0, v0, the radial term k1 and the pose. As in the paper, distortion is applied to the
observed (distorted) image point: Xu = Xd (1 + k1 rd^2), compared in the image plane
with the projection of the 3D point."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..errors import CalibrationError


@dataclass(frozen=True)
class Salvi1998Camera:
    f_mm: float
    ku: float  # px per mm on the image plane, along u
    kv: float
    u0: float
    v0: float
    k1: float  # per mm^2 (on the image plane, distorted coordinates)
    rvec: np.ndarray
    tvec: np.ndarray

    @property
    def fx(self) -> float:  # the OpenCV focal length in px
        return self.f_mm * self.ku

    @property
    def fy(self) -> float:
        return self.f_mm * self.kv

    @property
    def k1_opencv(self) -> float:
        """The nearest OpenCV k1 to first order: this model undistorts (Xu = Xd (1 + k1 rd^2)),
        OpenCV's distorts (xd = xu (1 + k ru^2)), in focal lengths, so k ~ -k1 f^2."""
        return -self.k1 * self.f_mm**2


@dataclass(frozen=True)
class Discrepancy:
    """The paper's Table 1: how far the model is from the calibration points."""

    image_max_px: float
    image_rms_px: float
    object_max_mm: float
    object_rms_mm: float


def _rot(rvec) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, np.float64))[0]


def toscani_linear(obj: np.ndarray, img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, R, t) from the projection matrix fitted linearly (needs non-coplanar points)."""
    n = len(obj)
    if n < 6:
        raise CalibrationError("the linear method needs at least 6 points")
    if np.linalg.matrix_rank(obj - obj.mean(axis=0), tol=1e-6) < 3:
        raise CalibrationError("the calibration points are coplanar: the two-plane object needs both planes")
    a = np.zeros((2 * n, 11))
    b = np.zeros(2 * n)
    x, y, z = obj.T
    u, v = img.T
    a[0::2, 0:3], a[0::2, 3] = obj, 1
    a[0::2, 8:11] = -u[:, None] * obj
    a[1::2, 4:7], a[1::2, 7] = obj, 1
    a[1::2, 8:11] = -v[:, None] * obj
    b[0::2], b[1::2] = u, v
    m, *_ = np.linalg.lstsq(a, b, rcond=None)
    p = np.append(m, 1.0).reshape(3, 4)
    k, r, c_h, *_ = cv2.decomposeProjectionMatrix(p)
    k = k / k[2, 2]
    c = (c_h[:3] / c_h[3]).ravel()
    if np.linalg.det(r) < 0:
        r = -r
    t = -r @ c
    return k, r, t


def _residuals(x, f, obj, img):
    ku, kv, u0, v0, k1 = x[:5]
    pts = obj @ _rot(x[5:8]).T + x[8:11]
    xu_proj = f * pts[:, 0] / pts[:, 2]
    yu_proj = f * pts[:, 1] / pts[:, 2]
    xd = (img[:, 0] - u0) / ku
    yd = (img[:, 1] - v0) / kv
    r2 = xd * xd + yd * yd
    xu_obs = xd * (1 + k1 * r2)
    yu_obs = yd * (1 + k1 * r2)
    # discrepancy on the image plane, expressed in pixels
    return np.concatenate([(xu_obs - xu_proj) * ku, (yu_obs - yu_proj) * kv])


def calibrate_salvi1998(obj: np.ndarray, img: np.ndarray, f_mm: float) -> tuple[Salvi1998Camera, Discrepancy]:
    """Calibrate one camera from 3D points ``obj`` (mm) and their pixels ``img``."""
    obj = np.asarray(obj, np.float64).reshape(-1, 3)
    img = np.asarray(img, np.float64).reshape(-1, 2)
    k, r, t = toscani_linear(obj, img)
    x0 = np.concatenate([[k[0, 0] / f_mm, k[1, 1] / f_mm, k[0, 2], k[1, 2], 0.0],
                         cv2.Rodrigues(r)[0].ravel(), t])
    sol = least_squares(_residuals, x0, args=(f_mm, obj, img), method="lm", xtol=1e-14, ftol=1e-14)
    if not sol.success or not np.all(np.isfinite(sol.x)):
        raise CalibrationError("the Gauss-Newton minimisation did not converge: check the points")
    x = sol.x
    cam = Salvi1998Camera(f_mm, x[0], x[1], x[2], x[3], x[4], x[5:8].copy(), x[8:11].copy())
    return cam, discrepancy(cam, obj, img)


def discrepancy(cam: Salvi1998Camera, obj: np.ndarray, img: np.ndarray) -> Discrepancy:
    """Image discrepancy (px) and object-space discrepancy: the distance of each 3D point
    from the ray through its observed, undistorted pixel (mm)."""
    x = np.concatenate([[cam.ku, cam.kv, cam.u0, cam.v0, cam.k1], cam.rvec, cam.tvec])
    r = _residuals(x, cam.f_mm, obj, img).reshape(2, -1).T
    img_err = np.linalg.norm(r, axis=1)
    pts = obj @ _rot(cam.rvec).T + cam.tvec
    xd = (img[:, 0] - cam.u0) / cam.ku
    yd = (img[:, 1] - cam.v0) / cam.kv
    r2 = xd * xd + yd * yd
    rays = np.stack([xd * (1 + cam.k1 * r2), yd * (1 + cam.k1 * r2), np.full(len(xd), cam.f_mm)], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    along = np.einsum("ij,ij->i", pts, rays)
    obj_err = np.linalg.norm(pts - rays * along[:, None], axis=1)
    return Discrepancy(float(img_err.max()), float(np.sqrt(np.mean(img_err**2))),
                       float(obj_err.max()), float(np.sqrt(np.mean(obj_err**2))))


def match_orderings(planes: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The planes' (object, image) points with each plane's detected corner order (which a
    chessboard detector may give reversed) chosen so the linear model fits best."""
    best = None
    obj = np.concatenate([o for o, _ in planes])
    for flips in range(1 << len(planes)):
        chosen = [(o, i[::-1] if flips >> k & 1 else i) for k, (o, i) in enumerate(planes)]
        img = np.concatenate([i for _, i in chosen])
        try:
            k, r, t = toscani_linear(obj, img)
        except (CalibrationError, cv2.error):
            continue
        proj, _ = cv2.projectPoints(obj, cv2.Rodrigues(r)[0], t, k, None)
        err = float(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1)))
        if best is None or err < best[0]:
            best = (err, chosen)
    if best is None:
        raise CalibrationError("the two-plane object's corners fit no camera")
    return best[1]


def detect_two_plane(image: np.ndarray, obj) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each face's (object points, image points): face 0 left of the image centre, face 1
    right of it (place the object's edge near the centre). The other half is blanked."""
    from .detection import detect_board

    split = image.shape[1] // 2
    fill = np.percentile(image, 99)
    out = []
    for face in (0, 1):
        im = image.copy()
        if face == 0:
            im[:, split:] = fill
        else:
            im[:, :split] = fill
        try:
            det = detect_board(im, obj.face)
        except CalibrationError as exc:
            raise CalibrationError(f"two-plane object, {'left' if face == 0 else 'right'} face: {exc}") from None
        out.append((obj.face_points(face), det.image_points))
    return out


def compare_with_opencv(obj: np.ndarray, img: np.ndarray, size_wh, salvi: Salvi1998Camera):
    """The OpenCV model (k1, k2, p1, p2; k3 fixed) on the same single view, started from
    the linear solution; returns (K, dist, rms_px)."""
    k, _, _ = toscani_linear(obj, img)
    k[0, 1] = 0.0  # OpenCV's model has no skew
    rms, K, dist, _, _ = cv2.calibrateCamera(
        [obj.astype(np.float32)], [img.astype(np.float32).reshape(-1, 1, 2)], tuple(size_wh), k.copy(),
        None, flags=cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3)
    return K, dist.ravel(), float(rms)
