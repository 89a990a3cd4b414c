"""Rig files: the rig (devices, calibration, scan plan, sim scene), loaded from YAML with
safe loading and validated by pydantic v2 models; errors name the file, the field path
and what was expected (scanner.yamlio).

The device sections live in scanner.device_config, the sim scene in scanner.scene_config,
codec parameters with their codec (scanner.codec_config finds them by ``kind``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, SerializeAsAny, field_validator, model_validator

from .calibration.model import DEFAULT_CAMERA, Calibration, StrictModel
from .codec_config import CodecConfig, codec_config, default_codec_config
from .device_config import (  # noqa: F401 - the rig file's sections, importable from here
    CameraConfig,
    ModernGLProjectorConfig,
    OffscreenProjectorConfig,
    OpenCVCameraConfig,
    PluginDeviceConfig,
    ProjectorConfig,
    SerialTurntableConfig,
    SimCameraConfig,
    SimProjectorConfig,
    SimTurntableConfig,
    TurntableConfig,
)
from .scene_config import (  # noqa: F401
    BoxObject,
    CharucoTexture,
    CheckerTexture,
    MeshObject,
    NoiseTexture,
    PlaneObject,
    SceneConfig,
    SphereObject,
    load_scene,
    resolve_meshes,
)
from .errors import ConfigError
from .brdf_config import BrdfConfig
from .appearance_config import AlbedoConfig, ColourSource
from .mesh_config import MeshConfig
from .planning_config import PlanningConfig
from .stage_config import RegistrationConfig, ScanSet, StageName
from .yamlio import load_model, read_yaml_mapping, validate_model


class TriangulationConfig(StrictModel):
    method: Literal["ray-ray", "ray-plane"] = "ray-ray"
    max_gap_mm: float = Field(1.5, gt=0, description="drop points whose rays pass farther apart")
    normals: bool = True


class TimeoutConfig(StrictModel):
    show_s: float = Field(2.0, gt=0)
    frame_s: float = Field(5.0, gt=0)
    move_s: float = Field(60.0, gt=0)


class HdrConfig(StrictModel):
    """Several exposures per pattern, fused per pixel before decoding (scanner.hdr)."""

    exposures_us: list[Annotated[float, Field(gt=0)]] = Field(
        min_length=2, max_length=8, description="ascending exposure times; the sequence is "
        "captured once at each")
    saturation_fraction: float = Field(0.98, gt=0.5, le=1.0, description="a pixel's white "
                                       "frame at or above this fraction of full scale is clipped")

    @field_validator("exposures_us")
    @classmethod
    def _ascending(cls, v: list[float]) -> list[float]:
        if any(b <= a for a, b in zip(v, v[1:])):
            raise ValueError(f"expected strictly ascending exposure times (got {v})")
        return v


class ScanPlan(StrictModel):
    """What one scan does: codec, views (turntable angles, optionally in sets),
    triangulation, storage, and the scan stages after the views (``stages``, each with
    its own section: ``registration``)."""

    codec: SerializeAsAny[CodecConfig] = Field(default_factory=default_codec_config)
    angles_deg: list[float] = Field(default_factory=lambda: [0.0], min_length=1,
                                    description="the views' turntable angles (with sets: "
                                    "filled in from them, every set's angles in turn)")
    sets: list[ScanSet] | None = Field(None, min_length=1, description="views grouped by how "
                                       "the object lies (upright, turned over), in order")
    stages: list[StageName] = Field(default_factory=list, description="what runs after all "
                                    "views: register (before the merge, scanner.registration), "
                                    "then mesh (on the session, scanner.mesh_session), then "
                                    "brdf (reflectance and photometric check on the mesh, "
                                    "scanner.brdf_session)")
    registration: RegistrationConfig = RegistrationConfig()
    triangulation: TriangulationConfig = TriangulationConfig()
    timeouts: TimeoutConfig = TimeoutConfig()
    save_frames: bool = True
    hdr: HdrConfig | None = Field(None, description="capture each view at several exposures "
                                  "and fuse them (dark and bright surfaces in one scan)")
    mesh: MeshConfig = MeshConfig()
    brdf: BrdfConfig = BrdfConfig()
    planning: PlanningConfig = PlanningConfig()  # scanner capture --plan auto
    colour: ColourSource = Field("white", description="the points' and the mesh's colour: white "
                                 "(the camera's fully lit frame, as it came) or albedo (measured "
                                 "from every pattern pair, shading and light fall-off taken out; "
                                 "view-NNN/albedo.png is written; scanner.appearance)")
    albedo: AlbedoConfig = AlbedoConfig()

    @field_validator("codec", mode="wrap")
    @classmethod
    def _codec_by_kind(cls, value: Any, handler: Any) -> CodecConfig:
        return handler(codec_config(value))

    @model_validator(mode="after")
    def _codec_fits(self) -> "ScanPlan":
        self.codec.check_triangulation(self.triangulation.method)
        if len(set(self.stages)) != len(self.stages):
            raise ValueError(f"stages: each stage once (got {self.stages})")
        session = [s for s in self.stages if s in ("mesh", "brdf")]
        if session and self.stages[-len(session):] != session:
            raise ValueError(f"stages: mesh and brdf run on the merged session, so they come last "
                             f"(got {self.stages})")
        if "brdf" in self.stages and self.stages[-2:] != ["mesh", "brdf"]:
            raise ValueError(f"stages: brdf needs the mesh, so mesh comes right before it (got "
                             f"{self.stages})")
        if self.colour == "albedo" and self.hdr is not None:
            raise ValueError("colour: albedo does not take an hdr capture yet (its pixels come "
                             "from different exposures); use colour: white or remove hdr")
        return self

    @model_validator(mode="after")
    def _angles_of_sets(self) -> "ScanPlan":
        if self.sets is None:
            return self
        names = [s.name for s in self.sets]
        if len(set(names)) != len(names):
            raise ValueError(f"sets: a name appears twice ({', '.join(names)})")
        angles = [a for s in self.sets for a in s.angles_deg]
        if "angles_deg" in self.model_fields_set and list(self.angles_deg) != angles:
            raise ValueError("give the views' angles in sets or in angles_deg, not both")
        object.__setattr__(self, "angles_deg", angles)  # the views, every set's in turn
        return self

    def set_of_view(self, view: int) -> int:
        """Index of the set view ``view`` belongs to (0 without sets)."""
        if self.sets is None:
            return 0
        end = 0
        for k, s in enumerate(self.sets):
            end += len(s.angles_deg)
            if view < end:
                return k
        raise IndexError(f"view {view}: the plan has {end} views")


# ------------------------------------------------------------------ the rig
class RigConfig(StrictModel):
    """A whole rig file. ``calibration`` is inline, a path to a calibration file, or
    ``sim-truth`` (the sim's true parameters; only for a fully simulated rig).

    Cameras are named: ``cameras: {left: ..., right: ...}``, or for the usual single
    camera ``camera: ...`` (the camera named ``camera``); the first is the reference."""

    name: str = "rig"
    cameras: dict[str, CameraConfig] = Field(min_length=1)
    projector: ProjectorConfig
    turntable: TurntableConfig | None = None
    calibration: Calibration | str = "sim-truth"
    scan: ScanPlan = Field(default_factory=ScanPlan)
    scene: SceneConfig | str | None = Field(None, description="inline, or a scene file's path")

    @model_validator(mode="before")
    @classmethod
    def _one_camera_shorthand(cls, data: Any) -> Any:
        if isinstance(data, dict) and "camera" in data:
            if "cameras" in data:
                raise ValueError("give 'camera' (one camera) or 'cameras' (named cameras), not both")
            data = {("cameras" if k == "camera" else k): ({DEFAULT_CAMERA: v} if k == "camera" else v)
                    for k, v in data.items()}
        return data

    @model_validator(mode="after")
    def _check_sim(self) -> "RigConfig":
        devices = [*self.cameras.values(), self.projector, self.turntable]
        sims = [s.kind == "sim" for s in devices if s]
        if any(sims) and self.scene is None:
            raise ValueError("a rig with sim devices needs a 'scene' section")
        for k, (name, cam) in enumerate(self.cameras.items()):
            pose = getattr(cam, "world_from_camera", None) if cam.kind == "sim" else None
            if k == 0 and pose is not None and (any(pose.rotvec_deg) or any(pose.translation_mm)):
                raise ValueError(f"cameras.{name}.world_from_camera: the first camera is the "
                                 "reference, its frame the world's: leave its pose out")
            if k > 0 and cam.kind == "sim" and pose is None:
                raise ValueError(f"cameras.{name}.world_from_camera: a second sim camera needs "
                                 "its pose in the reference camera's frame")
        if self.calibration == "sim-truth" and not all(sims):
            raise ValueError("calibration 'sim-truth' needs sim camera and projector; "
                             "give a calibration file or an inline calibration")
        if len(self.scan.angles_deg) > 1 and self.turntable is None:
            raise ValueError("scan.angles_deg lists several views but the rig has no turntable")
        if isinstance(self.calibration, Calibration):
            check_camera_names(self, self.calibration)
        if self.scan.codec.colour_only and getattr(self.camera, "color", True) is False:
            raise ValueError(f"scan.codec: the {self.scan.codec.kind} codec decodes colour frames; "
                             "the camera is grey (set camera.color: true)")
        return self

    @property
    def camera(self) -> Any:
        """The reference camera's section (the only one on a single-camera rig)."""
        return next(iter(self.cameras.values()))

    @property
    def camera_name(self) -> str:
        return next(iter(self.cameras))

    def with_camera(self, section: Any, name: str | None = None) -> "RigConfig":
        """The same rig with camera ``name`` (default: the reference) replaced."""
        name = name or self.camera_name
        return self.model_copy(update={"cameras": {**self.cameras, name: section}})

    @property
    def is_sim(self) -> bool:
        return all(c.kind == "sim" for c in self.cameras.values()) and self.projector.kind == "sim"


def check_camera_names(rig: RigConfig, calibration: Calibration) -> None:
    """The calibration must hold the rig's cameras (a single camera matches by position)."""
    if len(rig.cameras) == 1 and len(calibration.cameras) == 1:
        return
    missing = [n for n in rig.cameras if n not in calibration.cameras]
    if missing:
        raise ValueError(f"calibration has no camera {missing[0]!r} (it has "
                         f"{', '.join(calibration.cameras)}); calibrate the rig's cameras")


def load_calibration(path: Path) -> Calibration:
    """A calibration file (YAML written by ``Calibration.save`` or the wizard)."""
    return load_model(Calibration, path, "calibration fields")


def parse_rig(data: dict, source: Path = Path("<rig>")) -> RigConfig:
    """A validated rig from an already loaded mapping; paths resolve against ``source``."""
    shorthand = {("cameras", DEFAULT_CAMERA): ("camera",)} if "camera" in data else {}
    rig = validate_model(RigConfig, data, source, shorthand)  # errors say 'camera.' as written
    base = source.parent
    if isinstance(rig.calibration, str) and rig.calibration != "sim-truth":
        cal_path = (base / rig.calibration).resolve()
        calibration = load_calibration(cal_path)
        try:
            check_camera_names(rig, calibration)
            if not calibration.has_projector and len(rig.cameras) < 2:
                raise ValueError("it holds no projector (a camera-only calibration); a rig "
                                 "needs camera and projector calibrated (two-camera stereo "
                                 "needs none)")
        except ValueError as exc:
            raise ConfigError(f"{cal_path}: {exc}") from None
        rig = rig.model_copy(update={"calibration": calibration})
    if isinstance(rig.scene, str):
        rig = rig.model_copy(update={"scene": load_scene((base / rig.scene).resolve())})
    elif rig.scene is not None:
        rig = rig.model_copy(update={"scene": resolve_meshes(rig.scene, source)})
    return rig


def load_rig(path: str | Path) -> RigConfig:
    """Load and validate a rig file. Raises ConfigError with one line on bad input."""
    path = Path(path)
    return parse_rig(read_yaml_mapping(path, "rig sections"), path)
