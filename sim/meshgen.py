"""Procedural test objects for the simulator (nothing can be downloaded, so we make them).

``python -m sim.meshgen configs/objects/blob.ply`` writes the shipped turntable object;
``python -m sim.meshgen configs/objects/dented.ply dented`` the concave one.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def bumpy_blob(radius_mm: float = 40.0, subdivisions: int = 5, seed: int = 3):
    """A closed, star-shaped blob: an icosphere whose radius varies smoothly with
    direction (lobes and dents), so views from all sides see different shapes."""
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh.create_icosahedron(1.0)
    mesh = mesh.subdivide_loop(subdivisions)
    v = np.asarray(mesh.vertices)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(7, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    amps = rng.uniform(-0.18, 0.25, size=7)
    r = 1.0 + (amps[None, :] * np.exp((v @ dirs.T - 1.0) * 4.0)).sum(axis=1)
    r *= 1.0 + 0.04 * np.sin(5 * np.arctan2(v[:, 2], v[:, 0])) * np.cos(3 * v[:, 1])
    verts = v * (r * radius_mm)[:, None]
    verts[:, 1] *= 1.15  # a little taller than wide
    tris = np.asarray(mesh.triangles)
    return verts, tris


def dented_blob(radius_mm: float = 40.0, subdivisions: int = 5, seed: int = 3,
                depth: float = 0.5, width_rad: float = 0.3,
                towards: tuple[float, float, float] = (0.0, -0.15, -1.0)):
    """The bumpy blob with a deep, steep-walled pocket (concave): its radius drops by
    ``depth`` (a fraction) over a cap of angular radius about ``width_rad`` around the
    direction ``towards`` (object frame; the default faces the camera at table angle 0,
    a little above the equator). The pocket's walls hide its floor and each other from
    views that look into it obliquely, so the surface is seen only from a narrow range of
    angles. Smooth (a raised-cosine-flattened Gaussian profile) so a ~1 mm Poisson octree
    can follow it."""
    verts, tris = bumpy_blob(radius_mm, subdivisions, seed)
    d = np.asarray(towards, np.float64)
    d /= np.linalg.norm(d)
    v = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    ang = np.arccos(np.clip(v @ d, -1.0, 1.0))
    x = ang / width_rad
    # a flat-bottomed pocket: 1 inside, a smooth fall over the rim, 0 outside
    profile = np.exp(-(x**4))
    return verts * (1.0 - depth * profile)[:, None], tris


def write_mesh_ply(path: Path, verts: np.ndarray, tris: np.ndarray) -> None:
    """Binary little-endian PLY mesh (float32 vertices, uint8-counted int32 faces)."""
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment scanner procedural test object, mm\n"
        f"element vertex {len(verts)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(tris)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.empty(len(tris), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = tris
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(np.asarray(verts, "<f4").tobytes())
        f.write(faces.tobytes())


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "configs/objects/blob.ply")
    shape = sys.argv[2] if len(sys.argv) > 2 else "blob"
    if shape not in ("blob", "dented"):
        sys.exit(f"sim.meshgen: unknown shape {shape!r} (blob or dented)")
    verts, tris = bumpy_blob(subdivisions=4) if shape == "blob" else dented_blob()
    write_mesh_ply(out, verts, tris)
    print(f"wrote {out}: {len(verts)} vertices, {len(tris)} triangles")
