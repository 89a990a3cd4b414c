"""Rig-file sections of the devices: one schema per built-in driver kind, and the
section of a third-party driver (validated by the driver's own ``config_model``).

Each section picks its implementation with ``kind:``; the rig factory turns a kind into
a class (scanner.plugins) only when a rig is built, so validating a rig file never
imports a driver's window system, SDK or simulator."""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal, Union

from pydantic import BaseModel, ConfigDict, Discriminator, Field, PrivateAttr, Tag, ValidationError, model_validator

from .calibration.model import (FieldValueError, LensParams, PositiveSize, RigidTransform, Seed,
                                StrictModel, TurntableAxis)
from .plugins import PLUGIN_TAG, builtin_kinds, driver_class, plugin_drivers, unknown_kind_message

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
NonNegative = Annotated[float, Field(ge=0.0)]
Mix3 = tuple[Annotated[float, Field(ge=0.0, le=4.0)], Annotated[float, Field(ge=0.0, le=4.0)],
             Annotated[float, Field(ge=0.0, le=4.0)]]
IDENTITY3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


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
        return kind if isinstance(kind, str) and kind in builtin else PLUGIN_TAG

    return Discriminator(tag)


class PluginCameraConfig(PluginDeviceConfig):
    role: ClassVar[str] = "camera"


class PluginProjectorConfig(PluginDeviceConfig):
    role: ClassVar[str] = "projector"


class PluginTurntableConfig(PluginDeviceConfig):
    role: ClassVar[str] = "turntable"


# ------------------------------------------------------------------ sim optics
class SimLensParams(LensParams):
    """A sim device's true lens: the calibration model's five distortion terms plus
    OpenCV's rational and thin-prism terms, which the calibration does not fit (a lens
    model mismatch on purpose). ``calibration_params`` is what a perfect fit can reach."""

    rational: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="k4, k5, k6 of OpenCV's rational model (the radial "
        "factor's denominator); true only, the calibration fits five terms")
    thin_prism: tuple[float, float, float, float] = Field(
        (0.0, 0.0, 0.0, 0.0), description="s1, s2, s3, s4 of OpenCV's thin-prism model; true only")

    @property
    def has_extra_terms(self) -> bool:
        return any(self.rational) or any(self.thin_prism)

    def opencv_dist(self) -> list[float]:
        """OpenCV's 12-term distortion vector (k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4)."""
        five = (list(self.dist) + [0.0] * 5)[:5]
        return five + list(self.rational) + list(self.thin_prism)

    def calibration_params(self) -> LensParams:
        """The five-term lens the calibration model holds (extra terms dropped)."""
        return LensParams(size_wh=self.size_wh, fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy,
                          dist=list(self.dist))


class Defocus(StrictModel):
    """Thin-lens defocus of a sim lens: sharp at ``focus_mm`` (depth along the optical
    axis); a point at depth z blurs to a circle of diameter aperture_mm * f_px *
    |1/z - 1/focus_mm| pixels (f_px: the focal length in pixels, the mean of fx and fy),
    rendered as a Gaussian of the disc's second moment (sigma = diameter / 4), on top of
    the device's ``blur_sigma_px``. ``aperture_mm`` is the entrance pupil's diameter:
    focal length / f-number (a 16 mm lens at f/4: 4 mm)."""

    focus_mm: float = Field(gt=0, le=1e5)
    aperture_mm: float = Field(gt=0, le=200.0)


