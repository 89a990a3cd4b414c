"""Reflectance (scanner.appearance: Lambert + Blinn-Phong per material region) and the
photometric check: the fit on synthetic observations, the region split, the ray cast
against analytic geometry, the glTF material, and end to end through ``scanner capture``
(stages: [mesh, brdf]) on a glossy sim sphere (issue 14's BRDF targets) and on the sim
turntable object (the photometric target), half-size cameras; the errors a user can
cause, through the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from scanner.appearance.brdf import (Material, Observations, fit_material, gltf_material,
                                     roughness_from_shininess)
from scanner.appearance.material_regions import (crease_spread, merge_patches, normal_spread,
                                                 patches, segment)
from scanner.appearance.view_cast import vertex_normals
from scanner.appearance.photometric import Lighting, compare, error_image, render_white
from scanner.appearance.view_cast import MeshCaster
from scanner.config import ScanPlan
from scanner.export.glb import write_glb
from scanner.optics import Lens
from scanner.types import TriangleMesh

from .conftest import CONFIGS, half_size_rig_data
from .test_faults import one_line_error, run_cli
from .test_mesh import glb_accessor, read_glb

K = 230.0 * 0.98 * 650.0**2  # the sim rig's scale: white minus black of albedo 1 at 650 mm, at 1 mm
SPHERE = {"albedo": 0.5, "strength": 0.3, "shininess": 40.0}


def synthetic(n: int, albedo: float, specular: float, shininess: float | None, seed: int = 0,
              noise_dn: float = 2.4) -> Observations:
    """Observations of one material under random geometry, with the sim camera's noise."""
    rng = np.random.default_rng(seed)
    cos_l = rng.uniform(0.2, 1.0, n)
    theta_h = np.abs(rng.normal(0.0, 0.35, n))  # many near the lobe's peak
    cos_h = np.cos(np.minimum(theta_h, np.pi / 2))
    d = rng.uniform(600.0, 700.0, n)
    shade = albedo * cos_l + (specular * cos_h**shininess if shininess else 0.0)
    value = K / d**2 * shade + rng.normal(0.0, noise_dn, n)
    return Observations(value, d, cos_l, cos_h, rng.integers(0, 100, n))


# ------------------------------------------------------------------ units
def test_fit_recovers_a_blinn_phong_material_from_noisy_observations():
    m = fit_material(synthetic(20_000, 0.5, 0.3, 40.0), K)
    print(m)
    assert abs(m.albedo / 0.5 - 1) < 0.01
    assert abs(m.specular / 0.3 - 1) < 0.03
    assert abs(m.shininess / 40.0 - 1) < 0.05
    assert 2.2 < m.rms_dn < 2.6 and m.highlight_observations > 1000


def test_a_matte_material_gets_no_lobe():
    m = fit_material(synthetic(20_000, 0.75, 0.0, None, seed=1), K)
    assert m.shininess is None and m.specular == 0.0 and m.highlight_observations == 0
    assert abs(m.albedo / 0.75 - 1) < 0.005


def test_regions_split_by_albedo_and_fill_unseen_vertices():
    # a strip of triangles: the first half of the vertices dark, the rest light
    v = 200
    tri = np.array([[i, i + 1, i + 2] for i in range(v - 2)], np.int32)
    rng = np.random.default_rng(2)
    albedo = np.where(np.arange(v) < 100, 0.3, 0.7) + rng.normal(0, 0.01, v)
    albedo[[10, 150]] = np.nan  # never observed
    reg = segment(albedo, tri, max_regions=4, contrast=0.15)
    assert reg.count == 2 and 0.3 < reg.thresholds[0] < 0.7
    assert np.all(reg.vertex_label[:100] == 0) and np.all(reg.vertex_label[100:] == 1)
    assert np.all(reg.triangle_label[:95] == 0) and np.all(reg.triangle_label[105:] == 1)
    one = segment(0.5 + rng.normal(0, 0.02, v), tri, max_regions=4, contrast=0.15)
    assert one.count == 1 and np.all(one.vertex_label == 0)


