"""The mesh stage of a session: its merged cloud (scan.ply) becomes one mesh, written in
the formats asked for, with a preview image; what was done goes into session.json's
``mesh`` section. ``scanner mesh SESSION`` runs it, and so does ``scanner capture`` when
the scan plan's ``stages`` lists ``mesh``.

scan.ply holds the views one after another, in view order, each with the count of
points its record in session.json gives (``ScanPipeline.merge``), so the view of every
point, and the camera centre that saw it, is known without the view clouds. A view's
transform into the scan frame is its record's ``scan_from_view`` (a 4x4 list, where a
registration stage has refined it) or else the turntable prior (the calibrated axis and
the angle reached)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .appearance.albedo_png import ALBEDO_PNG, read_albedo_png
from .appearance.irradiance import projector_centre
from .appearance.texture_blend import Blend, ViewImage, blend_vertex_albedo, depth_image
from .appearance.view_albedo import srgb8
from .calibration.model import Calibration
from .errors import ConfigError, SessionError, storage_error
from .export.writers import write_mesh
from .files import write_json_atomic
from .mesh_config import MeshConfig
from .meshing.merge import MergeStats, merge_views, view_of_points
from .meshing.surface import SurfaceStats, reconstruct
from .pipeline import table_from_camera
from .ply import read_ply
from .preview import write_preview
from .session import MANIFEST, SavedSession, view_dir
from .types import TriangleMesh
from .yamlio import format_validation_error

MIN_POINTS = 100  # fewer merged points than this make no surface worth writing
PREVIEW = "preview.png"


@dataclass
class MeshResult:
    """The mesh of a session, the files written (per format), the preview (None when it
    could not be rendered: ``warning`` says why) and session.json's ``mesh`` record."""

    mesh: TriangleMesh
    merge: MergeStats
    surface: SurfaceStats
    files: dict[str, list[Path]]
    preview: Path | None
    warning: str | None
    record: dict = field(default_factory=dict)


def mesh_config(manifest: dict, overrides: dict | None, where: Path) -> MeshConfig:
    """The session's scan plan ``mesh`` section with ``overrides`` (the command line's)
    on top; a bad override is the user's (ConfigError), a bad stored one the session's."""
    scan = manifest.get("rig", {}).get("scan", {})
    stored = scan.get("mesh") if isinstance(scan, dict) else None
    stored = stored if isinstance(stored, dict) else {}
    try:
        MeshConfig.model_validate(stored)
    except ValidationError as exc:
        raise SessionError(format_validation_error(where, exc, manifest)) from None
    wanted = {**stored, **(overrides or {})}
    try:
        return MeshConfig.model_validate(wanted)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(Path("mesh setting"), exc, wanted)) from None


def view_poses(manifest: dict, calibration: Calibration, where: Path) -> list[np.ndarray]:
    """Each recorded view's 4x4 scan_from_view: the record's own (registration), else the
    turntable prior (identity without a turntable)."""
    poses = []
    for rec in manifest["views"]:
        given = rec.get("scan_from_view")
        if given is None:
            poses.append(table_from_camera(calibration, float(np.radians(rec["angle_deg"]))))
            continue
        m = np.asarray(given, np.float64) if isinstance(given, list) else None
        if m is None or m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise SessionError(f"{where}: views[{rec['index']}].scan_from_view: expected a 4x4 "
                               "list of finite numbers")
        poses.append(m)
    return poses


def crop_frames(manifest: dict, calibration: Calibration, poses: list[np.ndarray]) -> np.ndarray | None:
    """On a turntable rig, each view's table frame from the scan frame (its turntable
    transform after its registered pose), so the crop box cuts each set's table away
    where the object lay on it, turned over or not; None (the scan frame) without one."""
    if calibration.turntable is None:
        return None
    return np.stack([table_from_camera(calibration, float(np.radians(rec["angle_deg"]))) @ np.linalg.inv(p)
                     for rec, p in zip(manifest["views"], poses)])


def scan_up(calibration: Calibration) -> tuple[float, float, float]:
    """The scan frame's vertical: the turntable axis (z) on a turntable rig, else the
    camera frame's -y (image rows run down)."""
    return (0.0, 0.0, 1.0) if calibration.turntable is not None else (0.0, -1.0, 0.0)


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: is a file, not a folder (choose another)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise storage_error(exc, out) from None


