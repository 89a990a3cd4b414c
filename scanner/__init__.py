"""scanner: structured-light 3D scanning (projector + camera + optional turntable).

The Python API mirrors the command line::

    from scanner import load_rig, build_rig, ScanController
    from scanner.resources import find_config
    config = load_rig(find_config("sim-rig"))   # a shipped rig by name, or a rig file's path
    with build_rig(config) as rig:
        result = ScanController(rig, out_dir="scans/demo").run()
"""

__version__ = "0.1.0"

from .calibration import Calibration  # noqa: E402
from .codecs import GrayCodeCodec, make_codec  # noqa: E402
from .config import RigConfig, load_calibration, load_rig  # noqa: E402
from .controller import ScanController, ScanResult  # noqa: E402
from .errors import ConfigError, DeviceError, ScannerError, SessionError  # noqa: E402
from .ply import read_ply, write_ply  # noqa: E402
from .processing import process_session  # noqa: E402
from .rig import Rig, build_rig  # noqa: E402
from .triangulation import Triangulator, triangulate  # noqa: E402
from .types import CaptureStack, CorrespondenceMap, Frame, PatternSequence, PointCloud  # noqa: E402

__all__ = [
    "Calibration", "CaptureStack", "ConfigError", "CorrespondenceMap", "DeviceError", "Frame",
    "GrayCodeCodec", "PatternSequence", "PointCloud", "Rig", "RigConfig", "ScanController",
    "ScanResult", "ScannerError", "SessionError", "Triangulator", "build_rig", "load_calibration",
    "load_rig", "make_codec", "process_session", "read_ply", "triangulate", "write_ply",
]
