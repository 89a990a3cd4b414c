"""The ``register`` scan stage: refines every view's transform into the scan frame
(``ViewResult.scan_from_view``) before the merge; its report goes into session.json."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..calibration.model import Calibration
from ..pipeline import ViewResult
from ..stage_config import RegistrationConfig
from ..types import PointCloud
from .axis_model import Axis
from .clouds import reg_view, transform_points
from .register import register_views


def subset(cloud: PointCloud, keep: np.ndarray) -> PointCloud:
    """The points of ``cloud`` that ``keep`` selects, with their attributes."""
    def pick(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[keep]

    return PointCloud(cloud.points[keep], pick(cloud.colors), pick(cloud.normals), pick(cloud.pixels),
                      pick(cloud.gaps), pick(cloud.confidence))


def object_mask(view: ViewResult, calibration: Calibration, clearance_mm: float | None) -> np.ndarray | None:
    """Which points are the object's rather than the table's: higher than ``clearance_mm``
    above the calibrated axis point along the axis, upward (the camera's image up: -y),
    by the view's turntable transform. None: no table to leave out."""
    if clearance_mm is None or calibration.turntable is None or not len(view.cloud):
        return None
    up = 1.0 if calibration.turntable.direction[1] <= 0 else -1.0  # the turntable frame's z is the axis
    z = transform_points(view.scan_from_view, view.cloud.points.astype(np.float64))[:, 2]
    return up * z > clearance_mm


class Register:
    """Registers the views of a scan (scanner.registration.register_views): from the
    turntable prior where the calibration has an axis (``prior: auto``), sets aligned to
    each other by features; free-hand otherwise. A scan of one view passes unchanged."""

    name = "register"

    def __init__(self, config: RegistrationConfig, calibration: Calibration) -> None:
        self.config = config
        self.calibration = calibration
        self.report: dict | None = None

    def __call__(self, views: list[ViewResult]) -> list[ViewResult]:
        if len(views) < 2:
            self.report = {"skipped": f"{len(views)} view(s): nothing to register"}
            return views
        cfg = self.config
        use_prior = cfg.prior == "auto" and self.calibration.turntable is not None
        masks = {v.index: object_mask(v, self.calibration, cfg.table_clearance_mm) for v in views}
        reg_views = [reg_view(v.index, v.set_index, v.cloud.points, v.scan_from_view, masks[v.index])
                     for v in views]
        tt = self.calibration.turntable
        axis = None if tt is None else Axis(np.asarray(tt.point_mm, np.float64), np.asarray(tt.direction, np.float64))
        result = register_views(reg_views, cfg, use_prior, axis)
        several_sets = len({v.set_index for v in views}) > 1
        out = []
        for v in views:
            cloud = v.cloud
            if several_sets and masks[v.index] is not None:  # the table moved with the object's sets
                cloud = subset(cloud, masks[v.index])
            out.append(replace(v, cloud=cloud, scan_from_view=result.poses[v.index]))
        self.report = {**result.report, "config": cfg.model_dump(mode="json"),
                       "table_left_out": several_sets and cfg.table_clearance_mm is not None}
        return out
