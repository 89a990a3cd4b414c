"""Multi-view albedo on the mesh (issue 14, scanner.appearance.texture_blend): a 6-view
sim turntable scan (half-size camera, colour: albedo, the mesh stage) whose vertex
colours are the blend of the views' albedo images, against the sim's true albedo (blob
0.75, table top 0.6); and the gain matching that equalises seams, with one view's
albedo made 15 % bright as a lamp switched on would."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from scanner.appearance.albedo_png import read_albedo_png
from scanner.appearance.irradiance import projector_centre
from scanner.appearance.texture_blend import ViewImage, blend_vertex_albedo, depth_image
from scanner.appearance.view_albedo import srgb8
from scanner.calibration.model import Calibration
from scanner.config import RigConfig
from scanner.mesh_session import view_poses
from scanner.pipeline import table_from_camera
from scanner.ply import read_ply
from sim.surface_truth import SurfaceTruth
from sim.world import SimWorld

from .conftest import half_size_rig_data
from .test_faults import run_cli
from .test_mesh import read_ply_mesh

ANGLES = [0.0, 60.0, 120.0, 180.0, 240.0, 300.0]
BRIGHT = 1.15  # one view's albedo this much too bright


def turntable_rig(folder: Path) -> Path:
    """configs/sim-turntable.yaml with a 640x512 camera (no supersampling), six views,
    albedo colours and a PLY mesh; no registration."""
    data = half_size_rig_data("sim-turntable.yaml")
    # the table's own angles place the views (six 60 degrees apart overlap too little to
    # register, and registration is not what this tests)
    data["scan"].update(angles_deg=ANGLES, colour="albedo", stages=["mesh"])
    data["scan"]["mesh"].update(formats=["ply"], preview=False)
    path = folder / "turntable-albedo.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("blend")
    proc = run_cli("capture", "--rig", turntable_rig(tmp), "--out", tmp / "session", "--quiet",
                   "--no-frames", timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp / "session"


def true_albedo(manifest: dict, vertices: np.ndarray) -> np.ndarray:
    """The sim's albedo at scan-frame points: that of the nearest body's surface."""
    cal = Calibration.model_validate(manifest["calibration"])
    truth = SurfaceTruth(SimWorld(RigConfig.model_validate(manifest["rig"])), table_from_camera(cal, 0.0))
    m = np.linalg.inv(truth.scan_from_camera)
    cam = vertices.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    d = np.stack([b.distance(cam) for b in truth.world.bodies])
    nearest = np.argmin(d, axis=0)
    out = np.empty(len(cam))
    for i, body in enumerate(truth.world.bodies):
        sel = nearest == i
        out[sel] = body.albedo_at(cam[sel])
    return out


def views_of(root: Path, manifest: dict, bright_view: int | None = None) -> list[ViewImage]:
    """The session's views as the mesh stage reads them; ``bright_view``'s albedo x BRIGHT."""
    cal = Calibration.model_validate(manifest["calibration"])
    lens = cal.camera.lens()
    out = []
    for rec, pose in zip(manifest["views"], view_poses(manifest, cal, root / "session.json")):
        vd = root / f"view-{rec['index']:03d}"
        albedo = read_albedo_png(vd / "albedo.png")
        if rec["index"] == bright_view:
            albedo = albedo * np.float32(BRIGHT)
        out.append(ViewImage(albedo, depth_image(read_ply(vd / "cloud.ply").points, lens), pose,
                             projector_centre(cal)))
    return out


def relative_rms(albedo: np.ndarray, truth: np.ndarray) -> float:
    ok = np.isfinite(albedo)
    return float(np.sqrt(np.mean((albedo[ok] / truth[ok] - 1) ** 2)))


def test_mesh_colours_are_the_blend_of_the_views_albedo(session):
    m = json.loads((session / "session.json").read_text())
    record = m["mesh"]["albedo_blend"]
    props, vert, _ = read_ply_mesh(session / "mesh.ply")
    assert ("red", "u1") in props["vertex"]
    vertices = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    normals = np.stack([vert["nx"], vert["ny"], vert["nz"]], axis=1).astype(np.float64)
    lens = Calibration.model_validate(m["calibration"]).camera.lens()
    blend = blend_vertex_albedo(vertices, normals, views_of(session, m), lens, depth_tolerance_mm=2.0)
    seen = blend.views_per_vertex > 0
    assert record["vertices"] == len(vertices) and record["vertices_seen"] == seen.sum()
    assert seen.mean() > 0.95  # measured: 98.6 %
    assert record["mean_views"] > 1.5  # measured: 1.9
    # the mesh's colours are the blend (sRGB-encoded), where a view saw the vertex
    assert np.mean(vert["red"][seen] == srgb8(blend.albedo[seen, 0])) > 0.99
    truth = true_albedo(m, vertices)
    rms = relative_rms(blend.albedo[seen, 0], truth[seen])
    assert rms < 0.04, rms  # measured: 3.4 %
    several = blend.views_per_vertex >= 2
    rms2 = relative_rms(blend.albedo[several, 0], truth[several])
    assert rms2 < 0.025, rms2  # measured: 1.6 %; vertices only one view saw, obliquely, err most
    assert np.all(np.abs(np.array(record["gains"]) - 1) < 0.02)  # one light, one exposure
    assert record["seam_log_rms_after"] <= record["seam_log_rms_before"] < 0.03


def test_gain_matching_removes_the_seam_of_a_bright_view(session):
    m = json.loads((session / "session.json").read_text())
    props, vert, _ = read_ply_mesh(session / "mesh.ply")
    vertices = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    normals = np.stack([vert["nx"], vert["ny"], vert["nz"]], axis=1).astype(np.float64)
    truth = true_albedo(m, vertices)
    lens = Calibration.model_validate(m["calibration"]).camera.lens()
    clean = blend_vertex_albedo(vertices, normals, views_of(session, m), lens)
    bright = views_of(session, m, bright_view=2)
    matched = blend_vertex_albedo(vertices, normals, bright, lens)
    plain = blend_vertex_albedo(vertices, normals, bright, lens, match=False)
    assert matched.gains[2] == pytest.approx(1 / BRIGHT, rel=0.02)
    others = np.delete(matched.gains, 2)
    assert np.all(np.abs(others - 1) < 0.02)
    # the seam: RMS over view pairs of their median log albedo ratio on shared vertices
    assert plain.seam_before == pytest.approx(matched.seam_before)
    assert matched.seam_before > 3 * clean.seam_before  # measured: 0.089 against 0.023
    assert matched.seam_after < clean.seam_before  # measured: 0.020, as the clean views matched
    # where view 2 took part, the bright view shows unless matched
    part = np.isfinite(matched.albedo[:, 0]) & (np.abs(plain.albedo[:, 0] / clean.albedo[:, 0] - 1) > 0.01)
    assert part.sum() > 0.1 * len(vertices)
    err = {name: relative_rms(b.albedo[part, 0], truth[part])
           for name, b in (("clean", clean), ("matched", matched), ("plain", plain))}
    assert err["matched"] < err["clean"] + 0.005, err  # measured: 3.9 % both
    assert err["plain"] > err["matched"] + 0.02, err  # measured: 10.8 %
