"""`scanner calibrate --captures` and `scanner process --captures` on the five real
procam-kamino410 captures, from the command line: issue 3's real-data targets (the
figures of tests/test_calibration_real.py), and the board plane measured in the cloud."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from scanner import load_calibration
from scanner.calibration.boards import load_board
from scanner.calibration.detection import detect_board
from scanner.ply import read_ply

from .conftest import CONFIGS, require_shared
from .test_config_errors import run_cli

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    root = require_shared("procam-kamino410")
    out = tmp_path_factory.mktemp("real") / "cal"
    res = run_cli("calibrate", "--captures", str(root / "sample_data"), "--board",
                  str(CONFIGS / "boards" / "checker-9x7-75mm.yaml"), "--projector-size", "1024x768",
                  "--order", "procam-calibration", "--out", str(out))
    assert res.returncode == 0, res.stderr
    return root, out, res.stdout


def test_calibrate_captures_meets_the_real_data_targets(real):
    _, out, stdout = real
    print(stdout)
    cal = load_calibration(out / "calibration.yaml")
    cam, proj, t = cal.camera, cal.projector, cal.proj_from_cam.translation_mm
    errors = cal.errors
    print(f"camera fx {cam.fx:.1f} fy {cam.fy:.1f} cx {cam.cx:.1f} cy {cam.cy:.1f}; projector fx "
          f"{proj.fx:.1f} cy {proj.cy:.1f}; T {np.round(t, 1)}; errors {errors}")
    assert "graycode_pattern: left out" in stdout  # the patterns' folder is not a pose
    assert cal.steps["camera"].images == 5 and "left out: error" not in stdout
    assert abs(cam.fx / 3452.4 - 1) <= 0.01 and errors["camera_rms_px"] <= 0.5
    assert abs(proj.fx / 1896.0 - 1) <= 0.03 and proj.cy > 768
    assert errors["projector_rms_px"] <= 0.5 and errors["stereo_rms_px"] <= 0.5
    np.testing.assert_allclose(t, [94.2, -626.0, -238.2], atol=10.0)
    for name in ("opencv.yaml", "coverage.png", "residuals.png", "residual-vectors.png"):
        assert (out / name).is_file()


def test_process_captures_puts_the_board_on_its_plane(real, tmp_path):
    """The cloud of each pose against the board plane that the camera alone gives (the
    chessboard's corners, solvePnP with the calibrated camera): the points seen inside
    the board's corners lie on it. The board is 3.6 m away, the baseline 0.67 m: one
    projector pixel (1.9 mm there) is 10 mm of depth, so integer codes alone spread the
    points by 10 / sqrt(12) = 2.9 mm RMS; the mean offset tests the extrinsics."""
    root, out, _ = real
    res = run_cli("process", "--captures", str(root / "sample_data"), "--calibration",
                  str(out / "calibration.yaml"), "--order", "procam-calibration", "--out",
                  str(tmp_path / "clouds"))
    assert res.returncode == 0, res.stderr
    cal = load_calibration(out / "calibration.yaml")
    lens = cal.camera.lens()
    board = load_board(CONFIGS / "boards" / "checker-9x7-75mm.yaml")
    total = 0
    for n in range(5):
        cloud = read_ply(tmp_path / "clouds" / f"view-{n:03d}" / "cloud.ply")
        total += len(cloud)
        white = cv2.imread(str(root / "sample_data" / f"capture_{n}" / "graycode_40.png"), cv2.IMREAD_GRAYSCALE)
        det = detect_board(white, board)
        _, rvec, tvec = cv2.solvePnP(det.object_points, det.image_points, lens.K, lens.dist)
        rot = cv2.Rodrigues(rvec)[0]
        pix = cv2.projectPoints(cloud.points.astype(np.float64), np.zeros(3), np.zeros(3), lens.K, lens.dist)[0]
        pix = np.round(pix.reshape(-1, 2)).astype(int)
        region = det.region(white.shape)
        ok = (pix[:, 0] >= 0) & (pix[:, 0] < 1280) & (pix[:, 1] >= 0) & (pix[:, 1] < 1024)
        on = np.zeros(len(pix), bool)
        on[ok] = region[pix[ok, 1], pix[ok, 0]]
        dist = (cloud.points[on].astype(np.float64) - tvec.ravel()) @ rot[:, 2]
        rms, p99 = float(np.sqrt(np.mean(dist**2))), float(np.percentile(np.abs(dist), 99))
        print(f"pose {n}: {len(cloud)} points, {on.sum()} on the board: off its plane mean "
              f"{dist.mean():+.3f} mm, RMS {rms:.3f} mm, 99 % within {p99:.3f} mm; depth "
              f"{np.median(cloud.points[on, 2]):.0f} mm")
        assert on.sum() > 50_000
        assert abs(dist.mean()) <= 2.0 and rms <= 4.0 and p99 <= 10.0
    assert total > 3_000_000
    assert (tmp_path / "clouds" / "scan.ply").is_file() and (tmp_path / "clouds" / "process.json").is_file()
