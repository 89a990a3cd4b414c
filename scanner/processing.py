"""Offline processing: recompute every view's cloud from a session's saved frames with
the same decoder and triangulation as a live scan (optionally other settings)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .codecs.base import make_codec
from .config import ScanPlan, TriangulationConfig
from .errors import ConfigError, ScannerError, SessionError, storage_error
from .pipeline import ScanPipeline
from .appearance.albedo_png import ALBEDO_PNG, encode_albedo_png
from .scan_stages import albedo_step, build_scan_stages
from .ply import write_ply
from .yamlio import format_validation_error
from .files import discard, write_file_atomic, write_json_atomic
from .session import SavedSession, view_dir
from .stereo import StereoPair
from .types import PointCloud
from .view_maps import encode_view_maps, has_pixel_grid, manifest_entry


@dataclass
class ProcessResult:
    views: list[dict]
    cloud: PointCloud
    files: list[Path] = field(default_factory=list)  # what was written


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
    calibration = session.calibration()
    try:
        make_codec(m["codec"])  # what the session stored must be valid on its own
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
    others = session.other_cameras  # a stereo session's second camera
    pair = StereoPair.of(calibration) if others else None
    if session.layout == "npy":  # every view's file checked first, then read one at a time
        for v in session.view_indices:
            session.check_frames(v, (h, w))
            for name in others:
                session.check_frames(v, (h, w), camera=name)
        stacks = {}
    else:  # PNG frames are checked by reading them
        stacks = {v: session.load_frames(v, (h, w)) for v in session.view_indices}
    plan = saved_plan(m, where)
    pipeline = ScanPipeline.for_scan(calibration, tri, build_scan_stages(plan, calibration),
                                     albedo_step(plan, _section(m, where, "rig"), calibration))
    views = []
    for k, rec in enumerate(m["views"]):
        view = rec["index"]
        stack = stacks.pop(view) if stacks else session.load_frames(view, (h, w))
        angle = float(np.radians(rec["angle_deg"]))
        if pair is not None:
            both = [stack] + [session.load_frames(view, (h, w), camera=n) for n in others]
            views.append(pipeline.decode_stereo_view(view, angle, codec, both, proj, pair,
                                                     rec.get("timings", {}), int(rec.get("set", 0))))
            continue
        views.append(pipeline.decode_view(view, angle, codec, stack, proj, rec.get("timings", {}),
                                          int(rec.get("set", 0)), more_views=k + 1 < len(m["views"])))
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
    files: list[tuple[Path, PointCloud | bytes]] = []
    for r in views:
        vd = view_dir(session.root, r.index)
        files.append((vd / "cloud.ply", r.cloud))
        if has_pixel_grid(r.cloud, r.camera_shape):
            files += [(vd / name, png) for name, png in encode_view_maps(r.cloud, r.camera_shape).items()]
            m["view_maps"] = manifest_entry()
        if r.albedo is not None:
            files.append((vd / ALBEDO_PNG, encode_albedo_png(r.albedo.image)))
    files.append((session.root / "scan.ply", cloud))
    _swap_in(session.root, files, m)
    return ProcessResult(records, cloud, [path for path, _ in files])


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


NEW = ".processing"  # a new file waits as NAME.processing.EXT until every one is written


def _swap_in(root: Path, files: list[tuple[Path, PointCloud | bytes]], manifest: dict) -> None:
    """Write every new file (a cloud as PLY, or bytes as they are) beside its old one,
    then swap them in and save the manifest; a failed write leaves the old files and
    manifest, and no new file, behind."""
    staged = [(path.with_name(path.stem + NEW + path.suffix), path, data) for path, data in files]
    try:
        for new, _, data in staged:
            if isinstance(data, PointCloud):
                write_ply(new, data)
            else:
                write_file_atomic(new, data)
        for new, final, _ in staged:
            os.replace(new, final)
        write_json_atomic(root / "session.json", manifest)
    except OSError as exc:
        raise storage_error(exc) from None
    finally:
        for new, _, _ in staged:
            discard(new)  # write_ply leaves no .part of its own

