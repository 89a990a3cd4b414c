"""Merge, mesh, export and preview (scanner mesh, the scan plan's mesh stage): an 8-view
sim turntable scan (half-size camera) meshed against the true blob, each file format read
back by a plain reader written here (struct / json / text, no project code) and by Open3D,
and the errors a user can cause, through the CLI."""

from __future__ import annotations

import json
import os
import shutil
import struct
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pytest
import yaml

from scanner.calibration.model import Calibration
from scanner.config import RigConfig
from scanner.mesh_config import MeshConfig
from scanner.meshing.merge import merge_views, statistical_inliers, voxel_average
from scanner.meshing.surface import boundary_edge_count, poisson
from scanner.pipeline import table_from_camera
from scanner.types import PointCloud, TriangleMesh
from sim.surface_truth import SurfaceTruth
from sim.world import SimWorld

from .conftest import half_size_rig_data
from .test_faults import needs_small_disk, on_small_disk, one_line_error, run_cli



def half_size_turntable(folder: Path) -> Path:
    """configs/sim-turntable.yaml (8 views, the mesh stage) with a 640x512 camera."""
    data = half_size_rig_data("sim-turntable.yaml")
    path = folder / "turntable-half.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="session")
def meshed(tmp_path_factory):
    """`scanner capture` of the 8-view turntable rig; its plan's stages end with the mesh."""
    tmp = tmp_path_factory.mktemp("meshed")
    proc = run_cli("capture", "--rig", half_size_turntable(tmp), "--out", tmp / "session",
                   "--quiet", "--no-frames", timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp / "session", proc


@pytest.fixture(scope="session")
def truth(meshed):
    m = json.loads((meshed[0] / "session.json").read_text())
    cal = Calibration.model_validate(m["calibration"])
    return SurfaceTruth(SimWorld(RigConfig.model_validate(m["rig"])), table_from_camera(cal, 0.0))


def read_ply_mesh(path: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """A plain binary PLY mesh reader: header properties, vertex records, faces (T, 3)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    assert lines[0] == "ply" and lines[1] == "format binary_little_endian 1.0"
    counts, props, element = {}, {"vertex": []}, None
    for ln in lines:
        w = ln.split()
        if w[0] == "element":
            element, counts[w[1]] = w[1], int(w[2])
        elif w[0] == "property" and element == "vertex":
            props["vertex"].append((w[2], {"float": "<f4", "uchar": "u1"}[w[1]]))
        elif w[0] == "property" and element == "face":
            assert w[1:] == ["list", "uchar", "int", "vertex_indices"]
    vert = np.frombuffer(data, np.dtype(props["vertex"]), counts["vertex"], end)
    faces = np.frombuffer(data, np.dtype([("n", "u1"), ("i", "<i4", (3,))]), counts["face"],
                          end + vert.nbytes)
    assert np.all(faces["n"] == 3) and end + vert.nbytes + faces.nbytes == len(data)
    return props, vert, faces["i"]


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A plain binary STL reader: normals (T, 3), corners (T, 3, 3)."""
    data = path.read_bytes()
    (n,) = struct.unpack_from("<I", data, 80)
    assert len(data) == 84 + 50 * n
    rec = np.frombuffer(data, np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")]), n, 84)
    return rec["n"], rec["v"]


def read_obj(path: Path) -> dict:
    """A plain OBJ reader: v, vn, vt arrays, faces as (T, 3, 3) v/vt/vn indices (1-based),
    the material library and the texture it names."""
    v, vn, vt, faces, mtllib = [], [], [], [], None
    for ln in path.read_text().splitlines():
        w = ln.split()
        if not w or w[0].startswith("#"):
            continue
        if w[0] == "v":
            v.append([float(x) for x in w[1:4]])
        elif w[0] == "vn":
            vn.append([float(x) for x in w[1:4]])
        elif w[0] == "vt":
            vt.append([float(x) for x in w[1:3]])
        elif w[0] == "f":
            faces.append([[int(i) for i in c.split("/")] for c in w[1:]])
        elif w[0] == "mtllib":
            mtllib = w[1]
    mtl = {ln.split()[0]: ln.split()[1:] for ln in (path.parent / mtllib).read_text().splitlines()
           if ln.strip() and not ln.startswith("#")}
    return {"v": np.array(v), "vn": np.array(vn), "vt": np.array(vt), "f": np.array(faces), "mtl": mtl}


def read_glb(path: Path) -> tuple[dict, bytes]:
    """A plain glTF binary reader: the JSON document and the binary chunk."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert (magic, version, length) == (0x46546C67, 2, len(data))
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    doc = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942 and 28 + jlen + blen == len(data)
    return doc, data[28 + jlen:]


def glb_accessor(doc: dict, blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {5126: "<f4", 5125: "<u4"}[acc["componentType"]]
    width = {"VEC3": 3, "VEC2": 2, "SCALAR": 1}[acc["type"]]
    arr = np.frombuffer(blob, dtype, acc["count"] * width, view["byteOffset"] + acc.get("byteOffset", 0))
    return arr.reshape(-1, width) if width > 1 else arr


def check_glb(doc: dict, blob: bytes) -> None:
    """The glTF 2.0 rules a plain reader can check: every buffer view inside the binary
    chunk and 4-byte aligned, every accessor inside its view with its min/max the data's,
    every primitive's attributes of one count with indices below it, the embedded image a
    PNG, texture coordinates in [0, 1], the material's texture and sampler present."""
    assert doc["asset"]["version"] == "2.0" and doc["buffers"] == [{"byteLength": len(blob)}]
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0 and view["byteOffset"] + view["byteLength"] <= len(blob)
    for i, acc in enumerate(doc["accessors"]):
        view = doc["bufferViews"][acc["bufferView"]]
        size = {5126: 4, 5125: 4}[acc["componentType"]] * {"VEC3": 3, "VEC2": 2, "SCALAR": 1}[acc["type"]]
        assert acc["count"] * size <= view["byteLength"]
        data = glb_accessor(doc, blob, i)
        if "min" in acc:
            np.testing.assert_array_equal(np.atleast_1d(data.min(axis=0)), np.float32(acc["min"]))
            np.testing.assert_array_equal(np.atleast_1d(data.max(axis=0)), np.float32(acc["max"]))
    for prim in doc["meshes"][0]["primitives"]:
        counts = {doc["accessors"][a]["count"] for a in prim["attributes"].values()}
        assert len(counts) == 1 and prim["mode"] == 4
        idx = glb_accessor(doc, blob, prim["indices"])
        assert len(idx) % 3 == 0 and idx.max() < counts.pop()
        if "TEXCOORD_0" in prim["attributes"]:
            uv = glb_accessor(doc, blob, prim["attributes"]["TEXCOORD_0"])
            assert np.all((uv >= 0) & (uv <= 1))
            pbr = doc["materials"][prim["material"]]["pbrMetallicRoughness"]
            tex = doc["textures"][pbr["baseColorTexture"]["index"]]
            assert doc["samplers"][tex["sampler"]]["minFilter"] in (9728, 9729)  # no mipmaps
            image = doc["images"][tex["source"]]
            view = doc["bufferViews"][image["bufferView"]]
            assert image["mimeType"] == "image/png" and "target" not in view
            assert blob[view["byteOffset"]:view["byteOffset"] + 8] == b"\x89PNG\r\n\x1a\n"


def glb_texture(doc: dict, blob: bytes, index: int = 0) -> np.ndarray:
    """The embedded image ``index`` as RGB uint8."""
    view = doc["bufferViews"][doc["images"][index]["bufferView"]]
    png = np.frombuffer(blob, np.uint8, view["byteLength"], view["byteOffset"])
    return cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


# ------------------------------------------------------------------ merge and surface units
def test_voxel_average_weights_by_confidence():
    pts = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3], [1.2, 0.1, 0.1]])
    w = np.array([3.0, 1.0, 2.0])
    means, wsum, avg = voxel_average(pts, w, 1.0, c=np.array([10.0, 50.0, 7.0]))
    np.testing.assert_allclose(means, [[0.15, 0.15, 0.15], [1.2, 0.1, 0.1]])
    np.testing.assert_allclose(wsum, [4.0, 2.0])
    np.testing.assert_allclose(avg["c"][:, 0], [20.0, 7.0])


