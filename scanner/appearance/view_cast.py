"""The mesh as one view saw it: every camera pixel's ray cast onto the mesh (Open3D's
Embree ray casting, CPU), with what shading needs there: the hit point, the smooth
normal, the directions and distance to the projector (the only light) and to the camera,
and whether the projector reaches the point (a shadow ray toward its centre).

Rays are cast in the mesh's frame (the scan frame), from the view's camera centre;
everything returned is in that view's camera frame, per pixel (rows, columns)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..optics import Lens
from ..types import TriangleMesh

SHADOW_OFFSET_MM = 0.05  # shadow rays start this far off the surface, along the face normal
SHADOW_SLACK = 1e-3  # and stop this fraction short of the projector centre


def vertex_normals(mesh: TriangleMesh) -> np.ndarray:
    """Unit area-weighted vertex normals (V, 3) float64 from the triangles (outward for
    counter-clockwise triangles): smooth, and consistent with the faces whatever normals
    the file held."""
    v = mesh.vertices.astype(np.float64)
    tri = mesh.triangles
    n = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])  # 2 x area
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, tri[:, k], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(length > 0, length, 1.0)


def smoothed_normals(triangles: np.ndarray, normals: np.ndarray, iterations: int) -> np.ndarray:
    """Vertex normals averaged with their neighbours' (the vertices they share a triangle
    with) ``iterations`` times, renormalised: a reconstruction's small ripples (a
    fraction of a millimetre deep, yet degrees of slope) smoothed over about
    sqrt(iterations) edges."""
    if iterations <= 0:
        return normals
    from scipy.sparse import coo_matrix

    v = len(normals)
    rows = np.concatenate([triangles[:, a] for a in range(3) for b in range(3) if a != b])
    cols = np.concatenate([triangles[:, b] for a in range(3) for b in range(3) if a != b])
    adj = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(v, v)).tocsr()
    adj.data[:] = 1.0  # each neighbour once, however many triangles it shares
    adj = adj + coo_matrix((np.ones(v), (np.arange(v), np.arange(v))), shape=(v, v)).tocsr()
    out = normals
    for _ in range(iterations):
        out = adj @ out
        out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    return out


def smoothing_iterations(mesh: TriangleMesh, radius_mm: float, most: int = 400) -> int:
    """Neighbour averagings that smooth normals over about ``radius_mm``: a random walk of
    k steps of the mean edge length e spreads over e sqrt(k)."""
    if radius_mm <= 0 or not len(mesh.triangles):
        return 0
    v = mesh.vertices.astype(np.float64)
    t = mesh.triangles
    edge = float(np.mean(np.linalg.norm(v[t[:, 0]] - v[t[:, 1]], axis=1)))
    return int(min(round((radius_mm / max(edge, 1e-9)) ** 2), most))


@dataclass(frozen=True)
class ViewGeometry:
    """Per pixel of one view (h, w): the mesh's surface there, in the camera frame."""

    hit: np.ndarray  # bool: the pixel's ray meets the mesh
    triangle: np.ndarray  # int64 triangle index, -1 where not hit
    vertex: np.ndarray  # int64 the hit triangle's vertex nearest the hit, -1 where not hit
    points: np.ndarray  # (h, w, 3) float64 mm, NaN where not hit
    normals: np.ndarray  # (h, w, 3) unit, facing the camera
    cos_light: np.ndarray  # cosine of the incidence (normal, direction to the projector)
    cos_view: np.ndarray  # cosine of (normal, direction to the camera)
    cos_half: np.ndarray  # cosine of (normal, half vector of light and view), 0..1
    light_mm: np.ndarray  # distance to the projector centre
    lit: np.ndarray  # bool: hit, facing the projector, inside its image, not shadowed


