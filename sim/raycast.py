"""Compiled ray casting for the simulator: camera sub-sample rays into the scene bodies,
their projector coordinates and projector shadows, in a few passes per block of rows.

The numpy shapes of sim/scene.py (``Shape.intersect``) stay the reference; the kernels
here do the same float64 arithmetic, in the same order, one ray at a time (no per-ray
temporaries, no interpreter), compiled by numba and parallel over rays. Planes, spheres
and boxes are intersected in the kernels; triangle meshes stay with Open3D's Embree
(what ``Mesh.intersect`` uses), their rays built and their hits merged by the kernels;
only rays that meet a mesh's bounding sphere go to Embree.
Results equal the numpy path's except in the last bits of some float64 values (matrix
products there go through BLAS, whose order of summation is its own).

Undistorted camera rays depend on the lens only, so ``camera_rays`` keeps them for
every view and every SimWorld of the process (a few lenses, bounded).
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from scanner.kernels import PARALLEL_LOCK
from scanner.optics import Lens

from .lens import lens_vector
from .scene import Box, Mesh, Plane, SceneBody, Sphere

SPHERE, PLANE, BOX, MESH = 0, 1, 2, 3
SHADOW_T_MIN = 1e-4  # shadow rays start this far off the surface, along its normal
SHADOW_SLACK = 1e-3  # an occluder must be this much nearer than the projector
PRIMARY_T_MIN = 1e-6
FRONT_Z = 1.0  # points nearer the projector plane than this (mm) are not lit

# ------------------------------------------------------------------ camera rays
_RAY_CACHE: OrderedDict[tuple, np.ndarray] = OrderedDict()
_RAY_CACHE_BYTES = 512 * 2**20  # a lens at 2x2 supersampling takes 157 MB (sub-samples and centres)
_RAY_LOCK = threading.Lock()


def camera_rays(lens: Lens, offsets: np.ndarray) -> np.ndarray:
    """Unit rays (h*s, w*s, 3) float64 of the sub-samples at ``offsets`` (s of them, in
    pixels from each pixel centre, the same along x and y), undistorted: computed once per
    lens and offsets, shared read-only by every caller (least recently used go first)."""
    offsets = np.asarray(offsets, np.float64)
    key = (tuple(lens.size_wh), lens.K.tobytes(), np.asarray(lens.dist, np.float64).tobytes(),
           offsets.tobytes())
    with _RAY_LOCK:
        rays = _RAY_CACHE.get(key)
        if rays is not None:
            _RAY_CACHE.move_to_end(key)
            return rays
        s = len(offsets)
        w, h = lens.size_wh
        xs = (np.arange(w)[:, None] + offsets[None, :]).ravel()
        ys = (np.arange(h)[:, None] + offsets[None, :]).ravel()
        gx, gy = np.meshgrid(xs, ys)
        pix = np.stack([gx.ravel(), gy.ravel()], axis=1)
        # each point undistorts on its own, and OpenCV lets go of the GIL: use every core
        parts = np.array_split(pix, 4 * (os.cpu_count() or 1))
        with ThreadPoolExecutor(os.cpu_count()) as pool:
            rays = np.concatenate(list(pool.map(lens.rays, parts))).reshape(h * s, w * s, 3)
        rays.setflags(write=False)
        _RAY_CACHE[key] = rays
        while sum(r.nbytes for r in _RAY_CACHE.values()) > _RAY_CACHE_BYTES and len(_RAY_CACHE) > 1:
            _RAY_CACHE.popitem(last=False)
        return rays


# ------------------------------------------------------------------ packed scene
@dataclass(frozen=True)
class PackedScene:
    """The bodies at their current poses, as arrays the kernels read."""

    kind: np.ndarray  # (n,) int64: SPHERE, PLANE, BOX or MESH
    rot: np.ndarray  # (n, 3, 3) world_from_local rotation
    trans: np.ndarray  # (n, 3) world_from_local translation
    param: np.ndarray  # (n, 3): sphere (r, r^2, 0), plane (w/2, h/2, 0), box half sizes
    albedo: np.ndarray  # (n,) constant albedo, NaN for a textured body
    mesh_slot: np.ndarray  # (n,) int64 row of a mesh body in the mesh hit arrays, -1 if none
    meshes: tuple[tuple[int, Mesh], ...]  # (body index, mesh) of each mesh body


def pack(bodies: list[SceneBody]) -> PackedScene:
    """The kernels' view of ``bodies`` at their current poses."""
    n = len(bodies)
    kind = np.empty(n, np.int64)
    rot = np.empty((max(n, 1), 3, 3))
    trans = np.zeros((max(n, 1), 3))
    param = np.zeros((max(n, 1), 3))
    albedo = np.full(n, np.nan)
    slot = np.full(n, -1, np.int64)
    meshes = []
    for i, body in enumerate(bodies):
        rot[i] = body.pose[:3, :3]
        trans[i] = body.pose[:3, 3]
        shape = body.shape
        if isinstance(shape, Sphere):
            kind[i] = SPHERE
            param[i, :2] = shape.radius, shape.radius**2
        elif isinstance(shape, Plane):
            kind[i] = PLANE
            param[i, :2] = shape.size[0] / 2, shape.size[1] / 2
        elif isinstance(shape, Box):
            kind[i] = BOX
            param[i] = np.asarray(shape.size) / 2
        elif isinstance(shape, Mesh):
            kind[i] = MESH
            slot[i] = len(meshes)
            meshes.append((i, shape))
        else:
            raise TypeError(f"no compiled caster for {type(shape).__name__}")
        if body.texture is None:
            albedo[i] = body.albedo
    return PackedScene(kind, rot, trans, param, albedo, slot, tuple(meshes))