def test_statistical_outlier_removal_drops_stray_points():
    rng = np.random.default_rng(0)
    plane = np.column_stack([rng.uniform(0, 50, 5000), rng.uniform(0, 50, 5000), rng.normal(0, 0.05, 5000)])
    stray = rng.uniform(0, 50, (20, 3)) + [0, 0, 20]  # 20 to 70 mm off the plane
    kept = statistical_inliers(np.vstack([plane, stray]), 20, 2.0)
    assert np.count_nonzero(kept >= 5000) == 0
    assert np.count_nonzero(kept < 5000) > 4800


def test_merge_orients_normals_toward_the_camera_and_estimates_missing_ones():
    """A sphere seen by two cameras on opposite sides, normals left out: the merged
    normals are fitted and face the camera that saw each point (outward)."""
    rng = np.random.default_rng(2)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = (30 * d).astype(np.float32)
    pts = pts[np.abs(pts[:, 0]) > 3]  # what a camera 500 mm away on either side sees
    view = (pts[:, 0] > 0).astype(np.int32)  # view 1 sees x > 0 from x = +500
    centres = np.array([[-500.0, 0, 0], [500.0, 0, 0]])
    merged, stats = merge_views(PointCloud(pts), view, centres, MeshConfig(voxel_mm=1.0))
    assert stats.normals_estimated and stats.points == len(merged) > 9000
    outward = np.einsum("ij,ij->i", merged.normals, merged.points) / 30
    assert np.percentile(outward, 1) > 0.95


