"""What the views so far have seen of the object, without ground truth: screened Poisson
closes the merged cloud into one surface (guessing where nothing was measured); its
triangles far from every merged point are holes, and those near points but seen by no
view within the incidence limit are seen only at grazing angles. The rest is seen well,
and its share of the closed surface's area is the estimated coverage."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calibration.model import Calibration
from ..planning_config import PlanningConfig
from ..types import PointCloud
from .visibility import Occluder, ViewGeometry, seen_well, view_geometry


@dataclass
class SurfaceEstimate:
    """The closed surface (scan frame) with per-triangle area, centroid, outward normal,
    whether it was measured (a merged point within support_mm) and seen well."""

    vertices: np.ndarray
    triangles: np.ndarray
    centroids: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    measured: np.ndarray
    well: np.ndarray
    occluder: Occluder
    closed: object  # the Open3D mesh, untrimmed (for the mesh the mesh stage would make)
    densities: np.ndarray

    @property
    def total_area(self) -> float:
        return float(self.areas.sum())

    def fraction(self, mask: np.ndarray) -> float:
        """The share of the closed surface's area that ``mask`` selects."""
        return float(self.areas[mask].sum() / max(self.total_area, 1e-12))

    @property
    def coverage(self) -> float:
        """Estimated coverage: the area seen well over the closed surface's."""
        return self.fraction(self.well)

    def record(self) -> dict:
        return {"closed_area_mm2": round(self.total_area, 1), "triangles": int(len(self.triangles)),
                "measured": round(self.fraction(self.measured), 5),
                "grazing_only": round(self.fraction(self.measured & ~self.well), 5),
                "holes": round(self.fraction(~self.measured), 5), "coverage": round(self.coverage, 5)}


@dataclass(frozen=True)
class TakenView:
    """A view taken: its camera's pose in the scan frame and its set's table frame."""

    scan_from_camera: np.ndarray
    scan_from_table: np.ndarray




def estimate_surface(merged: PointCloud, views: list[TakenView], calibration: Calibration,
                     cfg: PlanningConfig) -> SurfaceEstimate:
    """The estimate of what ``views`` (their merged cloud: scan frame, outward normals)
    have seen: measured by support distance, seen well by the visibility model."""
    from scipy.spatial import cKDTree

    from ..meshing.surface import poisson_closed

    closed, densities = poisson_closed(merged, cfg.depth)
    vertices = np.asarray(closed.vertices, np.float64)
    triangles = np.asarray(closed.triangles, np.int64)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    length = np.linalg.norm(cross, axis=1)
    areas = 0.5 * length
    normals = cross / np.maximum(length, 1e-12)[:, None]
    centroids = (a + b + c) / 3.0
    gap, _ = cKDTree(merged.points.astype(np.float64)).query(centroids, distance_upper_bound=cfg.support_mm)
    measured = np.isfinite(gap)
    occluder = Occluder(vertices, triangles)
    well = np.zeros(len(triangles), bool)
    for v in views:
        idx = np.flatnonzero(measured & ~well)
        if not len(idx):
            break
        geo = view_geometry(calibration, v.scan_from_camera, v.scan_from_table)
        well[idx] = seen_well(centroids[idx], normals[idx], geo, cfg.max_incidence_deg, occluder,
                              cfg.table_radius_mm)
    return SurfaceEstimate(vertices, triangles, centroids, normals, areas, measured, well, occluder,
                           closed, densities)


def geometry_of(calibration: Calibration, view: TakenView) -> ViewGeometry:
    return view_geometry(calibration, view.scan_from_camera, view.scan_from_table)
