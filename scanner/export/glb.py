"""A triangle mesh as glTF 2.0 binary (.glb): one JSON chunk and one binary chunk with
float32 positions (mm) and normals, float32 linear RGB vertex colours (COLOR_0, from
the sRGB vertex colours) and uint32 indices. glTF's units are metres with +Y up, so the
one node carries the matrix that scales mm to m and turns the scan frame's ``up`` axis
(the turntable's axis; -y in a camera frame) onto +Y; the data stay in mm as in the
other formats."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from ..files import write_file_atomic
from ..types import TriangleMesh

GLB_MAGIC = 0x46546C67  # "glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
FLOAT, UINT = 5126, 5125  # glTF component types
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963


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


def write_glb(path: Path, mesh: TriangleMesh, up: tuple[float, float, float] = (0.0, 0.0, 1.0),
              materials: list[dict] | None = None, triangle_material: np.ndarray | None = None) -> None:
    """Write ``mesh`` at ``path`` as one .glb file. ``materials``: glTF material objects,
    ``triangle_material`` the index of each triangle's: one primitive per material, over
    the same vertices (the extensions the materials use are declared)."""
    arrays: list[tuple[str, np.ndarray, int, str]] = [
        ("POSITION", np.asarray(mesh.vertices, "<f4"), ARRAY_BUFFER, "VEC3")]
    if mesh.normals is not None:
        arrays.append(("NORMAL", np.asarray(mesh.normals, "<f4"), ARRAY_BUFFER, "VEC3"))
    if mesh.colors is not None:
        linear = srgb_to_linear(np.asarray(mesh.colors, np.float64) / 255.0)
        arrays.append(("COLOR_0", linear.astype("<f4"), ARRAY_BUFFER, "VEC3"))
    tri = np.asarray(mesh.triangles, "<u4")
    if materials:
        label = np.asarray(triangle_material, np.int64)
        groups = [(k, tri[label == k]) for k in range(len(materials))]
        groups = [(k, t) for k, t in groups if len(t)]
    else:
        groups = [(None, tri)]
    first_index = len(arrays)
    for _k, t in groups:
        arrays.append(("indices", t.ravel(), ELEMENT_ARRAY_BUFFER, "SCALAR"))
    blob, views, accessors = b"", [], []
    for name, data, target, kind in arrays:
        raw = np.ascontiguousarray(data).tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw), "target": target})
        acc = {"bufferView": len(views) - 1, "componentType": UINT if name == "indices" else FLOAT,
               "count": int(len(data) if kind == "VEC3" else data.size), "type": kind}
        if name == "POSITION" and len(data):
            acc["min"] = [float(v) for v in data.min(axis=0)]
            acc["max"] = [float(v) for v in data.max(axis=0)]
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
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": views, "accessors": accessors,
    }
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
