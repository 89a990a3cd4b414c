"""A surface from the merged cloud: screened Poisson (Kazhdan and Hoppe 2013, Open3D's
implementation) with the surface nothing supports trimmed away, or ball pivoting
(Bernardini et al. 1999) as an option.

Poisson fits one closed implicit surface to the oriented points, so where no view saw
the object (its underside, a deep hole) it still puts surface, guessed. Two trims take
it away, each removing vertices with their triangles: by density (how many input points
support a vertex; the lowest ``trim`` quantile), and by support distance (vertices
farther than ``support_mm`` from every input point). The pieces left too small (under
``MIN_PIECE`` of the triangles) go too. On the sim turntable scene the distance trim
keeps more of the seen surface for the same error (docs/codecs.md, Meshing). Vertex colours are Poisson's
interpolation of the points' colours (ball pivoting keeps the points' own)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..mesh_config import MeshConfig
from ..types import PointCloud, TriangleMesh

MIN_PIECE = 0.01  # connected pieces with fewer than this fraction of the triangles go


@dataclass(frozen=True)
class SurfaceStats:
    """What the reconstruction did."""

    method: str
    vertices: int
    triangles: int
    trimmed_vertices: int  # Poisson: removed by either trim
    pieces_removed: int  # small connected pieces removed
    boundary_edges: int  # edges of one triangle only: the rims of holes
    closed: bool  # no boundary edge, edge- and vertex-manifold
    timings: dict[str, float] = field(default_factory=dict)

    def record(self) -> dict:
        return {"method": self.method, "vertices": self.vertices, "triangles": self.triangles,
                "trimmed_vertices": self.trimmed_vertices, "pieces_removed": self.pieces_removed,
                "boundary_edges": self.boundary_edges, "closed": self.closed,
                "timings": dict(self.timings)}


def boundary_edge_count(triangles: np.ndarray) -> int:
    """Edges used by exactly one triangle (0 for a closed surface)."""
    t = np.asarray(triangles, np.int64)
    if len(t) == 0:
        return 0
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    key = edges[:, 0] * (int(t.max()) + 1) + edges[:, 1]
    _, counts = np.unique(key, return_counts=True)
    return int(np.count_nonzero(counts == 1))


def _closure(mesh) -> tuple[int, bool]:
    """Boundary edges, and whether the mesh is closed: no boundary, edge- and
    vertex-manifold. Open3D's is_watertight also tests self-intersection, which is
    quadratic in practice (525 s on a 232k-triangle Poisson mesh on this machine), so
    it is not run here."""
    boundary = boundary_edge_count(np.asarray(mesh.triangles))
    closed = (len(mesh.triangles) > 0 and boundary == 0 and mesh.is_edge_manifold(False)
              and mesh.is_vertex_manifold())
    return boundary, bool(closed)


def _o3d_cloud(cloud: PointCloud):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points.astype(np.float64)))
    pcd.normals = o3d.utility.Vector3dVector(cloud.normals.astype(np.float64))
    if cloud.colors is not None:
        pcd.colors = o3d.utility.Vector3dVector(cloud.colors.astype(np.float64) / 255.0)
    return pcd


def _remove_small_pieces(mesh) -> int:
    """Remove connected pieces under MIN_PIECE of the triangles; how many went."""
    if len(mesh.triangles) == 0:
        return 0
    labels, sizes, _ = mesh.cluster_connected_triangles()
    labels, sizes = np.asarray(labels), np.asarray(sizes)
    small = sizes < MIN_PIECE * len(labels)
    if small.any():
        mesh.remove_triangles_by_mask(small[labels])
        mesh.remove_unreferenced_vertices()
    return int(small.sum())


def _ours(mesh, with_colors: bool) -> TriangleMesh:
    mesh.compute_vertex_normals()
    colors = None
    if with_colors and mesh.has_vertex_colors():
        colors = np.clip(np.rint(np.asarray(mesh.vertex_colors) * 255), 0, 255).astype(np.uint8)
    return TriangleMesh(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.triangles, np.int32),
                        np.asarray(mesh.vertex_normals, np.float32), colors)


def poisson_closed(cloud: PointCloud, depth: int):
    """Screened Poisson at octree ``depth``, untrimmed: one closed surface (an Open3D
    mesh) over the seen and the guessed, with each vertex's density (its support)."""
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
            _o3d_cloud(cloud), depth=depth, n_threads=os.cpu_count() or 1)
    return mesh, np.asarray(densities)


