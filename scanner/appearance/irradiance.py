"""The projector's irradiance at a surface point, relative to a reference: a point light
at the calibrated projector centre, falling off with the inverse square of the distance
and the cosine of the incidence on the surface.

``relative_irradiance`` is 1 on a surface facing the projector at ``reference_mm``
from its centre; dividing a pixel's reflectance factor by it (and by the reference's
grey level) gives albedo. What the model leaves out: the projector lens's vignetting
and any fall-off across its image (a real projector is dimmer in its corners), and
light inter-reflected between surfaces."""

from __future__ import annotations

import numpy as np

from ..calibration.model import Calibration
from ..geometry import invert_transform


def projector_centre(calibration: Calibration) -> np.ndarray:
    """The projector's centre of projection in the camera frame (mm)."""
    calibration.require_projector("albedo")
    return invert_transform(calibration.proj_from_cam.matrix())[:3, 3]


def incidence(points: np.ndarray, normals: np.ndarray, centre: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Distance (N,) from each point (N, 3) to the projector centre and the cosine (N,) of
    the angle between its unit normal and the direction to the centre (negative: the
    surface faces away)."""
    to_proj = np.asarray(centre, np.float64)[None, :] - np.asarray(points, np.float64)
    dist = np.linalg.norm(to_proj, axis=1)
    cos = np.einsum("ij,ij->i", np.asarray(normals, np.float64), to_proj) / np.maximum(dist, 1e-9)
    return dist, cos


def relative_irradiance(points: np.ndarray, normals: np.ndarray, centre: np.ndarray,
                        reference_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The projector's irradiance at each point relative to that on a surface facing it at
    ``reference_mm`` (cos * (reference / distance)^2), and the cosine itself."""
    dist, cos = incidence(points, normals, centre)
    q = float(reference_mm) / np.maximum(dist, 1e-9)
    return cos * q * q, cos
