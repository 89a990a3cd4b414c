"""`scanner calibrate --auto` on the sim turntable rig (the default rig's camera and
projector), against the sim's true parameters; then a scan with the calibrated (not the
true) parameters; and the wizard's failure paths."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from scanner import load_calibration, load_rig
from scanner.calibration.wizard import CalibrationWizard
from scanner.calibration import calibrate_lens, load_board, projector_samples
from scanner.errors import CalibrationError, DeviceError
from scanner.geometry import rotation_angle_deg
from scanner.triangulation import Triangulator
from sim.board_mover import BOARD_BODY, SimStation, planned_board_poses
from sim.world import SimWorld

from .conftest import CONFIGS
from .test_config_errors import run_cli
from .test_sim_accuracy import check_3d

pytestmark = pytest.mark.slow
BOARD = CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml"


@pytest.fixture(scope="module")
def wizard_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("calib") / "cal"
    res = run_cli("calibrate", "--rig", str(CONFIGS / "sim-turntable.yaml"), "--board", str(BOARD),
                  "--auto", "--out", str(out))
    assert res.returncode == 0, res.stderr
    truth = SimWorld(load_rig(CONFIGS / "sim-turntable.yaml")).true_calibration()
    return load_calibration(out / "calibration.yaml"), truth, out, res.stdout


def _rel(a, b):
    return abs(a / b - 1)


def test_wizard_recovers_the_true_parameters(wizard_run):
    cal, truth, out, stdout = wizard_run
    for name, got, want, tol in (("camera", cal.camera, truth.camera, 0.002),
                                 ("projector", cal.projector, truth.projector, 0.005)):
        errs = [_rel(getattr(got, k), getattr(want, k)) for k in ("fx", "fy", "cx", "cy")]
        print(f"{name}: fx fy cx cy relative errors " + " ".join(f"{e:.5f}" for e in errs))
        assert max(errs) <= tol
    dt = np.subtract(cal.proj_from_cam.translation_mm, truth.proj_from_cam.translation_mm)
    rot = cal.proj_from_cam.matrix()[:3, :3] @ truth.proj_from_cam.matrix()[:3, :3].T
    d_true = np.asarray(truth.turntable.direction) / np.linalg.norm(truth.turntable.direction)
    axis_deg = np.degrees(np.arccos(np.clip(np.asarray(cal.turntable.direction) @ d_true, -1, 1)))
    off = np.asarray(cal.turntable.point_mm) - np.asarray(truth.turntable.point_mm)
    axis_mm = np.linalg.norm(off - (off @ d_true) * d_true)
    print(f"extrinsics: {np.linalg.norm(dt):.3f} mm, {rotation_angle_deg(rot):.4f} deg; axis "
          f"{axis_deg:.4f} deg, {axis_mm:.3f} mm; gamma {cal.projector_gamma:.4f}; errors {cal.errors}")
    assert np.linalg.norm(dt) <= 0.5 and rotation_angle_deg(rot) <= 0.05
    assert axis_deg <= 0.1 and axis_mm <= 0.5
    assert abs(cal.projector_gamma - 2.2) <= 0.05
    assert cal.errors["camera_rms_px"] <= 0.5 and cal.errors["projector_rms_px"] <= 0.5
    assert set(cal.steps) == {"exposure", "latency", "response", "camera", "projector", "turntable",
                              "validate"}
    assert cal.camera_exposure_us is not None
    # the validate step scanned the VDI/VDE 2634 artefact with this calibration and measured it
    v = cal.steps["validate"].errors
    print(f"validate step: {cal.steps['validate'].notes}")
    assert abs(v["sphere0_radius_error_mm"]) <= 0.15 and abs(v["sphere1_radius_error_mm"]) <= 0.15
    assert abs(v["spacing_error_mm"]) <= 0.2 and v["plane_rms_mm"] <= 0.6
    for name in ("opencv.yaml", "coverage.png", "residuals.png", "residual-vectors.png"):
        assert (out / name).is_file()
    assert "RMS" in stdout and "next:" in stdout  # it says what it found and what to add


def test_scan_with_the_calibrated_parameters_meets_3d_targets(wizard_run, sim_capture):
    cal = wizard_run[0]
    corr = sim_capture.codec.decode(sim_capture.stack, sim_capture.projector_size)
    cloud = Triangulator(cal, "ray-ray", 1.5)(corr)
    spheres, spacing, plane, angle, rms = check_3d(sim_capture, cloud)
    print(f"calibrated: radii {spheres[0].radius:.3f} {spheres[1].radius:.3f} spacing {spacing:.3f} "
          f"plane rms {plane.rms:.3f} normal {angle:.4f} deg surface rms {rms:.3f}")


def test_rerunning_one_step_keeps_the_others(wizard_run, tmp_path):
    cal, _, out, _ = wizard_run
    res = run_cli("calibrate", "--rig", str(CONFIGS / "sim-turntable.yaml"), "--board", str(BOARD),
                  "--auto", "--out", str(tmp_path / "again"), "--from", str(out / "calibration.yaml"),
                  "--step", "response")
    assert res.returncode == 0, res.stderr
    again = load_calibration(tmp_path / "again" / "calibration.yaml")
    assert again.camera == cal.camera and again.turntable == cal.turntable
    assert again.steps["response"].date >= cal.steps["response"].date


class FewPoses(SimStation):
    """The scripted mover, but with only some of its poses, plus one with no board in view."""

    def __init__(self, config, board, keep: int, lost_pose: bool = False):
        super().__init__(config, board)
        self.keep, self.lost_pose = keep, lost_pose

    def poses(self, step, rig, hint):
        world = rig.backend(SimWorld)
        plan = planned_board_poses()[: self.keep]
        for pose in plan:
            world.set_body_pose("calibration-board", pose)
            yield 0.0
        if self.lost_pose:
            far = plan[0].copy()
            far[0, 3] += 2000.0  # out of the camera's view
            world.set_body_pose("calibration-board", far)
            yield 0.0


def test_no_board_found_is_said_and_the_pose_kept_and_too_few_poses_fail_clearly(tmp_path):
    cfg = load_rig(CONFIGS / "sim-rig.yaml")
    board = load_board(BOARD)
    said = []
    wiz = CalibrationWizard(cfg, board, FewPoses(cfg, board, keep=2, lost_pose=True), tmp_path,
                            say=said.append)
    with pytest.raises(CalibrationError, match="2 usable board pose.s.; at least 3 are needed"):
        wiz.run(["camera"])
    assert any("pose 2: no 9x7 chessboard found" in m for m in said), said
    kept = sorted(p.name for p in (tmp_path / "poses").iterdir())
    assert kept == ["pose-00-corners.npy", "pose-00-preview.png", "pose-00-white.png",
                    "pose-01-corners.npy", "pose-01-preview.png", "pose-01-white.png",
                    "pose-02-preview.png", "pose-02-white.png"]


def test_a_projector_that_lights_nothing_says_what_to_do(tmp_path):
    cfg = load_rig(CONFIGS / "sim-rig.yaml")
    away = cfg.projector.model_copy(update={"world_from_projector": cfg.projector.world_from_projector.model_copy(
        update={"rotvec_deg": (0.0, 180.0, 0.0)})})
    room_light = cfg.scene.model_copy(update={"ambient": 0.6})  # the board is seen in room light
    cfg = cfg.model_copy(update={"projector": away, "scene": room_light})
    board = load_board(BOARD)
    wiz = CalibrationWizard(cfg, board, FewPoses(cfg, board, keep=3), tmp_path, say=lambda m: None)
    with pytest.raises(DeviceError, match="projector lights nothing the camera sees"):
        wiz.run(["camera", "projector"])


def test_a_projector_lighting_too_little_of_the_board_says_what_to_do(default_rig):
    """When the board is seen but hardly any decoded pixel falls on it."""
    from scanner.calibration import BoardDetection
    from scanner.types import CorrespondenceMap

    h, w = 1024, 1280
    corr = CorrespondenceMap(np.zeros((h, w), np.float32), np.zeros((h, w), np.float32),
                             np.zeros((h, w), bool), np.zeros((h, w), np.float32),
                             np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8))
    det = BoardDetection(np.array([[400.0, 300.0], [900.0, 300.0], [900.0, 700.0], [400.0, 700.0]]),
                         np.zeros((4, 3), np.float32))
    truth = SimWorld(default_rig).true_calibration()
    with pytest.raises(CalibrationError, match="projector lights almost nothing on the board"):
        projector_samples(corr, det, truth.camera, np.zeros(3), np.array([0, 0, 600.0]), (1280, 800))


def test_a_diverging_pose_is_left_out():
    board = load_board(BOARD)
    lens_truth = SimWorld(load_rig(CONFIGS / "sim-rig.yaml")).true_calibration().camera.lens()
    import cv2

    obj, img = [], []
    for pose in planned_board_poses():
        rvec = cv2.Rodrigues(pose[:3, :3])[0]
        pts, _ = cv2.projectPoints(board.object_points(), rvec, pose[:3, 3], lens_truth.K, lens_truth.dist)
        obj.append(board.object_points())
        img.append(pts.reshape(-1, 2) + np.random.default_rng(len(img)).normal(0, 0.05, (63, 2)))
    img[4] = img[4] + np.random.default_rng(9).normal(0, 4.0, img[4].shape)  # a bad detection
    cal = calibrate_lens(obj, img, (1280, 1024))
    assert 4 not in cal.used_views and len(cal.used_views) == 9
    assert abs(cal.lens.fx / 1800.0 - 1) < 0.002


def test_pose_previews_are_shown_in_a_window(xvfb, tmp_path):
    """With a display, each pose's preview (board, coverage, message) shows in a window of
    the projector's window stack, as well as being written to poses/."""
    from drivers.preview_window import PreviewWindow

    from .test_projectors import screen

    cfg = load_rig(CONFIGS / "sim-rig.yaml")
    board = load_board(BOARD)
    win = PreviewWindow()
    shots = []

    def preview(image):
        win.show(image)
        shots.append(screen(xvfb, size=win.size_wh))

    wiz = CalibrationWizard(cfg, board, FewPoses(cfg, board, keep=2, lost_pose=True), tmp_path,
                            say=lambda m: None, preview=preview)
    try:
        with pytest.raises(CalibrationError, match="at least 3 are needed"):
            wiz.run(["camera"])
    finally:
        win.close()
    assert len(shots) == 3 and win.size_wh == (1000, 800)  # 1280x1024 fitted to the 1280x800 screen
    written = [cv2.imread(str(tmp_path / "poses" / f"pose-{n:02d}-preview.png")) for n in range(3)]
    expected = [cv2.resize(w, win.size_wh, interpolation=cv2.INTER_AREA)[..., ::-1] for w in written]
    for n, shot in enumerate(shots):
        own = np.abs(shot.astype(int) - expected[n]).mean()
        other = np.abs(shot.astype(int) - expected[n - 1]).mean()
        print(f"preview {n}: mean abs difference to its own PNG {own:.2f}, to the previous one {other:.2f}")
        assert own < 4.0 and other > 2 * own, (n, own, other)


