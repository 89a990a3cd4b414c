"""The scan plan's ``brdf:`` section: how a session's appearance is fitted (Lambert plus a
Blinn-Phong lobe per material region, from every view's white and black frames on the
mesh) and checked against a held-out view (scanner.appearance; run by ``scanner brdf``
and by the scan plan's ``stages: [mesh, brdf]``)."""

from __future__ import annotations

from pydantic import Field

from .calibration.model import StrictModel


class RadiometricReference(StrictModel):
    """How bright the projector makes white paper: the grey level (white minus black
    frame, 8-bit scale) of an ideal matte surface of albedo 1 facing the projector at
    ``distance_mm`` from its centre, at the calibrated exposure. Albedo and specular
    strength are in units of this (a target of known albedo measures it)."""

    white_minus_black_dn: float = Field(gt=0, le=1e6)
    distance_mm: float = Field(gt=0, le=1e6)


class BrdfConfig(StrictModel):
    """Parameters of the ``brdf`` stage."""

    reference: RadiometricReference | None = Field(
        None, description="the radiometric scale (none: a sim rig's own, from its camera's "
        "white_level_dn and reference_distance_mm and its projector's black_level)")
    holdout_view: int | None = Field(None, ge=0, le=9999, description="the view left out "
                                     "of the fit and rendered for the photometric check "
                                     "(none: the last view)")
    normal_smoothing_mm: float = Field(3.0, ge=0, le=100, description="the mesh's vertex "
                                       "normals are averaged over about this radius (a "
                                       "reconstruction's ripples tilt them by degrees; 0: off)")
    max_regions: int = Field(4, ge=1, le=16, description="material regions at most")
    region_contrast: float = Field(0.15, gt=0, le=10, description="a cluster is split in two "
                                   "when their albedos differ by more than this fraction")
    crease_deg: float = Field(40.0, ge=0, le=180, description="the surface is cut into "
                              "patches where its normal turns by this much or more across "
                              "crease_radius_mm (0: regions by albedo alone)")
    crease_radius_mm: float = Field(1.5, gt=0, le=100, description="the scale of a crease: "
                                    "normals are compared over about this radius")
    merge_tolerance: float = Field(0.1, ge=0, le=100, description="patches are merged into "
                                   "one material while that raises neither's squared error "
                                   "by more than this fraction")
    edge_px: int = Field(2, ge=0, le=50, description="pixels this near a silhouette, shadow or "
                         "undecoded pixel are left out (camera blur mixes surfaces there)")
    depth_tolerance_mm: float = Field(1.5, gt=0, le=100, description="a pixel is used where "
                                      "its decoded point lies within this of the mesh")
    saturation_dn: float = Field(250.0, gt=0, le=255, description="white frames at or above "
                                 "this grey level (8-bit scale) are clipped: left out of the fit")
    min_shininess: float = Field(1.0, gt=0, le=1e5)
    max_shininess: float = Field(5000.0, gt=0, le=1e5)
    error_range_dn: float = Field(10.0, gt=0, le=255, description="photometric-error.png: "
                                  "full red (captured brighter) or blue (darker) at this error")
