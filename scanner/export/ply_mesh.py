"""A triangle mesh as binary little-endian PLY: float32 x y z (mm), float32 normals,
uint8 colours per vertex; faces as uchar-counted int32 index lists."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..files import write_file_atomic
from ..types import TriangleMesh


def write_mesh_ply(path: Path, mesh: TriangleMesh) -> None:
    """Write ``mesh`` at ``path`` (StorageError naming it when that fails)."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if mesh.normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if mesh.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vert = np.empty(len(mesh.vertices), dtype=fields)
    vert["x"], vert["y"], vert["z"] = np.asarray(mesh.vertices, np.float32).T
    if mesh.normals is not None:
        vert["nx"], vert["ny"], vert["nz"] = np.asarray(mesh.normals, np.float32).T
    if mesh.colors is not None:
        vert["red"], vert["green"], vert["blue"] = np.asarray(mesh.colors, np.uint8).T
    faces = np.empty(len(mesh.triangles), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = mesh.triangles
    types = {"<f4": "float", "|u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", "comment scanner mesh, mm",
              f"element vertex {len(vert)}"]
    header += [f"property {types[vert.dtype.fields[n][0].str]} {n}" for n in vert.dtype.names]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    write_file_atomic(Path(path), ("\n".join(header) + "\n").encode("ascii"),
                      memoryview(vert.view(np.uint8)), memoryview(faces.view(np.uint8)))