# ------------------------------------------------------------------ per-ray kernels
@njit(cache=True, inline="always", error_model="numpy")
def _sphere(param, o0, o1, o2, d0, d1, d2, t_min):
    """Sphere.intersect for one local ray: (t, local normal)."""
    b = o0 * d0 + o1 * d1 + o2 * d2
    c = (o0 * o0 + o1 * o1 + o2 * o2) - param[1]
    disc = b * b - c
    hit = disc >= 0
    root = np.sqrt(disc if hit else 0.0)
    t_near = -b - root
    t_far = -b + root
    t = t_near if t_near > t_min else t_far
    if not (hit and t > t_min):
        return np.inf, 0.0, 0.0, 0.0
    r = param[0]
    return t, (o0 + d0 * t) / r, (o1 + d1 * t) / r, (o2 + d2 * t) / r


@njit(cache=True, inline="always", error_model="numpy")
def _plane(param, o0, o1, o2, d0, d1, d2, t_min):
    """Plane.intersect for one local ray."""
    t = -o2 / d2
    x = o0 + t * d0
    y = o1 + t * d1
    inside = (abs(x) <= param[0]) and (abs(y) <= param[1])
    if inside and t > t_min and np.isfinite(t):
        return t, 0.0, 0.0, 1.0
    return np.inf, 0.0, 0.0, 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _slab(half, o, inv):
    """min and max of a slab's two crossings, NaN when either is (as np.minimum does)."""
    t1 = (-half - o) * inv
    t2 = (half - o) * inv
    if np.isnan(t1) or np.isnan(t2):
        return np.nan, np.nan
    return min(t1, t2), max(t1, t2)


@njit(cache=True, inline="always")
def _nanmax(a, b):
    if np.isnan(a):
        return b
    if np.isnan(b):
        return a
    return max(a, b)


@njit(cache=True, inline="always")
def _nanmin(a, b):
    if np.isnan(a):
        return b
    if np.isnan(b):
        return a
    return min(a, b)