def test_poisson_of_a_sphere_is_closed_and_on_the_surface():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(30000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    cloud = PointCloud((25 * d).astype(np.float32), normals=d.astype(np.float32))
    mesh, stats = poisson(cloud, depth=7, trim=0.0)
    r = np.linalg.norm(mesh.vertices, axis=1)
    assert np.abs(r - 25).max() < 0.15
    assert stats.closed and stats.boundary_edges == 0 == boundary_edge_count(mesh.triangles)
    o3 = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices.astype(np.float64)),
                                   o3d.utility.Vector3iVector(mesh.triangles))
    # Open3D's is_watertight adds a self-intersection test: it ran 5.5 min on this mesh and
    # said False (Poisson's marching-cubes slivers); its manifold tests are the closure here
    assert o3.is_edge_manifold(allow_boundary_edges=False) and o3.is_vertex_manifold()
    outward = np.einsum("ij,ij->i", mesh.face_normals(), mesh.vertices[mesh.triangles].mean(axis=1))
    assert np.all(outward > 0)
    # half the sphere seen: the support trim removes the guessed half
    half = cloud.points[:, 2] > 0
    cut, cut_stats = poisson(PointCloud(cloud.points[half], normals=cloud.normals[half]), 7, 0.0, 1.0)
    assert cut.vertices[:, 2].min() > -1.5 and not cut_stats.closed and cut_stats.boundary_edges > 50


# ------------------------------------------------------------------ the scan, meshed
@pytest.mark.slow
def test_capture_ends_with_the_mesh_and_reports_it(meshed):
    root, proc = meshed
    for name in ("mesh.ply", "mesh.obj", "mesh.mtl", "mesh_texture.png", "mesh.stl", "preview.png"):
        assert (root / name).is_file(), name
        assert str(root / name) in proc.stdout.replace("\n", "")
    assert not (root / "mesh.glb").exists()  # not in the plan's formats
    m = json.loads((root / "session.json").read_text())
    rec = m["mesh"]
    assert rec["config"]["method"] == "poisson" and rec["config"]["depth"] == 7
    assert rec["config"]["crop"]["min_mm"][2] == 5.0
    assert rec["surface"]["triangles"] > 50_000 and rec["merge"]["points"] > 30_000
    assert set(rec["timings"]) >= {"merge_s", "surface_s", "export_s", "preview_s"}
    assert "triangles" in proc.stdout and "merged" in proc.stdout