def _grid_mesh(surface, n: int = 81, half: float = 20.0) -> TriangleMesh:
    """A height field z = surface(x, y) over a square, 0.5 mm grid steps at the defaults."""
    xs = np.linspace(-half, half, n)
    gx, gy = np.meshgrid(xs, xs)
    verts = np.stack([gx.ravel(), gy.ravel(), surface(gx, gy).ravel()], axis=1)
    a = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    tri = np.concatenate([np.stack([a, a + 1, a + n], 1), np.stack([a + 1, a + n + 1, a + n], 1)])
    return TriangleMesh(verts.astype(np.float32), tri.astype(np.int32))


def test_normal_spread_finds_creases_not_curvature():
    """A roof (two planes, normals 60 degrees apart) is cut along its ridge into two
    patches; a sphere cap of radius 20 mm (curvature, no crease) stays one."""
    roof = _grid_mesh(lambda x, y: -np.abs(x) * np.tan(np.radians(30)))
    spread = normal_spread(roof.vertices, roof.triangles, vertex_normals(roof), 1.5)
    x = roof.vertices[:, 0]
    assert spread[np.abs(x) < 0.3].min() > crease_spread(50.0)  # the ridge: 1 - cos 30 = 0.134
    assert spread[np.abs(x) > 5].max() < 1e-6  # the planes
    crease = spread > crease_spread(40.0)
    assert 0.5 < np.abs(x[crease]).max() < 3.0  # a band a few mm wide along the ridge
    part = patches(np.zeros(len(x), np.int64), roof.triangles, crease, 100)
    assert part.max() == 1 and np.all(part[x < -0.3] == part[x < -0.3][0])
    assert np.all(part[x > 0.3] != part[x < -0.3][0])
    cap = _grid_mesh(lambda x, y: np.sqrt(20.0**2 - x**2 - y**2), half=10.0, n=41)
    spread = normal_spread(cap.vertices, cap.triangles, vertex_normals(cap), 1.5)
    inner = np.hypot(cap.vertices[:, 0], cap.vertices[:, 1]) < 7
    assert spread[inner].max() < 0.25 * crease_spread(40.0)
    part = patches(np.zeros(len(cap.vertices), np.int64), cap.triangles,
                   spread > crease_spread(40.0), 100)
    assert part.max() == 0


def test_patches_of_one_albedo_merge_by_their_lobes():
    """Three patches of one albedo: two glossy alike, one matte. Albedo cannot tell them
    apart; the fits can: the glossy two merge, the matte one stays apart."""
    a = synthetic(8000, 0.5, 0.3, 40.0, seed=3)
    b = synthetic(8000, 0.5, 0.3, 40.0, seed=4)
    c = synthetic(8000, 0.5, 0.0, None, seed=5)
    obs = Observations.concatenate([a, b, c])
    patch = np.repeat([0, 1, 2], 8000)
    region = merge_patches(obs, patch, 3, K, tolerance=0.1, max_regions=4)
    assert region[0] == region[1] != region[2]
    glossy = fit_material(obs.subset(region[patch] == region[0]), K)
    matte = fit_material(obs.subset(region[patch] == region[2]), K)
    assert abs(glossy.specular / 0.3 - 1) < 0.03 and matte.shininess is None
    pooled = fit_material(obs, K)  # what albedo alone gives: one lobe for both
    assert abs(pooled.specular / 0.3 - 1) > 0.2
    # more patches than regions allowed: the cheapest pair merges anyway
    assert merge_patches(obs, patch, 3, K, tolerance=0.1, max_regions=1).max() == 0


def _plane(z: float, half: float, step: float = 20.0) -> TriangleMesh:
    """A square grid facing the camera (normal -z), triangles counter-clockwise from it."""
    xs = np.arange(-half, half + 1e-9, step)
    gx, gy = np.meshgrid(xs, xs)
    verts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)
    n = len(xs)
    tri = []
    for r in range(n - 1):
        for c in range(n - 1):
            a = r * n + c
            tri += [[a, a + n, a + 1], [a + 1, a + n, a + n + 1]]
    return TriangleMesh(verts.astype(np.float32), np.array(tri, np.int32))


