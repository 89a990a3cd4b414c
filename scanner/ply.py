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


def write_ply(path: str | Path, cloud: PointCloud) -> None:
    """Write ``cloud`` atomically (a partly written file never replaces a good one);
    StorageError naming the path when the disk or folder refuses it."""
    n = len(cloud)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    header = ["ply", "format binary_little_endian 1.0", "comment scanner point cloud, mm",
              f"element vertex {n}", "property float x", "property float y", "property float z"]
    if cloud.normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
        header += ["property float nx", "property float ny", "property float nz"]
    if cloud.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    if cloud.confidence is not None:
        fields += [("confidence", "<f4")]
        header += ["property float confidence"]
    header.append("end_header")
    rec = np.empty(n, dtype=fields)
    rec["x"], rec["y"], rec["z"] = cloud.points.T
    if cloud.normals is not None:
        rec["nx"], rec["ny"], rec["nz"] = cloud.normals.T
    if cloud.colors is not None:
        rec["red"], rec["green"], rec["blue"] = cloud.colors.T
    if cloud.confidence is not None:
        rec["confidence"] = cloud.confidence
    # the records' own buffer, not a copy: a copy would hold the GIL for a cloud's size
    write_file_atomic(Path(path), ("\n".join(header) + "\n").encode("ascii"), memoryview(rec.view(np.uint8)))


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
