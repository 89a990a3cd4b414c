"""The brdf stage of a session: the reflectance of the meshed object (Lambert plus a
Blinn-Phong lobe per material region, scanner.appearance.brdf) fitted from every view's
white and black frames on the mesh, stored with it (brdf.json; mesh.glb with glTF
metallic-roughness materials), and checked photometrically: the model rendered under the
light of a view left out of the fit, compared with that view's white frame
(photometric-error.png, photometric-render.png, RMS). ``scanner brdf SESSION`` runs it, and
so does ``scanner capture`` when the scan plan's ``stages`` ends with ``mesh, brdf``.

Each view sees the mesh from its camera at the view's ``scan_from_view`` (registration)
or the turntable prior; the projector is the only light that moves with the camera."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .appearance.brdf import Material, Observations, fit_material
from .appearance.material_regions import find_regions
from .appearance.photometric import Comparison, Lighting, compare, error_image, fit_lighting, render_white
from .appearance.view_cast import MeshCaster, decoded_depth, usable, vertex_normals
from .brdf_config import BrdfConfig
from .calibration.model import Calibration
from .config import RigConfig
from .device_config import SimCameraConfig, SimProjectorConfig
from .errors import ConfigError, SessionError, storage_error
from .export.glb import write_glb
from .files import write_file_atomic, write_json_atomic
from .frames import encode_png, read_image
from .mesh_session import colour_source, scan_up, view_poses
from .ply import read_ply
from .session import MANIFEST, SavedSession, frame_path, frame_stack_path, view_dir
from .types import TriangleMesh
from .yamlio import format_validation_error

BRDF_JSON = "brdf.json"
ERROR_PNG = "photometric-error.png"
RENDER_PNG = "photometric-render.png"
GLB = "mesh.glb"
LUMA = np.array([0.299, 0.587, 0.114])  # Rec. 601, as the decoders see colour frames
MIN_REGION_OBSERVATIONS = 20


@dataclass
class BrdfResult:
    """The fitted materials, the photometric comparison and session.json's record."""

    materials: list[Material]
    lighting: Lighting
    comparison: Comparison
    holdout_view: int
    record: dict


def brdf_config(manifest: dict, overrides: dict | None, where: Path) -> BrdfConfig:
    """The session's scan plan ``brdf`` section with ``overrides`` on top."""
    scan = manifest.get("rig", {}).get("scan", {})
    stored = scan.get("brdf") if isinstance(scan, dict) else None
    stored = stored if isinstance(stored, dict) else {}
    try:
        BrdfConfig.model_validate(stored)
    except ValidationError as exc:
        raise SessionError(format_validation_error(where, exc, manifest)) from None
    wanted = {**stored, **(overrides or {})}
    try:
        return BrdfConfig.model_validate(wanted)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(Path("brdf setting"), exc, wanted)) from None


def radiometric_scale(manifest: dict, config: BrdfConfig, calibration: Calibration) -> tuple[float, str]:
    """K: the white-minus-black grey level of albedo-1 paper facing the projector at 1 mm
    (it falls off as 1 / d^2), and where it came from. A sim rig's from its own camera and
    projector (at the calibrated exposure and gain); any other rig needs brdf.reference."""
    if config.reference is not None:
        r = config.reference
        return r.white_minus_black_dn * r.distance_mm**2, "brdf.reference"
    try:
        rig = RigConfig.model_validate(manifest["rig"])
    except (ValidationError, ValueError):
        rig = None
    cam = rig.camera if rig is not None else None
    proj = rig.projector if rig is not None else None
    if not isinstance(cam, SimCameraConfig) or not isinstance(proj, SimProjectorConfig):
        raise ConfigError("brdf.reference: needed for a rig that is not simulated (the grey "
                          "level white minus black of a matte target of albedo 1 facing the "
                          "projector, white_minus_black_dn, at distance_mm)")
    mix = np.asarray(proj.color_mixing, np.float64).sum(axis=1)
    white = cam.white_level_dn * float(LUMA @ mix)
    cal_cam = next(iter(calibration.cameras.values()))
    exposure = (cal_cam.exposure_us / cam.exposure_us) if cal_cam.exposure_us else 1.0
    gain = cal_cam.gain or 1.0
    k = white * (1.0 - proj.black_level) * cam.reference_distance_mm**2 * exposure * gain
    return float(k), "sim rig (camera white_level_dn, projector black_level)"


def _grey(frame: np.ndarray) -> np.ndarray:
    """Luminance in grey levels of an 8-bit scale, float64 (16-bit: / 257)."""
    f = frame.astype(np.float64)
    if frame.dtype == np.uint16:
        f *= 255.0 / 65535.0
    return f @ LUMA if f.ndim == 3 else f


