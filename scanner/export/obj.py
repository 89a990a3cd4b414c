"""A triangle mesh as Wavefront OBJ (mm) with its material file and, where the mesh has
colours, a texture atlas image (scanner.export.atlas): ``NAME.obj`` refers to
``NAME.mtl``, which names ``NAME_texture.png`` as the diffuse map. Vertices, normals
and texture coordinates are written once each; faces are ``f v/vt/vn``, one texture
coordinate per triangle corner."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import StorageError
from ..files import write_file_atomic
from ..types import TriangleMesh
from .atlas import atlas_png, bake_vertex_colors


def _lines(fmt: str, rows: np.ndarray) -> str:
    """Each row of ``rows`` formatted by ``fmt`` (one line each), in one formatting pass."""
    rows = np.asarray(rows)
    if len(rows) == 0:
        return ""
    return (fmt * len(rows)) % tuple(rows.ravel().tolist())


def obj_paths(path: Path) -> list[Path]:
    """The files ``write_obj`` writes for ``path`` (NAME.obj): OBJ, MTL, texture."""
    path = Path(path)
    return [path, path.with_suffix(".mtl"), path.with_name(path.stem + "_texture.png")]


def write_obj(path: Path, mesh: TriangleMesh) -> list[Path]:
    """Write ``mesh`` as OBJ + MTL (+ texture PNG when it has colours); the files written."""
    obj, mtl, png = obj_paths(path)
    textured = mesh.colors is not None and len(mesh) > 0
    parts = [f"# scanner mesh, mm: {len(mesh.vertices)} vertices, {len(mesh)} triangles\n",
             f"mtllib {mtl.name}\n", "usemtl scan\n",
             _lines("v %.4f %.4f %.4f\n", mesh.vertices)]
    tri = np.asarray(mesh.triangles, np.int64) + 1
    corner_id = np.arange(1, 3 * len(tri) + 1).reshape(-1, 3)
    if mesh.normals is not None:
        parts.append(_lines("vn %.5f %.5f %.5f\n", mesh.normals))
    if textured:
        atlas = bake_vertex_colors(mesh.triangles, mesh.colors)
        uv = atlas.uv.reshape(-1, 2).copy()
        uv[:, 1] = 1.0 - uv[:, 1]  # OBJ's v runs up from the image's bottom row
        parts.append(_lines("vt %.6f %.6f\n", uv))
    if textured and mesh.normals is not None:
        faces = np.stack([tri, corner_id, tri], axis=2).reshape(-1, 9)
        parts.append(_lines("f %d/%d/%d %d/%d/%d %d/%d/%d\n", faces))
    elif textured:
        faces = np.stack([tri, corner_id], axis=2).reshape(-1, 6)
        parts.append(_lines("f %d/%d %d/%d %d/%d\n", faces))
    elif mesh.normals is not None:
        faces = np.stack([tri, tri], axis=2).reshape(-1, 6)
        parts.append(_lines("f %d//%d %d//%d %d//%d\n", faces))
    else:
        parts.append(_lines("f %d %d %d\n", tri))
    material = ["# scanner mesh material", "newmtl scan", "Ka 0 0 0", "Kd 1 1 1", "Ks 0 0 0", "d 1", "illum 1"]
    written = []
    if textured:
        try:
            data = atlas_png(atlas)
        except ValueError:
            raise StorageError(f"{png}: could not encode the texture") from None
        write_file_atomic(png, data)
        written.append(png)
        material.append(f"map_Kd {png.name}")
    write_file_atomic(mtl, ("\n".join(material) + "\n").encode("ascii"))
    write_file_atomic(obj, "".join(parts).encode("ascii"))
    return [obj, mtl, *written]