CHARUCO = CONFIGS / "boards" / "sim-charuco-10x8-30mm.yaml"


class PlanAndPartialView(SimStation):
    """The scripted poses, then one with a third of the board out of the image."""

    def poses(self, step, rig, hint):
        if step != "camera":
            yield from super().poses(step, rig, hint)
            return
        world = rig.backend(SimWorld)
        plan = planned_board_poses()
        for pose in plan:
            world.set_body_pose(BOARD_BODY, pose)
            yield 0.0
        part = plan[0].copy()
        part[0, 3] += 250.0  # to the right: the image cuts through the board
        world.set_body_pose(BOARD_BODY, part)
        yield 0.0


def test_charuco_board_calibrates_camera_and_turntable_with_a_partial_view(tmp_path):
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    board = load_board(CHARUCO)
    said = []
    wiz = CalibrationWizard(cfg, board, PlanAndPartialView(cfg, board), tmp_path, say=said.append)
    (tmp_path / "poses").mkdir()
    wiz.step_camera_projector(camera=True, projector=False)  # the steps without the projector's
    wiz.step_turntable()
    truth = SimWorld(cfg).true_calibration()
    errs = [_rel(getattr(wiz.camera, k), getattr(truth.camera, k)) for k in ("fx", "fy", "cx", "cy")]
    partial = next(m for m in said if m.startswith("pose 10:"))
    corners = int(partial.split()[2])
    d_true = np.asarray(truth.turntable.direction) / np.linalg.norm(truth.turntable.direction)
    axis_deg = np.degrees(np.arccos(np.clip(np.asarray(wiz.turntable.direction) @ d_true, -1, 1)))
    print(f"ChArUco: fx fy cx cy relative errors {' '.join(f'{e:.5f}' for e in errs)}; partial pose "
          f"{corners} of 63 corners; axis {axis_deg:.4f} deg; RMS {wiz.errors['camera_rms_px']:.3f} px")
    assert max(errs) <= 0.002 and wiz.errors["camera_rms_px"] <= 0.5
    assert 8 <= corners < 63 and wiz.records["camera"].images == 11  # the partial view is used
    assert axis_deg <= 0.1


def test_validate_from_another_folder_uses_the_shipped_board_and_artefact(wizard_run, tmp_path):
    """No --board, no --artefact, run from a folder without configs/: the shipped defaults
    are found with the package; the validate step scans the artefact built at this rig's
    working distance (its own scene, a mesh on the table, holds none)."""
    cal, _, out, stdout = wizard_run
    res = run_cli("calibrate", "--rig", str(CONFIGS / "sim-turntable.yaml"), "--auto", "--out", "again",
                  "--from", str(out / "calibration.yaml"), "--step", "validate", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    again = load_calibration(tmp_path / "again" / "calibration.yaml")
    v = again.steps["validate"].errors
    print(f"validate from {tmp_path}: {again.steps['validate'].notes}")
    assert abs(v["sphere0_radius_error_mm"]) <= 0.15 and abs(v["spacing_error_mm"]) <= 0.2
    # the wizard printed the intrinsics it saved (after the joint refinement)
    line = next(m for m in stdout.splitlines() if m.startswith("camera: fx"))
    assert f"fx {cal.camera.fx:.1f} fy {cal.camera.fy:.1f} cx {cal.camera.cx:.1f}" in line and "saved" in line
