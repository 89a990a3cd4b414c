"""Calibration refuses wrong results and says what to check (issue 9): a board file that
does not match the board, corners found far off, steps without a pose, images it cannot
read, a wizard without a terminal; and the scripted board mover plans for the rig at hand."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest
import yaml

from scanner import load_calibration, load_rig
from scanner.calibration import calibrate_lens, load_board
from scanner.calibration.detection import detect_board, read_board_image
from scanner.calibration.model import LensParams
from scanner.calibration.solve import CAMERA_GATE, PROJECTOR_GATE
from scanner.calibration.wizard import CalibrationWizard
from scanner.errors import CalibrationError
from sim.board_mover import SimStation, planned_board_poses, working_range

from .conftest import CONFIGS, ROOT

BOARD = CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml"


def run_cli(*args, cwd=ROOT, stdin=subprocess.DEVNULL):
    return subprocess.run([sys.executable, "-m", "scanner", *args], cwd=cwd, stdin=stdin,
                          capture_output=True, text=True, timeout=300)


def one_line_error(res, code: int) -> str:
    """The CLI failed with ``code`` and said so in one line, without a traceback."""
    assert res.returncode == code, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scanner: error: "), res.stderr
    return lines[0]


def near_rig(tmp_path, **scene_extra) -> "Path":  # noqa: F821
    """A small sim rig (640 x 512 wide-angle camera, k3 = 0.05) working at 420-580 mm:
    nearer than the default rig, with a wider view. Its scene holds the VDI/VDE 2634
    artefact at that distance (and ``scene_extra`` objects)."""
    data = {
        "name": "sim-near",
        "camera": {"kind": "sim", "lens": {"size_wh": [640, 512], "fx": 600.0, "fy": 600.0, "cx": 321.3,
                                           "cy": 255.6, "dist": [-0.12, 0.06, 0.0008, -0.0005, 0.05]},
                   "blur_sigma_px": 0.6, "exposure_us": 16667, "reference_distance_mm": 500, "seed": 3},
        "projector": {"kind": "sim", "lens": {"size_wh": [640, 400], "fx": 450.0, "fy": 450.0, "cx": 320.5,
                                              "cy": 200.5, "dist": [0.02, -0.01, 0.0, 0.0, 0.0]},
                      "world_from_projector": {"rotvec_deg": [0.0, -16.7, 0.0],
                                               "translation_mm": [150.0, 0.0, 0.0]}},
        "calibration": "sim-truth",
        "scan": {"codec": {"kind": "graycode", "shadow_threshold": 15, "bit_threshold": 5,
                           "bit_threshold_rel": 0.08, "rule": "robust"},
                 "triangulation": {"method": "ray-ray", "max_gap_mm": 1.5}, "angles_deg": [0]},
        "scene": {"ambient": 0.03, "objects": [
            {"name": "sphere-left", "kind": "sphere", "radius_mm": 25.0, "pose": {"translation_mm": [-90, 0, 450]}},
            {"name": "sphere-right", "kind": "sphere", "radius_mm": 25.0, "pose": {"translation_mm": [90, 0, 450]}},
            {"name": "plane", "kind": "plane", "size_mm": [700.0, 560.0],
             "pose": {"translation_mm": [0, 0, 530], "rotvec_deg": [0, 20, 0]},
             "texture": {"kind": "noise", "low": 0.4, "high": 0.9, "scale_mm": 40, "seed": 7}},
            *scene_extra.get("objects", [])]},
    }
    path = tmp_path / "near.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def lens_error_px(fit: LensParams, true: LensParams, step: int = 16) -> tuple[float, float]:
    """RMS and max (px) over the image of where the fitted lens puts the true lens's rays."""
    t, f = true.lens(), fit.lens()
    w, h = true.size_wh
    xs, ys = np.meshgrid(np.arange(0, w, step), np.arange(0, h, step))
    pix = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    d = np.linalg.norm(f.project(t.rays(pix)) - pix, axis=1)
    return float(np.sqrt(np.mean(d**2))), float(d.max())


