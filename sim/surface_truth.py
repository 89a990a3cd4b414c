"""Ground truth for meshes: a reconstructed mesh (scan frame) against the sim's true
surface, both ways (Hausdorff-style distance statistics). Used by tests and benches."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanner.geometry import invert_transform, rigid_fit
from scanner.types import TriangleMesh

from .scene import Mesh
from .world import SimWorld


@dataclass(frozen=True)
class Distances:
    """Statistics of unsigned distances (mm)."""

    mean: float
    p99: float
    max: float
    count: int

    @classmethod
    def of(cls, d: np.ndarray) -> "Distances":
        d = np.asarray(d, np.float64)
        if len(d) == 0:
            return cls(float("nan"), float("nan"), float("nan"), 0)
        return cls(float(d.mean()), float(np.percentile(d, 99)), float(d.max()), len(d))

    def __str__(self) -> str:
        return f"mean {self.mean:.3f} p99 {self.p99:.3f} max {self.max:.3f} mm ({self.count})"


def area_samples(vertices: np.ndarray, triangles: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` points spread uniformly over a triangle mesh's area (seeded)."""
    v = np.asarray(vertices, np.float64)
    a, b, c = (v[triangles[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    return (1 - s)[:, None] * a[tri] + (s * (1 - r2))[:, None] * b[tri] + (s * r2)[:, None] * c[tri]


def distance_to_mesh(points: np.ndarray, mesh: TriangleMesh) -> np.ndarray:
    """Unsigned distance of points to a triangle mesh (Open3D's raycasting scene)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.triangles, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy().astype(np.float64)


@dataclass
class SurfaceTruth:
    """The sim world's true surface seen from the scan frame: ``scan_from_camera`` maps
    the camera frame at turntable angle 0 (the world's bodies placed there) into it."""

    world: SimWorld
    scan_from_camera: np.ndarray

    def __post_init__(self) -> None:
        self.world.set_turntable_angle(0.0)
        self._camera_from_scan = invert_transform(self.scan_from_camera)

    def distance(self, points_scan: np.ndarray) -> np.ndarray:
        """Distance of scan-frame points to the nearest true surface (every body)."""
        m = self._camera_from_scan
        return self.world.distance_to_surface(np.asarray(points_scan, np.float64) @ m[:3, :3].T + m[:3, 3])

    def object_samples(self, name: str, n: int, seed: int = 0) -> np.ndarray:
        """Points spread over the true surface of the mesh body ``name``, scan frame."""
        body = next(b for b in self.world.bodies if b.name == name)
        if not isinstance(body.shape, Mesh):
            raise ValueError(f"body {name!r} is not a mesh")
        local = area_samples(body.shape.vertices, body.shape.triangles, n, seed)
        cam = local @ body.pose[:3, :3].T + body.pose[:3, 3]
        m = self.scan_from_camera
        return cam @ m[:3, :3].T + m[:3, 3]

    def mesh_to_truth(self, mesh: TriangleMesh, n: int = 200_000, seed: int = 0) -> Distances:
        """Distances from points spread over ``mesh`` to the true surface."""
        return Distances.of(self.distance(area_samples(mesh.vertices, mesh.triangles, n, seed)))

    def truth_to_mesh(self, mesh: TriangleMesh, name: str, n: int = 200_000, seed: int = 0,
                      near: np.ndarray | None = None, within_mm: float = 1.0) -> Distances:
        """Distances from the true surface of body ``name`` to ``mesh``; with ``near`` (a
        cloud, scan frame) only the true surface within ``within_mm`` of it (what was seen)."""
        samples = self.object_samples(name, n, seed)
        if near is not None:
            from scipy.spatial import cKDTree

            d, _ = cKDTree(np.asarray(near, np.float64)).query(samples, distance_upper_bound=within_mm)
            samples = samples[np.isfinite(d)]
        return Distances.of(distance_to_mesh(samples, mesh))



def true_coverage(world: SimWorld, mesh: TriangleMesh, scan_from_view: dict[int, np.ndarray], name: str,
                  within_mm: float = 0.5, n: int = 100_000, seed: int = 0) -> float:
    """The fraction of the true surface of mesh body ``name`` (by area) within ``within_mm``
    of ``mesh`` (scan frame). The body is placed in the scan frame by the best fit of every
    view's estimate of it (``scan_from_view`` after the body's true pose in that view's
    camera frame, from the sim turntable's log ``world.moves``, one move a view): the
    scan's frame is free, and the object may have been turned over between sets."""
    body, fit = _placed(world, scan_from_view, name)
    local = area_samples(body.shape.vertices, body.shape.triangles, n, seed)
    d = distance_to_mesh(local @ fit[:3, :3].T + fit[:3, 3], mesh)
    return float(np.mean(d <= within_mm))


def placed_truth(world: SimWorld, scan_from_view: dict[int, np.ndarray], name: str
                 ) -> tuple[TriangleMesh, np.ndarray]:
    """The true mesh of body ``name`` in the scan frame, placed as true_coverage places it,
    and its scan_from_local (to tell where on the object a point lies)."""
    body, fit = _placed(world, scan_from_view, name)
    v = np.asarray(body.shape.vertices, np.float64) @ fit[:3, :3].T + fit[:3, 3]
    return TriangleMesh(v.astype(np.float32), np.asarray(body.shape.triangles, np.int32)), fit


def _placed(world: SimWorld, scan_from_view: dict[int, np.ndarray], name: str):
    """Mesh body ``name`` and its best-fit scan_from_local over the views (true_coverage)."""
    body = next(b for b in world.bodies if b.name == name)
    if not isinstance(body.shape, Mesh):
        raise ValueError(f"body {name!r} is not a mesh")
    few = np.asarray(body.shape.vertices, np.float64)[::4]
    src, dst = [], []
    for v, pose in scan_from_view.items():
        est = np.asarray(pose, np.float64) @ world.moves[v].poses[name]
        src.append(few)
        dst.append(few @ est[:3, :3].T + est[:3, 3])
    return body, rigid_fit(np.concatenate(src), np.concatenate(dst))


def true_distances(world: SimWorld, mesh: TriangleMesh, scan_from_view: dict[int, np.ndarray], name: str,
                   n: int = 200_000, seed: int = 0) -> tuple[Distances, Distances]:
    """Hausdorff-style distances between ``mesh`` and the true surface of body ``name``
    placed as true_coverage places it: mesh -> truth and truth -> mesh."""
    body, fit = _placed(world, scan_from_view, name)
    true = TriangleMesh((np.asarray(body.shape.vertices, np.float64) @ fit[:3, :3].T + fit[:3, 3]).astype(np.float32),
                        np.asarray(body.shape.triangles, np.int32))
    local = area_samples(body.shape.vertices, body.shape.triangles, n, seed)
    ours = area_samples(mesh.vertices, mesh.triangles, n, seed)
    return (Distances.of(distance_to_mesh(ours, true)),
            Distances.of(distance_to_mesh(local @ fit[:3, :3].T + fit[:3, 3], mesh)))
