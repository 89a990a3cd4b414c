"""Writing a mesh in the formats asked for: ``mesh.ply``, ``mesh.obj`` (with
``mesh.mtl`` and ``mesh_texture.png``), ``mesh.stl``, ``mesh.glb``."""

from __future__ import annotations

from pathlib import Path

from ..mesh_config import MeshFormat
from ..types import TriangleMesh
from .glb import write_glb
from .obj import write_obj
from .ply_mesh import write_mesh_ply
from .stl import write_stl


def write_mesh(folder: Path, mesh: TriangleMesh, formats: list[MeshFormat], stem: str = "mesh",
               up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> dict[str, list[Path]]:
    """Write ``mesh`` as ``folder/STEM.FORMAT`` for each format; the files written per
    format. ``up``: the scan frame's vertical (for glTF's +Y up)."""
    written: dict[str, list[Path]] = {}
    for fmt in formats:
        path = Path(folder) / f"{stem}.{fmt}"
        if fmt == "ply":
            write_mesh_ply(path, mesh)
            written[fmt] = [path]
        elif fmt == "obj":
            written[fmt] = write_obj(path, mesh)
        elif fmt == "stl":
            write_stl(path, mesh)
            written[fmt] = [path]
        elif fmt == "glb":
            write_glb(path, mesh, up)
            written[fmt] = [path]
        else:  # the config's Literal admits no other
            raise ValueError(f"unknown mesh format {fmt!r}")
    return written
