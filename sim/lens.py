"""The sim devices' true lenses: OpenCV's full distortion model (rational k4..k6 and thin
prism s1..s4 beside the calibration model's five terms), so a sim rig can hold a lens the
calibration cannot fit exactly.

A lens without extra terms stays a plain ``scanner.optics.Lens`` (the five-term model,
exactly what triangulation uses), so default rigs render as before, bit for bit.
"""

from __future__ import annotations

import numpy as np

from scanner.calibration.model import LensParams
from scanner.device_config import SimLensParams
from scanner.optics import Lens


class FullModelLens(Lens):
    """A Lens whose ``dist`` holds OpenCV's 12 terms (k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4).
    ``rays`` is the base class's (cv2.undistortPoints for 12 terms); ``project`` is
    cv2.projectPoints' formula, vectorised."""

    def project(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64)
        x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = self.dist
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + r2 * s2)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + r2 * s4)
        K = self.K
        return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)


def sim_lens(params: LensParams) -> Lens:
    """The true lens of a sim device's ``lens`` section: the full model when it has
    rational or thin-prism terms, otherwise the five-term Lens."""
    base = params.lens()
    if isinstance(params, SimLensParams) and params.has_extra_terms:
        return FullModelLens(base.size_wh, base.K, np.array(params.opencv_dist(), np.float64))
    return base


def lens_vector(lens: Lens) -> np.ndarray:
    """What the compiled caster reads: fx fy cx cy and the five terms (9 values), or all
    twelve terms (16 values) for a full-model lens."""
    K = lens.K
    head = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    dist = np.asarray(lens.dist, np.float64)
    terms = dist if len(dist) > 5 and np.any(dist[5:]) else dist[:5]
    return np.array([*head, *terms], np.float64)
