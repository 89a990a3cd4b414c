"""The calibration of a rig: camera and projector lenses, their extrinsics, turntable axis."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
from functools import lru_cache
from typing import Annotated, Any, Literal, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..geometry import make_transform, rotation_from_rotvec
from ..optics import Lens

Vec3 = tuple[float, float, float]
MAX_SIZE_PX = 32768  # image sides above this are a typo (and would not fit in memory)
PositiveSize = tuple[Annotated[int, Field(gt=0, le=MAX_SIZE_PX)], Annotated[int, Field(gt=0, le=MAX_SIZE_PX)]]
Seed = Annotated[int, Field(ge=0, le=2**32 - 1)]


@lru_cache(maxsize=None)
def _takes_bool(annotation: Any) -> bool:
    """Whether true/false is a meaningful value somewhere in a field's type."""
    if annotation is bool or annotation is Any:
        return True
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return False  # a nested model checks its own fields
    return any(_takes_bool(a) for a in get_args(annotation) if isinstance(a, type) or get_args(a))


def _holds_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    return isinstance(value, (list, tuple)) and any(_holds_bool(v) for v in value)


class StrictModel(BaseModel):
    """Base of every config and calibration model: unknown fields are errors, numbers
    are finite, and true/false is not taken for a number (YAML's ``fy: true`` is 1)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_bool_for_numbers(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for name, value in data.items():
                field = cls.model_fields.get(name) if isinstance(name, str) else None
                if field is not None and _holds_bool(value) and not _takes_bool(field.annotation):
                    raise FieldValueError(name, "expected a number or text, not true/false")
        return data


class FieldValueError(ValueError):
    """A model-level check's finding about one of its fields (named in the error line)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


class LensParams(StrictModel):
    """Pinhole intrinsics in pixels with OpenCV distortion (k1, k2, p1, p2, k3)."""

    size_wh: PositiveSize
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    dist: list[float] = Field(default_factory=lambda: [0.0] * 5, max_length=5)

    def lens(self) -> Lens:
        return Lens.from_params(self.size_wh, self.fx, self.fy, self.cx, self.cy, self.dist)

    @classmethod
    def from_matrix(cls, size_wh: tuple[int, int], K: np.ndarray, dist: np.ndarray) -> "LensParams":
        """From OpenCV's camera matrix and distortion vector (the first five terms; fewer
        are padded with zeros)."""
        K = np.asarray(K, np.float64)
        d = np.zeros(5)
        flat = np.asarray(dist, np.float64).ravel()[:5]
        d[: flat.size] = flat
        return cls(size_wh=tuple(int(x) for x in size_wh), fx=float(K[0, 0]), fy=float(K[1, 1]),
                   cx=float(K[0, 2]), cy=float(K[1, 2]), dist=[float(x) for x in d])


class RigidTransform(StrictModel):
    """A rotation (axis-angle vector in degrees) followed by a translation in mm."""

    rotvec_deg: Vec3 = (0.0, 0.0, 0.0)
    translation_mm: Vec3 = (0.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        rot = rotation_from_rotvec(np.radians(self.rotvec_deg))
        return make_transform(rot, self.translation_mm)

    @classmethod
    def from_matrix(cls, m: np.ndarray) -> "RigidTransform":
        from ..geometry import rotvec_from_rotation

        rv = np.degrees(rotvec_from_rotation(m[:3, :3]))
        return cls(rotvec_deg=tuple(map(float, rv)), translation_mm=tuple(map(float, m[:3, 3])))


class TurntableAxis(StrictModel):
    """The turntable's rotation axis in camera coordinates; positive angles turn right-handed."""

    point_mm: Vec3
    direction: Vec3

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v: Vec3) -> Vec3:
        if float(np.linalg.norm(v)) < 1e-9:
            raise ValueError("direction must be a non-zero vector")
        return v


class StepRecord(StrictModel):
    """Provenance of one calibration step: when, from which images, with what errors."""

    date: str
    images: int
    errors: dict[str, float] = Field(default_factory=dict)
    notes: str = ""