@njit(cache=True, inline="always", error_model="numpy")
def _box(param, o0, o1, o2, d0, d1, d2, t_min):
    """Box.intersect for one local ray."""
    lo0, hi0 = _slab(param[0], o0, 1.0 / d0)
    lo1, hi1 = _slab(param[1], o1, 1.0 / d1)
    lo2, hi2 = _slab(param[2], o2, 1.0 / d2)
    t_lo = _nanmax(_nanmax(lo0, lo1), lo2)
    t_hi = _nanmin(_nanmin(hi0, hi1), hi2)
    t = t_lo if t_lo > t_min else t_hi
    if not ((t_hi >= t_lo) and (t > t_min)):
        return np.inf, 0.0, 0.0, 0.0
    p0 = o0 + d0 * t
    p1 = o1 + d1 * t
    p2 = o2 + d2 * t
    q0 = abs(p0) / param[0]
    q1 = abs(p1) / param[1]
    q2 = abs(p2) / param[2]
    face = 0
    best = q0
    if q1 > best or (np.isnan(q1) and not np.isnan(best)):
        face, best = 1, q1
    if q2 > best or (np.isnan(q2) and not np.isnan(best)):
        face = 2
    if face == 0:
        return t, np.sign(p0), 0.0, 0.0
    if face == 1:
        return t, 0.0, np.sign(p1), 0.0
    return t, 0.0, 0.0, np.sign(p2)


@njit(cache=True, inline="always", error_model="numpy")
def _nearest(kind, rot, trans, param, slot, mesh_t, mesh_n, j, o0, o1, o2, d0, d1, d2, t_min,
             t_stop):
    """Nearest body along one world ray: (t, body index or -1, world normal).

    Bodies are taken in order and a later one wins only when strictly nearer (as the numpy
    path does). Mesh bodies read their Embree hit from row ``slot[b]``, column ``j``.
    ``t_stop``: return as soon as a hit nearer than this is found (shadow rays)."""
    t_best = np.inf
    idx = -1
    n0 = n1 = n2 = 0.0
    for b in range(kind.shape[0]):
        r = rot[b]
        k = kind[b]
        if k == MESH:
            th = mesh_t[slot[b], j]
            if not np.isfinite(th):
                continue
            t = np.float64(th) + t_min
            m0 = np.float64(mesh_n[slot[b], j, 0])
            m1 = np.float64(mesh_n[slot[b], j, 1])
            m2 = np.float64(mesh_n[slot[b], j, 2])
        else:
            a0 = o0 - trans[b, 0]
            a1 = o1 - trans[b, 1]
            a2 = o2 - trans[b, 2]
            l0 = a0 * r[0, 0] + a1 * r[1, 0] + a2 * r[2, 0]
            l1 = a0 * r[0, 1] + a1 * r[1, 1] + a2 * r[2, 1]
            l2 = a0 * r[0, 2] + a1 * r[1, 2] + a2 * r[2, 2]
            e0 = d0 * r[0, 0] + d1 * r[1, 0] + d2 * r[2, 0]
            e1 = d0 * r[0, 1] + d1 * r[1, 1] + d2 * r[2, 1]
            e2 = d0 * r[0, 2] + d1 * r[1, 2] + d2 * r[2, 2]
            if k == SPHERE:
                t, m0, m1, m2 = _sphere(param[b], l0, l1, l2, e0, e1, e2, t_min)
            elif k == PLANE:
                t, m0, m1, m2 = _plane(param[b], l0, l1, l2, e0, e1, e2, t_min)
            else:
                t, m0, m1, m2 = _box(param[b], l0, l1, l2, e0, e1, e2, t_min)
        if t < t_best:
            t_best = t
            idx = b
            n0 = m0 * r[0, 0] + m1 * r[0, 1] + m2 * r[0, 2]
            n1 = m0 * r[1, 0] + m1 * r[1, 1] + m2 * r[1, 2]
            n2 = m0 * r[2, 0] + m1 * r[2, 1] + m2 * r[2, 2]
            if t_best < t_stop:
                break
    return t_best, idx, n0, n1, n2


