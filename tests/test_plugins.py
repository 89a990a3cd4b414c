"""Third-party drivers: an installed package registers a projector under the
``scanner.projectors`` entry point group and a rig file picks it by ``kind:``, with its
own settings validated as rig-file fields (docs/drivers.md)."""

from __future__ import annotations

import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
import yaml

from scanner import build_rig
from scanner.codecs import GrayCodeCodec
from scanner.config import parse_rig
from scanner.errors import ConfigError
from scanner.plugins import plugin_drivers

from .conftest import CONFIGS, ROOT, install_plugin

PLUGIN = '''
"""An example third-party projector: the off-screen renderer behind a vendor name."""
from typing import Literal

from pydantic import Field

from drivers.offscreen_projector import OffscreenProjector
from scanner.config import OffscreenProjectorConfig


class AcmeDLPConfig(OffscreenProjectorConfig):
    kind: Literal["acme-dlp"]
    usb_serial: str = Field(pattern=r"^[0-9A-F]{8}$")


class AcmeDLP(OffscreenProjector):
    config_model = AcmeDLPConfig

    def describe(self):
        return f"ACME DLP {self.config.usb_serial} {self.size_wh[0]}x{self.size_wh[1]}"
'''


@pytest.fixture
def acme_plugin(tmp_path, monkeypatch):
    """A package 'acme-dlp' installed on sys.path with its entry point (as pip would)."""
    return install_plugin(tmp_path / "site", monkeypatch, "acme-dlp", PLUGIN, "scanner.projectors",
                          "acme-dlp = acme_dlp:AcmeDLP")


def rig_file(tmp_path, projector: dict):
    """A rig without sim devices: a recorded video as the camera, the plugin projector."""
    video = tmp_path / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    for k in range(5):
        writer.write(np.full((120, 160, 3), 40 * k, np.uint8))
    writer.release()
    example = yaml.safe_load((CONFIGS / "rig.example.yaml").read_text())
    cal = example["calibration"]
    cal["camera"]["size_wh"] = [160, 120]
    data = {"name": "plugin-rig", "camera": {"kind": "opencv", "device": str(video), "size_wh": [160, 120]},
            "projector": projector, "calibration": cal}
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return path, data


def test_plugin_kind_is_chosen_like_a_builtin(acme_plugin, tmp_path):
    assert "acme-dlp" in plugin_drivers("projector")
    _, data = rig_file(tmp_path, {"kind": "acme-dlp", "usb_serial": "0123ABCD", "size_wh": [640, 400]})
    cfg = parse_rig(data, tmp_path / "rig.yaml")
    rig = build_rig(cfg)
    assert type(rig.projector).__name__ == "AcmeDLP"
    assert rig.projector.config.usb_serial == "0123ABCD"  # its own validated settings
    seq = GrayCodeCodec().generate((640, 400))
    rig.projector.open()
    try:
        rig.projector.load(seq)
        rig.projector.show(5, timeout_s=2.0)
        np.testing.assert_array_equal(rig.projector.last_image, seq.images[5])
    finally:
        rig.projector.close()


def test_plugin_settings_and_unknown_kinds_are_rig_file_errors(acme_plugin, tmp_path):
    _, data = rig_file(tmp_path, {"kind": "acme-dlp", "usb_serial": "not-hex"})
    with pytest.raises(ConfigError, match=r"rig.yaml: projector: acme-dlp driver: usb_serial: "
                                          r"String should match pattern"):
        parse_rig(data, tmp_path / "rig.yaml")
    data["projector"] = {"kind": "acme-lcd"}
    with pytest.raises(ConfigError, match=r"projector: no projector driver for kind 'acme-lcd' "
                                          r"\(built in: sim, moderngl, offscreen; from installed "
                                          r"plugins: acme-dlp\)"):
        parse_rig(data, tmp_path / "rig.yaml")


def test_scanner_check_opens_the_plugin_device(acme_plugin, tmp_path):
    path, _ = rig_file(tmp_path, {"kind": "acme-dlp", "usb_serial": "0123ABCD"})
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(acme_plugin), str(ROOT)])}
    res = subprocess.run([sys.executable, "-m", "scanner", "check", "--rig", str(path)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "projector  ACME DLP 0123ABCD 1280x800: opened and closed" in res.stdout
    assert f"camera     OpenCV camera {tmp_path / 'camera.avi'}: opened and closed" in res.stdout


def test_devices_lists_installed_plugins(acme_plugin):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(acme_plugin), str(ROOT)])}
    res = subprocess.run([sys.executable, "-m", "scanner", "devices"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    assert "third-party drivers:\n  projector acme-dlp  (acme_dlp:AcmeDLP)" in res.stdout
