"""scanner: structured-light 3D scanning (projector + camera + optional turntable).

The Python API mirrors the command line::

    from scanner import load_rig, build_rig, ScanController
    from scanner.resources import find_config
    config = load_rig(find_config("sim-rig"))   # a shipped rig by name, or a rig file's path
    with build_rig(config) as rig:
        result = ScanController(rig, out_dir="scans/demo").run()
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .lazy_exports import lazy_attributes
from .version import __version__

# Re-exported names and the module each lives in: imported on first use (PEP 562), so
# ``import scanner.x`` (the CLI, each tool) loads only what x needs.
_EXPORTS = {
    "Calibration": "calibration.model", "Codec": "codecs", "GrayCodeCodec": "codecs",
    "make_codec": "codecs", "RigConfig": "config", "load_calibration": "config",
    "load_rig": "config", "ScanController": "controller", "ScanResult": "controller",
    "ConfigError": "errors", "DeviceError": "errors", "ScannerError": "errors",
    "SessionError": "errors", "read_ply": "ply", "write_ply": "ply",
    "process_session": "processing", "Rig": "rig", "build_rig": "rig",
    "Triangulator": "triangulation", "triangulate": "triangulation",
    "CaptureStack": "types", "CorrespondenceMap": "types", "Frame": "types",
    "PatternSequence": "types", "PointCloud": "types",
}

__all__ = [
    "Calibration", "CaptureStack", "Codec", "ConfigError", "CorrespondenceMap", "DeviceError", "Frame",
    "GrayCodeCodec", "PatternSequence", "PointCloud", "Rig", "RigConfig", "ScanController",
    "ScanResult", "ScannerError", "SessionError", "Triangulator", "build_rig", "load_calibration",
    "load_rig", "make_codec", "process_session", "read_ply", "triangulate", "write_ply", "__version__",
]


__getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS, globals())
del lazy_attributes


if TYPE_CHECKING:
    from .calibration.model import Calibration
    from .codecs import Codec, GrayCodeCodec, make_codec
    from .config import RigConfig, load_calibration, load_rig
    from .controller import ScanController, ScanResult
    from .errors import ConfigError, DeviceError, ScannerError, SessionError
    from .ply import read_ply, write_ply
    from .processing import process_session
    from .rig import Rig, build_rig
    from .triangulation import Triangulator, triangulate
    from .types import CaptureStack, CorrespondenceMap, Frame, PatternSequence, PointCloud
