"""Rig configuration: pydantic v2 models loaded from YAML with safe loading.

Every device section picks its implementation with ``kind:``; the rig factory turns a
kind into a class. Errors name the file, the field path and what was expected.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Union

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    ValidationError,
    model_validator,
)

from .calibration.boards import CharucoBoardConfig
from .calibration.model import (
    Calibration,
    LensParams,
    PositiveSize,
    RigidTransform,
    StrictModel,
    TurntableAxis,
)
from .errors import ConfigError
from .plugins import builtin_kinds, driver_class, plugin_drivers, unknown_kind_message

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
NonNegative = Annotated[float, Field(ge=0.0)]
PLUGIN_TAG = "third-party driver"  # the union branch of kinds that plugins provide


class PluginDeviceConfig(BaseModel):
    """A device section whose ``kind`` a third-party driver provides (scanner.plugins).
    Its other fields belong to the driver: when the driver class has a pydantic
    ``config_model``, they are validated by it here, so mistakes surface as rig-file
    errors; ``settings`` is then that model, otherwise this section itself."""

    model_config = ConfigDict(extra="allow", frozen=True)
    role: ClassVar[str] = ""
    kind: str
    _settings: Any = PrivateAttr(None)

    @model_validator(mode="after")
    def _known_kind(self) -> "PluginDeviceConfig":
        if self.kind not in plugin_drivers(self.role):
            raise ValueError(unknown_kind_message(self.role, self.kind))
        model = getattr(driver_class(self.role, self.kind), "config_model", None)
        if model is not None:
            try:
                self._settings = model.model_validate(self.model_dump())
            except ValidationError as exc:
                e = exc.errors(include_url=False)[0]
                where = ".".join(str(p) for p in e["loc"])
                raise ValueError(f"{self.kind} driver: {where}: {e['msg']}") from None
        return self

    @property
    def settings(self) -> Any:
        return self if self._settings is None else self._settings


def _by_kind(role: str):
    """Discriminator of a device section: its kind if built in, else the plugin branch."""
    builtin = set(builtin_kinds(role))

    def tag(value: Any) -> str:
        kind = value.get("kind") if isinstance(value, dict) else getattr(value, "kind", None)
        return kind if kind in builtin else PLUGIN_TAG

    return Discriminator(tag)


class PluginCameraConfig(PluginDeviceConfig):
    role: ClassVar[str] = "camera"


class PluginProjectorConfig(PluginDeviceConfig):
    role: ClassVar[str] = "projector"


class PluginTurntableConfig(PluginDeviceConfig):
    role: ClassVar[str] = "turntable"


# ------------------------------------------------------------------ cameras
class SimCameraConfig(StrictModel):
    """The simulated camera: true lens, optics and sensor of the sim world."""

    kind: Literal["sim"]
    lens: LensParams
    blur_sigma_px: NonNegative = 0.7
    read_noise_dn: NonNegative = 1.5
    full_well_e: float = Field(10000.0, gt=0)
    white_level_dn: float = Field(230.0, gt=0, description="grey level of an albedo-1 surface "
                                  "facing the projector at the reference distance, under full "
                                  "white, at exposure_us")
    exposure_us: float = Field(10000.0, gt=0, description="exposure time (adjustable at run time)")
    max_exposure_us: float = Field(100000.0, gt=0, description="the longest exposure the sensor takes")
    max_gain: float = Field(16.0, ge=1.0, description="analogue gain range: 1 to this (noise grows with it)")
    reference_distance_mm: float = Field(650.0, gt=0)
    supersampling: int = Field(2, ge=1, le=4)
    seed: int = 0


class OpenCVCameraConfig(StrictModel):
    """A UVC / V4L2 camera through OpenCV."""

    kind: Literal["opencv"]
    device: str | int = Field(0, description="index, /dev/video path or USB vendor:product[:serial]")
    size_wh: PositiveSize = (1280, 1024)
    pixel_format: Literal["MJPG", "YUYV", "GREY"] = "YUYV"
    exposure_us: float | None = Field(None, gt=0)
    gain: float | None = Field(None, ge=0)
    fps: float | None = Field(None, gt=0)
    flush_frames: int = Field(2, ge=0, le=10, description="frames dropped after not_before: "
                              "the driver's queue may still hold older ones")


CameraConfig = Annotated[
    Union[Annotated[SimCameraConfig, Tag("sim")], Annotated[OpenCVCameraConfig, Tag("opencv")],
          Annotated[PluginCameraConfig, Tag(PLUGIN_TAG)]],
    _by_kind("camera"),
]


# ------------------------------------------------------------------ projectors
class SimProjectorConfig(StrictModel):
    """The simulated projector: true lens, pose in camera coordinates, response and blur."""

    kind: Literal["sim"]
    lens: LensParams
    world_from_projector: RigidTransform
    gamma: float = Field(2.2, gt=0.1, le=5.0)
    black_level: Fraction = 0.02
    blur_sigma_px: NonNegative = 0.5
    latency_s: float = Field(0.0, ge=0, le=2.0, description="true display latency: a pattern "
                             "reaches the screen this long after show(), at the next refresh")
    frame_period_s: float = Field(1 / 60, gt=0, le=1.0)


class WindowProjectorConfig(StrictModel):
    """A projector driven as a fullscreen (or windowed) moderngl display."""

    kind: Literal["moderngl"]
    monitor: str | int = Field(1, description="index or name, as 'scanner devices' lists them")
    size_wh: PositiveSize = Field((1280, 800), description="the projector's native resolution")
    fullscreen: bool = Field(True, description="false: an ordinary window (single-monitor desk)")
    vsync: bool = True
    gamma_compensation: bool = Field(True, description="pre-compensate patterns for the "
                                     "calibration's measured projector gamma, in the shader")


class OffscreenProjectorConfig(StrictModel):
    """The same renderer into an off-screen framebuffer (no projector attached)."""

    kind: Literal["offscreen"]
    size_wh: PositiveSize = (1280, 800)
    gamma_compensation: bool = True
    backend: Literal["egl", "default"] = Field("egl", description="egl: headless; default: "
                                               "the platform's standalone context")


ProjectorConfig = Annotated[
    Union[Annotated[SimProjectorConfig, Tag("sim")], Annotated[WindowProjectorConfig, Tag("moderngl")],
          Annotated[OffscreenProjectorConfig, Tag("offscreen")],
          Annotated[PluginProjectorConfig, Tag(PLUGIN_TAG)]],
    _by_kind("projector"),
]


# ------------------------------------------------------------------ turntables
class SimTurntableConfig(StrictModel):
    """A simulated turntable: objects with ``on_turntable`` turn about its true axis."""

    kind: Literal["sim"]
    axis: TurntableAxis
    speed_deg_s: float = Field(90.0, gt=0)


class SerialTurntableConfig(StrictModel):
    """A turntable speaking the scanner's G-code line protocol over a serial port."""

    kind: Literal["serial"]
    port: str
    baudrate: int = Field(115200, gt=0)
    reply_timeout_s: float = Field(2.0, gt=0)


