"""The scan plan's ``mesh:`` section: how a session's views are merged into one cloud,
meshed and exported (scanner.meshing, scanner.export; run by ``scanner mesh`` and by
the scan plan's ``stages: [mesh]``)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from .calibration.model import StrictModel

MESH_FORMATS = ("ply", "obj", "stl", "glb")
MeshFormat = Literal["ply", "obj", "stl", "glb"]
MeshMethod = Literal["poisson", "ball-pivoting"]


class CropBox(StrictModel):
    """Keep only points inside this axis-aligned box of the scan frame (mm): on a
    turntable rig the frame's z runs along the axis, so ``min_mm``'s z above the table
    top cuts the table away from the object."""

    min_mm: tuple[float, float, float]
    max_mm: tuple[float, float, float]

    @model_validator(mode="after")
    def _ordered(self) -> "CropBox":
        if any(hi <= lo for lo, hi in zip(self.min_mm, self.max_mm)):
            raise ValueError(f"expected max_mm above min_mm on every axis (got {list(self.min_mm)} "
                             f"and {list(self.max_mm)})")
        return self


class MeshConfig(StrictModel):
    """Merge (voxel averaging weighted by confidence, outlier removal), surface
    reconstruction and the files written."""

    voxel_mm: float = Field(0.5, gt=0, le=50, description="merge grid: the points of a voxel "
                            "become one, their confidence-weighted mean")
    outlier_neighbours: int = Field(0, ge=0, le=200, description="statistical outlier removal: "
                                    "neighbours per point (0: off, the default: it also removes "
                                    "the sparse points of surfaces seen at grazing angles)")
    outlier_std_ratio: float = Field(2.0, gt=0, description="drop points whose mean neighbour "
                                     "distance is this many standard deviations above the mean")
    crop: CropBox | None = None
    method: MeshMethod = "poisson"
    depth: int = Field(8, ge=5, le=12, description="screened Poisson octree depth")
    trim: float = Field(0.0, ge=0, lt=1, description="Poisson: drop the vertices of this "
                        "lowest quantile of density (how many points support them)")
    support_voxels: float = Field(2.0, ge=0, description="Poisson: drop vertices farther than "
                                  "this many voxels from every merged point: surface nothing saw "
                                  "(0: off)")
    radii_mm: list[Annotated[float, Field(gt=0)]] | None = Field(
        None, min_length=1, max_length=8, description="ball pivoting's ball radii (default: "
        "2, 4 and 8 voxels)")
    formats: list[MeshFormat] = Field(default_factory=lambda: list(MESH_FORMATS), min_length=1)
    preview: bool = Field(True, description="a 2x2 grid of rendered views, preview.png")

    @model_validator(mode="after")
    def _unique_formats(self) -> "MeshConfig":
        if len(set(self.formats)) != len(self.formats):
            raise ValueError(f"formats: each format once (got {self.formats})")
        return self

    def ball_radii(self) -> list[float]:
        """Ball pivoting's radii: as given, or 2, 4 and 8 voxels."""
        return list(self.radii_mm) if self.radii_mm else [2 * self.voxel_mm, 4 * self.voxel_mm,
                                                           8 * self.voxel_mm]
