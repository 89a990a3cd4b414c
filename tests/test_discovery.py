"""`scanner devices`: cameras from sysfs with their USB identity, rig-file lines, and a
clear answer on a machine with nothing attached."""

from __future__ import annotations

import os

from drivers.discovery import cameras

from .test_config_errors import run_cli


def fake_sysfs(root):
    usb = root / "devices" / "usb1" / "1-2"
    (usb / "1-2:1.0" / "video4linux").mkdir(parents=True)
    (usb / "idVendor").write_text("046d\n")
    (usb / "idProduct").write_text("0825\n")
    (usb / "serial").write_text("A1B2C3\n")
    cls = root / "class" / "video4linux"
    for n, index in ((0, "0"), (1, "1")):
        node = cls / f"video{n}"
        node.mkdir(parents=True)
        (node / "name").write_text("USB Camera\n")
        (node / "index").write_text(index + "\n")
        os.symlink(usb / "1-2:1.0", node / "device")
    return cls


def test_cameras_from_sysfs_with_usb_identity(tmp_path):
    found = cameras(fake_sysfs(tmp_path))
    assert [(f.path, f.name, f.usb_id) for f in found] == [("/dev/video0", "USB Camera", "046d:0825:A1B2C3")]
    assert found[0].snippet() == 'camera: {kind: opencv, device: "046d:0825:A1B2C3"}'


def test_devices_command_says_what_it_found(tmp_path):
    assert cameras(tmp_path / "absent") == []
    res = run_cli("devices")
    assert res.returncode == 0, res.stderr
    for title in ("cameras:", "serial ports:", "monitors:", "third-party drivers:"):
        assert title in res.stdout
    assert "none found" in res.stdout  # this machine has no camera or no display