TurntableConfig = Annotated[
    Union[Annotated[SimTurntableConfig, Tag("sim")], Annotated[SerialTurntableConfig, Tag("serial")],
          Annotated[PluginTurntableConfig, Tag(PLUGIN_TAG)]],
    _by_kind("turntable"),
]


# ------------------------------------------------------------------ scene (sim only)
class NoiseTexture(StrictModel):
    """A smooth seeded albedo texture between ``low`` and ``high``."""

    kind: Literal["noise"] = "noise"
    low: Fraction = 0.4
    high: Fraction = 0.9
    scale_mm: float = Field(40.0, gt=0)
    seed: int = 0


class CheckerTexture(StrictModel):
    """A printed chessboard centred on a plane: (columns + 1) x (rows + 1) squares, the
    rest of the plane light. Edges are smoothed over ``edge_mm`` (print and paper blur)
    symmetrically, so the corners stay exactly where they are drawn."""

    kind: Literal["checker"]
    inner_corners: tuple[Annotated[int, Field(ge=2)], Annotated[int, Field(ge=2)]]
    square_mm: float = Field(gt=0)
    dark: Fraction = 0.08
    light: Fraction = 0.85
    edge_mm: float = Field(0.2, gt=0)


class CharucoTexture(StrictModel):
    """A printed ChArUco board centred on a plane (the board file's own description),
    tabulated at ``texel_mm``; the rest of the plane light."""

    kind: Literal["charuco"]
    board: CharucoBoardConfig
    dark: Fraction = 0.08
    light: Fraction = 0.85
    texel_mm: float = Field(0.1, gt=0, le=1.0)


