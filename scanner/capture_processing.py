"""``scanner process --captures``: decode and triangulate frames captured by any tool, one
sub-folder per view (scanner.capture_folder), with a calibration of any format and the
same pipeline as a scan. Views carry no turntable angle: each cloud stays in the camera
frame, and the merged cloud is all of them together."""

from __future__ import annotations

import json
import time
from pathlib import Path

from .calibration.model import Calibration
from .capture_folder import list_images, load_view, pattern_folders, read_frame, view_folders
from .codecs.base import Codec
from .config import TriangulationConfig
from .errors import ConfigError, SessionError, storage_error
from .files import write_file_atomic
from .pipeline import ScanPipeline
from .ply import write_ply
from .processing import ProcessResult
from .session import view_dir
from .view_maps import encode_view_maps, has_pixel_grid, manifest_entry


def first_frame_size(folder: str | Path) -> tuple[int, int]:
    """(w, h) of the first frame of the first view: the camera's size, for a calibration
    file that does not say it."""
    first = view_folders(folder)[0]
    h, w = read_frame(list_images(first)[0]).shape[:2]
    return w, h


def process_captures(folder: str | Path, calibration: Calibration, codec: Codec,
                     triangulation: TriangulationConfig, out: str | Path | None = None,
                     order: str = "scanner", allow_empty: bool = False) -> tuple[ProcessResult, Path]:
    """Every view folder of ``folder`` decoded with ``codec`` (frames in ``order``) and
    triangulated with ``calibration``. ``out``: a .ply file for the merged cloud, or a
    folder for it (scan.ply) with each view's cloud (view-NNN/cloud.ply) and its depth,
    coverage and confidence images (scanner.view_maps), and what was done (process.json); default ``FOLDER/scan.ply``. Returns the result and the merged
    cloud's path. Every view is decoded before anything is written."""
    folders = view_folders(folder)
    calibration.require_projector("--calibration")
    cal = calibration.model_copy(update={"turntable": None})  # no angles: camera frame
    psize = tuple(cal.projector.size_wh)
    skipped = pattern_folders(folders, psize)
    folders = [f for f in folders if f not in skipped]
    names = tuple(codec.pattern_names(psize))
    try:
        codec.config.check_triangulation(triangulation.method)
    except ValueError as exc:
        raise ConfigError(f"decode setting: {exc}") from None
    pipeline = ScanPipeline.for_scan(cal, triangulation)
    views = []
    for i, sub in enumerate(folders):
        stack = load_view(sub, names, order, cal.camera.size_wh)
        views.append(pipeline.decode_view(i, 0.0, codec, stack, psize, more_views=i + 1 < len(folders)))
        del stack
    cloud = pipeline.merge(views)
    if len(cloud) == 0 and not allow_empty:
        raise SessionError(f"{folder}: no point in any view with these settings (check --order, the "
                           "calibration and the decode settings; --allow-empty writes it anyway)")
    target = Path(out) if out is not None else Path(folder) / "scan.ply"
    records = [{**v.record(), "folder": sub.name} for v, sub in zip(views, folders)]
    try:
        if target.suffix.lower() == ".ply":
            target.parent.mkdir(parents=True, exist_ok=True)
            write_ply(target, cloud)
            return ProcessResult(records, cloud, [target]), target
        if target.exists() and not target.is_dir():
            raise ConfigError(f"--out {target}: is a file; give a .ply file or a folder")
        files = []
        for v in views:
            vd = view_dir(target, v.index)
            vd.mkdir(parents=True, exist_ok=True)
            write_ply(vd / "cloud.ply", v.cloud)
            files.append(vd / "cloud.ply")
            if has_pixel_grid(v.cloud, v.camera_shape):
                for name, png in encode_view_maps(v.cloud, v.camera_shape).items():
                    write_file_atomic(vd / name, png)
                    files.append(vd / name)
        write_ply(target / "scan.ply", cloud)
        manifest = {"captures": str(Path(folder).resolve()), "order": order, "codec": codec.params(),
                    "triangulation": triangulation.model_dump(), "calibration": cal.model_dump(mode="json"),
                    "views": records, "view_maps": manifest_entry(),
                    "at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        write_file_atomic(target / "process.json", json.dumps(manifest, indent=2).encode("utf-8"))
    except OSError as exc:
        raise storage_error(exc) from None
    return ProcessResult(records, cloud, files + [target / "scan.ply", target / "process.json"]), target / "scan.ply"
