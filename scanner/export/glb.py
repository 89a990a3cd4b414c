"""A triangle mesh as glTF 2.0 binary (.glb): one JSON chunk and one binary chunk with
float32 positions (mm) and normals, uint32 indices and, where the mesh has colours, the
texture atlas of the OBJ export (scanner.export.atlas) embedded as a PNG image with one
TEXCOORD_0 per vertex. The atlas gives every triangle its own cell, and glTF has one
texture coordinate per vertex, so a textured mesh's vertices are split: three per
triangle, in triangle order (3 t + corner). The atlas is sRGB-encoded as glTF's
baseColorTexture must be; no COLOR_0 then (glTF multiplies it into the base colour,
which would apply the colour twice). ``texture=False`` writes the shared vertices with
linear-light COLOR_0 instead (from the sRGB vertex colours).

glTF's units are metres with +Y up, so the one node carries the matrix that scales mm to
m and turns the scan frame's ``up`` axis (the turntable's axis; -y in a camera frame)
onto +Y; the data stay in mm as in the other formats."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from ..files import write_file_atomic
from ..types import TriangleMesh
from .atlas import atlas_png, bake_vertex_colors

GLB_MAGIC = 0x46546C67  # "glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
FLOAT, UINT = 5126, 5125  # glTF component types
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
LINEAR, CLAMP_TO_EDGE = 9729, 33071  # sampler: no mipmaps (they would mix atlas cells)
MATTE = {"metallicFactor": 0.0, "roughnessFactor": 1.0}  # a scan's default: a matte dielectric


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values 0-1 to linear light 0-1."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def gltf_from_scan(up: np.ndarray) -> np.ndarray:
    """4x4: scan frame (mm, ``up`` its vertical) -> glTF (m, +Y up)."""
    up = np.asarray(up, np.float64)
    up = up / np.linalg.norm(up)
    x = np.array([1.0, 0.0, 0.0]) - up[0] * up
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - up[1] * up
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, :3] = 0.001 * np.stack([x, up, np.cross(x, up)])
    return m


def _pad(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


def _textured_materials(materials: list[dict] | None) -> list[dict]:
    """The materials with the atlas as base colour texture: the caller's (metallic,
    roughness and extensions kept; baseColorFactor white, as the texture is the colour
    and the factor multiplies it), else one matte material."""
    out = []
    for mat in materials or [{"name": "scan", "pbrMetallicRoughness": dict(MATTE)}]:
        pbr = {**mat.get("pbrMetallicRoughness", {}), "baseColorTexture": {"index": 0, "texCoord": 0}}
        pbr["baseColorFactor"] = [1.0, 1.0, 1.0, 1.0]
        out.append({**mat, "pbrMetallicRoughness": pbr})
    return out


def write_glb(path: Path, mesh: TriangleMesh, up: tuple[float, float, float] = (0.0, 0.0, 1.0),
              materials: list[dict] | None = None, triangle_material: np.ndarray | None = None,
              texture: bool = True) -> None:
    """Write ``mesh`` at ``path`` as one .glb file, textured (the atlas) when it has
    colours and ``texture``. ``materials``: glTF material objects, ``triangle_material``
    the index of each triangle's: one primitive per material, over the same vertices
    (the extensions the materials use are declared)."""
    tri = np.asarray(mesh.triangles, np.int64)
    textured = texture and mesh.colors is not None and len(tri) > 0
    corner = tri.ravel() if textured else slice(None)  # split vertices: one per corner
    arrays: list[tuple[str, np.ndarray, int | None, str]] = [
        ("POSITION", np.asarray(mesh.vertices, "<f4")[corner], ARRAY_BUFFER, "VEC3")]
    if mesh.normals is not None:
        arrays.append(("NORMAL", np.asarray(mesh.normals, "<f4")[corner], ARRAY_BUFFER, "VEC3"))
    image = None
    if textured:
        atlas = bake_vertex_colors(tri, mesh.colors)
        arrays.append(("TEXCOORD_0", atlas.uv.reshape(-1, 2).astype("<f4"), ARRAY_BUFFER, "VEC2"))
        image = atlas_png(atlas)
        vertex_of = np.arange(3 * len(tri), dtype="<u4").reshape(-1, 3)
        materials = _textured_materials(materials)
        if triangle_material is None:
            triangle_material = np.zeros(len(tri), np.int64)
    else:
        vertex_of = tri.astype("<u4")
        if mesh.colors is not None:
            linear = srgb_to_linear(np.asarray(mesh.colors, np.float64) / 255.0)
            arrays.append(("COLOR_0", linear.astype("<f4"), ARRAY_BUFFER, "VEC3"))
        if not materials:  # glTF's default material is metallic: a scan is a matte dielectric
            materials = [{"name": "scan", "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                                                   **MATTE}}]
            triangle_material = np.zeros(len(tri), np.int64)
    if materials:
        label = np.asarray(triangle_material, np.int64)
        groups = [(k, vertex_of[label == k]) for k in range(len(materials))]
        groups = [(k, t) for k, t in groups if len(t)]
    else:
        groups = [(None, vertex_of)]
    first_index = len(arrays)
    for _k, t in groups:
        arrays.append(("indices", t.ravel(), ELEMENT_ARRAY_BUFFER, "SCALAR"))
    blob, views, accessors = b"", [], []
    for name, data, target, kind in arrays:
        raw = np.ascontiguousarray(data).tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw), "target": target})
        acc = {"bufferView": len(views) - 1, "componentType": UINT if name == "indices" else FLOAT,
               "count": int(len(data)), "type": kind}
        if len(data):  # bounds of every accessor (POSITION's are required)
            lo, hi = data.min(axis=0), data.max(axis=0)
            cast = int if name == "indices" else float
            acc["min"] = [cast(v) for v in np.atleast_1d(lo)]
            acc["max"] = [cast(v) for v in np.atleast_1d(hi)]
        accessors.append(acc)
        blob = _pad(blob + raw, b"\0")
    attributes = {name: i for i, (name, *_rest) in enumerate(arrays) if name != "indices"}
    doc = {
        "asset": {"version": "2.0", "generator": "scanner"},
        "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "scan", "mesh": 0,
                   "matrix": [float(v) for v in gltf_from_scan(np.asarray(up)).T.ravel()]}],
        "meshes": [{"name": "scan", "primitives": [
            {"attributes": attributes, "indices": first_index + i, "mode": 4,
             **({"material": k} if k is not None else {})} for i, (k, _t) in enumerate(groups)]}],
    }
    if image is not None:  # the PNG in the same buffer, a view of its own (no target)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(image)})
        blob = _pad(blob + image, b"\0")
        doc["images"] = [{"name": "atlas", "bufferView": len(views) - 1, "mimeType": "image/png"}]
        doc["samplers"] = [{"magFilter": LINEAR, "minFilter": LINEAR,
                            "wrapS": CLAMP_TO_EDGE, "wrapT": CLAMP_TO_EDGE}]
        doc["textures"] = [{"sampler": 0, "source": 0}]
    doc["buffers"] = [{"byteLength": len(blob)}]
    doc["bufferViews"], doc["accessors"] = views, accessors
    if materials:
        doc["materials"] = materials
        used = sorted({e for mat in materials for e in mat.get("extensions", {})})
        if used:
            doc["extensionsUsed"] = used
    text = _pad(json.dumps(doc, separators=(",", ":")).encode("utf-8"), b" ")
    total = 12 + 8 + len(text) + 8 + len(blob)
    write_file_atomic(Path(path), struct.pack("<III", GLB_MAGIC, 2, total),
                      struct.pack("<II", len(text), CHUNK_JSON), text,
                      struct.pack("<II", len(blob), CHUNK_BIN), blob)
