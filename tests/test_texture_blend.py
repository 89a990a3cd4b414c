"""Multi-view albedo on the mesh (issue 14, scanner.appearance.texture_blend): a 6-view
sim turntable scan (half-size camera, colour: albedo, the mesh stage) whose vertex
colours are the blend of the views' albedo images, against the sim's true albedo (blob
0.75, table top 0.6); the gain matching that equalises seams, with one view's albedo
made 15 % bright as a lamp switched on would; and the same scan with a colour camera
and coloured bodies, one view's channels scaled apart (a white balance that changed),
matched per channel."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from scanner.appearance.albedo_png import read_albedo_png
from scanner.appearance.irradiance import projector_centre
from scanner.appearance.texture_blend import (ViewImage, blend_vertex_albedo, depth_image, match_gains,
                                              pair_log_ratios)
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
CAST = np.float32([1.15, 1.0, 0.9])  # one view's channels scaled apart: red up, blue down
COLOURS = {"blob": [0.9, 0.7, 0.5], "table-top": [0.8, 0.85, 0.95]}  # RGB shares of the albedo


def turntable_rig(folder: Path, colour: bool = False) -> Path:
    """configs/sim-turntable.yaml with a 640x512 camera (no supersampling), six views,
    albedo colours and a PLY mesh; no registration. ``colour``: a colour camera and the
    bodies coloured (``COLOURS``)."""
    data = half_size_rig_data("sim-turntable.yaml")
    # the table's own angles place the views (six 60 degrees apart overlap too little to
    # register, and registration is not what this tests)
    data["scan"].update(angles_deg=ANGLES, colour="albedo", stages=["mesh"])
    data["scan"]["mesh"].update(formats=["ply"], preview=False)
    if colour:
        data["camera"]["color"] = True
        for obj in data["scene"]["objects"]:
            obj["color"] = COLOURS[obj["name"]]
    path = folder / "turntable-albedo.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _capture(folder: Path, colour: bool) -> Path:
    proc = run_cli("capture", "--rig", turntable_rig(folder, colour), "--out", folder / "session",
                   "--quiet", "--no-frames", timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return folder / "session"


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    return _capture(tmp_path_factory.mktemp("blend"), colour=False)


@pytest.fixture(scope="module")
def colour_session(tmp_path_factory) -> Path:
    return _capture(tmp_path_factory.mktemp("blend-colour"), colour=True)


def true_albedo(manifest: dict, vertices: np.ndarray, colour: bool = False) -> np.ndarray:
    """The sim's albedo at scan-frame points: that of the nearest body's surface, (V,),
    or per channel (V, 3) with ``colour``."""
    cal = Calibration.model_validate(manifest["calibration"])
    truth = SurfaceTruth(SimWorld(RigConfig.model_validate(manifest["rig"])), table_from_camera(cal, 0.0))
    m = np.linalg.inv(truth.scan_from_camera)
    cam = vertices.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    d = np.stack([b.distance(cam) for b in truth.world.bodies])
    nearest = np.argmin(d, axis=0)
    out = np.empty((len(cam), 3) if colour else len(cam))
    for i, body in enumerate(truth.world.bodies):
        sel = nearest == i
        a = body.albedo_at(cam[sel])
        out[sel] = a[:, None] * body.color_at(cam[sel]) if colour else a
    return out


def views_of(root: Path, manifest: dict, bright_view: int | None = None,
             scale: np.ndarray | float = BRIGHT) -> list[ViewImage]:
    """The session's views as the mesh stage reads them; ``bright_view``'s albedo x
    ``scale`` (a number, or one a channel)."""
    cal = Calibration.model_validate(manifest["calibration"])
    lens = cal.camera.lens()
    out = []
    for rec, pose in zip(manifest["views"], view_poses(manifest, cal, root / "session.json")):
        vd = root / f"view-{rec['index']:03d}"
        albedo = read_albedo_png(vd / "albedo.png")
        if rec["index"] == bright_view:
            albedo = albedo * np.asarray(scale, np.float32)
        out.append(ViewImage(albedo, depth_image(read_ply(vd / "cloud.ply").points, lens), pose,
                             projector_centre(cal)))
    return out


def relative_rms(albedo: np.ndarray, truth: np.ndarray) -> float:
    ok = np.isfinite(albedo)
    return float(np.sqrt(np.mean((albedo[ok] / truth[ok] - 1) ** 2)))


def test_gains_per_channel_from_overlaps():
    """Four views around a ring, each sharing half its vertices with the next; view 1's
    channels scaled by CAST, 2 % noise: its gains 1 / CAST within 0.5 %, the others 1; a
    grey camera's gains (one channel) are those of its one channel alone."""
    rng = np.random.default_rng(4)
    n = 4000
    albedo = rng.uniform(0.2, 0.9, (n, 3)).astype(np.float32)
    values = np.full((4, n, 3), np.nan, np.float32)
    weights = np.zeros((4, n), np.float32)
    for v in range(4):
        sel = (np.arange(n) - v * n // 4) % n < n // 2  # a half ring, overlapping its neighbours
        values[v, sel] = albedo[sel] * rng.normal(1, 0.02, (sel.sum(), 3))
        weights[v, sel] = 1.0
    values[1] *= CAST
    gains = match_gains(pair_log_ratios(values, weights), 4)
    ideal = np.ones((4, 3))
    ideal[1] = 1 / CAST
    assert gains.shape == (4, 3)
    np.testing.assert_allclose(gains, ideal, rtol=0.005)
    grey = match_gains(pair_log_ratios(values[:, :, :1], weights), 4)
    assert grey.shape == (4, 1)
    np.testing.assert_allclose(grey[:, 0], gains[:, 0], rtol=1e-9)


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
    assert matched.gains.shape == (len(ANGLES), 1)  # a grey camera: one gain a view
    assert matched.gains[2, 0] == pytest.approx(1 / BRIGHT, rel=0.02)
    others = np.delete(matched.gains[:, 0], 2)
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


def mesh_of(session: Path) -> tuple[dict, np.ndarray, np.ndarray, dict]:
    """The session's manifest, mesh vertices and normals (V, 3) and vertex records."""
    m = json.loads((session / "session.json").read_text())
    _, vert, _ = read_ply_mesh(session / "mesh.ply")
    vertices = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    normals = np.stack([vert["nx"], vert["ny"], vert["nz"]], axis=1).astype(np.float64)
    return m, vertices, normals, vert


@pytest.mark.slow
def test_colour_gains_are_matched_per_channel(colour_session):
    """One view's red 15 % up and blue 10 % down: its gains come back as 1/1.15, 1, 1/0.9
    within 1 % (of the clean views' own gains times the cast's inverse), the others 1, and
    the blend's error per channel against the sim's true colour albedo is that of the
    clean views, where no matching leaves the cast."""
    m, vertices, normals, vert = mesh_of(colour_session)
    lens = Calibration.model_validate(m["calibration"]).camera.lens()
    truth = true_albedo(m, vertices, colour=True)
    record = m["mesh"]["albedo_blend"]
    assert np.array(record["gains"]).shape == (len(ANGLES), 3)  # the mesh stage's, per channel
    assert np.all(np.abs(np.array(record["gains"]) - 1) < 0.02)
    clean = blend_vertex_albedo(vertices, normals, views_of(colour_session, m), lens)
    assert np.mean(np.stack([vert["red"], vert["green"], vert["blue"]], axis=1)[clean.views_per_vertex > 0]
                   == srgb8(clean.albedo[clean.views_per_vertex > 0])) > 0.99  # the mesh's colours
    cast = views_of(colour_session, m, bright_view=2, scale=CAST)
    matched = blend_vertex_albedo(vertices, normals, cast, lens)
    plain = blend_vertex_albedo(vertices, normals, cast, lens, match=False)
    ideal = np.ones((len(ANGLES), 3))
    ideal[2] = 1 / CAST
    # the clean views' own gains (their small mismatch) times the cast's inverse
    want = clean.gains * ideal
    print("gains recovered / ideal:", np.round(matched.gains / ideal, 4).tolist())
    np.testing.assert_allclose(matched.gains, want, rtol=0.01)
    np.testing.assert_allclose(matched.gains, ideal, rtol=0.02)
    assert matched.seam_after < clean.seam_before < matched.seam_before / 2
    part = np.isfinite(matched.albedo[:, 0]) & (np.abs(plain.albedo[:, 0] / clean.albedo[:, 0] - 1) > 0.01)
    assert part.sum() > 0.1 * len(vertices)
    seen = np.isfinite(matched.albedo[:, 0])
    for c, name in enumerate("RGB"):
        err = {k: relative_rms(b.albedo[part, c], truth[part, c])
               for k, b in (("clean", clean), ("matched", matched), ("plain", plain))}
        whole = relative_rms(matched.albedo[seen, c], truth[seen, c])
        print(f"{name}: blended albedo RMS vs truth {whole:.4f} (all seen vertices); where view 2 "
              f"took part: clean {err['clean']:.4f}, matched {err['matched']:.4f}, plain {err['plain']:.4f}")
        assert whole < 0.045, (name, whole)
        assert err["matched"] < err["clean"] + 0.005, (name, err)
        if c != 1:  # green was not scaled
            assert err["plain"] > err["matched"] + 0.02, (name, err)