# ------------------------------------------------------------------ 1. the quality gate
def test_a_board_file_with_the_wrong_corner_count_is_refused():
    """A 9 x 6 board's corners taken as the 8 x 5 grid a board file says (as a finder
    that counts rows wrong would): the fit cannot match them and is refused, with what
    to check, instead of being saved."""
    from scanner.calibration.boards import CheckerboardConfig

    lens = load_rig(CONFIGS / "sim-rig.yaml").camera.lens.lens()
    printed = CheckerboardConfig(inner_corners=(9, 6), square_mm=30.0)
    file = CheckerboardConfig(inner_corners=(8, 5), square_mm=30.0)
    obj, img = [], []
    for pose in planned_board_poses():
        rvec = cv2.Rodrigues(pose[:3, :3])[0]
        pts, _ = cv2.projectPoints(printed.object_points() - [120, 75, 0], rvec, pose[:3, 3], lens.K, lens.dist)
        obj.append(file.object_points())
        img.append(pts.reshape(-1, 2)[:40])  # the first 40 corners, row after row of 9
    with pytest.raises(CalibrationError) as err:
        calibrate_lens(obj, img, (1280, 1024), gate=CAMERA_GATE, what="camera")
    msg = str(err.value)
    print(msg)
    assert msg.startswith("camera calibration refused: reprojection RMS")
    assert "check the board file's inner_corners and square_mm against the printed board" in msg


def _synthetic_views(noise_px: float = 0.05):
    board = load_board(BOARD)
    lens = load_rig(CONFIGS / "sim-rig.yaml").camera.lens.lens()
    obj, img = [], []
    for pose in planned_board_poses():
        rvec = cv2.Rodrigues(pose[:3, :3])[0]
        pts, _ = cv2.projectPoints(board.object_points(), rvec, pose[:3, 3], lens.K, lens.dist)
        obj.append(board.object_points())
        img.append(pts.reshape(-1, 2) + np.random.default_rng(len(img)).normal(0, noise_px, (63, 2)))
    return obj, img


def test_corners_found_far_off_are_dropped_not_the_poses():
    """Corners 17-37 px off (where the projector's edge crossed the board) in three poses
    cost those corners; every pose is kept and the focal length stays right."""
    obj, img = _synthetic_views()
    rng = np.random.default_rng(5)
    spoilt = {1: [0, 1, 2], 4: [60, 61], 7: [30, 31, 32, 33]}
    for v, idx in spoilt.items():
        angle = rng.uniform(0, 2 * np.pi, len(idx))
        img[v][idx] += rng.uniform(17, 37, (len(idx), 1)) * np.stack([np.cos(angle), np.sin(angle)], 1)
    cal = calibrate_lens(obj, img, (1280, 1024), gate=CAMERA_GATE, what="camera")
    print(f"dropped {cal.dropped_corners}, views {cal.used_views}, fx {cal.lens.fx:.2f}, RMS {cal.rms_px:.3f}")
    assert cal.used_views == list(range(10))
    assert cal.dropped_corners == {v: len(i) for v, i in spoilt.items()}
    assert abs(cal.lens.fx / 1800.0 - 1) < 0.001 and cal.rms_px < 0.1
    assert set(cal.std) >= {"fx", "fy", "cx", "cy", "k3"} and 0 < cal.std["fx"] < 1.0


@pytest.mark.parametrize("change, expected", [
    ({"fx": 8640.0, "fy": 330829.0}, "fx / fy = 8640 / 330829"),
    ({"cx": 1500.0}, "principal point (1500, 509) not inside the image (1280x1024)"),
    ({"cy": -40.0}, "principal point (644, -40) not inside the image"),
])
def test_the_gate_names_what_is_wrong_and_what_to_check(change, expected):
    lens = LensParams(size_wh=(1280, 1024), fx=1800, fy=1800, cx=644.2, cy=508.7).model_copy(update=change)
    with pytest.raises(CalibrationError, match="inner_corners and square_mm") as err:
        CAMERA_GATE.check("camera", lens, 0.1)
    assert expected in str(err.value)
    with pytest.raises(CalibrationError, match=r"reprojection RMS 11.00 px \(at most 1\)"):
        CAMERA_GATE.check("camera", lens.model_copy(update={"fx": 1800.0, "fy": 1800.0, "cx": 644.2,
                                                            "cy": 508.7}), 11.0)
    with pytest.raises(CalibrationError, match="70 of 630 corners far from the fit"):
        CAMERA_GATE.check("camera", LensParams(size_wh=(1280, 1024), fx=1800, fy=1800, cx=644, cy=508),
                          0.1, dropped=70, total=630)
    # a projector's lens shift puts its principal point at (or past) the bottom edge: accepted
    PROJECTOR_GATE.check("projector", LensParams(size_wh=(1024, 768), fx=1896, fy=1896, cx=512, cy=850), 0.2)