Texture = Annotated[Union[NoiseTexture, CheckerTexture, CharucoTexture], Field(discriminator="kind")]


class _SceneObject(StrictModel):
    name: str = ""
    pose: RigidTransform = RigidTransform()
    albedo: Fraction = 0.8
    on_turntable: bool = False


class PlaneObject(_SceneObject):
    """A rectangle in its local z = 0 plane, centred on the origin, normal +z."""

    kind: Literal["plane"]
    size_mm: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]]
    texture: Texture | None = None


class SphereObject(_SceneObject):
    kind: Literal["sphere"]
    radius_mm: float = Field(gt=0)


class BoxObject(_SceneObject):
    kind: Literal["box"]
    size_mm: tuple[
        Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]
    ]


class MeshObject(_SceneObject):
    """A triangle mesh from a PLY or OBJ file (path relative to the rig file), in mm."""

    kind: Literal["mesh"]
    path: Path
    scale: float = Field(1.0, gt=0)


SceneObject = Annotated[
    Union[PlaneObject, SphereObject, BoxObject, MeshObject], Field(discriminator="kind")
]


class SceneConfig(StrictModel):
    """The simulated world in camera coordinates (mm); ambient is a fraction of projector white."""

    ambient: Fraction = 0.03
    objects: list[SceneObject] = Field(min_length=1)


# ------------------------------------------------------------------ scan plan
class GrayCodeConfig(StrictModel):
    kind: Literal["graycode"] = "graycode"
    shadow_threshold: float = Field(15.0, ge=0, le=255)
    shadow_threshold_rel: Fraction = 0.5
    bit_threshold: float = Field(5.0, ge=0, le=255)
    bit_threshold_rel: Fraction = 0.08
    rule: Literal["robust", "opencv"] = "robust"
    rows: bool = True


CodecConfig = Annotated[Union[GrayCodeConfig], Field(discriminator="kind")]


class TriangulationConfig(StrictModel):
    method: Literal["ray-ray", "ray-plane"] = "ray-ray"
    max_gap_mm: float = Field(1.5, gt=0, description="drop points whose rays pass farther apart")
    normals: bool = True


class TimeoutConfig(StrictModel):
    show_s: float = Field(2.0, gt=0)
    frame_s: float = Field(5.0, gt=0)
    move_s: float = Field(60.0, gt=0)


class ScanPlan(StrictModel):
    """What one scan does: codec, views (turntable angles), triangulation, storage."""

    codec: CodecConfig = GrayCodeConfig()
    angles_deg: list[float] = Field(default_factory=lambda: [0.0], min_length=1)
    triangulation: TriangulationConfig = TriangulationConfig()
    timeouts: TimeoutConfig = TimeoutConfig()
    save_frames: bool = True


# ------------------------------------------------------------------ the rig
class RigConfig(StrictModel):
    """A whole rig file. ``calibration`` is inline, a path to a calibration file, or
    ``sim-truth`` (the sim's true parameters; only for a fully simulated rig)."""

    name: str = "rig"
    camera: CameraConfig
    projector: ProjectorConfig
    turntable: TurntableConfig | None = None
    calibration: Calibration | str = "sim-truth"
    scan: ScanPlan = ScanPlan()
    scene: SceneConfig | str | None = Field(None, description="inline, or a scene file's path")

    @model_validator(mode="after")
    def _check_sim(self) -> "RigConfig":
        sims = [s.kind == "sim" for s in (self.camera, self.projector, self.turntable) if s]
        if any(sims) and self.scene is None:
            raise ValueError("a rig with sim devices needs a 'scene' section")
        if self.calibration == "sim-truth" and not all(sims):
            raise ValueError("calibration 'sim-truth' needs sim camera and projector; "
                             "give a calibration file or an inline calibration")
        if self.scan.triangulation.method == "ray-ray" and not self.scan.codec.rows:
            raise ValueError("scan.triangulation.method ray-ray needs scan.codec.rows: true "
                             "(or use ray-plane)")
        if len(self.scan.angles_deg) > 1 and self.turntable is None:
            raise ValueError("scan.angles_deg lists several views but the rig has no turntable")
        return self

    @property
    def is_sim(self) -> bool:
        return self.camera.kind == "sim" and self.projector.kind == "sim"


