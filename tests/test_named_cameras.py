"""Named cameras in the data model: a rig and a calibration hold cameras by name (one,
or two for stereo); single-camera rig files and schema 1 calibration files of
before still load unchanged."""

from __future__ import annotations


import pytest
import yaml

from scanner.calibration.model import Calibration, CameraCalibration, LensParams, RigidTransform
from scanner.config import load_calibration, load_rig, parse_rig
from scanner.errors import ConfigError

from .conftest import CONFIGS

LENS = {"size_wh": [1280, 1024], "fx": 1800.0, "fy": 1801.0, "cx": 640.0, "cy": 512.0,
        "dist": [-0.1, 0.05, 0.0, 0.0, 0.0]}
PROJ = {"size_wh": [1280, 800], "fx": 1500.0, "fy": 1500.0, "cx": 640.0, "cy": 780.0,
        "dist": [0.0] * 5}
SCHEMA_1 = {"schema_version": 1, "camera": LENS, "projector": PROJ,
            "proj_from_cam": {"rotvec_deg": [0.0, -17.0, 0.0], "translation_mm": [200.0, 150.0, 0.0]},
            "camera_exposure_us": 12000.0, "camera_gain": 1.5, "display_latency_s": 0.07,
            "projector_gamma": 2.2, "source": "scanner calibrate (old)"}


def test_schema_1_calibration_file_migrates_on_load(tmp_path):
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(SCHEMA_1))
    cal = load_calibration(path)
    assert cal.schema_version == 2 and list(cal.cameras) == ["camera"]
    cam = cal.cameras["camera"]
    assert cam.lens.fy == 1801.0 and cam.exposure_us == 12000.0 and cam.gain == 1.5
    assert cam.proj_from_cam.translation_mm == (200.0, 150.0, 0.0)
    # the reference camera still reads under the old names
    assert cal.camera == cam.lens and cal.proj_from_cam == cam.proj_from_cam
    assert cal.camera_exposure_us == 12000.0 and cal.camera_gain == 1.5
    assert cal.display_latency_s == 0.07 and cal.projector.cy == 780.0
    # saved again it is schema 2, and reads back equal
    cal.save(tmp_path / "v2.yaml")
    saved = yaml.safe_load((tmp_path / "v2.yaml").read_text())
    assert saved["schema_version"] == 2 and "camera" not in saved and "cameras" in saved
    assert load_calibration(tmp_path / "v2.yaml") == cal


def test_two_camera_calibration_keeps_both_in_order(tmp_path):
    left = CameraCalibration(lens=LensParams(**LENS), proj_from_cam=RigidTransform())
    right = CameraCalibration(lens=LensParams(**{**LENS, "cx": 600.0}),
                              proj_from_cam=RigidTransform(translation_mm=(-150.0, 0.0, 0.0)))
    cal = Calibration(cameras={"left": left, "right": right}, projector=LensParams(**PROJ))
    cal.save(tmp_path / "two.yaml")
    back = load_calibration(tmp_path / "two.yaml")
    assert list(back.cameras) == ["left", "right"] and back.reference_name == "left"
    assert back.camera.cx == 640.0 and back.for_camera("right").camera.cx == 600.0
    with pytest.raises(KeyError, match="no camera 'middle'"):
        back.for_camera("middle")


def test_schema_2_file_with_a_schema_1_field_is_named(tmp_path):
    path = tmp_path / "bad.yaml"
    bad = {"schema_version": 2, "camera": LENS, "projector": PROJ,
           "cameras": {"c": {"lens": LENS, "proj_from_cam": {}}}}
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match=r"bad.yaml: camera: unknown field"):
        load_calibration(path)


def _rig_data() -> dict:
    return yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())


def test_single_camera_rig_file_is_the_camera_named_camera():
    rig = load_rig(CONFIGS / "sim-rig.yaml")
    assert list(rig.cameras) == ["camera"] and rig.camera_name == "camera"
    assert rig.camera is rig.cameras["camera"] and rig.camera.lens.fx == 1800.0
    again = parse_rig(rig.model_dump(mode="json"), CONFIGS / "sim-rig.yaml")  # as session.json keeps it
    assert again.cameras == rig.cameras


def test_rig_file_errors_name_the_field_as_written():
    data = _rig_data()
    data["camera"]["lens"]["fx"] = -5
    with pytest.raises(ConfigError, match=r"sim-rig.yaml: camera\.lens\.fx: Input should be greater than 0"):
        parse_rig(data, CONFIGS / "sim-rig.yaml")
    named = _rig_data()
    named["cameras"] = {"left": named.pop("camera")}
    named["cameras"]["left"]["lens"]["fy"] = "tall"
    with pytest.raises(ConfigError, match=r"cameras\.left\.lens\.fy: Input should be a valid number"):
        parse_rig(named, CONFIGS / "sim-rig.yaml")
    both = _rig_data()
    both["cameras"] = {"left": both["camera"]}
    with pytest.raises(ConfigError, match="give 'camera' \\(one camera\\) or 'cameras'"):
        parse_rig(both, CONFIGS / "sim-rig.yaml")


def test_two_camera_rig_validates_and_a_second_sim_camera_needs_its_pose(tmp_path):
    data = _rig_data()
    cam = data.pop("camera")
    data["cameras"] = {"left": cam, "right": {**cam, "seed": 2}}
    data["scene"] = str((CONFIGS / data["scene"]).resolve())
    with pytest.raises(ConfigError, match=r"cameras\.right\.world_from_camera: a second sim camera "
                       "needs its pose"):
        parse_rig(data, tmp_path / "two.yaml")
    data["cameras"]["right"]["world_from_camera"] = {"translation_mm": [300.0, 0.0, 0.0]}
    rig = parse_rig(data, tmp_path / "two.yaml")
    assert list(rig.cameras) == ["left", "right"] and rig.camera_name == "left"
    data["cameras"]["left"]["world_from_camera"] = {"translation_mm": [1.0, 0.0, 0.0]}
    with pytest.raises(ConfigError, match=r"cameras\.left\.world_from_camera: the first camera is "
                       "the reference"):
        parse_rig(data, tmp_path / "two.yaml")


def test_calibration_camera_names_must_match_the_rig(tmp_path):
    left = CameraCalibration(lens=LensParams(**LENS), proj_from_cam=RigidTransform())
    cal = Calibration(cameras={"left": left, "right": left}, projector=LensParams(**PROJ))
    cal.save(tmp_path / "cal.yaml")
    data = _rig_data()
    data["scene"] = str((CONFIGS / data["scene"]).resolve())
    data["calibration"] = "cal.yaml"
    with pytest.raises(ConfigError, match=r"cal.yaml: calibration has no camera 'camera' \(it has left, right\)"):
        parse_rig(data, tmp_path / "rig.yaml")