@pytest.mark.slow
def test_mesh_lies_on_the_true_surface(meshed, truth):
    """The brief's target: Hausdorff distance to the true surface, p99 at most 0.5 mm."""
    root, _ = meshed
    _, vert, faces = read_ply_mesh(root / "mesh.ply")
    mesh = TriangleMesh(np.stack([vert["x"], vert["y"], vert["z"]], axis=1), faces.astype(np.int32))
    to_truth = truth.mesh_to_truth(mesh)
    scan = o3d.io.read_point_cloud(str(root / "scan.ply"))
    seen = truth.truth_to_mesh(mesh, "blob", near=np.asarray(scan.points), within_mm=0.5)
    whole = truth.truth_to_mesh(mesh, "blob")
    print(f"mesh -> truth {to_truth}; truth (seen) -> mesh {seen}; truth (all) -> mesh {whole}")
    assert to_truth.p99 <= 0.5 and to_truth.mean < 0.15
    assert seen.p99 <= 1.0 and seen.mean < 0.15
    assert whole.mean < 2.0  # the unseen underside is trimmed away: open there
    # the table is cropped away: nothing of the mesh below the table top
    assert mesh.vertices[:, 2].min() > 4.0
    # triangles face outward (away from the axis, roughly)
    fn = mesh.face_normals()
    centre = mesh.vertices[mesh.triangles].mean(axis=1) - [0, 0, 55]
    assert np.mean(np.einsum("ij,ij->i", fn, centre) > 0) > 0.99