# ------------------------------------------------------------------ 2. no pose, images, boards
class NoPoses(SimStation):
    def poses(self, step, rig, hint):
        return iter(())


@pytest.mark.parametrize("step", ["exposure", "latency", "response", "validate"])
def test_a_station_that_gives_no_pose_says_so(tmp_path, step):
    from scanner.validation import load_artefact

    cfg = load_rig(CONFIGS / "sim-rig.yaml")
    board = load_board(BOARD)
    wiz = CalibrationWizard(cfg, board, NoPoses(cfg, board), tmp_path, say=lambda m: None,
                            previous=load_calibration_truth(cfg),
                            artefact=load_artefact(CONFIGS / "artefacts" / "vdi2634.yaml"))
    with pytest.raises(CalibrationError, match=f"^{step}: the station gave no pose, so nothing was captured"):
        wiz.run([step])


def load_calibration_truth(cfg):
    from sim.world import SimWorld

    return SimWorld(cfg).true_calibration()


def test_turntable_step_without_poses_says_what_to_do(tmp_path):
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    board = load_board(BOARD)
    wiz = CalibrationWizard(cfg, board, NoPoses(cfg, board), tmp_path, say=lambda m: None,
                            previous=load_calibration_truth(cfg))
    with pytest.raises(CalibrationError, match="board was found at 0 table angle.s.; at least 3"):
        wiz.run(["turntable"])


