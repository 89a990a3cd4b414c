"""scanner: structured-light 3D scanning (projector + camera + optional turntable).

The Python API mirrors the command line::

    from scanner import load_rig, build_rig, ScanController
    from scanner.resources import find_config
    config = load_rig(find_config("sim-rig"))   # a shipped rig by name, or a rig file's path
    with build_rig(config) as rig:
        result = ScanController(rig, out_dir="scans/demo").run()
"""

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
from .version import __version__

__all__ = [
    "Calibration", "CaptureStack", "Codec", "ConfigError", "CorrespondenceMap", "DeviceError", "Frame",
    "GrayCodeCodec", "PatternSequence", "PointCloud", "Rig", "RigConfig", "ScanController",
    "ScanResult", "ScannerError", "SessionError", "Triangulator", "build_rig", "load_calibration",
    "load_rig", "make_codec", "process_session", "read_ply", "triangulate", "write_ply", "__version__",
]