def test_view_cast_of_a_plane_and_its_shadow():
    """Distances, cosines and the shadow of an occluder against the analytic values."""
    lens = Lens.from_params((160, 120), 200.0, 200.0, 79.5, 59.5, [0.0] * 5)
    wall = _plane(600.0, 300.0)
    blocker = _plane(300.0, 20.0, step=40.0)  # a 40 mm square halfway to the projector
    both = TriangleMesh(np.vstack([wall.vertices, blocker.vertices]),
                        np.vstack([wall.triangles, blocker.triangles + len(wall.vertices)]))
    proj_from_cam = np.eye(4)
    proj_from_cam[:3, 3] = [-100.0, 0.0, 0.0]  # projector centre at x = +100 mm
    geom = MeshCaster(wall).view(lens, np.eye(4), proj_from_cam)
    row, col = 60, 80  # near the optical axis: the wall point (0.125, 0.125, 600)
    p = geom.points[row, col]
    assert np.allclose(p, [(col - 79.5) * 3, (row - 59.5) * 3, 600.0], atol=1e-3)
    to_l = np.array([100.0, 0.0, 0.0]) - p
    assert geom.light_mm[row, col] == pytest.approx(np.linalg.norm(to_l), rel=1e-6)
    assert geom.cos_light[row, col] == pytest.approx(-to_l[2] / np.linalg.norm(to_l), rel=1e-5)
    half = to_l / np.linalg.norm(to_l) - p / np.linalg.norm(p)
    assert geom.cos_half[row, col] == pytest.approx(-half[2] / np.linalg.norm(half), rel=1e-5)
    assert np.allclose(geom.normals[row, col], [0, 0, -1], atol=1e-6) and geom.lit.all()
    shadowed = MeshCaster(both).view(lens, np.eye(4), proj_from_cam)
    # the blocker (x, y in +-20 at z 300) shadows wall points whose ray to (100, 0, 0)
    # crosses z = 300 inside it: x in -140..-60 and y in -40..40 on the wall
    hits_wall = shadowed.points[:, :, 2] > 599
    x, y = shadowed.points[:, :, 0], shadowed.points[:, :, 1]
    inside = hits_wall & (np.abs(x + 100) < 38) & (np.abs(y) < 38)
    outside = hits_wall & ((np.abs(x + 100) > 42) | (np.abs(y) > 42))
    assert inside.sum() > 50 and not shadowed.lit[inside].any() and shadowed.lit[outside].all()
    # rendered: ambient only in the shadow, the model's shade elsewhere
    mat = Material(0.6, 0.0, None, 0, 0, 0.0)
    img = render_white(shadowed, [mat], np.zeros(len(both.triangles), np.int64), K,
                       Lighting(0.02, 5.0))
    r, c = 60, 140  # on the wall, lit
    d = shadowed.light_mm[r, c]
    assert img[inside] == pytest.approx(0.6 * 5.0)
    assert img[r, c] == pytest.approx(1.02 * K / d**2 * 0.6 * shadowed.cos_light[r, c] + 3.0)
    cmp = compare(img, img + 2.0, hits_wall)
    assert cmp.rms_dn == pytest.approx(2.0) and cmp.pixels == hits_wall.sum()
    rgb = error_image(cmp.error, 4.0)
    assert tuple(rgb[r, c]) == (255, 128, 128) and tuple(rgb[~hits_wall][0]) == (0, 0, 0)


def test_gltf_material_and_primitives_per_region(tmp_path):
    glossy = Material(0.5, 0.3, 40.0, 100, 10, 2.0)
    matte = Material(0.7, 0.0, None, 100, 0, 2.0)
    r = roughness_from_shininess(40.0)
    assert r == pytest.approx((2 / 42) ** 0.25) and roughness_from_shininess(None) == 1.0
    g = gltf_material(glossy)
    f0 = 0.3 * 4 * r**4
    ior = g["extensions"]["KHR_materials_ior"]["ior"]
    assert ((ior - 1) / (ior + 1)) ** 2 == pytest.approx(f0)
    assert g["baseColorFactor"] == [0.5, 0.5, 0.5, 1.0] and g["metallicFactor"] == 0.0
    assert gltf_material(matte)["extensions"] == {"KHR_materials_specular": {"specularFactor": 0.0}}
    mesh = _plane(0.0, 40.0)
    label = np.arange(len(mesh.triangles)) % 2
    mats = [{"name": f"region-{k}", "pbrMetallicRoughness": {"roughnessFactor": 0.5},
             "extensions": gltf_material(m)["extensions"]} for k, m in enumerate((glossy, matte))]
    write_glb(tmp_path / "m.glb", mesh, materials=mats, triangle_material=label)
    doc, blob = read_glb(tmp_path / "m.glb")
    prims = doc["meshes"][0]["primitives"]
    assert [p["material"] for p in prims] == [0, 1] and len(doc["materials"]) == 2
    assert doc["extensionsUsed"] == ["KHR_materials_ior", "KHR_materials_specular"]
    for k, p in enumerate(prims):
        idx = glb_accessor(doc, blob, p["indices"]).reshape(-1, 3)
        assert np.array_equal(idx, mesh.triangles[label == k])