@njit(cache=True, inline="always", error_model="numpy")
def _toward_projector(p0, p1, p2, n0, n1, n2, proj_rot, proj_t, centre, lens, size):
    """Projector pixel (u, v) of a camera-frame point (-1e4 where it is behind the
    projector; ``lens``: sim.lens.lens_vector), whether that lies on the projector image, the unit direction to the
    projector centre, the distance to it and the cosine of the incidence at normal n."""
    q0 = p0 * proj_rot[0, 0] + p1 * proj_rot[0, 1] + p2 * proj_rot[0, 2] + proj_t[0]
    q1 = p0 * proj_rot[1, 0] + p1 * proj_rot[1, 1] + p2 * proj_rot[1, 2] + proj_t[1]
    q2 = p0 * proj_rot[2, 0] + p1 * proj_rot[2, 1] + p2 * proj_rot[2, 2] + proj_t[2]
    u = v = -1e4
    inside = False
    if q2 > FRONT_Z:  # Lens.project, term by term
        fx, fy, cx, cy, k1, k2, c1, c2, k3 = (lens[0], lens[1], lens[2], lens[3], lens[4],
                                              lens[5], lens[6], lens[7], lens[8])
        x = q0 / q2
        y = q1 / q2
        r2 = x * x + y * y
        if lens.shape[0] > 9:  # OpenCV's full model (sim.lens.FullModelLens.project)
            k4, k5, k6, s1, s2, s3, s4 = (lens[9], lens[10], lens[11], lens[12], lens[13],
                                          lens[14], lens[15])
            radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
            xd = x * radial + 2 * c1 * x * y + c2 * (r2 + 2 * x * x) + r2 * (s1 + r2 * s2)
            yd = y * radial + c1 * (r2 + 2 * y * y) + 2 * c2 * x * y + r2 * (s3 + r2 * s4)
        else:
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = x * radial + 2 * c1 * x * y + c2 * (r2 + 2 * x * x)
            yd = y * radial + c1 * (r2 + 2 * y * y) + 2 * c2 * x * y
        u = fx * xd + cx
        v = fy * yd + cy
        inside = (u >= -0.5) and (u <= size[0] - 0.5) and (v >= -0.5) and (v <= size[1] - 0.5)
    w0 = centre[0] - p0
    w1 = centre[1] - p1
    w2 = centre[2] - p2
    dist = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    s = max(dist, 1e-9)
    w0 /= s
    w1 /= s
    w2 /= s
    cos_p = n0 * w0 + n1 * w1 + n2 * w2
    return u, v, inside, w0, w1, w2, dist, cos_p


# ------------------------------------------------------------------ passes
@njit(cache=True, parallel=True, error_model="numpy")
def _mesh_rays(d, origin, rot, trans, t_min, centre, radius, out, near):
    """Embree rays (n, 6) float32 of world rays (origin (n, 3), or (1, 3) for all), in a
    mesh's local frame, started ``t_min`` along (as Mesh.intersect does), and whether
    each meets the mesh's bounding sphere (those that do not cannot hit it)."""
    for i in prange(d.shape[0]):
        j = min(np.int64(i), origin.shape[0] - 1)
        a0 = origin[j, 0] - trans[0]
        a1 = origin[j, 1] - trans[1]
        a2 = origin[j, 2] - trans[2]
        for c in range(3):
            lo = a0 * rot[0, c] + a1 * rot[1, c] + a2 * rot[2, c]
            ld = d[i, 0] * rot[0, c] + d[i, 1] * rot[1, c] + d[i, 2] * rot[2, c]
            out[i, c] = np.float32(lo + ld * t_min)
            out[i, 3 + c] = np.float32(ld)
        # the float32 ray as Embree takes it, from t = 0 on
        q0 = np.float64(out[i, 0]) - centre[0]
        q1 = np.float64(out[i, 1]) - centre[1]
        q2 = np.float64(out[i, 2]) - centre[2]
        e0, e1, e2 = np.float64(out[i, 3]), np.float64(out[i, 4]), np.float64(out[i, 5])
        a = e0 * e0 + e1 * e1 + e2 * e2
        b = q0 * e0 + q1 * e1 + q2 * e2
        disc = b * b - a * (q0 * q0 + q1 * q1 + q2 * q2 - radius * radius)
        near[i] = disc >= 0 and -b + np.sqrt(max(disc, 0.0)) >= 0


