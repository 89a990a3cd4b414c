"""``scanner register SESSION``: register a saved session's views (their camera-frame
clouds) and write the refined transforms into session.json and the merged scan.ply."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .config import ScanPlan, TriangulationConfig
from .errors import ConfigError, ScannerError, SessionError
from .pipeline import ScanPipeline
from .ply import read_ply
from .processing import _swap_in, saved_plan
from .registration.stage import Register
from .session import SavedSession, view_dir
from .stage_config import RegistrationConfig
from .types import PointCloud
from .yamlio import format_validation_error


@dataclass
class RegisterResult:
    report: dict
    cloud: PointCloud
    views: list[dict]


def registration_config(plan: ScanPlan, overrides: dict | None) -> RegistrationConfig:
    """The plan's ``registration`` section with ``overrides`` (the command line's) over
    it, where a None sets a setting to none; ConfigError naming the setting when the
    result does not validate."""
    wanted = {**plan.registration.model_dump(), **(overrides or {})}
    try:
        return RegistrationConfig.model_validate(wanted)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(Path("registration setting"), exc, wanted)) from None


def register_session(root: str | Path, overrides: dict | None = None) -> RegisterResult:
    """Register the views of the session at ``root`` with its plan's ``registration``
    section, changed by ``overrides`` (e.g. ``{"method": "posegraph"}``); writes the new
    transforms (each view record's ``scan_from_view``), the report (``register``, as a
    capture's stage writes it) and
    the merged scan.ply, all or nothing."""
    session = SavedSession.open(root)
    m = session.manifest
    where = Path(root) / "session.json"
    if len(m["views"]) < 2:
        raise SessionError(f"{root}: registration needs at least two finished views "
                           f"(the session holds {len(m['views'])})")
    calibration = session.calibration()
    cfg = registration_config(saved_plan(m, where), overrides)
    pipeline = ScanPipeline.for_scan(calibration, TriangulationConfig(), [Register(cfg, calibration)])
    views = []
    for rec in m["views"]:
        path = view_dir(session.root, rec["index"]) / "cloud.ply"
        try:
            cloud = read_ply(path)
        except (OSError, ValueError, ScannerError) as exc:
            raise SessionError(f"{path}: cannot read the view's cloud ({exc})") from None
        views.append(pipeline.restore(rec["index"], float(np.radians(rec["angle_deg"])), cloud,
                                      float(rec.get("coverage", 0.0)), {}, int(rec.get("set", 0))))
    t0 = time.perf_counter()
    cloud = pipeline.merge(views)
    report = {**pipeline.reports["register"], "at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
              "by": "scanner register", "seconds": round(time.perf_counter() - t0, 3)}
    merged = {v.index: v for v in pipeline.merged_views}
    records = []
    for rec in m["views"]:
        pose = merged[rec["index"]].scan_from_view
        records.append({**rec, "scan_from_view": [[float(x) for x in row] for row in pose]})
    _swap_in(session.root, [(session.root / "scan.ply", cloud)],
             {**m, "views": records, "register": report})
    return RegisterResult(report, cloud, records)
