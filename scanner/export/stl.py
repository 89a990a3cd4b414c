"""A triangle mesh as binary STL (mm): an 80-byte header, the triangle count, then per
triangle its unit normal and three corners (float32) and a zero attribute word."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..files import write_file_atomic
from ..types import TriangleMesh

STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])


def write_stl(path: Path, mesh: TriangleMesh) -> None:
    """Write ``mesh`` at ``path``; STL has no colours."""
    rec = np.zeros(len(mesh), STL_RECORD)
    rec["normal"] = mesh.face_normals()
    rec["corners"] = np.asarray(mesh.vertices, np.float32)[mesh.triangles]
    header = b"scanner mesh, binary STL, mm".ljust(80, b" ")
    write_file_atomic(Path(path), header, struct.pack("<I", len(rec)), memoryview(rec.view(np.uint8)))
