"""Calibration files of other tools, written here in each layout with cv2.FileStorage
and json: what is read from which name, export and import round trips, and the user's
mistakes with offline calibration and capture folders, one line each from the CLI."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from scanner import load_calibration
from scanner.calibration.calibration_files import export_calibration, import_calibration
from scanner.errors import ConfigError

from .conftest import CONFIGS
from .test_config_errors import run_cli

K1 = np.array([[1400.0, 0, 640.5], [0, 1401.0, 480.25], [0, 0, 1]])
K2 = np.array([[1390.0, 0, 630.0], [0, 1389.0, 470.0], [0, 0, 1]])
D1 = np.array([[-0.11, 0.05, 0.001, -0.002, 0.01]])
D2 = np.array([[-0.09, 0.04, 0.0, 0.001, 0.0]])
R = cv2.Rodrigues(np.array([0.01, -0.2, 0.005]))[0]
T = np.array([[-120.0], [1.5], [3.0]])


def write_fs(path, entries):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in entries.items():
        fs.write(k, v)
    fs.release()
    return path


@pytest.mark.parametrize("ext", ["yml", "xml"])
def test_opencv_stereo_sample_names(tmp_path, ext):
    path = write_fs(tmp_path / f"stereo.{ext}", {"M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": R, "T": T,
                                                 "image_size": np.array([1280.0, 960.0]),
                                                 "R1": np.eye(3), "Q": np.eye(4)})
    cal, used = import_calibration([path])
    assert used["layout"] == "OpenCV stereo sample"
    assert used["camera 1 matrix"] == "M1" and used["camera 2 distortion"] == "D2"
    assert list(cal.cameras) == ["cam1", "cam2"] and cal.projector is None
    c1, c2 = cal.cameras["cam1"], cal.cameras["cam2"]
    assert c1.lens.size_wh == (1280, 960) and c2.lens.fx == 1390.0 and c1.lens.dist[4] == 0.01
    m = c2.cam_from_reference.matrix()
    np.testing.assert_allclose(m[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], T.ravel())


def test_stereo_sample_two_files_intrinsics_and_extrinsics(tmp_path):
    """OpenCV's stereo_calib writes intrinsics.yml and extrinsics.yml: read together."""
    a = write_fs(tmp_path / "intrinsics.yml", {"M1": K1, "D1": D1, "M2": K2, "D2": D2})
    b = write_fs(tmp_path / "extrinsics.yml", {"R": R, "T": T, "R1": np.eye(3), "P1": np.eye(3, 4)})
    cal, used = import_calibration([a, b], camera_size_wh=(1280, 960))
    assert used["camera 1 image size"] == "given on the command line"
    np.testing.assert_allclose(cal.cameras["cam2"].cam_from_reference.translation_mm, T.ravel())


def test_per_camera_names_any_case_and_distorsion(tmp_path):
    path = write_fs(tmp_path / "cams.yaml", {
        "Cam1_Intrinsics": K1, "cam1_distorsion": D1, "CAM1_SIZE": np.array([1280.0, 960.0]),
        "cam2_intrinsics": K2, "cam2_distortion": D2, "cam2_size": np.array([1280.0, 960.0]),
        "R": R, "T": T, "rms": 0.3})
    cal, used = import_calibration([path])
    assert used["layout"] == "per camera (camN_...)"
    assert used["camera 1 distortion"] == "cam1_distorsion" and used["camera 1 matrix"] == "Cam1_Intrinsics"
    np.testing.assert_allclose(cal.cameras["cam1"].lens.lens().K, K1)
    np.testing.assert_allclose(cal.cameras["cam2"].lens.dist, D2.ravel())
    np.testing.assert_allclose(cal.cameras["cam2"].cam_from_reference.matrix()[:3, :3], R, atol=1e-12)


def test_procam_calibration_names(tmp_path):
    """procam-calibration's names, its (height, width) img_shape, and its published
    file's misspelt 'roration'."""
    Kp = np.array([[1895.6, 0, 484.0], [0, 1895.8, 849.8], [0, 0, 1]])
    path = write_fs(tmp_path / "calibration_result.xml", {
        "img_shape": np.array([[1024.0], [1280.0]]), "rms": 0.31, "cam_int": K1, "cam_dist": D1,
        "proj_int": Kp, "proj_dist": D2, "roration": R, "translation": T})
    cal, used = import_calibration([path], projector_size_wh=(1024, 768))
    assert used["camera image shape (height, width)"] == "img_shape"
    assert used["projector from camera rotation"] == "roration"
    assert cal.camera.size_wh == (1280, 1024) and cal.projector.size_wh == (1024, 768)
    assert cal.projector.cy == pytest.approx(849.8)
    np.testing.assert_allclose(cal.proj_from_cam.translation_mm, T.ravel())


