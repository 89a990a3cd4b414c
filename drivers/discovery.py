"""What is attached: cameras (V4L2 nodes with their USB identity, from sysfs), serial
ports (with USB ids), cameras on the USB bus (pyusb: UVC and USB3 Vision), monitors,
installed third-party drivers; and the rig-file lines that select each one. Works, and says so, on a machine with none of them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scanner.plugins import ROLES, plugin_drivers


@dataclass(frozen=True)
class Found:
    kind: str  # camera, serial, monitor
    path: str
    name: str
    usb_id: str = ""  # vendor:product[:serial]

    def snippet(self) -> str:
        if self.kind == "camera":
            device = f'"{self.usb_id}"' if self.usb_id else self.path
            return f"camera: {{kind: opencv, device: {device}}}"
        if self.kind == "serial":
            return f"turntable: {{kind: serial, port: {self.path}}}"
        if self.kind == "usb":
            if "USB3 Vision" in self.name:
                return "camera: {kind: <the GenICam plugin's kind>, ...}"
            return f'camera: {{kind: opencv, device: "{self.usb_id}"}}'
        return f"projector: {{kind: moderngl, monitor: {self.path}}}"


def _usb_identity(device_dir: Path) -> str:
    """vendor:product[:serial] of the USB device a sysfs node hangs off, walking upward."""
    d = device_dir.resolve()
    for _ in range(8):
        vid, pid = d / "idVendor", d / "idProduct"
        if vid.is_file() and pid.is_file():
            ident = f"{vid.read_text().strip()}:{pid.read_text().strip()}"
            serial = d / "serial"
            return ident + (f":{serial.read_text().strip()}" if serial.is_file() else "")
        d = d.parent
    return ""


def cameras(sysfs: Path = Path("/sys/class/video4linux")) -> list[Found]:
    """Capture nodes (index 0 of each V4L2 device) with their USB identity."""
    if not sysfs.is_dir():
        return []
    out = []
    for node in sorted(sysfs.iterdir()):
        index = node / "index"
        if index.is_file() and index.read_text().strip() != "0":
            continue  # metadata nodes of the same camera
        name = (node / "name").read_text().strip() if (node / "name").is_file() else node.name
        usb = _usb_identity(node / "device") if (node / "device").exists() else ""
        out.append(Found("camera", f"/dev/{node.name}", name, usb))
    return out


USB_VIDEO = 0x0E  # interface class of USB Video Class (UVC) cameras: V4L2 on Linux
USB3_VISION = (0xEF, 0x05)  # interface class, subclass: a GenICam driver, not V4L2


def usb_cameras(find: Callable[..., Any] | None = None) -> tuple[list[Found], str]:
    """Cameras on the USB bus (via pyusb), each with its class: UVC devices, and USB3
    Vision devices, which have no V4L2 node and need a third-party GenICam driver."""
    try:
        if find is None:
            import usb.core

            find = usb.core.find
        devices = list(find(find_all=True))
    except Exception as exc:  # noqa: BLE001 - pyusb without a libusb backend, no permission
        return [], f"the USB bus cannot be read ({exc})"
    out = []
    for dev in devices:
        classes = {(intf.bInterfaceClass, intf.bInterfaceSubClass) for cfg in dev for intf in cfg}
        if USB3_VISION in classes:
            kind = "USB3 Vision camera (needs a GenICam driver plugin, see docs/drivers.md)"
        elif any(c == USB_VIDEO for c, _ in classes):
            kind = "USB video class camera"
        else:
            continue
        try:
            serial = dev.serial_number or ""
        except Exception:  # noqa: BLE001 - reading strings needs permission on the device
            serial = ""
        ident = f"{dev.idVendor:04x}:{dev.idProduct:04x}" + (f":{serial}" if serial else "")
        out.append(Found("usb", f"bus {dev.bus} address {dev.address}", kind, ident))
    return out, "" if out else "no USB camera on the bus"


def serial_ports() -> list[Found]:
    from serial.tools import list_ports

    out = []
    for p in list_ports.comports():
        usb = f"{p.vid:04x}:{p.pid:04x}" + (f":{p.serial_number}" if p.serial_number else "") if p.vid else ""
        out.append(Found("serial", p.device, p.description or p.name or "", usb))
    return out


def monitors() -> tuple[list[Found], str]:
    """Monitors and, when there are none to list, why."""
    from scanner.errors import DeviceError

    from . import glfw_session

    try:
        glfw = glfw_session.acquire("monitors")
    except DeviceError as exc:
        return [], str(exc).removeprefix("monitors: ")
    try:
        found = []
        for i, m in enumerate(glfw.get_monitors() or []):
            mode = glfw.get_video_mode(m)
            name = glfw.get_monitor_name(m)
            name = name.decode() if isinstance(name, bytes) else str(name)
            found.append(Found("monitor", str(i), f"{name} {mode.size.width}x{mode.size.height}"))
        return found, "" if found else "the display reports no monitors"
    finally:
        glfw_session.release()


def report() -> list[str]:
    """Lines for ``scanner devices``."""
    lines = []
    for title, items, why in (("cameras", cameras(), "no V4L2 camera (/sys/class/video4linux is empty or absent)"),
                              ("USB cameras (pyusb)", *usb_cameras()),
                              ("serial ports", serial_ports(), "no serial port"),
                              ("monitors", *monitors())):
        lines.append(f"{title}:")
        if not items:
            lines.append(f"  none found: {why}")
        for f in items:
            ident = f" [{f.usb_id}]" if f.usb_id else ""
            lines.append(f"  {f.path}  {f.name}{ident}")
            lines.append(f"    rig file: {f.snippet()}")
    lines.append("third-party drivers:")
    plugins = [(role, kind, ep.value) for role in ROLES for kind, ep in sorted(plugin_drivers(role).items())]
    if not plugins:
        lines.append("  none installed (docs/drivers.md shows how to add one)")
    for role, kind, target in plugins:
        lines.append(f"  {role} {kind}  ({target})")
        lines.append(f"    rig file: {role}: {{kind: {kind}, ...}}")
    return lines