@njit(cache=True, parallel=True, error_model="numpy")
def _primary(d, kind, rot, trans, param, slot, mesh_t, mesh_n, albedo_const, proj_rot, proj_t,
             centre, lens, size, hit_id, points, normals, albedo, lit):
    """Camera rays from the origin: nearest body, hit point, normal facing the camera,
    constant albedo (NaN: textured, filled in later) and whether the projector can light
    the point before shadows (on its image, facing it)."""
    for i in prange(d.shape[0]):
        d0, d1, d2 = d[i, 0], d[i, 1], d[i, 2]
        t, idx, n0, n1, n2 = _nearest(kind, rot, trans, param, slot, mesh_t, mesh_n, i, 0.0, 0.0,
                                      0.0, d0, d1, d2, PRIMARY_T_MIN, -np.inf)
        s = t if idx >= 0 else 0.0
        p0, p1, p2 = d0 * s, d1 * s, d2 * s
        if n0 * d0 + n1 * d1 + n2 * d2 > 0:  # bodies are two-sided
            n0, n1, n2 = -n0, -n1, -n2
        hit_id[i] = idx
        points[i, 0], points[i, 1], points[i, 2] = p0, p1, p2
        normals[i, 0], normals[i, 1], normals[i, 2] = n0, n1, n2
        albedo[i] = albedo_const[idx] if idx >= 0 else 0.0
        if idx < 0:
            lit[i] = False
            continue
        _, _, inside, _, _, _, _, cos_p = _toward_projector(p0, p1, p2, n0, n1, n2, proj_rot,
                                                            proj_t, centre, lens, size)
        lit[i] = inside and cos_p > 0


@njit(cache=True, parallel=True)
def _local_xy(sel, points, rot, trans, out):
    """Local x, y (n, 2) of world points ``sel`` on a body (its textures vary over them)."""
    for j in prange(sel.shape[0]):
        i = sel[j]
        a0 = points[i, 0] - trans[0]
        a1 = points[i, 1] - trans[1]
        a2 = points[i, 2] - trans[2]
        for c in range(2):
            out[j, c] = a0 * rot[0, c] + a1 * rot[1, c] + a2 * rot[2, c]


@njit(cache=True, parallel=True, error_model="numpy")
def _shadow_rays(sel, points, normals, centre, origin, direction, dist):
    """Origins (off the surface), unit directions and distances of the shadow rays of
    samples ``sel``."""
    for j in prange(sel.shape[0]):
        i = sel[j]
        w0 = centre[0] - points[i, 0]
        w1 = centre[1] - points[i, 1]
        w2 = centre[2] - points[i, 2]
        r = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        s = max(r, 1e-9)
        direction[j, 0], direction[j, 1], direction[j, 2] = w0 / s, w1 / s, w2 / s
        for c in range(3):
            origin[j, c] = points[i, c] + normals[i, c] * SHADOW_T_MIN
        dist[j] = r


@njit(cache=True, parallel=True, error_model="numpy")
def _shadow(sel, origin, direction, dist, kind, rot, trans, param, slot, mesh_t, mesh_n, lit):
    """Clears ``lit`` of samples ``sel`` whose ray to the projector hits a body first."""
    for j in prange(sel.shape[0]):
        stop = dist[j] - SHADOW_SLACK
        t, _, _, _, _ = _nearest(kind, rot, trans, param, slot, mesh_t, mesh_n, j, origin[j, 0],
                                 origin[j, 1], origin[j, 2], direction[j, 0], direction[j, 1],
                                 direction[j, 2], SHADOW_T_MIN, stop)
        if t < stop:
            lit[sel[j]] = False


@njit(cache=True, parallel=True, error_model="numpy")
def _finish(hit_id, points, normals, albedo, lit, white, ref, ambient, proj_rot, proj_t, centre,
            lens, size, map_u, map_v, gain, amb, keep_points):
    """float32 lookup tables: projector (u, v) (-1e4 where unlit), gain per unit emission
    (albedo, cosine, inverse square) and ambient; hit points NaN where nothing is hit."""
    for i in prange(hit_id.shape[0]):
        a = albedo[i]
        amb[i] = np.float32(a * white * ambient)
        if lit[i]:
            u, v, _, _, _, _, dist, cos_p = _toward_projector(
                points[i, 0], points[i, 1], points[i, 2], normals[i, 0], normals[i, 1],
                normals[i, 2], proj_rot, proj_t, centre, lens, size)
            q = ref / max(dist, 1e-9)
            gain[i] = np.float32(a * white * cos_p * (q * q))
            map_u[i] = np.float32(u)
            map_v[i] = np.float32(v)
        else:
            gain[i] = np.float32(0.0)
            map_u[i] = np.float32(-1e4)
            map_v[i] = np.float32(-1e4)
        if keep_points and hit_id[i] < 0:
            points[i, 0] = points[i, 1] = points[i, 2] = np.nan


