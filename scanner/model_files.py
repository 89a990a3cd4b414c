"""Read a point cloud or mesh file of the common formats (PLY clouds and meshes, OBJ, STL,
glTF binary) into our types, through Open3D's readers, with one-line errors for a file
that is missing, of an unknown format or damaged: Open3D itself reads a cut-short PLY
without failing (it only prints an RPly error), so its error output is caught and
turned into the error, and a binary PLY's size is checked against its header."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import ConfigError, SessionError
from .types import PointCloud, TriangleMesh

MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf")
SUFFIXES = (".ply", *MESH_SUFFIXES)
_PLY_SIZES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2,
              "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
              "double": 8, "float64": 8}


def ply_elements(path: Path) -> tuple[str, dict[str, int], int]:
    """(format, element counts, least bytes of data after the header: list properties
    counted with no entries) of a PLY file; SessionError when it is none."""
    counts: dict[str, int] = {}
    least = 0
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise SessionError(f"{path}: not a PLY file (no 'ply' line at the start)")
        fmt, element = None, None
        for _ in range(10_000):
            line = f.readline()
            if not line:
                break
            words = line.decode("ascii", "replace").split()
            if not words:
                continue
            try:
                if words[0] == "end_header":
                    return fmt or "", counts, least
                if words[0] == "format":
                    fmt = words[1]
                elif words[0] == "element":
                    element, counts[words[1]] = words[1], int(words[2])
                elif words[0] == "property" and element is not None:
                    size = _PLY_SIZES[words[2] if words[1] == "list" else words[1]]
                    least += size * counts[element]
            except (IndexError, KeyError, ValueError):
                raise SessionError(f"{path}: damaged PLY header ({' '.join(words)[:60]!r})") from None
    raise SessionError(f"{path}: damaged PLY header (no end_header)")


@contextmanager
def _caught_stderr() -> Iterator[list[str]]:
    """What the C++ readers print on file descriptor 2 meanwhile, as lines (kept off the
    terminal: the user gets one error line instead)."""
    lines: list[str] = []
    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines += [ln for ln in tmp.read().decode("utf-8", "replace").splitlines() if ln.strip()]


def _failure(lines: list[str]) -> str | None:
    bad = [ln for ln in lines if "error" in ln.lower() or "fail" in ln.lower()]
    return bad[0].strip()[:120] if bad else None


def read_model(path: str | Path) -> PointCloud | TriangleMesh:
    """A .ply (a mesh when it has faces, else a cloud), .obj, .stl, .glb or .gltf file.
    ConfigError for a missing file or an unknown format, SessionError for a damaged one."""
    import open3d as o3d

    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such file or folder")
    if not path.is_file():
        raise ConfigError(f"{path}: not a file")
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ConfigError(f"{path}: unknown format {suffix or '(no suffix)'!r}; expected a point "
                          f"cloud or mesh: {', '.join(SUFFIXES)}, or a session folder")
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    is_mesh = suffix != ".ply"
    if suffix == ".ply":
        fmt, counts, least = ply_elements(path)
        is_mesh = counts.get("face", 0) > 0
        if fmt.startswith("binary"):
            with open(path, "rb") as f:
                while f.readline().strip() != b"end_header":
                    pass
                header = f.tell()
            if path.stat().st_size - header < least:
                raise SessionError(f"{path}: damaged (truncated: {path.stat().st_size - header} "
                                   f"bytes of data, the header needs at least {least})")
    with _caught_stderr() as lines:
        if is_mesh:
            geometry = o3d.io.read_triangle_mesh(str(path), enable_post_processing=suffix != ".ply")
            empty = len(geometry.triangles) == 0
        else:
            geometry = o3d.io.read_point_cloud(str(path))
            empty = len(geometry.points) == 0
    failed = _failure(lines)
    what = "mesh" if is_mesh else "point cloud"
    if failed:
        raise SessionError(f"{path}: damaged or not a {what} in the {suffix[1:].upper()} format ({failed})")
    if empty:
        raise SessionError(f"{path}: holds no {'triangle' if is_mesh else 'point'} (empty, damaged "
                           f"or not in the {suffix[1:].upper()} format)")
    if is_mesh:
        mesh = _mesh(geometry, path)
        if suffix in (".glb", ".gltf") and geometry.has_vertex_colors():  # COLOR_0 is linear light
            mesh.colors = _colors(linear_to_srgb(np.asarray(geometry.vertex_colors, np.float64)))
        return mesh
    return _cloud(geometry)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear light 0-1 to sRGB-encoded 0-1 (the inverse of scanner.export.glb's)."""
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _colors(values: np.ndarray) -> np.ndarray | None:
    if len(values) == 0:
        return None
    return np.clip(np.rint(np.asarray(values) * 255), 0, 255).astype(np.uint8)


def _texture_colors(m) -> np.ndarray | None:
    """Vertex colours from a textured mesh's first texture at its corners' UVs (OBJ with
    MTL, glTF); None without one."""
    if not (m.has_textures() and m.has_triangle_uvs()):
        return None
    tex = np.asarray(m.textures[0])
    uv = np.asarray(m.triangle_uvs, np.float64)
    if tex.ndim != 3 or tex.shape[2] < 3 or len(uv) != 3 * len(m.triangles):
        return None
    h, w = tex.shape[:2]
    px = np.clip((uv[:, 0] * w).astype(np.int64), 0, w - 1)
    py = np.clip((uv[:, 1] * h).astype(np.int64), 0, h - 1)
    texel = tex[py, px, :3]
    if texel.dtype != np.uint8:
        texel = np.clip(np.rint(np.asarray(texel, np.float64) * 255), 0, 255).astype(np.uint8)
    colors = np.full((len(m.vertices), 3), 204, np.uint8)
    colors[np.asarray(m.triangles).ravel()] = texel
    return colors


def _mesh(m, path: Path) -> TriangleMesh:
    if not m.has_vertex_normals():
        m.compute_vertex_normals()
    v = np.asarray(m.vertices, np.float32)
    if not np.all(np.isfinite(v)):
        raise SessionError(f"{path}: a vertex is not a finite number (damaged)")
    colors = _colors(np.asarray(m.vertex_colors)) if m.has_vertex_colors() else _texture_colors(m)
    return TriangleMesh(v, np.asarray(m.triangles, np.int32), np.asarray(m.vertex_normals, np.float32),
                        colors)


def _cloud(p) -> PointCloud:
    pts = np.asarray(p.points, np.float32)
    keep = np.all(np.isfinite(pts), axis=1)
    normals = np.asarray(p.normals, np.float32)[keep] if p.has_normals() else None
    colors = _colors(np.asarray(p.colors)[keep]) if p.has_colors() else None
    return PointCloud(pts[keep], colors, normals)
