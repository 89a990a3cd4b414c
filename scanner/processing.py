"""Offline processing: recompute every view's cloud from a session's saved frames with
the same decoder and triangulation as a live scan (optionally other settings)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .calibration.model import Calibration
from .codecs.base import make_codec
from .config import ScanPlan, TriangulationConfig
from .errors import ConfigError, ScannerError, SessionError, storage_error
from .pipeline import ScanPipeline
from .appearance.albedo_png import ALBEDO_PNG, write_albedo_png
from .scan_stages import albedo_step, build_scan_stages
from .ply import write_ply
from .yamlio import format_validation_error
from .files import discard, write_json_atomic
from .session import SavedSession, view_dir
from .types import PointCloud


@dataclass
class ProcessResult:
    views: list[dict]
    cloud: PointCloud


def process_session(
    root: str | Path,
    codec_overrides: dict | None = None,
    triangulation_overrides: dict | None = None,
    allow_empty: bool = False,
) -> ProcessResult:
    """Re-decode and re-triangulate a saved session in place.

    Every frame of every view is checked (a frames.npy by its header and size, PNG frames
    by reading them) before anything is written, and the
    new clouds are written beside the old ones and swapped in only when every view has
    succeeded, so a failure leaves the session exactly as it was. A result without a
    single point is refused (it would replace good clouds by empty ones) unless
    ``allow_empty``. A session that stopped early is marked complete when its recorded
    views are every view its plan asked for."""
    session = SavedSession.open(root)
    m = session.manifest
    if not m.get("save_frames", True):
        raise SessionError(f"{root}: this session was captured with --no-frames; nothing to process")
    if not m["views"]:
        raise SessionError(f"{root}: the session holds no finished view; nothing to process")
    where = Path(root) / "session.json"
    try:
        make_codec(m["codec"])  # what the session stored must be valid on its own
        calibration = Calibration.model_validate(m["calibration"])
    except ValidationError as exc:
        raise SessionError(format_validation_error(where, exc, m)) from None
    except (ValueError, TypeError, ScannerError) as exc:
        raise SessionError(f"{where}: {exc}") from None
    tri_saved = _section(m, where, "rig", "scan", "triangulation")
    tri_wanted = {**tri_saved, **(triangulation_overrides or {})}
    try:
        tri = TriangulationConfig.model_validate(tri_wanted)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(Path("triangulation setting"), exc, tri_wanted)) from None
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
    if session.layout == "npy":  # every view's file checked first, then read one at a time
        for v in session.view_indices:
            session.check_frames(v, (h, w))
        stacks = {}
    else:  # PNG frames are checked by reading them
        stacks = {v: session.load_frames(v, (h, w)) for v in session.view_indices}
    plan = saved_plan(m, where)
    pipeline = ScanPipeline.for_scan(calibration, tri, build_scan_stages(plan, calibration),
                                     albedo_step(plan, _section(m, where, "rig"), calibration))
    views = []
    for rec in m["views"]:
        view = rec["index"]
        stack = stacks.pop(view) if stacks else session.load_frames(view, (h, w))
        views.append(pipeline.decode_view(view, float(np.radians(rec["angle_deg"])), codec,
                                          stack, proj, rec.get("timings", {}), int(rec.get("set", 0))))
    cloud = pipeline.merge(views)
    merged = {v.index: v for v in pipeline.merged_views}
    if len(cloud) == 0 and not allow_empty:
        raise SessionError(f"{root}: these settings leave no point in any view; nothing was "
                           "overwritten (loosen the thresholds, or --allow-empty to write it anyway)")
    records = [{**rec, **merged[result.index].record()} for rec, result in zip(m["views"], views)]
    if pipeline.albedo is not None:  # the reference and gamma it was measured with
        m = {**m, "albedo": pipeline.albedo.settings.record()}
    m = {**m, "views": records, "codec": codec.params(), **pipeline.reports, "processed": {
        "at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "triangulation": tri.model_dump()}}
    planned = _section(m, where, "rig", "scan").get("angles_deg")
    if isinstance(planned, list) and len(records) == len(planned) and m.get("status") != "complete":
        m["status"] = "complete"
        m["completed_by"] = "scanner process"
    _swap_in(session.root, [(view_dir(session.root, r.index) / "cloud.ply", r.cloud) for r in views]
             + [(session.root / "scan.ply", cloud)], m,
             [(view_dir(session.root, r.index) / ALBEDO_PNG, r.albedo.image) for r in views
              if r.albedo is not None])
    return ProcessResult(records, cloud)


def saved_plan(manifest: dict, where: Path) -> ScanPlan:
    """The scan plan a session was captured with (its stages and their sections)."""
    try:
        return ScanPlan.model_validate(_section(manifest, where, "rig", "scan"))
    except ValidationError as exc:
        raise SessionError(format_validation_error(where, exc, manifest.get("rig", {}).get("scan", {}))) from None


def _section(manifest: dict, where: Path, *path: str) -> dict:
    """A nested mapping of the manifest ({} where absent: older sessions); SessionError
    naming the field when it is there but not a mapping."""
    node = manifest
    for i, key in enumerate(path):
        node = node.get(key)
        if node is None:
            return {}
        if not isinstance(node, dict):
            raise SessionError(f"{where}: {'.'.join(path[: i + 1])}: expected a mapping "
                               f"(got {type(node).__name__})")
    return node


NEW = ".processing.ply"  # a new cloud waits under this name until every one is written
NEW_IMAGE = ".processing.png"  # and a new albedo image under this one


def _swap_in(root: Path, clouds: list[tuple[Path, PointCloud]], manifest: dict,
             albedo: list[tuple[Path, np.ndarray]] | None = None) -> None:
    """Write every new cloud (and albedo image) beside its old one, then swap them in and
    save the manifest; a failed write leaves the old files and manifest, and no new file,
    behind."""
    staged = [(path.with_name(path.stem + NEW), path, cloud) for path, cloud in clouds]
    images = [(path.with_name(path.stem + NEW_IMAGE), path, image) for path, image in albedo or []]
    try:
        for new, _, cloud in staged:
            write_ply(new, cloud)
        for new, _, image in images:
            write_albedo_png(new, image)
        for new, final, _ in staged + images:
            os.replace(new, final)
        write_json_atomic(root / "session.json", manifest)
    except OSError as exc:
        raise storage_error(exc) from None
    finally:
        for new, _, _ in staged + images:
            discard(new)  # write_ply leaves no .part of its own

