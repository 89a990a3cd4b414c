"""The scan plan's ``albedo:`` section: how each view's albedo is measured from its
pattern frames (scanner.appearance.albedo) when the plan's ``colour`` is ``albedo``."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .calibration.model import StrictModel

ColourSource = Literal["white", "albedo"]
Level = Annotated[float, Field(gt=0, le=1e6)]


class AlbedoConfig(StrictModel):
    """Albedo from every pattern/inverse pair: per pixel and channel I = u + r p over the
    frames whose pattern is uniform around the pixel's projector point, then r divided
    by the projector's irradiance there (distance, incidence) and a reference level."""

    reference_dn: Level | tuple[Level, Level, Level] | None = Field(
        None, description="white minus black (grey levels, 8-bit scale) of an albedo-1 "
        "matte surface facing the projector at reference_distance_mm, per channel or one for "
        "all; none: a sim camera's white_level_dn x (1 - the sim projector's black_level) "
        "(through its colour mixing), 255 for any other camera (albedo then relative)")
    reference_distance_mm: float | None = Field(
        None, gt=0, le=1e5, description="distance from the projector centre of the reference; "
        "none: a sim camera's reference_distance_mm, 650 for any other")
    gamma: float | None = Field(
        None, gt=0.1, le=5.0, description="the projector's response exponent as the camera "
        "sees it; none: 1 where the projector pre-compensates the calibration's measured gamma, "
        "else that gamma, else the codec's gamma parameter, else 1")
    margin_px: int = Field(3, ge=0, le=32, description="a frame counts for a pixel when its "
                           "pattern is uniform this many projector pixels around the pixel's "
                           "projector point (blur and the pixel's footprint stay inside)")
    normal_radius_mm: float = Field(6.0, gt=0, le=100, description="normals for the incidence: "
                                    "a quadric fitted to the points this far around each")
    min_cos: float = Field(0.15, gt=0, lt=1, description="no albedo where the projector's light "
                           "meets the surface more obliquely (its cosine below this)")
    saturation: float = Field(0.98, gt=0.5, le=1.0, description="samples at or above this "
                              "fraction of full scale are left out (clipped)")
