"""Measure a known artefact in a scanned cloud: sphere radii and spacing, plane flatness.

The plane is found by RANSAC, the spheres as the largest connected clusters of what is
left (on a voxel grid); each is then fitted by least squares, as VDI/VDE 2634 part 2
measures its sphere-spacing and flatness errors."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field
from scipy import ndimage

from .calibration.model import StrictModel
from .errors import CalibrationError
from .fitting import fit_plane, fit_sphere
from .yamlio import load_model


class ArtefactConfig(StrictModel):
    kind: Literal["spheres-and-plane"] = "spheres-and-plane"
    sphere_radius_mm: float = Field(gt=0)
    sphere_spacing_mm: float | None = Field(None, gt=0)
    spheres: int = Field(2, ge=0, le=8)
    plane: bool = True


def load_artefact(path: str | Path) -> ArtefactConfig:
    """An artefact file (configs/artefacts/*.yaml); errors name the file and field."""
    return load_model(ArtefactConfig, path, "artefact fields")


@dataclass(frozen=True)
class ValidationReport:
    radii_mm: list[float]
    radius_errors_mm: list[float]
    spacing_mm: float | None
    spacing_error_mm: float | None
    plane_rms_mm: float | None
    plane_points: int

    def errors(self) -> dict[str, float]:
        out = {f"sphere{i}_radius_error_mm": e for i, e in enumerate(self.radius_errors_mm)}
        if self.spacing_error_mm is not None:
            out["spacing_error_mm"] = self.spacing_error_mm
        if self.plane_rms_mm is not None:
            out["plane_rms_mm"] = self.plane_rms_mm
        return out

    def summary(self) -> str:
        parts = [f"sphere radius {r:.3f} mm ({e:+.3f})" for r, e in zip(self.radii_mm, self.radius_errors_mm)]
        if self.spacing_mm is not None:
            parts.append(f"spacing {self.spacing_mm:.3f} mm ({self.spacing_error_mm:+.3f})")
        if self.plane_rms_mm is not None:
            parts.append(f"plane flatness RMS {self.plane_rms_mm:.3f} mm")
        return ", ".join(parts)


def _ransac_plane(points: np.ndarray, threshold: float, rng: np.random.Generator,
                  hypotheses: int = 400) -> np.ndarray:
    """Inlier mask of the plane with most support (evaluated on a subsample)."""
    sub = points[rng.choice(len(points), min(len(points), 20000), replace=False)]
    tri = sub[rng.integers(0, len(sub), (hypotheses, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-6
    n, tri = n[ok] / norm[ok, None], tri[ok]
    d = np.einsum("ij,ij->i", n, tri[:, 0])
    support = (np.abs(sub @ n.T - d) < threshold).sum(axis=0)
    best = int(np.argmax(support))
    return np.abs(points @ n[best] - d[best]) < threshold


def _clusters(points: np.ndarray, voxel_mm: float) -> np.ndarray:
    """Connected-component label of each point on a voxel grid (26-neighbourhood)."""
    idx = np.floor((points - points.min(axis=0)) / voxel_mm).astype(np.int64)
    shape = idx.max(axis=0) + 1
    grid = np.zeros(shape, bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    labels, _ = ndimage.label(grid, structure=np.ones((3, 3, 3), bool))
    return labels[idx[:, 0], idx[:, 1], idx[:, 2]]


def validate_cloud(points: np.ndarray, artefact: ArtefactConfig, seed: int = 0) -> ValidationReport:
    """Fit the artefact's plane and spheres in ``points`` (mm) and compare with its sizes."""
    pts = np.asarray(points, np.float64)
    rng = np.random.default_rng(seed)
    plane_rms, plane_n = None, 0
    rest = pts
    if artefact.plane:
        inliers = _ransac_plane(pts, 1.5, rng)
        fit = fit_plane(pts[inliers], trim_sigma=4.0)
        plane_rms, plane_n = fit.rms, int(inliers.sum())
        rest = pts[np.abs(pts @ fit.normal - fit.offset) > 4.0]
    radii, centres = [], []
    if artefact.spheres:
        labels = _clusters(rest, 4.0)
        ids, counts = np.unique(labels[labels > 0], return_counts=True)
        order = ids[np.argsort(counts)[::-1]]
        for lab in order[: artefact.spheres]:
            member = rest[labels == lab]
            if len(member) < 200:
                break
            s = fit_sphere(member, trim_sigma=4.0)
            radii.append(s.radius)
            centres.append(s.center)
        if len(radii) < artefact.spheres:
            raise CalibrationError(f"found {len(radii)} of the artefact's {artefact.spheres} spheres in "
                                   "the scan: place them fully in view of camera and projector")
    order = np.argsort([c[0] for c in centres])
    radii = [float(radii[i]) for i in order]
    centres = [centres[i] for i in order]
    spacing = spacing_err = None
    if len(centres) >= 2 and artefact.sphere_spacing_mm is not None:
        spacing = float(np.linalg.norm(centres[0] - centres[1]))
        spacing_err = spacing - artefact.sphere_spacing_mm
    return ValidationReport(radii, [r - artefact.sphere_radius_mm for r in radii], spacing, spacing_err,
                            plane_rms, plane_n)