def test_stage_order_is_checked():
    assert ScanPlan.model_validate({"stages": ["register", "mesh", "brdf"]}).stages[-1] == "brdf"
    for bad in (["brdf"], ["brdf", "mesh"], ["mesh", "register", "brdf"]):
        with pytest.raises(ValueError, match="stages"):
            ScanPlan.model_validate({"stages": bad})


# ------------------------------------------------------------------ end to end
def _half_size(name: str) -> dict:
    """``configs/NAME`` at half size whose scan ends with the mesh (PLY only) and brdf."""
    data = half_size_rig_data(name)
    data["scan"]["stages"] = ["mesh", "brdf"]
    data["scan"]["mesh"]["formats"] = ["ply"]
    data["scan"]["mesh"]["preview"] = False
    return data


def _capture(folder: Path, data: dict) -> tuple[Path, str]:
    rig = folder / "rig.yaml"
    rig.write_text(yaml.safe_dump(data, sort_keys=False))
    proc = run_cli("capture", "--rig", rig, "--out", folder / "session", "--quiet", timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return folder / "session", proc.stdout


BALL_CENTRE = np.array([5.0, -8.0, 610.0])  # camera frame at table angle 0, mm
CAP_CENTRE = np.array([5.0, -53.0, 610.0])  # the matte cap: radius 20, 45 mm above the ball's centre


def two_balls() -> dict:
    """The sphere scene: a glossy ball (albedo 0.5, lobe 0.3, shininess 40, radius 35 mm)
    with a matte cap of the same albedo on top (radius 20, sunk 10 mm into it: the two
    meet along a groove), on the turntable, 4 views at half size. Albedo alone cannot
    tell the two materials apart."""
    data = _half_size("sim-turntable.yaml")
    data["scan"]["angles_deg"] = [0.0, 90.0, 180.0, 270.0]
    data["scene"]["objects"][0] = {
        "name": "ball", "kind": "sphere", "radius_mm": 35.0, "albedo": SPHERE["albedo"],
        "on_turntable": True, "pose": {"translation_mm": BALL_CENTRE.tolist()},
        "specular": {"strength": SPHERE["strength"], "shininess": SPHERE["shininess"]}}
    data["scene"]["objects"].insert(1, {
        "name": "cap", "kind": "sphere", "radius_mm": 20.0, "albedo": SPHERE["albedo"],
        "on_turntable": True, "pose": {"translation_mm": CAP_CENTRE.tolist()}})
    data["scene"].pop("set_poses", None)  # they place the blob, which the balls replace
    return data


@pytest.fixture(scope="module")
def sphere(tmp_path_factory):
    """The two-ball scene captured, meshed and fitted (``two_balls``)."""
    return _capture(tmp_path_factory.mktemp("sphere"), two_balls())


def _region_bodies(root: Path, regions: int) -> list[np.ndarray]:
    """Per region of mesh.glb, the share of its vertices nearest the ball and nearest the
    cap (the true spheres placed in the scan frame, the turntable frame of view 0)."""
    from scanner.calibration.model import Calibration
    from scanner.pipeline import table_from_camera

    cal = Calibration.model_validate(json.loads((root / "session.json").read_text())["calibration"])
    t = table_from_camera(cal, 0.0)
    centres = [c @ t[:3, :3].T + t[:3, 3] for c in (BALL_CENTRE, CAP_CENTRE)]
    doc, blob = read_glb(root / "mesh.glb")
    prims = doc["meshes"][0]["primitives"]
    assert len(prims) == regions
    out = []
    for p in prims:
        v = glb_accessor(doc, blob, p["attributes"]["POSITION"])
        used = v[np.unique(glb_accessor(doc, blob, p["indices"]))].astype(np.float64)
        off = np.stack([np.abs(np.linalg.norm(used - c, axis=1) - r)
                        for c, r in zip(centres, (35.0, 20.0))], axis=1)
        out.append(np.bincount(np.argmin(off, axis=1), minlength=2) / len(used))
    return out


@pytest.mark.slow
def test_brdf_of_a_glossy_ball_and_a_matte_cap(sphere):
    """Issue 14: the glossy ball's diffuse albedo within 5 %, specular within 10 %,
    exponent within 20 %; the matte cap, of the same albedo, a region of its own (the
    normals cut the surface at the groove, the lobes keep the two apart), matte, its
    albedo within 5 %; the held-out view within 3 grey levels RMS."""
    root, stdout = sphere
    report = json.loads((root / "brdf.json").read_text())
    print(json.dumps([{k: v for k, v in r.items() if k != "gltf"} for r in report["regions"]], indent=1),
          report["photometric"], report["patches"])
    glossy, matte = sorted(report["regions"], key=lambda r: r["shininess"] is None)
    assert abs(glossy["albedo"] / SPHERE["albedo"] - 1) <= 0.05
    assert abs(glossy["specular"] / SPHERE["strength"] - 1) <= 0.10
    assert abs(glossy["shininess"] / SPHERE["shininess"] - 1) <= 0.20
    assert glossy["highlight_observations"] > 500
    assert matte["shininess"] is None and abs(matte["albedo"] / SPHERE["albedo"] - 1) <= 0.05
    assert report["patches"] == 2  # the groove cuts the surface in two; their lobes keep them apart
    shares = _region_bodies(root, 2)
    assert shares[glossy["index"]][0] > 0.95 and shares[matte["index"]][1] > 0.95
    assert report["radiometric_scale"]["K_dn_mm2"] == pytest.approx(K)
    assert report["fitted_views"] == [0, 1, 2] and report["photometric"]["view"] == 3
    assert report["photometric"]["rms_dn"] <= 3.0
    rec = json.loads((root / "session.json").read_text())["brdf"]
    assert rec["regions"][glossy["index"]]["shininess"] == glossy["shininess"]
    assert "total_s" in rec["timings"]
    assert "region 0: albedo" in stdout and "photometric check, held-out view 3" in stdout
    doc, _ = read_glb(root / "mesh.glb")
    # colour: white (the mesh's colours are shaded grey levels): the regions' albedo is the
    # base colour, no texture
    assert "images" not in doc and "COLOR_0" not in doc["meshes"][0]["primitives"][0]["attributes"]
    for r in report["regions"]:
        assert doc["materials"][r["index"]]["pbrMetallicRoughness"]["baseColorFactor"] == pytest.approx(
            [r["albedo"]] * 3 + [1.0])
    mat = doc["materials"][glossy["index"]]
    assert mat["pbrMetallicRoughness"]["roughnessFactor"] == pytest.approx(
        roughness_from_shininess(glossy["shininess"]))
    assert mat["extras"]["blinn_phong"]["specular"] == glossy["specular"]
    assert doc["materials"][matte["index"]]["extensions"] == {
        "KHR_materials_specular": {"specularFactor": 0.0}}
    err = cv2.imread(str(root / "photometric-error.png"))
    assert err.shape == (512, 640, 3) and (err.sum(axis=2) > 0).sum() == report["photometric"]["pixels"]


@pytest.mark.slow
def test_regions_by_albedo_alone_mix_the_ball_and_the_cap(sphere, tmp_path):
    """Without the normals (crease_deg 0) albedo cannot separate the two materials: the
    cap shares the ball's lobe, and its held-out view shows a highlight it has not."""
    from scanner.brdf_session import brdf_session

    root, _ = sphere
    copy = tmp_path / "albedo-only"
    shutil.copytree(root, copy)
    result = brdf_session(copy, {"crease_deg": 0})
    regions = result.record["regions"]
    print(regions, result.record["photometric"])
    shares = _region_bodies(copy, len(regions))
    cap = max(range(len(regions)), key=lambda r: shares[r][1] * regions[r]["vertices"])
    assert shares[cap][0] > 0.5 and regions[cap]["shininess"] is not None  # mostly ball, glossy
    both = json.loads((root / "brdf.json").read_text())["photometric"]
    assert result.record["photometric"]["rms_dn"] > 2 * both["rms_dn"]


@pytest.mark.slow
def test_photometric_check_on_the_glossy_turntable_object(tmp_path_factory):
    """Issue 14: the held-out view of the glossy sim turntable blob (albedo 0.75, lobe 0.25,
    shininess 30, shaded smooth) rendered from the fit within 3 grey levels RMS of its
    white frame (the sensor's noise alone is 2.44 there); one material region on the one
    smooth body, its parameters near the truth."""
    data = _half_size("sim-turntable-glossy.yaml")
    root, stdout = _capture(tmp_path_factory.mktemp("turntable"), data)
    report = json.loads((root / "brdf.json").read_text())
    print(json.dumps(report["regions"], indent=1), report["photometric"], report["lighting"])
    ph = report["photometric"]
    assert ph["held_out"] and ph["view"] == 7 and ph["pixels"] > 12_000
    assert ph["rms_dn"] <= 3.0 and abs(ph["mean_dn"]) < 0.5
    (reg,) = report["regions"]
    assert report["patches"] == 1  # no crease on the blob
    assert abs(reg["albedo"] / 0.75 - 1) <= 0.02
    assert abs(reg["specular"] / 0.25 - 1) <= 0.05 and abs(reg["shininess"] / 30.0 - 1) <= 0.10
    light = report["lighting"]  # black level 0.02, ambient 0.03 of white (230 grey levels)
    assert abs(light["black_ratio"] / (0.02 / 0.98) - 1) < 0.2
    assert abs(light["ambient_dn_per_albedo"] / (0.03 * 230) - 1) < 0.2


@pytest.mark.slow
def test_brdf_errors_are_one_line(sphere, tmp_path):
    root, _ = sphere
    one_line_error(run_cli("brdf", tmp_path / "nothing"), 2, "not a scan session folder")
    one_line_error(run_cli("brdf", root, "--holdout-view", "9"), 2, "holdout_view", "0, 1, 2, 3")
    one_line_error(run_cli("brdf", root, "--max-regions", "0"), 2, "max_regions")
    one_line_error(run_cli("brdf", root, "--crease-deg", "-5"), 2, "crease_deg")
    one_line_error(run_cli("brdf", root, "--reference-dn", "200"), 2, "--reference-mm")
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    (copy / "mesh.ply").unlink()
    one_line_error(run_cli("brdf", copy), 2, "no mesh.ply", "scanner mesh")
    m = json.loads((copy / "session.json").read_text())
    m["save_frames"] = False
    (copy / "session.json").write_text(json.dumps(m))
    one_line_error(run_cli("brdf", copy), 2, "--no-frames")
    # a given radiometric scale is used as given: half the brightness, twice the albedo
    again = tmp_path / "again"
    shutil.copytree(root, again)
    proc = run_cli("brdf", again, "--reference-dn", str(230 * 0.98 / 2), "--reference-mm", "650")
    assert proc.returncode == 0, proc.stderr
    reg = json.loads((again / "brdf.json").read_text())["regions"][0]
    assert abs(reg["albedo"] / (2 * SPHERE["albedo"]) - 1) <= 0.05


def test_the_shipped_glossy_turntable_rig():
    from scanner import load_rig

    rig = load_rig(CONFIGS / "sim-turntable-glossy.yaml")
    assert rig.scan.stages == ["mesh", "brdf"] and rig.scan.brdf.holdout_view == 7
    blob = rig.scene.objects[0]
    assert blob.specular.strength == 0.25 and blob.specular.shininess == 30.0
    assert blob.shading == "smooth" and rig.scan.brdf.crease_deg == 40.0