class MeshCaster:
    """One mesh (scan frame, mm) ready for casting from any view."""

    def __init__(self, mesh: TriangleMesh, smooth: bool = True, smoothing_mm: float = 0.0) -> None:
        import open3d as o3d

        self.mesh = mesh
        self.smooth = smooth  # interpolated vertex normals; False: each triangle's own
        self.smoothing_iterations = smoothing_iterations(mesh, smoothing_mm)
        self.normals = smoothed_normals(mesh.triangles, vertex_normals(mesh), self.smoothing_iterations)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, np.float32)),
                                  o3d.core.Tensor(np.ascontiguousarray(mesh.triangles, np.uint32)))

    def _cast(self, rays: np.ndarray) -> dict:
        import open3d as o3d

        out = self._scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays, np.float32)))
        return {k: v.numpy() for k, v in out.items()}

    def _occluded(self, rays: np.ndarray, t_far: float) -> np.ndarray:
        import open3d as o3d

        out = self._scene.test_occlusions(o3d.core.Tensor(np.ascontiguousarray(rays, np.float32)),
                                          tnear=0.0, tfar=t_far)
        return out.numpy().astype(bool)

    def view(self, lens: Lens, scan_from_camera: np.ndarray, proj_from_cam: np.ndarray,
             projector: Lens | None = None) -> ViewGeometry:
        """The mesh seen by the camera of ``lens`` at ``scan_from_camera`` (4x4), lit by
        the projector at ``proj_from_cam`` (4x4; ``projector``: its lens, for the bounds
        of its image, None: unbounded)."""
        w, h = lens.size_wh
        d_cam = lens.rays(lens.pixel_grid())  # (n, 3) unit, camera frame
        rot, centre = scan_from_camera[:3, :3], scan_from_camera[:3, 3]
        rays = np.empty((len(d_cam), 6))
        rays[:, :3] = centre
        rays[:, 3:] = d_cam @ rot.T
        res = self._cast(rays)
        t = res["t_hit"].astype(np.float64)
        hit = np.isfinite(t)
        n_pix = len(d_cam)
        tri = np.where(hit, res["primitive_ids"].astype(np.int64), -1)
        sel = np.flatnonzero(hit)
        uv = res["primitive_uvs"][sel].astype(np.float64)
        bary = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
        corners = self.mesh.triangles[tri[sel]]
        vertex = np.full(n_pix, -1, np.int64)
        vertex[sel] = corners[np.arange(len(sel)), np.argmax(bary, axis=1)]
        face = res["primitive_normals"][sel].astype(np.float64) @ rot  # camera frame
        if self.smooth:
            normal = np.einsum("nk,nkc->nc", bary, self.normals[corners]) @ rot
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        else:
            normal = face.copy()
        p = d_cam[sel] * t[sel, None]
        facing = np.einsum("nc,nc->n", normal, d_cam[sel]) > 0  # two-sided: face the camera
        normal[facing] *= -1
        face[np.einsum("nc,nc->n", face, d_cam[sel]) > 0] *= -1
        cam_from_proj = np.linalg.inv(proj_from_cam)
        c = cam_from_proj[:3, 3]
        to_light = c - p
        dist = np.linalg.norm(to_light, axis=1)
        to_light /= np.maximum(dist, 1e-9)[:, None]
        to_view = -d_cam[sel]
        half = to_light + to_view
        half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-12)
        cos_l = np.einsum("nc,nc->n", normal, to_light)
        cos_v = np.einsum("nc,nc->n", normal, to_view)
        cos_h = np.clip(np.einsum("nc,nc->n", normal, half), 0.0, 1.0)
        lit = cos_l > 0
        q = p @ proj_from_cam[:3, :3].T + proj_from_cam[:3, 3]
        lit &= q[:, 2] > 1.0
        if projector is not None and lit.any():
            pw, ph = projector.size_wh
            uvp = np.full((len(sel), 2), -1e4)
            uvp[lit] = projector.project(q[lit])
            lit &= (uvp[:, 0] >= -0.5) & (uvp[:, 0] <= pw - 0.5) & (uvp[:, 1] >= -0.5) & (uvp[:, 1] <= ph - 0.5)
        if lit.any():  # shadow rays, in the scan frame: t = 1 at the projector centre
            k = np.flatnonzero(lit)
            origin = p[k] + face[k] * SHADOW_OFFSET_MM
            shadow = np.empty((len(k), 6))
            shadow[:, :3] = origin @ rot.T + centre
            shadow[:, 3:] = (c - origin) @ rot.T
            lit[k[self._occluded(shadow, 1.0 - SHADOW_SLACK)]] = False

        def grid(values: np.ndarray, fill: float) -> np.ndarray:
            out = np.full((n_pix, *values.shape[1:]), fill, values.dtype)
            out[sel] = values
            return out.reshape(h, w, *values.shape[1:])

        return ViewGeometry(hit.reshape(h, w), tri.reshape(h, w), vertex.reshape(h, w),
                            grid(p, np.nan), grid(normal, 0.0), grid(cos_l, 0.0), grid(cos_v, 0.0),
                            grid(cos_h, 0.0), grid(dist, np.nan), grid(lit, False))


def decoded_depth(points_cam: np.ndarray, lens: Lens) -> np.ndarray:
    """(h, w) camera z (mm) of a view's decoded points at the pixels they were decoded
    at (each lies on its pixel centre's ray, so projecting it finds that pixel); NaN
    where nothing was decoded."""
    w, h = lens.size_wh
    out = np.full((h, w), np.nan)
    p = np.asarray(points_cam, np.float64)
    p = p[np.isfinite(p).all(axis=1) & (p[:, 2] > 0)]
    if len(p):
        px = np.rint(lens.project(p)).astype(np.int64)
        ok = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        out[px[ok, 1], px[ok, 0]] = p[ok, 2]
    return out


def usable(geom: ViewGeometry, decoded_z: np.ndarray, tolerance_mm: float, edge_px: int) -> np.ndarray:
    """(h, w) bool: pixels whose reading is the mesh's surface under the projector alone:
    lit on the mesh, decoded (so the projector did reach it: no shadow of anything the mesh
    lacks, such as the table) at a point within ``tolerance_mm`` of the mesh, and at least
    ``edge_px`` from any pixel that is not (camera blur mixes surfaces at edges)."""
    import cv2

    with np.errstate(invalid="ignore"):
        ok = geom.lit & (np.abs(decoded_z - geom.points[:, :, 2]) <= tolerance_mm)
    if edge_px > 0:
        ok = cv2.erode(ok.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=edge_px,
                       borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    return ok