# ------------------------------------------------------------------ loading
def _field_path(loc: tuple, data: object) -> str:
    """The dotted path as the user wrote it: pydantic adds the ``kind`` tag of a
    discriminated union (and union branch names) to the location; leave those out."""
    parts, node = [], data
    for item in loc:
        if isinstance(node, dict) and item not in node and item in (node.get("kind"), PLUGIN_TAG):
            continue  # a union tag, not a field
        if isinstance(node, dict) and item not in node and isinstance(item, str) and item[:1].isupper():
            continue  # a union branch (a model name)
        parts.append(str(item))
        if isinstance(node, dict):
            node = node.get(item)
        elif isinstance(node, list) and isinstance(item, int) and item < len(node):
            node = node[item]
        else:
            node = None
    return ".".join(parts) or "(top level)"


def format_validation_error(path: Path, err: ValidationError, data: object = None) -> str:
    errors = err.errors(include_url=False)
    # in unions pydantic reports every branch: the deepest location is the real mistake
    e = max(errors, key=lambda item: len(item["loc"]))
    loc = _field_path(tuple(e["loc"]), data)
    msg = e["msg"]
    if e["type"] == "extra_forbidden":
        msg = "unknown field (misspelt?)"
    elif e["type"] == "value_error" and "error" in e.get("ctx", {}):
        msg = str(e["ctx"]["error"])  # our own check: its text says it all
    got = e.get("input")
    quiet = e["type"] in ("missing", "extra_forbidden") or isinstance(got, (dict, list))
    shown = "" if quiet else f" (got {got!r})"
    where = "" if loc == "(top level)" else f"{loc}: "
    return f"{path}: {where}{msg}{shown}"


def read_yaml_mapping(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}:{where}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of rig sections at the top level")
    return data


def load_calibration(path: Path) -> Calibration:
    """A calibration file (YAML written by ``Calibration.save`` or the wizard)."""
    path = Path(path)
    try:
        data = read_yaml_mapping(path)
        return Calibration.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc, data)) from None


def parse_rig(data: dict, source: Path = Path("<rig>")) -> RigConfig:
    """A validated rig from an already loaded mapping; paths resolve against ``source``."""
    try:
        rig = RigConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc, data)) from None
    base = source.parent
    if isinstance(rig.calibration, str) and rig.calibration != "sim-truth":
        cal_path = (base / rig.calibration).resolve()
        rig = rig.model_copy(update={"calibration": load_calibration(cal_path)})
    if isinstance(rig.scene, str):
        rig = rig.model_copy(update={"scene": load_scene((base / rig.scene).resolve())})
    elif rig.scene is not None:
        rig = rig.model_copy(update={"scene": _resolve_meshes(rig.scene, source)})
    return rig


def load_scene(path: Path) -> SceneConfig:
    """A sim scene file (the ``scene`` section of a rig file, on its own)."""
    data = read_yaml_mapping(path)
    try:
        scene = SceneConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc, data)) from None
    return _resolve_meshes(scene, path)


def _resolve_meshes(scene: SceneConfig, source: Path) -> SceneConfig:
    """Mesh paths made absolute against the file that names them; missing files named."""
    objs = []
    for i, obj in enumerate(scene.objects):
        if isinstance(obj, MeshObject):
            p = obj.path if obj.path.is_absolute() else (source.parent / obj.path).resolve()
            if not p.is_file():
                raise ConfigError(f"{source}: scene.objects.{i}.path: file not found ({p})")
            obj = obj.model_copy(update={"path": p})
        objs.append(obj)
    return scene.model_copy(update={"objects": objs})


def load_rig(path: str | Path) -> RigConfig:
    """Load and validate a rig file. Raises ConfigError with one line on bad input."""
    path = Path(path)
    return parse_rig(read_yaml_mapping(path), path)