# ------------------------------------------------------------------ cameras
class SimCameraConfig(StrictModel):
    """The simulated camera: true lens, optics and sensor of the sim world."""

    kind: Literal["sim"]
    lens: SimLensParams
    world_from_camera: RigidTransform | None = Field(
        None, description="a second camera's true pose in the reference camera's frame (the "
        "world's); none for the reference camera itself")
    blur_sigma_px: NonNegative = 0.7
    defocus: Defocus | None = Field(None, description="depth-dependent blur; none: "
                                    "blur_sigma_px everywhere")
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
    seed: Seed = 0
    color: bool = Field(False, description="RGB frames (each body's 'color' tints its albedo)")
    bit_depth: Literal[8, 10, 12, 16] = Field(8, description="above 8: uint16 frames, the "
                                              "sensor's levels in the top bits")
    bayer: Literal["RGGB", "BGGR", "GRBG", "GBRG"] | None = Field(
        None, description="a colour filter mosaic (its top-left 2x2 block, rows first): the "
        "sensor samples one channel per pixel, noise on the mosaic, and the frame is "
        "demosaiced with OpenCV; none: every pixel sees all three channels")

    @model_validator(mode="after")
    def _exposure_in_range(self) -> "SimCameraConfig":
        if self.exposure_us > self.max_exposure_us:
            raise FieldValueError("exposure_us", f"above the sensor's max_exposure_us "
                                  f"({self.max_exposure_us:g}; got {self.exposure_us:g})")
        if self.bayer is not None and not self.color:
            raise FieldValueError("bayer", f"a Bayer mosaic needs color: true (got {self.bayer} "
                                  "on a grey camera)")
        return self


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
    color: bool = Field(False, description="deliver RGB frames (decoding uses their "
                        "luminance; point colours keep the colour); false: grey")


CameraConfig = Annotated[
    Union[Annotated[SimCameraConfig, Tag("sim")], Annotated[OpenCVCameraConfig, Tag("opencv")],
          Annotated[PluginCameraConfig, Tag(PLUGIN_TAG)]],
    _by_kind("camera"),
]


# ------------------------------------------------------------------ projectors
class SimProjectorConfig(StrictModel):
    """The simulated projector: true lens, pose in camera coordinates, response and blur."""

    kind: Literal["sim"]
    lens: SimLensParams
    world_from_projector: RigidTransform
    gamma: float = Field(2.2, gt=0.1, le=5.0)
    black_level: Fraction = 0.02
    blur_sigma_px: NonNegative = 0.5
    defocus: Defocus | None = Field(None, description="depth-dependent blur of the emission "
                                    "by the depth of the surface it lands on")
    latency_s: float = Field(0.0, ge=0, le=2.0, description="true display latency: a pattern "
                             "reaches the screen this long after show(), at the next refresh")
    frame_period_s: float = Field(1 / 60, gt=0, le=1.0)
    color_mixing: tuple[Mix3, Mix3, Mix3] = Field(
        IDENTITY3, description="the primaries as the camera sees them: row = camera channel "
        "(R, G, B), column = projector primary (R, G, B), each the channel's response to the "
        "primary at full level relative to white_level_dn (off the diagonal: crosstalk); "
        "a grey camera sees the mix's luminance")

    @property
    def mixing_is_identity(self) -> bool:
        return tuple(map(tuple, self.color_mixing)) == IDENTITY3


class ModernGLProjectorConfig(StrictModel):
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
    Union[Annotated[SimProjectorConfig, Tag("sim")], Annotated[ModernGLProjectorConfig, Tag("moderngl")],
          Annotated[OffscreenProjectorConfig, Tag("offscreen")],
          Annotated[PluginProjectorConfig, Tag(PLUGIN_TAG)]],
    _by_kind("projector"),
]


# ------------------------------------------------------------------ turntables
class TableAngleError(StrictModel):
    """How far a sim turntable's true angle strays from the commanded one (it reports the
    commanded angle, as a real table does): backlash (the table lags the motor by half
    of it, behind the direction of the last move) and a seeded random error per move."""

    backlash_deg: float = Field(0.0, ge=0, le=10.0)
    random_deg: float = Field(0.0, ge=0, le=10.0, description="standard deviation of a "
                              "normal error added at every move")
    seed: Seed = 0


class SimTurntableConfig(StrictModel):
    """A simulated turntable: objects with ``on_turntable`` turn about its true axis."""

    kind: Literal["sim"]
    axis: TurntableAxis
    speed_deg_s: float = Field(90.0, gt=0)
    angle_error: TableAngleError | None = Field(None, description="true angle off the "
                                                "commanded one (none: exact)")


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
