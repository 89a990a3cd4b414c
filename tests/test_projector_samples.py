"""Projector calibration samples from a sub-pixel correspondence map, against the exact
board points of the projector pixel centres (a synthetic board plane, the default
rig's true camera and projector)."""

from __future__ import annotations

import cv2
import numpy as np

from scanner.calibration import BoardDetection, projector_samples
from scanner.geometry import invert_transform
from scanner.types import CorrespondenceMap
from sim.world import SimWorld

BOARD_MM = np.array([[0, 0, 0], [280, 0, 0], [280, 200, 0], [0, 200, 0]], np.float64)


def board_view(cal, rvec: np.ndarray, tvec: np.ndarray) -> tuple[np.ndarray, np.ndarray, BoardDetection]:
    """Exact projector (u, v) per camera pixel (NaN where the projector misses it) of a
    board plane at pose (rvec, tvec), as an (H, W, 2) array; the lit mask; the board's
    outline as a detection."""
    cam, proj = cal.camera.lens(), cal.projector.lens()
    w, h = cam.size_wh
    rot = cv2.Rodrigues(rvec)[0]
    rays = cam.rays(cam.pixel_grid())
    normal = rot[:, 2]
    points = rays * ((normal @ tvec) / (rays @ normal))[:, None]
    pfc = cal.proj_from_cam.matrix()
    uv = proj.project(points @ pfc[:3, :3].T + pfc[:3, 3])
    pw, ph = proj.size_wh
    lit = (uv[:, 0] >= -0.5) & (uv[:, 0] <= pw - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= ph - 0.5)
    uv[~lit] = np.nan
    corners = cam.project(BOARD_MM @ rot.T + tvec)
    return uv.reshape(h, w, 2), lit.reshape(h, w), BoardDetection(corners, BOARD_MM.astype(np.float32))


def exact_board_points(cal, rvec: np.ndarray, tvec: np.ndarray,
                       proj_pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where each projector pixel centre's ray meets the board: board (x, y) and the
    camera pixel that sees it."""
    cam, proj = cal.camera.lens(), cal.projector.lens()
    cam_from_proj = invert_transform(cal.proj_from_cam.matrix())
    centre = cam_from_proj[:3, 3]
    rays = proj.rays(proj_pixels) @ cam_from_proj[:3, :3].T
    rot = cv2.Rodrigues(rvec)[0]
    normal = rot[:, 2]
    points = centre + rays * ((normal @ (tvec - centre)) / (rays @ normal))[:, None]
    return ((points - tvec) @ rot)[:, :2], cam.project(points)


def test_sub_pixel_map_gives_the_exact_board_points(default_rig):
    """From the exact sub-pixel (u, v) every projector pixel centre's board point is
    within a micrometre or so of the truth, where the integer map's centroids are off by
    several hundredths of a millimetre; and more projector pixels get a sample (a fit
    takes the samples up to a pixel around its centre, a centroid only those inside)."""
    cal = SimWorld(default_rig).true_calibration()
    rvec, tvec = np.radians([12.0, 25.0, 3.0]), np.array([-130.0, -90.0, 620.0])
    uv, lit, det = board_view(cal, rvec, tvec)
    h, w = lit.shape
    zeros = np.zeros((h, w), np.uint8)
    fine = CorrespondenceMap(uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32), lit,
                             lit.astype(np.float32), zeros, zeros, subpixel=True)
    coarse = CorrespondenceMap(np.rint(uv[..., 0]).astype(np.float32),
                               np.rint(uv[..., 1]).astype(np.float32), lit, lit.astype(np.float32),
                               zeros, zeros)
    errs = {}
    for name, corr in (("sub-pixel", fine), ("integer", coarse)):
        s = projector_samples(corr, det, cal.camera, rvec, tvec, cal.projector.size_wh)
        board, pixel = exact_board_points(cal, rvec, tvec, s.projector_pixels.astype(np.float64))
        err = np.linalg.norm(s.board_points[:, :2] - board, axis=1)
        cam_err = np.linalg.norm(s.camera_pixels - pixel, axis=1)
        assert np.all(s.board_points[:, 2] == 0)
        assert np.all(s.projector_pixels % 3 == 0)
        errs[name] = (len(s.board_points), float(np.sqrt(np.mean(err**2))), float(err.max()),
                      float(cam_err.max()))
        print(f"{name}: {errs[name][0]} samples, board error rms {errs[name][1]:.2e} max "
              f"{errs[name][2]:.2e} mm, camera pixel error max {errs[name][3]:.2e} px")
    n, rms, worst, cam_worst = errs["sub-pixel"]
    assert n > 20_000 and n > 2 * errs["integer"][0]
    assert rms < 5e-4 and worst < 5e-3 and cam_worst < 0.01
    assert rms < errs["integer"][1] / 20


def test_sub_pixel_map_needs_samples_spread_over_both_axes(default_rig):
    """Projector pixels whose samples all lie on one line in (u, v) have no affine fit
    and are left out, as are those with fewer than ``min_pixels`` samples."""
    cal = SimWorld(default_rig).true_calibration()
    rvec, tvec = np.radians([12.0, 25.0, 3.0]), np.array([-130.0, -90.0, 620.0])
    uv, lit, det = board_view(cal, rvec, tvec)
    h, w = lit.shape
    zeros = np.zeros((h, w), np.uint8)
    v_line = np.rint(uv[..., 1])  # every sample of a centre on its row: no spread in v
    corr = CorrespondenceMap(uv[..., 0].astype(np.float32), v_line.astype(np.float32), lit,
                             lit.astype(np.float32), zeros, zeros, subpixel=True)
    assert len(projector_samples(corr, det, cal.camera, rvec, tvec, cal.projector.size_wh).board_points) == 0
    fine = CorrespondenceMap(uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32), lit,
                             lit.astype(np.float32), zeros, zeros, subpixel=True)
    some = projector_samples(fine, det, cal.camera, rvec, tvec, cal.projector.size_wh)
    fewer = projector_samples(fine, det, cal.camera, rvec, tvec, cal.projector.size_wh, min_pixels=12)
    assert 0 < len(fewer.board_points) < len(some.board_points)