@njit(cache=True, parallel=True, error_model="numpy")
def _nearest_all(origin, d, kind, rot, trans, param, slot, mesh_t, mesh_n, t_min, t, idx, normals):
    for i in prange(d.shape[0]):
        j = min(np.int64(i), origin.shape[0] - 1)
        t[i], idx[i], normals[i, 0], normals[i, 1], normals[i, 2] = _nearest(
            kind, rot, trans, param, slot, mesh_t, mesh_n, i, origin[j, 0], origin[j, 1],
            origin[j, 2], d[i, 0], d[i, 1], d[i, 2], t_min, -np.inf)


# ------------------------------------------------------------------ driver
@dataclass(frozen=True)
class Optics:
    """What shading needs beyond the bodies: projector pose and lens, camera levels."""

    projector_from_world: np.ndarray  # 4x4
    world_from_projector: np.ndarray  # 4x4, its inverse as configured (the centre comes from it)
    projector_lens: Lens
    white_dn: float
    reference_mm: float
    ambient: float


@dataclass(frozen=True)
class CastBlock:
    """Where ``cast_block`` writes one block of samples: lookup tables and, when wanted,
    hit points (flat, writable; views of the view's tables)."""

    map_u: np.ndarray  # float32 (n,)
    map_v: np.ndarray
    gain: np.ndarray
    ambient: np.ndarray
    lit: np.ndarray  # bool
    hit_id: np.ndarray  # int16
    points: np.ndarray | None  # (n, 3) float64, NaN where nothing is hit