def poisson(cloud: PointCloud, depth: int, trim: float,
            support_mm: float = 0.0) -> tuple[TriangleMesh, SurfaceStats]:
    """Screened Poisson at octree ``depth``, the lowest ``trim`` quantile of vertex
    densities removed, and the vertices farther than ``support_mm`` (when > 0) from
    every point; the cloud needs outward (camera-facing) normals."""
    t0 = time.perf_counter()
    mesh, densities = poisson_closed(cloud, depth)
    timings = {"poisson_s": time.perf_counter() - t0}
    t0 = time.perf_counter()
    out, trimmed, pieces, boundary, closed = trimmed_surface(mesh, densities, cloud, trim, support_mm)
    timings["trim_s"] = time.perf_counter() - t0
    return out, SurfaceStats("poisson", len(out.vertices), len(out), trimmed, pieces, boundary,
                             closed, timings)


def trimmed_surface(mesh, densities: np.ndarray, cloud: PointCloud, trim: float,
                    support_mm: float) -> tuple[TriangleMesh, int, int, int, bool]:
    """Poisson's closed surface (an Open3D mesh, changed in place) with the two trims and
    the small pieces removed: the mesh, vertices trimmed, pieces removed, boundary edges,
    closed."""
    densities = np.asarray(densities)
    drop = np.zeros(len(densities), bool)
    if trim > 0 and len(densities):
        drop |= densities < np.quantile(densities, trim)
    if support_mm > 0 and len(densities):
        from scipy.spatial import cKDTree

        gap, _ = cKDTree(cloud.points).query(np.asarray(mesh.vertices), distance_upper_bound=support_mm)
        drop |= ~np.isfinite(gap)
    trimmed = int(drop.sum())
    if trimmed:
        mesh.remove_vertices_by_mask(drop)
    pieces = _remove_small_pieces(mesh)
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    boundary, closed = _closure(mesh)
    return _ours(mesh, cloud.colors is not None), trimmed, pieces, boundary, closed


def ball_pivoting(cloud: PointCloud, radii_mm: list[float]) -> tuple[TriangleMesh, SurfaceStats]:
    """Ball pivoting with balls of ``radii_mm``: triangles only between measured points
    (no surface is guessed; holes stay open)."""
    import open3d as o3d

    t0 = time.perf_counter()
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
        _o3d_cloud(cloud), o3d.utility.DoubleVector([float(r) for r in radii_mm]))
    timings = {"ball_pivoting_s": time.perf_counter() - t0}
    t0 = time.perf_counter()
    pieces = _remove_small_pieces(mesh)
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    boundary, closed = _closure(mesh)
    timings["trim_s"] = time.perf_counter() - t0
    out = _ours(mesh, cloud.colors is not None)
    return out, SurfaceStats("ball-pivoting", len(out.vertices), len(out), 0, pieces, boundary,
                             closed, timings)


def reconstruct(cloud: PointCloud, config: MeshConfig) -> tuple[TriangleMesh, SurfaceStats]:
    """The surface of the merged cloud by the configured method."""
    if cloud.normals is None:
        raise ValueError("surface reconstruction needs oriented normals (scanner.meshing.merge)")
    if config.method == "ball-pivoting":
        return ball_pivoting(cloud, config.ball_radii())
    return poisson(cloud, config.depth, config.trim, config.support_voxels * config.voxel_mm)
