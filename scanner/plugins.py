"""Registries by ``kind``. Device drivers: the built-in ones, and third-party ones that
packages register as entry points (groups ``scanner.cameras``, ``scanner.projectors``,
``scanner.turntables``; docs/drivers.md). Codecs: entry point group ``scanner.codecs``,
the built-in ones included (this package registers them in its pyproject.toml). A rig
file picks any of them by ``kind`` the same way.

Classes are imported only when a rig file names their kind, so ``import scanner`` never
pulls in a window system, OpenGL, a camera SDK or a simulator."""

from __future__ import annotations

import importlib
from importlib.metadata import EntryPoint, entry_points

from .errors import ConfigError, DeviceError

ROLES = ("camera", "projector", "turntable")
PLUGIN_TAG = "third-party driver"  # the rig-file union branch of kinds that plugins provide
GROUPS = {role: f"scanner.{role}s" for role in ROLES}

BUILTIN_DRIVERS: dict[tuple[str, str], str] = {
    ("camera", "sim"): "sim.devices:SimCamera",
    ("camera", "opencv"): "drivers.opencv_camera:OpenCVCamera",
    ("projector", "sim"): "sim.devices:SimProjector",
    ("projector", "moderngl"): "drivers.window_projector:ModernGLProjector",
    ("projector", "offscreen"): "drivers.offscreen_projector:OffscreenProjector",
    ("turntable", "sim"): "sim.devices:SimTurntable",
    ("turntable", "serial"): "drivers.serial_turntable:SerialTurntable",
    ("preview", "window"): "drivers.preview_window:PreviewWindow",  # the wizard's pose previews
}
SERIAL_URL_HANDLERS = ("sim",)  # packages with pyserial URL handlers: simturntable://NAME


def builtin_kinds(role: str) -> list[str]:
    return [kind for r, kind in BUILTIN_DRIVERS if r == role]


def plugin_drivers(role: str) -> dict[str, EntryPoint]:
    """Installed third-party drivers for ``role``, by kind (built-in kinds win)."""
    found = {ep.name: ep for ep in entry_points(group=GROUPS[role])}
    for kind in builtin_kinds(role):
        found.pop(kind, None)
    return found


def unknown_kind_message(role: str, kind: object) -> str:
    plugins = sorted(plugin_drivers(role))
    extra = f"; from installed plugins: {', '.join(plugins)}" if plugins else ""
    return (f"no {role} driver for kind {kind!r} (built in: {', '.join(builtin_kinds(role))}"
            f"{extra})")


def driver_class(role: str, kind: str) -> type:
    """The class that implements ``kind`` for ``role``."""
    target = BUILTIN_DRIVERS.get((role, kind))
    if target is not None:
        module, _, name = target.partition(":")
        try:
            return getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as exc:
            raise DeviceError(f"{role} kind {kind!r}: driver {target} is not available ({exc})") from None
    ep = plugin_drivers(role).get(kind)
    if ep is None:
        raise ConfigError(f"{role}.kind: {unknown_kind_message(role, kind)}")
    try:
        return ep.load()
    except Exception as exc:  # noqa: BLE001 - whatever a third-party import raises
        raise DeviceError(f"{role} kind {kind!r}: plugin driver {ep.value} failed to load ({exc})") from None


CODEC_GROUP = "scanner.codecs"
# what this package's pyproject.toml registers, for a source tree run without installing
BUILTIN_CODECS = {"bcsl": "scanner.codecs.bcsl:BCSLCodec",
                  "colorgray": "scanner.codecs.colorgray:ColorGrayCodec",
                  "graycode": "scanner.codecs.graycode:GrayCodeCodec",
                  "linesweep": "scanner.codecs.linesweep:LineSweepCodec",
                  "phaseshift": "scanner.codecs.phaseshift:PhaseShiftCodec",
                  "rainbow": "scanner.codecs.rainbow:RainbowCodec",
                  "salvi1998": "scanner.codecs.salvi1998:Salvi1998Codec",
                  "stripe-boundary": "scanner.codecs.stripe_boundary:StripeBoundaryCodec"}


def codec_entry_points() -> dict[str, EntryPoint]:
    """Installed codecs by kind (the built-in ones are registered the same way)."""
    found = {ep.name: ep for ep in entry_points(group=CODEC_GROUP)}
    for kind, value in BUILTIN_CODECS.items():
        found.setdefault(kind, EntryPoint(kind, value, CODEC_GROUP))
    return found


def codec_kinds() -> list[str]:
    return sorted(codec_entry_points())


def codec_class(kind: str) -> type:
    """The codec class registered as ``kind``; it carries its parameters' model as ``Config``."""
    ep = codec_entry_points().get(kind)
    if ep is None:
        known = ", ".join(codec_kinds()) or "none: is the package installed? (scripts/setup.sh)"
        raise ConfigError(f"codec.kind: no codec kind {kind!r} (installed: {known})")
    try:
        cls = ep.load()
    except Exception as exc:  # noqa: BLE001 - whatever a third-party import raises
        raise ConfigError(f"codec kind {kind!r}: {ep.value} failed to load ({exc})") from None
    if not hasattr(cls, "Config"):
        raise ConfigError(f"codec kind {kind!r}: {ep.value} has no Config model")
    return cls
