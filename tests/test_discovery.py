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
    for title in ("cameras:", "USB cameras (pyusb):", "serial ports:", "monitors:", "third-party drivers:"):
        assert title in res.stdout
    assert "none found" in res.stdout  # this machine has no camera or no display


class FakeInterface:
    def __init__(self, cls: int, sub: int) -> None:
        self.bInterfaceClass, self.bInterfaceSubClass = cls, sub


class FakeUSBDevice:
    """What pyusb's usb.core.find yields: ids, bus position, configurations of interfaces."""

    def __init__(self, vid, pid, interfaces, serial="", bus=1, address=4, readable=True):
        self.idVendor, self.idProduct, self.bus, self.address = vid, pid, bus, address
        self._configs = [[FakeInterface(*i) for i in interfaces]]
        self._serial, self._readable = serial, readable

    def __iter__(self):
        return iter(self._configs)

    @property
    def serial_number(self):
        if not self._readable:
            raise ValueError("The device has no langid (permission denied)")
        return self._serial


def test_usb_cameras_by_class_via_pyusb():
    from drivers.discovery import usb_cameras

    bus = [FakeUSBDevice(0x046D, 0x0825, [(0x0E, 1), (0x0E, 2), (0x01, 1)], serial="A1B2C3"),  # UVC webcam
           FakeUSBDevice(0x1AB2, 0x0001, [(0xEF, 0x05)], serial="21034567", address=7),  # USB3 Vision
           FakeUSBDevice(0x0403, 0x6001, [(0xFF, 0xFF)]),  # a USB-serial adaptor: not a camera
           FakeUSBDevice(0x046D, 0x085B, [(0x0E, 1)], readable=False, address=9)]  # no permission
    found, why = usb_cameras(lambda find_all: bus)
    assert why == ""
    assert [(f.path, f.usb_id) for f in found] == [("bus 1 address 4", "046d:0825:A1B2C3"),
                                                   ("bus 1 address 7", "1ab2:0001:21034567"),
                                                   ("bus 1 address 9", "046d:085b")]
    assert found[0].snippet() == 'camera: {kind: opencv, device: "046d:0825:A1B2C3"}'
    assert "GenICam driver plugin" in found[1].name and "GenICam plugin" in found[1].snippet()

    def no_backend(find_all):
        raise RuntimeError("No backend available")

    assert usb_cameras(no_backend) == ([], "the USB bus cannot be read (No backend available)")
    assert usb_cameras(lambda find_all: []) == ([], "no USB camera on the bus")
