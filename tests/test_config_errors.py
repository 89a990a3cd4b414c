"""Rig files: the shipped ones validate; each kind of mistake gives one line and exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from scanner import ConfigError, load_rig

from .conftest import CONFIGS, ROOT


@pytest.mark.parametrize("name", ["sim-rig.yaml", "sim-turntable.yaml", "rig.example.yaml"])
def test_shipped_rig_files_validate(name):
    rig = load_rig(CONFIGS / name)
    assert rig.scan.codec.kind == "graycode"


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "scanner", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def broken_rig(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    data["scene"] = str(CONFIGS / data["scene"])  # the copy lives elsewhere
    edit(data)
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _misspelt(d):
    d["camera"]["blur_sigma"] = d["camera"].pop("blur_sigma_px")


def _wrong_type(d):
    d["camera"]["lens"]["fx"] = "eighteen hundred"


def _out_of_range(d):
    d["projector"]["gamma"] = -2.2


def _bad_kind(d):
    d["camera"]["kind"] = "webcam"


@pytest.mark.parametrize("edit, field, words", [
    (_misspelt, "camera.blur_sigma", "unknown field"),
    (_wrong_type, "camera.lens.fx", "valid number"),
    (_out_of_range, "projector.gamma", "greater than 0.1"),
    (_bad_kind, "camera", "no camera driver for kind 'webcam' (built in: sim, opencv)"),
])
def test_bad_rig_file_gives_one_line_and_exit_2(tmp_path, edit, field, words):
    path = broken_rig(tmp_path, edit)
    res = run_cli("check", "--rig", str(path))
    assert res.returncode == 2, res
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"scanner: error: {path}: {field}: "), lines[0]
    assert words in lines[0], lines[0]
    assert "Traceback" not in res.stderr + res.stdout


def test_missing_rig_file(tmp_path):
    res = run_cli("capture", "--rig", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "s"))
    assert res.returncode == 2
    assert res.stderr.strip() == f"scanner: error: {tmp_path / 'nope.yaml'}: file not found"
    assert not (tmp_path / "s").exists()


def test_bad_scene_file_is_named(tmp_path):
    (tmp_path / "scene.yaml").write_text("ambient: 0.03\nobjects:\n  - {kind: sphere, radius_mm: -1}\n")
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    data["scene"] = "scene.yaml"
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"scene\.yaml: objects\.0\.radius_mm: Input should be greater than 0"):
        load_rig(tmp_path / "rig.yaml")


def test_missing_mesh_and_calibration_files_are_named(tmp_path):
    data = yaml.safe_load((CONFIGS / "sim-turntable.yaml").read_text())
    data["scene"]["objects"][0]["path"] = "missing.ply"
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"scene\.objects\.0\.path: file not found"):
        load_rig(tmp_path / "rig.yaml")
    data = yaml.safe_load((CONFIGS / "rig.example.yaml").read_text())
    data["calibration"] = "calib/none.yaml"
    (tmp_path / "real.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"none\.yaml: file not found"):
        load_rig(tmp_path / "real.yaml")


def test_invalid_yaml_and_sim_truth_on_real_rig(tmp_path):
    (tmp_path / "bad.yaml").write_text("camera: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_rig(tmp_path / "bad.yaml")
    data = yaml.safe_load((CONFIGS / "rig.example.yaml").read_text())
    data["calibration"] = "sim-truth"
    (tmp_path / "real.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="sim-truth"):
        load_rig(tmp_path / "real.yaml")


def test_inconsistent_scan_plan_is_a_config_error(tmp_path):
    def columns_only(d):
        d["scan"]["codec"]["rows"] = False

    with pytest.raises(ConfigError, match="ray-ray needs scan.codec.rows"):
        load_rig(broken_rig(tmp_path, columns_only))

    def views_without_table(d):
        d["scan"]["angles_deg"] = [0, 90]

    with pytest.raises(ConfigError, match="no turntable"):
        load_rig(broken_rig(tmp_path, views_without_table))
