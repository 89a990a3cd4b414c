"""The simulated world of a sim rig (the rig file's ``scene`` section, or a scene
file): bodies with exact geometry, albedo and printed textures, in camera coordinates."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import Field, model_validator

from .calibration.boards import CharucoBoardConfig
from .calibration.model import FieldValueError, RigidTransform, Seed, StrictModel
from .errors import ConfigError
from .yamlio import load_model

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
RGB = tuple[Fraction, Fraction, Fraction]
WHITE: RGB = (1.0, 1.0, 1.0)
TextureColors = tuple[RGB, RGB]
_COLORS_DOC = ("RGB reflectance shares of the texture's two phases ({}), blended as the "
               "albedo is; a colour sim camera sees albedo x colour (none: the body's color)")


class NoiseTexture(StrictModel):
    """A smooth seeded albedo texture between ``low`` and ``high``."""

    kind: Literal["noise"] = "noise"
    low: Fraction = 0.4
    high: Fraction = 0.9
    scale_mm: float = Field(40.0, gt=0)
    seed: Seed = 0
    colors: TextureColors | None = Field(None, description=_COLORS_DOC.format("low, high"))

    @model_validator(mode="after")
    def _ordered(self) -> "NoiseTexture":
        if self.high < self.low:
            raise FieldValueError("high", f"must be at least low ({self.low:g}; got {self.high:g})")
        return self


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
    colors: TextureColors | None = Field(None, description=_COLORS_DOC.format("dark, light"))


class CharucoTexture(StrictModel):
    """A printed ChArUco board centred on a plane (the board file's own description),
    tabulated at ``texel_mm``; the rest of the plane light."""

    kind: Literal["charuco"]
    board: CharucoBoardConfig
    dark: Fraction = 0.08
    light: Fraction = 0.85
    texel_mm: float = Field(0.1, gt=0, le=1.0)


Texture = Annotated[Union[NoiseTexture, CheckerTexture, CharucoTexture], Field(discriminator="kind")]


class Specular(StrictModel):
    """A Blinn-Phong lobe: the projector is the light, the camera the viewer. Reflected
    light per unit projector irradiance is albedo * cos(incidence) + strength *
    cos(normal, half vector)^shininess, so strength 1 at the lobe's peak is as bright as
    white paper facing the projector (a glossy highlight is many times that)."""

    strength: float = Field(gt=0, le=1000.0)
    shininess: float = Field(gt=0, le=10000.0)


MAX_SPEED = 1e5  # mm/s and deg/s: far beyond any scan, a bound on typos
Speed = Annotated[float, Field(ge=-MAX_SPEED, le=MAX_SPEED)]
Speed3 = tuple[Speed, Speed, Speed]


class Motion(StrictModel):
    """A body moving on the sim clock: at time t (s) its pose is the configured one
    turned by angular_velocity_deg_s * t (a rotation vector in camera coordinates,
    about the body's own origin: a sphere's or box's centre) and shifted by
    velocity_mm_s * t. The sim camera renders a frame with the poses at its exposure's
    start (no motion blur)."""

    velocity_mm_s: Speed3 = (0.0, 0.0, 0.0)
    angular_velocity_deg_s: Speed3 = (0.0, 0.0, 0.0)

    @property
    def moves(self) -> bool:
        return any(self.velocity_mm_s) or any(self.angular_velocity_deg_s)


class _SceneObject(StrictModel):
    name: str = ""
    pose: RigidTransform = RigidTransform()
    albedo: Fraction = 0.8
    color: RGB = Field(
        WHITE, description="red, green, blue reflectance as fractions of the albedo "
        "(seen by a colour sim camera; a grey one sees the albedo)")
    on_turntable: bool = False
    specular: Specular | None = Field(None, description="a glossy lobe on top of the "
                                      "matte albedo (none: matte)")
    motion: Motion | None = Field(None, description="linear and angular velocity on the sim "
                                  "clock (none: still)")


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
    shading: Literal["flat", "smooth"] = Field(
        "flat", description="flat: each triangle lit with its own normal (a faceted body); "
        "smooth: with the vertex normals interpolated over it (Phong shading: the smooth "
        "surface the triangles approximate, whose facets no scan could resolve)")


SceneObject = Annotated[
    Union[PlaneObject, SphereObject, BoxObject, MeshObject], Field(discriminator="kind")
]


class SceneConfig(StrictModel):
    """The simulated world in camera coordinates (mm); ambient is a fraction of projector white."""

    ambient: Fraction = 0.03
    ambient_color: RGB = Field(WHITE, description="the ambient light's colour: the share of "
                               "``ambient`` in each camera channel (red, green, blue); a grey "
                               "camera sees its luminance (Rec. 601 weights)")
    objects: list[SceneObject] = Field(min_length=1)
    set_poses: dict[str, dict[str, RigidTransform]] = Field(
        default_factory=dict, description="the sim's hand between scan sets: for a set's "
        "name, bodies (by name) placed at a new pose (camera coordinates at table angle 0) "
        "before its first view; a set not named here has the configured poses")

    @model_validator(mode="after")
    def _set_bodies_exist(self) -> "SceneConfig":
        names = {o.name for o in self.objects}
        for set_name, poses in self.set_poses.items():
            for body in poses:
                if body not in names:
                    raise FieldValueError(f"set_poses.{set_name}.{body}", "no scene object of "
                                          f"that name ({', '.join(sorted(n for n in names if n))})")
        return self


def load_scene(path: Path) -> SceneConfig:
    """A sim scene file (the ``scene`` section of a rig file, on its own)."""
    return resolve_meshes(load_model(SceneConfig, path), path)


def resolve_meshes(scene: SceneConfig, source: Path) -> SceneConfig:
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