def mesh_session(root: str | Path, overrides: dict | None = None,
                 out: str | Path | None = None) -> MeshResult:
    """Merge, mesh and export a session (files in ``out``, default the session folder)
    and record it in session.json. SessionError for a session without points, ConfigError
    for bad settings, StorageError when the files cannot be written."""
    session = SavedSession.open(root)
    root = session.root
    m = session.manifest
    where = root / MANIFEST
    config = mesh_config(m, overrides, where)
    calibration = session.calibration()
    scan_path = root / "scan.ply"
    if not m["views"]:
        raise SessionError(f"{root}: the session holds no finished view; nothing to mesh")
    if not scan_path.is_file():
        raise SessionError(f"{scan_path}: missing (the scan wrote no merged cloud; run "
                           f"'scanner process {root}')")
    out_dir = Path(out) if out is not None else root
    _check_out(out_dir)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        cloud = read_ply(scan_path)
    except (OSError, ValueError, KeyError) as exc:
        raise SessionError(f"{scan_path}: cannot read ({exc})") from None
    timings["read_s"] = time.perf_counter() - t0
    counts = [int(r["points"]) for r in m["views"]]
    if len(cloud) == 0:
        raise SessionError(f"{scan_path}: holds no point; nothing to mesh")
    if sum(counts) != len(cloud):
        raise SessionError(f"{scan_path}: holds {len(cloud)} points, session.json's views "
                           f"{sum(counts)} (changed since the scan; run 'scanner process {root}')")
    poses = view_poses(m, calibration, where)
    centres = np.stack([p[:3, 3] for p in poses])
    t0 = time.perf_counter()
    merged, merge_stats = merge_views(cloud, view_of_points(counts), centres, config,
                                      crop_frames(m, calibration, poses))
    timings["merge_s"] = time.perf_counter() - t0
    if len(merged) < MIN_POINTS:
        raise SessionError(f"{root}: {len(merged)} points are left after the merge (of "
                           f"{len(cloud)}; {merge_stats.cropped_points} inside the crop box): "
                           "too few to mesh (check mesh.crop)")
    t0 = time.perf_counter()
    mesh, surface_stats = reconstruct(merged, config)
    timings["surface_s"] = time.perf_counter() - t0
    if len(mesh) == 0:
        raise SessionError(f"{root}: the reconstruction left no triangle (loosen the trim)")
    blend = None
    if colour_source(m) == "albedo":
        t0 = time.perf_counter()
        mesh, blend = blend_albedo(root, m, mesh, calibration, view_poses(m, calibration, where),
                                   config.voxel_mm)
        timings["albedo_blend_s"] = time.perf_counter() - t0
    up = scan_up(calibration)
    t0 = time.perf_counter()
    files = write_mesh(out_dir, mesh, config.formats, up=up)
    timings["export_s"] = time.perf_counter() - t0
    preview, warning = None, None
    if config.preview:
        t0 = time.perf_counter()
        warning = write_preview(out_dir / PREVIEW, mesh, np.asarray(up))
        preview = out_dir / PREVIEW if warning is None else None
        timings["preview_s"] = time.perf_counter() - t0
    record = {
        "at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "config": config.model_dump(mode="json"),
        "merge": merge_stats.record(),
        "surface": surface_stats.record(),
        "files": {fmt: [_relative(p, root) for p in paths] for fmt, paths in files.items()},
        "preview": _relative(preview, root) if preview is not None else None,
        "preview_warning": warning,
        "timings": timings,
    }
    if blend is not None:
        record["albedo_blend"] = blend.record()
    try:
        write_json_atomic(where, {**m, "mesh": record})
    except OSError as exc:
        raise storage_error(exc, where) from None
    return MeshResult(mesh, merge_stats, surface_stats, files, preview, warning, record)


def colour_source(manifest: dict) -> str:
    """What the session's mesh colours are: the scan plan's ``colour`` (white: the white
    frame's grey levels, shading and all; albedo: the reflectance)."""
    scan = manifest.get("rig", {}).get("scan", {})
    return scan.get("colour", "white") if isinstance(scan, dict) else "white"


def blend_albedo(root: Path, manifest: dict, mesh: TriangleMesh, calibration: Calibration,
                 poses: list[np.ndarray], voxel_mm: float) -> tuple[TriangleMesh, Blend]:
    """The mesh with vertex colours blended from every view's albedo.png
    (scanner.appearance.texture_blend), each view's points (cloud.ply) telling where it
    saw the surface; vertices no view saw keep the colour the surface gave them."""
    lens = calibration.camera.lens()
    centre = projector_centre(calibration)
    views = []
    for rec, pose in zip(manifest["views"], poses):
        vd = view_dir(root, rec["index"])
        try:
            albedo = read_albedo_png(vd / ALBEDO_PNG)
            points = read_ply(vd / "cloud.ply").points
        except (OSError, ValueError, KeyError) as exc:
            raise SessionError(f"{vd}: cannot read the view's albedo and points ({exc}); run "
                               f"'scanner process {root}'") from None
        views.append(ViewImage(albedo, depth_image(points, lens), pose, centre))
    normals = mesh.normals if mesh.normals is not None else np.zeros_like(mesh.vertices)
    blend = blend_vertex_albedo(mesh.vertices, normals, views, lens,
                                depth_tolerance_mm=max(2.0, 4 * voxel_mm))
    seen = np.isfinite(blend.albedo[:, 0])
    albedo = blend.albedo if blend.albedo.shape[1] == 3 else np.repeat(blend.albedo, 3, axis=1)
    colours = (mesh.colors.copy() if mesh.colors is not None
               else np.full((len(mesh.vertices), 3), 128, np.uint8))
    colours[seen] = srgb8(albedo[seen])
    return TriangleMesh(mesh.vertices, mesh.triangles, mesh.normals, colours), blend


def _relative(path: Path, root: Path) -> str:
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        return str(path)