@pytest.mark.slow
def test_each_format_reads_back_plainly_and_in_open3d(meshed, tmp_path):
    root, _ = meshed
    proc = run_cli("mesh", root, "--format", "ply,obj,stl,glb", "--out", tmp_path, "--no-preview",
                   timeout=300)
    assert proc.returncode == 0, proc.stderr
    props, vert, faces = read_ply_mesh(tmp_path / "mesh.ply")
    names = [n for n, _ in props["vertex"]]
    assert names == ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"]
    v = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    n = np.stack([vert["nx"], vert["ny"], vert["nz"]], axis=1)
    rgb = np.stack([vert["red"], vert["green"], vert["blue"]], axis=1)
    assert faces.min() == 0 and faces.max() == len(v) - 1
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-4)
    assert rgb.std() > 5  # real colours, not a constant
    # STL: the same triangles, normals by the right-hand rule
    sn, corners = read_stl(tmp_path / "mesh.stl")
    assert len(corners) == len(faces)
    np.testing.assert_allclose(corners, v[faces], atol=1e-4)
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    assert np.mean(np.einsum("ij,ij->i", cross, sn) > 0) > 0.999
    # OBJ: same vertices and faces, a texture whose texels at the corners' UVs are the
    # vertex colours
    obj = read_obj(tmp_path / "mesh.obj")
    np.testing.assert_allclose(obj["v"], v, atol=1e-3)
    np.testing.assert_array_equal(obj["f"][:, :, 0] - 1, faces)
    np.testing.assert_array_equal(obj["f"][:, :, 2] - 1, faces)
    assert obj["mtl"]["map_Kd"] == ["mesh_texture.png"] and "newmtl" in obj["mtl"]
    tex = cv2.cvtColor(cv2.imread(str(tmp_path / "mesh_texture.png")), cv2.COLOR_BGR2RGB)
    uv = obj["vt"][obj["f"][:, :, 1] - 1]  # (T, 3, 2)
    assert np.all((uv > 0) & (uv < 1))
    px = np.floor(uv[..., 0] * tex.shape[1]).astype(int)
    py = np.floor((1 - uv[..., 1]) * tex.shape[0]).astype(int)
    np.testing.assert_allclose(tex[py, px].astype(int), rgb[faces].astype(int), atol=1)
    # glTF binary: the same data, three vertices a triangle (the atlas's UVs), the
    # texture the OBJ's, mm to m and the turntable axis onto +Y in the node
    doc, blob = read_glb(tmp_path / "mesh.glb")
    check_glb(doc, blob)
    (prim,) = doc["meshes"][0]["primitives"]
    assert set(prim["attributes"]) == {"POSITION", "NORMAL", "TEXCOORD_0"}  # no COLOR_0 on top
    pos = glb_accessor(doc, blob, prim["attributes"]["POSITION"])
    idx = glb_accessor(doc, blob, prim["indices"]).reshape(-1, 3)
    np.testing.assert_allclose(pos, v[faces].reshape(-1, 3), atol=1e-4)
    np.testing.assert_array_equal(idx.ravel(), np.arange(3 * len(faces)))
    np.testing.assert_allclose(glb_accessor(doc, blob, prim["attributes"]["NORMAL"]),
                               n[faces].reshape(-1, 3), atol=1e-6)
    (mat,) = doc["materials"]
    assert mat["pbrMetallicRoughness"]["metallicFactor"] == 0.0  # a matte dielectric
    gtex = glb_texture(doc, blob)
    np.testing.assert_array_equal(gtex, tex)  # one atlas for both formats
    guv = glb_accessor(doc, blob, prim["attributes"]["TEXCOORD_0"]).astype(np.float64)
    gx = np.floor(guv[:, 0] * gtex.shape[1]).astype(int)
    gy = np.floor(guv[:, 1] * gtex.shape[0]).astype(int)  # glTF's v runs down from the top row
    diff = gtex[gy, gx].astype(int) - rgb[faces].reshape(-1, 3)
    print(f"glb texture at the UVs - vertex colours: max {np.abs(diff).max()}, "
          f"RMS {np.sqrt(np.mean(diff ** 2)):.3f} grey levels over {len(diff)} corners")
    assert np.abs(diff).max() <= 1
    node = np.array(doc["nodes"][0]["matrix"]).reshape(4, 4).T  # glTF stores columns
    np.testing.assert_allclose(node[:3, :3] @ [0, 0, 1], [0, 0.001, 0], atol=1e-12)  # z up -> +Y, m
    # each opens in Open3D with the same counts
    for name in ("mesh.ply", "mesh.obj", "mesh.stl", "mesh.glb"):
        o3 = o3d.io.read_triangle_mesh(str(tmp_path / name))
        assert len(o3.triangles) == len(faces), name
    for name in ("mesh.obj", "mesh.glb"):
        o3 = o3d.io.read_triangle_mesh(str(tmp_path / name), enable_post_processing=True)
        assert o3.has_textures() and o3.has_triangle_uvs(), name  # the texture loaded too
    model = o3d.io.read_triangle_model(str(tmp_path / "mesh.glb"))
    assert model.materials[0].albedo_img is not None and model.materials[0].base_metallic == 0.0
    np.testing.assert_array_equal(np.asarray(model.materials[0].albedo_img), tex)
    m = json.loads((root / "session.json").read_text())
    assert m["mesh"]["config"]["formats"] == ["ply", "obj", "stl", "glb"]  # written there


@pytest.mark.slow
def test_preview_shows_the_object_from_four_sides(meshed):
    img = cv2.imread(str(meshed[0] / "preview.png"))
    assert img.shape == (1024, 1024, 3)
    for tile in (img[:512, :512], img[:512, 512:], img[512:, :512], img[512:, 512:]):
        drawn = np.count_nonzero(tile.min(axis=2) < 200)  # not the white background
        assert 0.05 * tile.shape[0] * tile.shape[1] < drawn < 0.6 * tile.shape[0] * tile.shape[1]


