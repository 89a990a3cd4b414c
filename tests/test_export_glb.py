"""glTF binary with the texture atlas (issue 14, scanner.export.glb): a small coloured
sphere written as .glb, read back by the plain reader of tests/test_mesh.py (struct /
json, no project code) and by Open3D; the texture's colours against the vertex colours
at the corners and inside the triangles; BRDF materials keep their parameters; and the
untextured layout (shared vertices, linear COLOR_0) where asked."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from scanner.export.glb import srgb_to_linear, write_glb
from scanner.model_files import read_model
from scanner.types import TriangleMesh

from .test_mesh import check_glb, glb_accessor, glb_texture, read_glb


def sphere(resolution: int = 12) -> TriangleMesh:
    """A 20 mm sphere whose vertex colours vary smoothly (a colour per direction)."""
    s = o3d.geometry.TriangleMesh.create_sphere(radius=20.0, resolution=resolution)
    s.compute_vertex_normals()
    n = np.asarray(s.vertex_normals)
    rgb = np.rint(127.5 + 120 * n).astype(np.uint8)
    return TriangleMesh(np.asarray(s.vertices, np.float32) + np.float32([5, -3, 60]),
                        np.asarray(s.triangles, np.int32), n.astype(np.float32), rgb)


def bilinear(tex: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """glTF's LINEAR sampling of an (H, W, 3) image at UVs (N, 2) (v down, texel centres
    at (i + 0.5) / W)."""
    h, w = tex.shape[:2]
    x, y = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    t = tex.astype(np.float64)
    at = lambda yy, xx: t[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]  # noqa: E731
    return ((1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x0 + 1))
            + fy * ((1 - fx) * at(y0 + 1, x0) + fx * at(y0 + 1, x0 + 1)))


def test_textured_glb_is_valid_and_its_texture_is_the_vertex_colours(tmp_path):
    mesh = sphere()
    write_glb(tmp_path / "s.glb", mesh)
    doc, blob = read_glb(tmp_path / "s.glb")
    check_glb(doc, blob)
    (prim,) = doc["meshes"][0]["primitives"]
    att = prim["attributes"]
    assert set(att) == {"POSITION", "NORMAL", "TEXCOORD_0"}
    t = len(mesh.triangles)
    assert doc["accessors"][att["TEXCOORD_0"]]["count"] == 3 * t
    pos = glb_accessor(doc, blob, att["POSITION"])
    np.testing.assert_array_equal(pos, mesh.vertices[mesh.triangles].reshape(-1, 3))
    (mat,) = doc["materials"]
    pbr = mat["pbrMetallicRoughness"]
    assert pbr["baseColorTexture"] == {"index": 0, "texCoord": 0} and pbr["baseColorFactor"] == [1, 1, 1, 1]
    assert (pbr["metallicFactor"], pbr["roughnessFactor"]) == (0.0, 1.0)
    tex = glb_texture(doc, blob)
    uv = glb_accessor(doc, blob, att["TEXCOORD_0"]).astype(np.float64)
    corner_rgb = mesh.colors[mesh.triangles].reshape(-1, 3).astype(np.float64)
    # at the corners: the vertex colours (each corner on a texel centre; float32 UVs)
    np.testing.assert_allclose(bilinear(tex, uv), corner_rgb, atol=0.01)
    # inside the triangles, sampled as a viewer does: the colours interpolated from the
    # corners, as vertex colours would be drawn
    rng = np.random.default_rng(1)
    b = rng.dirichlet([1, 1, 1], t)  # (T, 3) a point in each triangle
    inner_uv = np.einsum("tk,tkc->tc", b, uv.reshape(t, 3, 2))
    want = np.einsum("tk,tkc->tc", b, corner_rgb.reshape(t, 3, 3))
    err = bilinear(tex, inner_uv) - want
    rms = float(np.sqrt(np.mean(err**2)))
    print(f"texture inside the triangles - interpolated vertex colours: RMS {rms:.2f}, "
          f"max {np.abs(err).max():.1f} grey levels ({t} triangles, 4 x 4 texel cells)")
    assert rms < 1.5 and np.abs(err).max() < 6  # measured: RMS 0.40, max 2.3


def test_open3d_reads_the_texture_and_the_material(tmp_path):
    mesh = sphere()
    write_glb(tmp_path / "s.glb", mesh)
    doc, blob = read_glb(tmp_path / "s.glb")
    model = o3d.io.read_triangle_model(str(tmp_path / "s.glb"))
    (mat,) = model.materials
    assert mat.base_metallic == 0.0 and mat.base_roughness == 1.0
    np.testing.assert_array_equal(np.asarray(mat.albedo_img), glb_texture(doc, blob))
    o3 = o3d.io.read_triangle_mesh(str(tmp_path / "s.glb"), enable_post_processing=True)
    assert o3.has_textures() and o3.has_triangle_uvs() and not o3.has_vertex_colors()
    assert len(o3.triangles) == len(mesh.triangles) and len(o3.vertices) == 3 * len(mesh.triangles)
    # the project's reader (scanner view) takes the texture's colours at the corners
    back = read_model(tmp_path / "s.glb")
    np.testing.assert_array_equal(back.colors, mesh.colors[mesh.triangles].reshape(-1, 3))


def test_brdf_materials_keep_their_parameters_with_the_texture(tmp_path):
    mesh = sphere()
    label = (mesh.vertices[mesh.triangles].mean(axis=1)[:, 2] > 60).astype(np.int64)
    mats = [{"name": "region-0", "pbrMetallicRoughness": {"baseColorFactor": [0.7, 0.7, 0.7, 1.0],
                                                          "metallicFactor": 0.0, "roughnessFactor": 0.4},
             "extensions": {"KHR_materials_ior": {"ior": 1.6}}},
            {"name": "region-1", "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 1.0},
             "extensions": {"KHR_materials_specular": {"specularFactor": 0.0}}}]
    write_glb(tmp_path / "m.glb", mesh, materials=mats, triangle_material=label)
    doc, blob = read_glb(tmp_path / "m.glb")
    check_glb(doc, blob)
    prims = doc["meshes"][0]["primitives"]
    assert [p["material"] for p in prims] == [0, 1]
    assert doc["extensionsUsed"] == ["KHR_materials_ior", "KHR_materials_specular"]
    got = doc["materials"]
    assert [m["pbrMetallicRoughness"]["roughnessFactor"] for m in got] == [0.4, 1.0]
    assert got[0]["extensions"] == mats[0]["extensions"] and got[1]["name"] == "region-1"
    for m in got:  # the texture is the colour: a factor would multiply it in again
        assert m["pbrMetallicRoughness"]["baseColorTexture"]["index"] == 0
        assert m["pbrMetallicRoughness"]["baseColorFactor"] == [1.0, 1.0, 1.0, 1.0]
    for k, p in enumerate(prims):  # each region's triangles, by their split corners
        idx = glb_accessor(doc, blob, p["indices"]).reshape(-1, 3)
        np.testing.assert_array_equal(idx // 3, np.flatnonzero(label == k)[:, None].repeat(3, 1))
        np.testing.assert_array_equal(idx % 3, np.tile([0, 1, 2], (len(idx), 1)))


def test_untextured_glb_shares_vertices_with_linear_colours(tmp_path):
    mesh = sphere()
    write_glb(tmp_path / "v.glb", mesh, texture=False)
    doc, blob = read_glb(tmp_path / "v.glb")
    check_glb(doc, blob)
    (prim,) = doc["meshes"][0]["primitives"]
    assert "images" not in doc and "TEXCOORD_0" not in prim["attributes"]
    np.testing.assert_array_equal(glb_accessor(doc, blob, prim["indices"]).reshape(-1, 3), mesh.triangles)
    colour = glb_accessor(doc, blob, prim["attributes"]["COLOR_0"])
    np.testing.assert_allclose(colour, srgb_to_linear(mesh.colors / 255.0), atol=1e-6)
    assert srgb_to_linear(np.array([0.5]))[0] == pytest.approx(0.2140, abs=1e-4)
    # no colours: neither texture nor COLOR_0
    write_glb(tmp_path / "g.glb", TriangleMesh(mesh.vertices, mesh.triangles, mesh.normals))
    doc, blob = read_glb(tmp_path / "g.glb")
    check_glb(doc, blob)
    assert set(doc["meshes"][0]["primitives"][0]["attributes"]) == {"POSITION", "NORMAL"}
    # either way one matte white material (glTF's default, no material, is a metal), which
    # COLOR_0 multiplies
    for name in ("v.glb", "g.glb"):
        doc, _ = read_glb(tmp_path / name)
        (prim,) = doc["meshes"][0]["primitives"]
        assert doc["materials"] == [{"name": "scan", "pbrMetallicRoughness": {
            "baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0, "roughnessFactor": 1.0}}]
        assert prim["material"] == 0