def test_json_form_and_round_trips(tmp_path):
    data = {"camera_size_wh": [1280, 960], "camera_matrix": K1.tolist(), "camera_distortion": D1.tolist(),
            "projector_size_wh": [1024, 768], "projector_matrix": K2.tolist(),
            "projector_distortion": D2.ravel().tolist(), "R": R.tolist(), "T": T.ravel().tolist()}
    (tmp_path / "cal.json").write_text(json.dumps(data))
    cal, used = import_calibration([tmp_path / "cal.json"])
    assert used["projector matrix"] == "projector_matrix"
    for ext in ("json", "xml", "yml", "yaml"):  # export, import: the same numbers
        export_calibration(cal, tmp_path / f"out.{ext}")
        back, _ = import_calibration([tmp_path / f"out.{ext}"])
        np.testing.assert_allclose(back.camera.lens().K, K1, rtol=1e-12)
        np.testing.assert_allclose(back.projector.dist, D2.ravel(), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(back.proj_from_cam.matrix(), cal.proj_from_cam.matrix(), atol=1e-9)
        assert back.projector.size_wh == (1024, 768)
    # two cameras export as camN_ names and read back
    stereo, _ = import_calibration([write_fs(tmp_path / "s.yml", {
        "M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": R, "T": T, "imageSize": np.array([1280.0, 960.0])})])
    export_calibration(stereo, tmp_path / "s2.json")
    back, used = import_calibration([tmp_path / "s2.json"])
    assert used["layout"] == "per camera (camN_...)"
    np.testing.assert_allclose(back.cameras["cam2"].cam_from_reference.matrix(),
                               stereo.cameras["cam2"].cam_from_reference.matrix(), atol=1e-9)


def test_unknown_and_bad_entries_are_refused(tmp_path):
    path = write_fs(tmp_path / "odd.yml", {"camera_matrix": K1, "camera_distortion": D1,
                                           "camera_size_wh": np.array([1280.0, 960.0]), "lens_fov": 3.0})
    with pytest.raises(ConfigError, match=r"unknown entries lens_fov \(read as one camera"):
        import_calibration([path])
    path = write_fs(tmp_path / "rational.yml", {"camera_matrix": K1, "camera_size_wh": np.array([1280.0, 960.0]),
                                                "camera_distortion": np.array([[0.1, 0, 0, 0, 0, 0.3, 0, 0]])})
    with pytest.raises(ConfigError, match="non-zero ones past the fifth"):
        import_calibration([path])
    path = write_fs(tmp_path / "nosize.yml", {"camera_matrix": K1, "camera_distortion": D1})
    with pytest.raises(ConfigError, match="no camera image size.*--camera-size"):
        import_calibration([path])


def test_import_and_export_through_the_cli(tmp_path):
    path = write_fs(tmp_path / "stereo.yml", {"M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": R, "T": T})
    res = run_cli("import-calibration", str(path), "--camera-size", "1280x960", "--out", str(tmp_path / "c.yaml"))
    assert res.returncode == 0, res.stderr
    assert "read as OpenCV stereo sample" in res.stdout and "camera 1 matrix <- M1" in res.stdout
    cal = load_calibration(tmp_path / "c.yaml")
    assert cal.cameras["cam1"].lens.size_wh == (1280, 960)
    res = run_cli("export-calibration", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "c.xml"))
    assert res.returncode == 0, res.stderr
    back, _ = import_calibration([tmp_path / "c.xml"])
    np.testing.assert_allclose(back.cameras["cam2"].lens.lens().K, K2)


def _one_line(res, pattern: str, code: int | None = None) -> None:
    import re

    lines = res.stderr.strip().splitlines()
    assert res.returncode != 0 and (code is None or res.returncode == code), (res.returncode, res.stderr)
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert re.search(pattern, lines[0]), lines[0]


def test_user_mistakes_are_one_line_each(tmp_path):
    board = str(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml")
    empty = tmp_path / "empty"
    empty.mkdir()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "a.png").write_bytes(b"not a png")
    blank = tmp_path / "blank"
    blank.mkdir()
    for i in range(3):
        cv2.imwrite(str(blank / f"{i}.png"), np.full((120, 160), 128, np.uint8))
    caps = tmp_path / "caps" / "pose0"
    caps.mkdir(parents=True)
    for i in range(5):
        cv2.imwrite(str(caps / f"{i}.png"), np.zeros((60, 80), np.uint8))
    odd = write_fs(tmp_path / "odd.yml", {"camera_matrix": K1, "camera_distortion": D1, "focus": 1.0,
                                          "camera_size_wh": np.array([80.0, 60.0])})
    cases = [
        (("calibrate", "--images", str(tmp_path / "nope"), "--board", board), r"--images .*nope: no such folder"),
        (("calibrate", "--images", str(empty), "--board", board), r"no image files"),
        (("calibrate", "--images", str(broken), "--board", board), r"a\.png: not an image OpenCV can read"),
        (("calibrate", "--images", str(blank), "--board", board), r"no board found in any of the 3 images"),
        (("calibrate", "--images", str(blank)), r"--images needs --board"),
        (("calibrate", "--captures", str(tmp_path / "caps"), "--board", board), r"needs --projector-size"),
        (("calibrate", "--captures", str(tmp_path / "caps"), "--board", board, "--projector-size", "1024"),
         r"--projector-size 1024: expected WIDTHxHEIGHT"),
        (("calibrate", "--captures", str(tmp_path / "caps"), "--board", board, "--projector-size", "64x32",
          "--order", "zigzag"), r"--order zigzag: unknown order; orders are scanner, procam-calibration"),
        (("calibrate", "--captures", str(tmp_path / "caps"), "--board", board, "--projector-size", "64x32",
          "--order", "procam-calibration"), r"pose0: 5 image files, but procam-calibration order has 24"),
        (("process", "--captures", str(tmp_path / "caps"), "--calibration", str(odd)),
         r"odd\.yml: unknown entries focus"),
        (("process", "--captures", str(tmp_path / "caps")), r"--captures needs --calibration"),
        (("import-calibration", str(tmp_path / "missing.yml"), "--out", str(tmp_path / "x.yaml")),
         r"missing\.yml: file not found"),
    ]
    for args, pattern in cases:
        _one_line(run_cli(*args, "--out", str(tmp_path / "out")) if args[0] == "calibrate" else run_cli(*args),
                  pattern)