def _white_black(session: SavedSession, view: int, shape: tuple[int, int], names: list[str]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A view's white and black frames (grey levels, float64) and where the white one
    clips in any channel (at the dtype's top)."""
    root = session.root
    iw, ib = names.index("white"), names.index("black")
    if session.layout == "npy":
        session.check_frames(view, shape)
        path = frame_stack_path(root, view)
        try:
            stack = np.load(path, mmap_mode="r")
            white, black = np.array(stack[iw]), np.array(stack[ib])
        except (OSError, ValueError) as exc:
            raise SessionError(f"{root}: view {view:03d}: cannot read "
                               f"{path.relative_to(root)} ({exc})") from None
    else:
        frames = []
        for i in (iw, ib):
            img = read_image(str(frame_path(root, view, i, names[i])))
            if img is None:
                raise SessionError(f"{root}: view {view:03d}, frame {i:03d} ({names[i]}): "
                                   "missing or unreadable")
            frames.append(img)
        white, black = frames
    top = np.iinfo(white.dtype).max
    clipped = (white >= top).any(axis=2) if white.ndim == 3 else white >= top
    return _grey(white), _grey(black), clipped


def _read_mesh(root: Path, manifest: dict) -> tuple[TriangleMesh, Path]:
    """The session's mesh (the mesh stage's PLY)."""
    import open3d as o3d

    files = (manifest.get("mesh") or {}).get("files") or {}
    rel = (files.get("ply") or [None])[0]
    path = root / rel if rel else root / "mesh.ply"
    if not path.is_file():
        raise SessionError(f"{root}: no mesh.ply (run 'scanner mesh {root}' with the ply format "
                           "first)")
    mesh = o3d.io.read_triangle_mesh(str(path))
    tri = np.asarray(mesh.triangles, np.int32)
    if not len(tri):
        raise SessionError(f"{path}: holds no triangle")
    colors = None
    if mesh.has_vertex_colors():
        colors = np.rint(np.asarray(mesh.vertex_colors) * 255).astype(np.uint8)
    return TriangleMesh(np.asarray(mesh.vertices, np.float32), tri, colors=colors), path


def brdf_session(root: str | Path, overrides: dict | None = None) -> BrdfResult:
    """Fit, store and check the session's reflectance; session.json's ``brdf`` records it.
    SessionError for a session without frames, mesh or white and black frames,
    ConfigError for bad settings, StorageError when the files cannot be written."""
    t_start = time.perf_counter()
    session = SavedSession.open(root)
    root, m = session.root, session.manifest
    where = root / MANIFEST
    config = brdf_config(m, overrides, where)
    calibration = session.calibration()
    names = list(m["pattern_names"])
    if "white" not in names or "black" not in names:
        raise SessionError(f"{root}: the codec ({m.get('codec', {}).get('kind', '?')}) projects no "
                           "white and black frames; the brdf stage needs them")
    if not m["views"]:
        raise SessionError(f"{root}: the session holds no finished view")
    if not m.get("save_frames", True):
        raise SessionError(f"{root}: the session kept no frames (captured with --no-frames); "
                           "the brdf stage needs each view's white and black frames")
    cam = next(iter(calibration.cameras.values()))
    if cam.proj_from_cam is None or calibration.projector is None:
        raise SessionError(f"{where}: calibration: the brdf stage needs the projector's pose and lens")
    indices = [int(v["index"]) for v in m["views"]]
    holdout = config.holdout_view if config.holdout_view is not None else indices[-1]
    if holdout not in indices:
        raise ConfigError(f"brdf.holdout_view: {holdout} is not a view of the session "
                          f"({', '.join(map(str, indices))})")
    scale, scale_source = radiometric_scale(m, config, calibration)
    mesh, mesh_path = _read_mesh(root, m)
    lens = cam.lens.lens()
    shape = (lens.size_wh[1], lens.size_wh[0])
    proj_from_cam = cam.proj_from_cam.matrix()
    projector = calibration.projector.lens()
    poses = view_poses(m, calibration, where)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    caster = MeshCaster(mesh, smoothing_mm=config.normal_smoothing_mm)
    train: list[Observations] = []
    blacks: list[np.ndarray] = []
    held = None
    for rec, pose in zip(m["views"], poses):
        view = int(rec["index"])
        geom = caster.view(lens, pose, proj_from_cam, projector)
        white, black, clipped = _white_black(session, view, shape, names)
        cloud_path = view_dir(root, view) / "cloud.ply"
        try:
            pts = read_ply(cloud_path).points
        except (OSError, ValueError, KeyError) as exc:
            raise SessionError(f"{cloud_path}: cannot read ({exc})") from None
        mask = usable(geom, decoded_depth(pts, lens), config.depth_tolerance_mm, config.edge_px)
        if view == holdout and len(indices) > 1:
            held = (geom, white, mask)
            continue
        if view == holdout:
            held = (geom, white, mask)
        fit = mask & ~clipped & (white < config.saturation_dn)
        d = (white - black)[fit]
        train.append(Observations(d, geom.light_mm[fit], geom.cos_light[fit], geom.cos_half[fit],
                                  geom.vertex[fit]))
        blacks.append(black[fit])
    timings["cast_s"] = time.perf_counter() - t0
    obs = Observations.concatenate(train)
    black_obs = np.concatenate(blacks)
    if len(obs) < 100:
        raise SessionError(f"{root}: {len(obs)} pixels of the fitted views see the mesh lit and "
                           "decoded; too few to fit a reflectance")
    t0 = time.perf_counter()
    regions = find_regions(obs, mesh.vertices, mesh.triangles, vertex_normals(mesh), scale,
                           max_regions=config.max_regions, contrast=config.region_contrast,
                           crease_deg=config.crease_deg, crease_radius_mm=config.crease_radius_mm,
                           merge_tolerance=config.merge_tolerance,
                           min_shininess=config.min_shininess, max_shininess=config.max_shininess)
    obs_label = regions.vertex_label[obs.vertex]
    materials = []
    for r in range(regions.count):
        part = obs.subset(obs_label == r)
        if len(part) < MIN_REGION_OBSERVATIONS:
            est = part.value * part.light_mm**2 / (scale * np.maximum(part.cos_light, 1e-3))
            materials.append(Material(float(np.median(est)) if len(est) else 0.0, 0.0, None,
                                      len(part), 0, float("nan")))
            continue
        materials.append(fit_material(part, scale, config.min_shininess, config.max_shininess))
    albedo_obs = np.array([mt.albedo for mt in materials])[obs_label]
    lighting = fit_lighting(black_obs, obs.value, albedo_obs)
    timings["fit_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    geom, white, mask = held
    rendered = render_white(geom, materials, regions.triangle_label, scale, lighting)
    comparison = compare(rendered, white, mask)
    if comparison.pixels == 0:
        raise SessionError(f"{root}: view {holdout:03d} sees no lit, decoded pixel of the mesh; "
                           "nothing to compare (choose another brdf.holdout_view)")
    timings["render_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    up = scan_up(calibration)
    gltf = [{"name": f"region-{r}", "pbrMetallicRoughness": {
        k: v for k, v in mt.record()["gltf"].items() if k != "extensions"},
        "extensions": mt.record()["gltf"]["extensions"],
        "extras": {"blinn_phong": {"albedo": mt.albedo, "specular": mt.specular,
                                   "shininess": mt.shininess}}} for r, mt in enumerate(materials)]
    render8 = np.rint(np.nan_to_num(rendered, nan=0.0)).astype(np.uint8)
    try:
        # the mesh's colours as base colour only where they are albedo: the white frame's
        # grey levels hold the shading the materials render themselves
        colours = mesh.colors if colour_source(m) == "albedo" else None
        write_glb(root / GLB, TriangleMesh(mesh.vertices, mesh.triangles,
                                           caster.normals.astype(np.float32), colours),
                  up, materials=gltf, triangle_material=regions.triangle_label)
        write_file_atomic(root / ERROR_PNG, encode_png(error_image(comparison.error,
                                                                   config.error_range_dn)))
        write_file_atomic(root / RENDER_PNG, encode_png(render8))
    except OSError as exc:
        raise storage_error(exc) from None
    report = {
        "model": "lambert + blinn-phong: D = K / d^2 * (albedo cos_incidence + specular "
                 "cos_half^shininess)",
        "radiometric_scale": {"K_dn_mm2": scale, "source": scale_source},
        "mesh": str(mesh_path.relative_to(root)) if mesh_path.is_relative_to(root) else str(mesh_path),
        "fitted_views": [i for i in indices if i != holdout or len(indices) == 1],
        "observations": len(obs),
        "regions": [{"index": r, "vertices": int(np.sum(regions.vertex_label == r)),
                     "triangles": int(np.sum(regions.triangle_label == r)), **mt.record()}
                    for r, mt in enumerate(materials)],
        "region_thresholds": regions.thresholds,
        "patches": regions.patches,
        "lighting": lighting.record(),
        "photometric": {"view": holdout, "held_out": len(indices) > 1, **comparison.record(),
                        "error_image": ERROR_PNG, "render_image": RENDER_PNG},
    }
    try:
        write_file_atomic(root / BRDF_JSON, json.dumps(report, indent=2).encode())
    except OSError as exc:
        raise storage_error(exc, root / BRDF_JSON) from None
    timings["write_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    record = {"at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "config": config.model_dump(mode="json"),
              "regions": [{k: v for k, v in reg.items() if k != "gltf"} for reg in report["regions"]],
              "patches": regions.patches,
              "photometric": report["photometric"], "lighting": report["lighting"],
              "radiometric_scale": report["radiometric_scale"],
              "files": [BRDF_JSON, GLB, ERROR_PNG, RENDER_PNG], "timings": timings}
    try:
        write_json_atomic(where, {**SavedSession.open(root).manifest, "brdf": record})
    except OSError as exc:
        raise storage_error(exc, where) from None
    return BrdfResult(materials, lighting, comparison, holdout, record)
