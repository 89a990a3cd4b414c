"""Offline processing: recompute every view's cloud from a session's saved frames with
the same decoder and triangulation as a live scan (optionally other settings)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .calibration.model import Calibration
from .codecs.base import make_codec
from .config import TriangulationConfig
from .errors import ConfigError, SessionError
from .pipeline import ScanPipeline
from .ply import write_ply
from .yamlio import format_validation_error
from .session import SavedSession, view_dir, write_json_atomic
from .types import PointCloud


@dataclass
class ProcessResult:
    views: list[dict]
    cloud: PointCloud


def process_session(
    root: str | Path,
    codec_overrides: dict | None = None,
    triangulation_overrides: dict | None = None,
) -> ProcessResult:
    """Re-decode and re-triangulate a saved session in place.

    Every frame of every view is read and checked before anything is written, so a
    missing or damaged frame leaves the session exactly as it was."""
    session = SavedSession.open(root)
    m = session.manifest
    if not m.get("save_frames", True):
        raise SessionError(f"{root}: this session was captured with --no-frames; nothing to process")
    where = Path(root) / "session.json"
    try:
        make_codec(m["codec"])  # what the session stored must be valid on its own
        tri = TriangulationConfig.model_validate(
            {**m["rig"]["scan"]["triangulation"], **(triangulation_overrides or {})})
        calibration = Calibration.model_validate(m["calibration"])
    except (ValueError, TypeError) as exc:
        raise SessionError(f"{where}: {exc}") from None
    overrides = dict(codec_overrides or {})
    try:  # a mistake in the settings asked for is the user's, not the session's
        codec = make_codec({**m["codec"], **overrides})
        codec.config.check_triangulation(tri.method)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(Path("decode setting"), exc, overrides)) from None
    except ValueError as exc:
        raise ConfigError(f"decode setting: {exc}") from None
    w, h = m["camera_size_wh"]
    proj = tuple(m["projector_size_wh"])
    if list(codec.pattern_names(proj)) != m["pattern_names"]:
        raise SessionError(f"{root}: the decode settings change the pattern sequence; "
                           "only decoding options can differ from the capture")
    stacks = {v: session.load_frames(v, (h, w)) for v in session.view_indices}
    pipeline = ScanPipeline.for_scan(calibration, tri)
    views = []
    for rec in m["views"]:
        view = rec["index"]
        t0 = time.perf_counter()
        corr = codec.decode(stacks[view], proj)
        timings = {**rec.get("timings", {}), "decode_s": time.perf_counter() - t0}
        views.append(pipeline.view(view, float(np.radians(rec["angle_deg"])), corr, timings))
    for result in views:
        write_ply(view_dir(session.root, result.index) / "cloud.ply", result.cloud)
    cloud = pipeline.merge(views)
    write_ply(session.root / "scan.ply", cloud)
    records = [{**rec, **result.record()} for rec, result in zip(m["views"], views)]
    m = {**m, "views": records, "codec": codec.params(), "processed": {
        "at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "triangulation": tri.model_dump()}}
    write_json_atomic(session.root / "session.json", m)
    return ProcessResult(records, cloud)
