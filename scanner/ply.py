"""Binary little-endian PLY: float32 x y z (mm), float32 normals, uint8 colours."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import SessionError
from .files import write_file_atomic
from .types import PointCloud

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


_PROPERTY_LINES = {"<f4": "float", "u1": "uchar"}


def ply_records(cloud: PointCloud) -> np.ndarray:
    """The cloud as PLY vertex records (a structured array in the file's layout): x y z,
    then normals, colours and confidence where the cloud has them."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cloud.normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if cloud.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if cloud.confidence is not None:
        fields += [("confidence", "<f4")]
    rec = np.empty(len(cloud), dtype=fields)
    rec["x"], rec["y"], rec["z"] = cloud.points.T
    if cloud.normals is not None:
        rec["nx"], rec["ny"], rec["nz"] = cloud.normals.T
    if cloud.colors is not None:
        rec["red"], rec["green"], rec["blue"] = cloud.colors.T
    if cloud.confidence is not None:
        rec["confidence"] = cloud.confidence
    return rec


def write_ply(path: str | Path, cloud: PointCloud) -> None:
    """Write ``cloud`` atomically (a partly written file never replaces a good one);
    StorageError naming the path when the disk or folder refuses it."""
    write_ply_records(path, [ply_records(cloud)])


def write_ply_records(path: str | Path, parts: list[np.ndarray]) -> None:
    """One PLY file of the records of ``parts`` one after another (``ply_records`` of
    clouds with the same attributes), written from their buffers: a scan's views encoded
    while the next was captured are only written at the end. Atomic, as ``write_ply``."""
    dtype = parts[0].dtype if parts else ply_records(PointCloud(np.zeros((0, 3), np.float32))).dtype
    if any(p.dtype != dtype for p in parts):
        raise ValueError("PLY parts with different vertex properties")
    header = ["ply", "format binary_little_endian 1.0", "comment scanner point cloud, mm",
              f"element vertex {sum(len(p) for p in parts)}"]
    header += [f"property {_PROPERTY_LINES[dtype.fields[name][0].str.replace('|', '')]} {name}"
               for name in dtype.names]
    header.append("end_header")
    # the records' own buffers, not copies: a copy would hold the GIL for a cloud's size
    write_file_atomic(Path(path), ("\n".join(header) + "\n").encode("ascii"),
                      *(memoryview(p.view(np.uint8)) for p in parts))


def read_ply(path: str | Path) -> PointCloud:
    """Read the vertices of a binary little-endian PLY (as written by ``write_ply``)."""
    path = Path(path)
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise SessionError(f"{path}: not a PLY file")
        fmt, count, props, in_vertex = None, 0, [], False
        while True:
            line = f.readline()
            if not line:
                raise SessionError(f"{path}: PLY header has no end_header")
            words = line.decode("ascii", "replace").split()
            if not words:
                continue
            if words[0] == "end_header":
                break
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                in_vertex = words[1] == "vertex"
                if in_vertex:
                    count = int(words[2])
            elif words[0] == "property" and in_vertex:
                if words[1] == "list":
                    raise SessionError(f"{path}: list properties in vertices are not supported")
                props.append((words[2], "<" + _PLY_TYPES[words[1]]))
        if fmt != "binary_little_endian":
            raise SessionError(f"{path}: expected binary_little_endian PLY, got {fmt}")
        data = np.fromfile(f, dtype=np.dtype(props), count=count)
    if len(data) != count:
        raise SessionError(f"{path}: truncated ({len(data)} of {count} vertices)")
    names = data.dtype.names
    pts = np.stack([data["x"], data["y"], data["z"]], axis=1).astype(np.float32)
    nrm = np.stack([data["nx"], data["ny"], data["nz"]], axis=1) if "nx" in names else None
    col = np.stack([data["red"], data["green"], data["blue"]], axis=1) if "red" in names else None
    conf = np.ascontiguousarray(data["confidence"], np.float32) if "confidence" in names else None
    return PointCloud(pts, col, nrm, confidence=conf)
