"""The turntable's axis from a board standing on the table, seen at several angles.

Each board corner moves on a circle about the axis: a plane fit to its positions gives
the axis direction (the plane's normal) and a circle fit in that plane a point on the
axis. The fits of all corners are combined, then refined jointly with the board's pose
by minimising the corners' reprojection error over every angle."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..errors import CalibrationError
from ..geometry import rotation_about_axis
from .model import LensParams, TurntableAxis


@dataclass(frozen=True)
class AxisFit:
    axis: TurntableAxis
    rms_px: float  # corner reprojection RMS after the joint refinement
    initial_direction: np.ndarray
    initial_point: np.ndarray


def _circle_centre(points2d: np.ndarray) -> np.ndarray:
    """Algebraic (Kasa) circle fit."""
    a = np.concatenate([2 * points2d, np.ones((len(points2d), 1))], axis=1)
    sol, *_ = np.linalg.lstsq(a, (points2d**2).sum(axis=1), rcond=None)
    return sol[:2]


def fit_axis(
    angles_rad: list[float],
    board_points: list[np.ndarray],
    image_points: list[np.ndarray],
    camera: LensParams,
) -> AxisFit:
    """Axis (camera frame) from the board's corners ``image_points[i]`` detected at the
    table angles ``angles_rad[i]``, ``board_points[i]`` being those corners in board
    coordinates (a ChArUco board may show different corners at each angle)."""
    if len(angles_rad) < 3:
        raise CalibrationError("the turntable axis needs the board at three or more angles")
    lens = camera.lens()
    objs = [np.asarray(b, np.float64).reshape(-1, 3) for b in board_points]
    poses = []
    for obj, img in zip(objs, image_points):
        ok, rvec, tvec = cv2.solvePnP(obj, np.asarray(img, np.float64), lens.K, lens.dist)
        if not ok:
            raise CalibrationError("could not find the board's pose at one of the angles")
        poses.append((cv2.Rodrigues(rvec)[0], tvec.ravel()))
    track = np.unique(np.concatenate(objs), axis=0)  # every board point seen: each view's pose moves it
    corners = np.stack([track @ r.T + t for r, t in poses], axis=1)  # (point, angle, 3)
    # plane fit per corner: normal = axis direction; circle fit in the plane: the centre
    normals, centres = [], []
    for track in corners:
        c = track.mean(axis=0)
        _, _, vt = np.linalg.svd(track - c)
        n = vt[2]
        if normals and n @ normals[0] < 0:
            n = -n
        u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        uv = np.stack([(track - c) @ u, (track - c) @ v], axis=1)
        cc = _circle_centre(uv)
        normals.append(n)
        centres.append(c + cc[0] * u + cc[1] * v)
    direction = np.mean(normals, axis=0)
    direction /= np.linalg.norm(direction)
    # positive angles turn right-handed about the direction: check with the first corner
    a0, a1 = angles_rad[0], angles_rad[-1]
    p0, p1 = corners[0, 0], corners[0, -1]
    centre0 = np.mean(centres, axis=0)
    turned = rotation_about_axis(direction, a1 - a0) @ (p0 - centre0) + centre0
    if np.linalg.norm(turned - p1) > np.linalg.norm(
            rotation_about_axis(-direction, a1 - a0) @ (p0 - centre0) + centre0 - p1):
        direction = -direction
    # a point on the axis: the centres' mean, moved along the axis next to the board
    point = centre0 + direction * ((corners.mean(axis=(0, 1)) - centre0) @ direction)

    # joint refinement: axis (direction, point) and the board pose at the first angle
    r0, t0 = poses[0]
    x0 = np.concatenate([direction, point, cv2.Rodrigues(r0)[0].ravel(), t0])
    imgs = [np.asarray(i, np.float64).reshape(-1, 2) for i in image_points]

    def resid(x):
        d, p = x[:3] / np.linalg.norm(x[:3]), x[3:6]
        rb, tb = cv2.Rodrigues(x[6:9])[0], x[9:12]
        out = []
        for ang, obj, img in zip(angles_rad, objs, imgs):
            rot = rotation_about_axis(d, ang - angles_rad[0])
            pts = (obj @ rb.T + tb - p) @ rot.T + p
            proj, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), lens.K, lens.dist)
            out.append((proj.reshape(-1, 2) - img).ravel())
        # keep the point next to the board along the axis (it is free to slide along it)
        out.append([(p - (track @ rb.T + tb).mean(axis=0)) @ d])
        return np.concatenate([np.ravel(o) for o in out])

    sol = least_squares(resid, x0, method="lm")
    d = sol.x[:3] / np.linalg.norm(sol.x[:3])
    p = sol.x[3:6]
    r = resid(sol.x)[:-1]
    return AxisFit(TurntableAxis(point_mm=tuple(map(float, p)), direction=tuple(map(float, d))),
                   float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2 * 2))), direction, point)