def test_colour_and_16_bit_images_are_converted_and_unreadable_files_named(tmp_path):
    board = load_board(BOARD)
    grey = np.pad(board.image(4.0, margin_mm=15.0), 40, constant_values=255)
    grey = cv2.GaussianBlur(grey, (0, 0), 1.0)
    want = detect_board(grey, board).image_points
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    deep = grey.astype(np.uint16) * 257
    for image in (rgb, deep, np.concatenate([rgb, np.full_like(grey[:, :, None], 255)], axis=2)):
        np.testing.assert_allclose(detect_board(image, board).image_points, want, atol=0.05)
    cv2.imwrite(str(tmp_path / "board.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    np.testing.assert_allclose(detect_board(read_board_image(tmp_path / "board.png"), board).image_points,
                               want, atol=0.05)
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(CalibrationError, match=r"broken.png: not an image OpenCV can read"):
        read_board_image(tmp_path / "broken.png")
    with pytest.raises(CalibrationError, match=r"missing.png: no such image file"):
        read_board_image(tmp_path / "missing.png")
    with pytest.raises(CalibrationError, match=r"image: expected a grey or colour image of 8 or 16 bits"):
        detect_board(grey.astype(np.float32), board)


@pytest.mark.parametrize("text, field", [
    ("kind: checkerboard\ninner_corners: [0, 0]\nsquare_mm: 30\n", "inner_corners.0"),
    ("kind: checkerboard\ninner_corners: [9, 2]\nsquare_mm: 30\n", "inner_corners.1"),
    ("kind: two-plane\nface: {inner_corners: [1, 5], square_mm: 25}\n", "face.inner_corners.0"),
])
def test_a_board_too_small_to_find_is_refused_by_the_board_file_check(tmp_path, text, field):
    bad = tmp_path / "board.yaml"
    bad.write_text(text)
    for args in (["board", str(bad), "--out", str(tmp_path / "b.png")],
                 ["calibrate", "--auto", "--board", str(bad), "--out", str(tmp_path / "cal")]):
        line = one_line_error(run_cli(*args), 2)
        assert line == (f"scanner: error: {bad}: {field}: Input should be greater than or equal to 3 "
                        f"(got {line.rsplit('got ', 1)[1]}"), line
    assert not (tmp_path / "cal").exists() and not (tmp_path / "b.png").exists()


# ------------------------------------------------------------------ 3. no terminal
def test_the_wizard_without_a_terminal_says_it_needs_one(tmp_path):
    res = run_cli("calibrate", "--out", str(tmp_path / "cal"), "--no-preview-window", cwd=tmp_path)
    line = one_line_error(res, 2)
    assert "input is closed: run it in a terminal, or use --auto" in line, line


# ------------------------------------------------------------------ 4. planned for the rig
def test_board_poses_are_planned_for_the_rig_in_view_and_lit(tmp_path):
    from sim.board_mover import _outline, _Views

    near = load_rig(near_rig(tmp_path))
    default = load_rig(CONFIGS / "sim-rig.yaml")
    lo, hi = working_range(near)
    print(f"working range: near rig {lo:.0f}-{hi:.0f} mm, default rig "
          f"{working_range(default)[0]:.0f}-{working_range(default)[1]:.0f} mm")
    assert 420 <= lo < hi <= 640 and working_range(default)[0] > 600
    board = load_board(BOARD)
    for rig in (near, default):
        views = _Views.of(rig)
        poses = planned_board_poses(rig, board)
        depths = [p[2, 3] for p in poses]
        cam = rig.camera.lens
        lens = cam.lens()
        centred = board.object_points().astype(np.float64) - [120.0, 90.0, 0.0]  # the print is centred
        corners = [lens.project(centred @ p[:3, :3].T + p[:3, 3]) for p in poses]
        allc = np.concatenate(corners)
        print(f"{rig.name}: depths {np.round(depths).astype(int).tolist()} mm; corners reach "
              f"x {allc[:, 0].min():.0f}-{allc[:, 0].max():.0f}, y {allc[:, 1].min():.0f}-{allc[:, 1].max():.0f}")
        for p in poses:  # wholly in view, squares lit
            plate = _outline((340, 280)) @ p[:3, :3].T + p[:3, 3]
            squares = _outline((320, 260)) @ p[:3, :3].T + p[:3, 3]
            assert views.sees(plate, squares)
        # the corners reach near every edge of the image
        w, h = cam.size_wh
        assert allc[:, 0].min() < 0.2 * w and allc[:, 0].max() > 0.8 * w
        assert allc[:, 1].min() < 0.2 * h and allc[:, 1].max() > 0.75 * h
    assert max(p[2, 3] for p in planned_board_poses(near, board)) < 640  # not at the default 560-650 plan


@pytest.mark.slow
def test_auto_calibration_of_a_nearer_wider_rig_gets_k3_and_validates_its_own_scene(tmp_path):
    """On a rig working at 420-580 mm with a wide-angle lens the fixed 560-650 mm plan of
    before fitted k3 = -6.7 (true 0.05; 36 px RMS from the true lens over the image)."""
    rig = near_rig(tmp_path)
    out = tmp_path / "cal"
    res = run_cli("calibrate", "--auto", "--rig", str(rig), "--step", "camera", "--step", "projector",
                  "--step", "validate", "--out", str(out))
    assert res.returncode == 0, res.stderr
    cal = load_calibration(out / "calibration.yaml")
    true = load_rig(rig).camera.lens
    rms, worst = lens_error_px(cal.camera, true)
    v = cal.steps["validate"].errors
    print(f"k3 {cal.camera.dist[4]:+.4f} (true {true.dist[4]}), fx {cal.camera.fx:.2f}; the fitted lens is "
          f"{rms:.3f} px RMS, {worst:.3f} px at most from the true one; validate {cal.steps['validate'].notes}")
    assert abs(cal.camera.dist[4] - true.dist[4]) < 0.15
    assert rms < 1.0 and worst < 2.0
    assert abs(cal.camera.fx / true.fx - 1) < 0.005
    # the validate step scanned the rig's own scene at 450-530 mm: spheres found where they are
    assert abs(v["sphere0_radius_error_mm"]) < 0.3 and abs(v["sphere1_radius_error_mm"]) < 0.3
    assert abs(v["spacing_error_mm"]) < 0.3
    # it prints what it saves
    saved = next(line for line in res.stdout.splitlines() if line.startswith("camera: fx"))
    assert f"cx {cal.camera.cx:.1f} cy {cal.camera.cy:.1f}" in saved and "saved" in saved