class CameraCalibration(StrictModel):
    """One camera of the rig: its lens, where the projector is from it (None: a camera
    calibrated alone, or a stereo pair's camera with no projector), where it is from the
    reference camera (``cam_from_reference``: a stereo pair's R, T; None for the
    reference itself), and the exposure and gain the wizard chose for it."""

    lens: LensParams
    proj_from_cam: RigidTransform | None = None
    cam_from_reference: RigidTransform | None = None
    exposure_us: float | None = Field(None, gt=0, description="chosen by the exposure step")
    gain: float | None = Field(None, ge=1.0, description="chosen by the exposure step "
                               "(1: the lowest; raised only at the longest exposure)")


SCHEMA_VERSION = 2
V1_CAMERA_FIELDS = {"camera": "lens", "proj_from_cam": "proj_from_cam",
                    "camera_exposure_us": "exposure_us", "camera_gain": "gain"}
DEFAULT_CAMERA = "camera"  # the name a rig's only camera has (``camera:`` in a rig file)


class Calibration(StrictModel):
    """Everything triangulation needs, with provenance so a user can tell where it came from.

    ``cameras`` holds every camera by name (one today; two for stereo); the first is the
    reference: the turntable axis and the merged scan are in its frame. Schema 1 files
    (one ``camera`` with ``proj_from_cam``, ``camera_exposure_us``, ``camera_gain`` at the
    top) are migrated on load, and the same names still read the reference camera."""

    schema_version: Literal[2] = SCHEMA_VERSION
    cameras: dict[str, CameraCalibration] = Field(min_length=1)
    projector: LensParams | None = Field(None, description="None: cameras only (calibrated "
                                         "from board images, or imported without a projector)")
    turntable: TurntableAxis | None = Field(None, description="in the reference camera's frame")
    projector_gamma: float | None = Field(None, gt=0, description="measured projector response")
    display_latency_s: float = Field(0.0, ge=0, description="safe wait from show() to exposure")
    source: str = "unknown"
    created: str = Field(default_factory=lambda: datetime.now(timezone.utc).isoformat())
    errors: dict[str, float] = Field(default_factory=dict)
    steps: dict[str, StepRecord] = Field(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _migrate(cls, data: Any) -> Any:
        """Schema 1 (one camera, its fields at the top level) -> schema 2."""
        if not isinstance(data, dict) or "cameras" in data or "camera" not in data:
            return data
        if data.get("schema_version", 1) != 1:
            return data  # a schema 2 file with a stray 'camera': let validation name it
        data = dict(data)
        cam = {new: data.pop(old) for old, new in V1_CAMERA_FIELDS.items() if old in data}
        data["schema_version"] = SCHEMA_VERSION
        data["cameras"] = {DEFAULT_CAMERA: cam}
        return data

    @property
    def reference(self) -> CameraCalibration:
        return next(iter(self.cameras.values()))

    @property
    def reference_name(self) -> str:
        return next(iter(self.cameras))

    # the reference camera under schema 1's names, for single-camera code
    @property
    def camera(self) -> LensParams:
        return self.reference.lens

    @property
    def proj_from_cam(self) -> RigidTransform | None:
        return self.reference.proj_from_cam

    @property
    def has_projector(self) -> bool:
        """Whether projector-camera triangulation can use it: a projector lens and the
        reference camera's pose of it."""
        return self.projector is not None and self.proj_from_cam is not None

    def require_projector(self, what: str) -> None:
        """CalibrationError naming ``what`` when the calibration holds no projector."""
        from ..errors import CalibrationError

        if not self.has_projector:
            raise CalibrationError(f"{what}: the calibration holds no projector ({self.source}): "
                             "calibrate camera and projector (scanner calibrate, or "
                             "scanner calibrate --captures), or import a file that has one")

    @property
    def camera_exposure_us(self) -> float | None:
        return self.reference.exposure_us

    @property
    def camera_gain(self) -> float | None:
        return self.reference.gain

    def for_camera(self, name: str) -> "Calibration":
        """The same calibration with ``name`` as its only camera (single-camera code
        paths, such as projector-camera triangulation, run on each camera this way)."""
        if name not in self.cameras:
            raise KeyError(f"no camera {name!r} in the calibration (has {', '.join(self.cameras)})")
        return self.model_copy(update={"cameras": {name: self.cameras[name]}})

    def save(self, path: Path) -> None:
        import yaml

        from ..files import write_file_atomic

        text = yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)
        write_file_atomic(Path(path), text.encode("utf-8"))
