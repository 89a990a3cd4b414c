"""Calibration on the default sim rig with the scripted board mover, against the sim's
true parameters; then a scan with the calibrated (not the true) parameters."""

from __future__ import annotations

import numpy as np
import pytest

from scanner import build_rig
from scanner.calibration import (
    Calibration,
    calibrate_lens,
    calibrate_stereo,
    detect_board,
    load_board,
    projector_samples,
)
from scanner.controller import capture_frames
from scanner.geometry import rotation_angle_deg
from scanner.triangulation import Triangulator
from sim.board_mover import BOARD_BODY, planned_board_poses, rig_with_board

from .conftest import CONFIGS
from .test_sim_accuracy import check_3d

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def calibrated(default_rig):
    board = load_board(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml")
    cfg = rig_with_board(default_rig, board)
    codec = default_rig.scan.codec
    from scanner.codecs import make_codec

    codec = make_codec(codec.model_dump())
    detections, corrs = [], []
    with build_rig(cfg) as rig:
        world = rig.shared["sim_world"]
        truth = world.true_calibration()
        seq = codec.generate(rig.projector.size_wh)
        rig.projector.load(seq)
        for pose in planned_board_poses():
            world.set_body_pose(BOARD_BODY, pose)
            stack = capture_frames(rig, seq, cfg.scan.timeouts)
            detections.append(detect_board(stack.frames[0], board))  # under the white pattern
            corrs.append(codec.decode(stack, rig.projector.size_wh))
    cam = calibrate_lens([d.object_points for d in detections],
                         [d.image_points for d in detections], truth.camera.size_wh)
    samples = [projector_samples(c, d, cam.lens, cam.rvecs[i], cam.tvecs[i], truth.projector.size_wh)
               for i, (c, d) in enumerate(zip(corrs, detections))]
    proj = calibrate_lens([s.board_points for s in samples], [s.projector_pixels for s in samples],
                          truth.projector.size_wh, fix_k3=True)
    stereo = calibrate_stereo(samples, cam.lens, proj.lens)
    return truth, cam, proj, stereo


def _rel(a, b):
    return abs(a / b - 1)


def test_camera_and_projector_intrinsics_and_extrinsics(calibrated):
    truth, cam, proj, stereo = calibrated
    for name, got, want, tol in (("camera", stereo.camera, truth.camera, 0.002),
                                 ("projector", stereo.projector, truth.projector, 0.005)):
        errs = [_rel(getattr(got, k), getattr(want, k)) for k in ("fx", "fy", "cx", "cy")]
        print(f"{name}: fx fy cx cy relative errors " + " ".join(f"{e:.5f}" for e in errs))
        assert max(errs) <= tol
    dt = np.subtract(stereo.proj_from_cam.translation_mm, truth.proj_from_cam.translation_mm)
    rot = stereo.proj_from_cam.matrix()[:3, :3] @ truth.proj_from_cam.matrix()[:3, :3].T
    print(f"translation error {np.round(dt, 3)} mm, rotation error {rotation_angle_deg(rot):.4f} deg; "
          f"RMS camera {cam.rms_px:.3f} px, projector {proj.rms_px:.3f} px, stereo {stereo.rms_px:.3f} px")
    assert np.linalg.norm(dt) <= 0.5
    assert rotation_angle_deg(rot) <= 0.05
    assert cam.rms_px <= 0.5 and proj.rms_px <= 0.5 and stereo.rms_px <= 0.5


def test_scan_with_calibrated_parameters_meets_3d_targets(calibrated, sim_capture):
    _, _, _, stereo = calibrated
    cal = Calibration(camera=stereo.camera, projector=stereo.projector,
                      proj_from_cam=stereo.proj_from_cam, source="sim board calibration")
    corr = sim_capture.codec.decode(sim_capture.stack, sim_capture.projector_size)
    cloud = Triangulator(cal, "ray-ray", 1.5)(corr)
    spheres, spacing, plane, angle, rms = check_3d(sim_capture, cloud)
    print(f"calibrated: radii {spheres[0].radius:.3f} {spheres[1].radius:.3f} spacing {spacing:.3f} "
          f"plane rms {plane.rms:.3f} normal {angle:.4f} deg surface rms {rms:.3f}")
