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


class NoiseTexture(StrictModel):
    """A smooth seeded albedo texture between ``low`` and ``high``."""

    kind: Literal["noise"] = "noise"
    low: Fraction = 0.4
    high: Fraction = 0.9
    scale_mm: float = Field(40.0, gt=0)
    seed: Seed = 0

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


class _SceneObject(StrictModel):
    name: str = ""
    pose: RigidTransform = RigidTransform()
    albedo: Fraction = 0.8
    color: tuple[Fraction, Fraction, Fraction] = Field(
        (1.0, 1.0, 1.0), description="red, green, blue reflectance as fractions of the albedo "
        "(seen by a colour sim camera; a grey one sees the albedo)")
    on_turntable: bool = False
    specular: Specular | None = Field(None, description="a glossy lobe on top of the "
                                      "matte albedo (none: matte)")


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
