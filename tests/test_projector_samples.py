"""Projector calibration samples from a sub-pixel correspondence map, against the exact
board points of the projector pixel centres (a synthetic board plane, the default
rig's true camera and projector)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from scanner import load_rig
from scanner.calibration import BoardDetection, projector_samples
from scanner.calibration.solve import albedo_edges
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


def test_albedo_edges_flag_the_print_edges_and_dark_squares_only():
    """A light square beside a dark one, blurred as the camera blurs: the five columns
    of pixels about the edge are flagged, both interiors are not; a flat texture (or
    none) flags nothing."""
    lit = np.full((40, 80), 200.0, np.float32)
    lit[:, 40:] = 20.0  # a dark square on the right
    lit = cv2.GaussianBlur(lit, (0, 0), 0.7)
    zeros = np.zeros((40, 80), np.uint8)
    corr = CorrespondenceMap(zeros.astype(np.float32), zeros.astype(np.float32), zeros == 0,
                             zeros.astype(np.float32), lit.astype(np.uint8) + 10, zeros + 10,
                             subpixel=True)
    edges = albedo_edges(corr)
    assert (edges == edges[0]).all() and np.array_equal(np.flatnonzero(edges[0]), np.arange(38, 43))
    flat = replace(corr, texture=zeros + 120)
    assert not albedo_edges(flat).any() and not albedo_edges(replace(corr, texture=None)).any()


@pytest.mark.slow
def test_phase_shift_calibrates_the_projector_several_times_better_than_gray_code(default_rig):
    """Three poses of the sim's checkerboard, decoded with Gray code and with 16-step
    phase shifting (configs/sim-rig-phase.yaml), the board poses and camera known: the
    projector's reprojection RMS from the phase codes is under a fifth of Gray code's
    (the issue asks for half), and leaving the print's edges in triples it (the camera's
    blur mixes the fringes of a dark and a light square there)."""
    from scanner.calibration import calibrate_lens, detect_board, load_board
    from scanner.codecs.base import make_codec
    from scanner.types import CaptureStack
    from sim.board_mover import BOARD_BODY, planned_board_poses, rig_with_board

    from .conftest import CONFIGS

    board = load_board(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml")
    phase_rig = load_rig(CONFIGS / "sim-rig-phase.yaml")
    world = SimWorld(rig_with_board(default_rig, board))
    cal = world.true_calibration()
    psize = tuple(default_rig.projector.lens.size_wh)
    rng = np.random.default_rng(3)
    samples: dict[str, list] = {"graycode": [], "phase": [], "phase, print edges kept": []}
    for pose in planned_board_poses(default_rig, board)[:3]:
        world.set_body_pose(BOARD_BODY, pose)
        rvec, tvec = cv2.Rodrigues(pose[:3, :3])[0].ravel(), pose[:3, 3]
        for name, codec in (("graycode", make_codec(default_rig.scan.codec)),
                            ("phase", make_codec(phase_rig.scan.codec))):
            seq = codec.generate(psize)
            frames = []
            for image in seq.images:
                world.set_pattern(image)
                frames.append(world.render(rng))
            corr = codec.decode(CaptureStack(np.stack(frames), seq.names), psize)
            det = detect_board(frames[codec.reference_index("white", psize)], board)
            samples[name].append(projector_samples(corr, det, cal.camera, rvec, tvec, psize))
            if name == "phase":
                no_mask = replace(corr, texture=np.zeros_like(corr.texture))
                samples["phase, print edges kept"].append(
                    projector_samples(no_mask, det, cal.camera, rvec, tvec, psize))
    rms = {}
    for name, found in samples.items():
        fit = calibrate_lens([s.board_points for s in found], [s.projector_pixels for s in found],
                             psize, fix_k3=True, gate=None, what="projector")
        rms[name] = fit.rms_px
    print("projector reprojection RMS (px): " + ", ".join(f"{k} {v:.4f}" for k, v in rms.items()))
    assert rms["phase"] < rms["graycode"] / 5 and rms["phase"] < 0.03
    assert rms["phase, print edges kept"] > 3 * rms["phase"]