@pytest.mark.slow
def test_ball_pivoting_and_settings_are_recorded(meshed, tmp_path):
    session = shutil.copytree(meshed[0], tmp_path / "s")
    proc = run_cli("mesh", session, "--method", "ball-pivoting", "--voxel-mm", "1.0", "--format",
                   "stl", "--no-preview", timeout=300)
    assert proc.returncode == 0, proc.stderr
    rec = json.loads((session / "session.json").read_text())["mesh"]
    assert rec["config"]["method"] == "ball-pivoting" and rec["config"]["voxel_mm"] == 1.0
    assert rec["files"] == {"stl": ["mesh.stl"]} and rec["preview"] is None
    _, corners = read_stl(session / "mesh.stl")
    assert len(corners) == rec["surface"]["triangles"] > 10_000
    world = SurfaceTruth(SimWorld(RigConfig.model_validate(json.loads(
        (session / "session.json").read_text())["rig"])), table_from_camera(Calibration.model_validate(
            json.loads((session / "session.json").read_text())["calibration"]), 0.0))
    d = world.distance(corners.reshape(-1, 3)[::7])
    assert np.percentile(d, 99) < 0.8  # its vertices are merged points


# ------------------------------------------------------------------ errors a user can cause
def test_mesh_of_no_session_is_one_line(tmp_path):
    one_line_error(run_cli("mesh", tmp_path / "nothing"), 2, "no session.json")


@pytest.mark.slow
def test_mesh_errors_are_one_line(meshed, tmp_path):
    root, _ = meshed
    one_line_error(run_cli("mesh", root, "--format", "ply,fbx"), 2, "--format", "fbx")
    one_line_error(run_cli("mesh", root, "--depth", "40"), 2, "depth")
    (tmp_path / "file").write_text("")
    one_line_error(run_cli("mesh", root, "--out", tmp_path / "file"), 2, "is a file")
    # a crop that leaves nothing: no points
    bare = shutil.copytree(root, tmp_path / "bare", ignore=shutil.ignore_patterns("mesh*", "preview*"))
    m = json.loads((bare / "session.json").read_text())
    m["rig"]["scan"]["mesh"]["crop"] = {"min_mm": [500, 500, 500], "max_mm": [600, 600, 600]}
    (bare / "session.json").write_text(json.dumps(m))
    one_line_error(run_cli("mesh", bare), 2, "points are left", "crop")
    # a session whose scan.ply is gone
    (bare / "scan.ply").unlink()
    one_line_error(run_cli("mesh", bare), 2, "scan.ply", "missing")
    assert not list(bare.glob("mesh*"))


@needs_small_disk
@pytest.mark.slow
def test_mesh_on_a_read_only_session_is_one_line(meshed, tmp_path):
    src = shutil.copytree(meshed[0], tmp_path / "src", ignore=shutil.ignore_patterns("mesh*", "preview*"))
    proc, after = on_small_disk(tmp_path, ["mesh", "DISK/session", "--format", "stl"], size_kb=65536,
                                seed=src, readonly=True, timeout=300)
    one_line_error(proc, 3, "Read-only file system")
    assert not list((after / "session").glob("mesh*"))


@pytest.mark.slow
def test_no_gl_context_is_one_warning_and_the_mesh_is_still_written(meshed, tmp_path):
    session = shutil.copytree(meshed[0], tmp_path / "s", ignore=shutil.ignore_patterns("preview*"))
    env = {**os.environ, "__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent/egl.json"}
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "scanner", "mesh", str(session), "--format", "ply"],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("scanner: warning: no preview image"), proc.stderr
    assert "Traceback" not in proc.stderr and (session / "mesh.ply").is_file()
    assert not (session / "preview.png").exists()
    assert json.loads((session / "session.json").read_text())["mesh"]["preview_warning"]


def test_merge_of_a_crop_that_holds_nothing_is_empty():
    cloud = PointCloud(np.zeros((10, 3), np.float32), normals=np.tile([0, 0, 1.0], (10, 1)).astype(np.float32))
    box = {"min_mm": [5, 5, 5], "max_mm": [6, 6, 6]}
    merged, stats = merge_views(cloud, np.zeros(10, np.int32), np.array([[0, 0, 100.0]]),
                                MeshConfig(crop=box))
    assert len(merged) == 0 and stats.cropped_points == 0 and stats.input_points == 10