def _embree(scene: PackedScene, d: np.ndarray, origin: np.ndarray, t_min: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """Embree hit distances (m, n) and local normals (m, n, 3), float32, of every mesh body."""
    m, n = len(scene.meshes), len(d)
    if m == 0:
        return np.empty((0, 0), np.float32), np.empty((0, 0, 3), np.float32)
    t_hit = np.full((m, n), np.inf, np.float32)
    normals = np.empty((m, n, 3), np.float32)  # left undefined where t_hit is inf
    rays = np.empty((n, 6), np.float32)
    near = np.empty(n, np.bool_)
    for row, (b, mesh) in enumerate(scene.meshes):
        centre, radius = mesh.bounding_sphere
        with PARALLEL_LOCK:
            _mesh_rays(d, origin, scene.rot[b], scene.trans[b], t_min, centre, radius, rays, near)
        sel = np.flatnonzero(near)
        if len(sel):  # Embree only for the rays that can hit
            t_hit[row, sel], normals[row, sel] = mesh.cast(rays[sel])
    return t_hit, normals


def nearest_hits(scene: PackedScene, origin: np.ndarray, d: np.ndarray, t_min: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit of world rays (origin (n, 3) or (1, 3), unit d (n, 3)) beyond ``t_min``:
    distance (inf on miss), body index (-1) and world normal (as the body gives it)."""
    origin = np.ascontiguousarray(origin, np.float64)
    d = np.ascontiguousarray(d, np.float64)
    n = len(d)
    t = np.empty(n)
    idx = np.empty(n, np.int16)
    normals = np.empty((n, 3))
    mesh_t, mesh_n = _embree(scene, d, origin, t_min)
    with PARALLEL_LOCK:
        _nearest_all(origin, d, scene.kind, scene.rot, scene.trans, scene.param, scene.mesh_slot,
                     mesh_t, mesh_n, t_min, t, idx, normals)
    return t, idx, normals


def cast_block(bodies: list[SceneBody], scene: PackedScene, optics: Optics, d: np.ndarray,
               out: CastBlock) -> None:
    """Cast camera rays ``d`` (n, 3) from the camera centre and shade their hits into ``out``."""
    n = len(d)
    d = np.ascontiguousarray(d, np.float64)
    pfw = optics.projector_from_world
    proj_rot = np.ascontiguousarray(pfw[:3, :3])
    proj_t = np.ascontiguousarray(pfw[:3, 3])
    centre = np.ascontiguousarray(optics.world_from_projector[:3, 3])
    lens = optics.projector_lens
    lens_v = lens_vector(lens)
    size = np.array(lens.size_wh, np.float64)
    hit_id, lit = out.hit_id, out.lit
    keep_points = out.points is not None
    points = out.points if keep_points else np.empty((n, 3))
    normals = np.empty((n, 3))
    albedo = np.empty(n)
    mesh_t, mesh_n = _embree(scene, d, np.zeros((1, 3)), PRIMARY_T_MIN)
    with PARALLEL_LOCK:
        _primary(d, scene.kind, scene.rot, scene.trans, scene.param, scene.mesh_slot, mesh_t,
                 mesh_n, scene.albedo, proj_rot, proj_t, centre, lens_v, size, hit_id, points,
                 normals, albedo, lit)
    for i, body in enumerate(bodies):  # textures: the samplers of sim/scene.py
        if np.isnan(scene.albedo[i]):
            sel = np.flatnonzero(hit_id == i)
            if len(sel):
                local = np.empty((len(sel), 2))
                with PARALLEL_LOCK:
                    _local_xy(sel, points, scene.rot[i], scene.trans[i], local)
                albedo[sel] = body.albedo_local(local)
    sel = np.flatnonzero(lit)
    if len(sel):
        origin = np.empty((len(sel), 3))
        direction = np.empty((len(sel), 3))
        dist = np.empty(len(sel))
        with PARALLEL_LOCK:
            _shadow_rays(sel, points, normals, centre, origin, direction, dist)
        mesh_t, mesh_n = _embree(scene, direction, origin, SHADOW_T_MIN)
        with PARALLEL_LOCK:
            _shadow(sel, origin, direction, dist, scene.kind, scene.rot, scene.trans, scene.param,
                    scene.mesh_slot, mesh_t, mesh_n, lit)
    with PARALLEL_LOCK:
        _finish(hit_id, points, normals, albedo, lit, float(optics.white_dn), float(optics.reference_mm),
                float(optics.ambient), proj_rot, proj_t, centre, lens_v, size, out.map_u, out.map_v,
                out.gain, out.ambient, keep_points)
    for i, body in enumerate(bodies):
        if body.specular is not None:
            sel = np.flatnonzero(lit & (hit_id == i))
            if len(sel):
                out.gain[sel] = specular_gain(points[sel], normals[sel], albedo[sel], centre,
                                              body.specular, optics)


def specular_gain(points: np.ndarray, normals: np.ndarray, albedo: np.ndarray, centre: np.ndarray,
                  specular: tuple[float, float], optics: Optics) -> np.ndarray:
    """float32 gain of lit samples on a glossy body: the Lambertian term plus a
    Blinn-Phong lobe, strength * cos(n, h)^shininess, h halfway between the directions
    to the projector (the light) and to the camera (at the origin); both fall off with
    the inverse square of the distance to the projector."""
    to_proj = centre - points
    dist = np.maximum(np.linalg.norm(to_proj, axis=1), 1e-9)
    to_proj /= dist[:, None]
    half = to_proj - points / np.maximum(np.linalg.norm(points, axis=1), 1e-9)[:, None]
    half /= np.maximum(np.linalg.norm(half, axis=1), 1e-12)[:, None]
    cos_p = np.einsum("ij,ij->i", normals, to_proj)
    cos_h = np.clip(np.einsum("ij,ij->i", normals, half), 0.0, 1.0)
    strength, shininess = specular
    q = optics.reference_mm / dist
    white = float(optics.white_dn)
    return (white * (q * q) * (albedo * cos_p + strength * cos_h**shininess)).astype(np.float32)
