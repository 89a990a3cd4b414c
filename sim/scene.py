"""Exact scene geometry for the simulator: planes, spheres, boxes and triangle meshes.

Each shape intersects rays in its own local frame; ``SceneBody`` places a shape in the
world with a pose (which a turntable may change) and gives it an albedo (and, when
configured, a specular lobe).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from scanner.scene_config import (
    BoxObject,
    CharucoTexture,
    CheckerTexture,
    MeshObject,
    NoiseTexture,
    PlaneObject,
    SceneObject,
    SphereObject,
)
from scanner.errors import ConfigError
from scanner.geometry import make_transform, rotation_from_rotvec
from scanner.sampling import sample_bilinear

MISS = np.inf
TEXEL_MM = 0.5
_TABLES: dict[tuple, tuple[np.ndarray, tuple[float, float], float]] = {}  # texture tables
_TABLES_MAX = 8  # a table is a few MB
_TABLE_LOCK = threading.Lock()


class Shape(ABC):
    """Ray intersection in the shape's local frame: distances (inf on miss) and normals."""

    @abstractmethod
    def intersect(self, o: np.ndarray, d: np.ndarray, t_min: float) -> tuple[np.ndarray, np.ndarray]:
        """Distance along unit rays (o, d) to the first hit beyond ``t_min``, and its normal."""

    @abstractmethod
    def distance(self, p: np.ndarray) -> np.ndarray:
        """Unsigned distance of local points to the surface."""


@dataclass
class Sphere(Shape):
    radius: float

    def intersect(self, o, d, t_min):
        b = np.einsum("ij,ij->i", o, d)
        c = np.einsum("ij,ij->i", o, o) - self.radius**2
        disc = b * b - c
        hit = disc >= 0
        root = np.sqrt(np.where(hit, disc, 0.0))
        t_near, t_far = -b - root, -b + root
        t = np.where(t_near > t_min, t_near, t_far)
        t = np.where(hit & (t > t_min), t, MISS)
        p = o + d * np.where(np.isfinite(t), t, 0.0)[:, None]
        return t, p / self.radius

    def distance(self, p):
        return np.abs(np.linalg.norm(p, axis=1) - self.radius)


@dataclass
class Plane(Shape):
    """Rectangle of size (w, h) in local z = 0."""

    size: tuple[float, float]

    def intersect(self, o, d, t_min):
        dz = d[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[:, 2] / dz
        x = o[:, 0] + t * d[:, 0]
        y = o[:, 1] + t * d[:, 1]
        inside = (np.abs(x) <= self.size[0] / 2) & (np.abs(y) <= self.size[1] / 2)
        t = np.where(inside & (t > t_min) & np.isfinite(t), t, MISS)
        n = np.zeros_like(o)
        n[:, 2] = 1.0
        return t, n

    def distance(self, p):
        half = np.asarray(self.size) / 2
        outside = np.maximum(np.abs(p[:, :2]) - half, 0.0)
        return np.sqrt((outside**2).sum(axis=1) + p[:, 2] ** 2)


@dataclass
class Box(Shape):
    """Axis-aligned box of full size (sx, sy, sz) centred on the local origin."""

    size: tuple[float, float, float]

    def intersect(self, o, d, t_min):
        half = np.asarray(self.size) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (-half - o) * inv
            t2 = (half - o) * inv
        t_lo = np.nanmax(np.minimum(t1, t2), axis=1)
        t_hi = np.nanmin(np.maximum(t1, t2), axis=1)
        t = np.where(t_lo > t_min, t_lo, t_hi)
        hit = (t_hi >= t_lo) & (t > t_min)
        t = np.where(hit, t, MISS)
        p = o + d * np.where(hit, t, 0.0)[:, None]
        face = np.argmax(np.abs(p) / half, axis=1)
        n = np.zeros_like(o)
        n[np.arange(len(o)), face] = np.sign(p[np.arange(len(o)), face])
        return t, n

    def distance(self, p):
        q = np.abs(p) - np.asarray(self.size) / 2
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = np.minimum(q.max(axis=1), 0.0)
        return np.abs(outside + inside)


class Mesh(Shape):
    """Triangle mesh intersected with Open3D's ray casting (Embree)."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, smooth: bool = False) -> None:
        import open3d as o3d

        self.vertices = np.asarray(vertices, np.float32)
        self.triangles = np.asarray(triangles, np.uint32)
        # smooth shading: unit area-weighted vertex normals, interpolated over each hit triangle
        self.vertex_normals = _vertex_normals(self.vertices, self.triangles) if smooth else None
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(self.vertices), o3d.core.Tensor(self.triangles)
        )
        self._o3c = o3d.core
        v = self.vertices.astype(np.float64)
        centre = (v.min(axis=0) + v.max(axis=0)) / 2 if len(v) else np.zeros(3)
        radius = float(np.linalg.norm(v - centre, axis=1).max()) if len(v) else 0.0
        # local centre and radius of a sphere round every vertex (a margin for float32 rays)
        self.bounding_sphere = (centre, radius * (1 + 1e-5) + 1e-3)

    def intersect(self, o, d, t_min):
        rays = np.concatenate([o + d * t_min, d], axis=1).astype(np.float32)
        t, normals = self.cast(rays)
        t = t.astype(np.float64)
        t = np.where(np.isfinite(t), t + t_min, MISS)
        return t, normals.astype(np.float64)

    def cast(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Embree's hit distances (n,) (inf on miss) and triangle normals (n, 3), float32,
        of local rays (n, 6) float32: origin, unit direction."""
        ans = self._scene.cast_rays(self._o3c.Tensor(rays))
        t, normals = ans["t_hit"].numpy(), ans["primitive_normals"].numpy()
        if self.vertex_normals is None:
            return t, normals
        hit = np.flatnonzero(np.isfinite(t))
        uv = ans["primitive_uvs"].numpy()[hit]
        corners = self.triangles[ans["primitive_ids"].numpy()[hit].astype(np.int64)]
        vn = self.vertex_normals
        smooth = ((1.0 - uv[:, :1] - uv[:, 1:]) * vn[corners[:, 0]] + uv[:, :1] * vn[corners[:, 1]]
                  + uv[:, 1:] * vn[corners[:, 2]])
        smooth /= np.maximum(np.linalg.norm(smooth, axis=1, keepdims=True), 1e-12)
        face = normals[hit]
        d = rays[hit, 3:]
        # on the same side of the ray as the face (at a grazing silhouette it may not be)
        same = np.sign(np.einsum("ij,ij->i", smooth, d)) == np.sign(np.einsum("ij,ij->i", face, d))
        normals[hit] = np.where(same[:, None], smooth, face)
        return t, normals

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance of points (local frame) to the surface."""
        q = self._o3c.Tensor(np.asarray(points, np.float32))
        return self._scene.compute_distance(q).numpy().astype(np.float64)

    @classmethod
    def load(cls, path, scale: float = 1.0, smooth: bool = False) -> "Mesh":
        import open3d as o3d

        mesh = o3d.io.read_triangle_mesh(str(path))
        if len(mesh.triangles) == 0:
            raise ConfigError(f"{path}: no triangles found (expected a PLY or OBJ mesh)")
        return cls(np.asarray(mesh.vertices) * scale, np.asarray(mesh.triangles), smooth)


def _vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(V, 3) float32 unit area-weighted vertex normals (outward for counter-clockwise
    triangles, as Embree's face normals)."""
    v = np.asarray(vertices, np.float64)
    t = np.asarray(triangles, np.int64)
    face = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, t[:, k], face)
    return (out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)).astype(np.float32)


def noise_albedo(tex: NoiseTexture, xy: np.ndarray) -> np.ndarray:
    """Smooth seeded albedo in [low, high] from a sum of random plane waves over local x, y."""
    rng = np.random.default_rng(tex.seed)
    n = 12
    freqs = rng.normal(size=(n, 2))
    freqs /= np.linalg.norm(freqs, axis=1, keepdims=True)
    freqs *= rng.uniform(0.5, 1.5, size=(n, 1)) * (2 * np.pi / tex.scale_mm)
    phases = rng.uniform(0, 2 * np.pi, size=n)
    f = np.cos(xy @ freqs.T + phases).sum(axis=1) / np.sqrt(n / 2)  # ~unit variance
    f = np.tanh(f / 1.5)  # soft-limit to (-1, 1)
    return tex.low + (tex.high - tex.low) * (f + 1) / 2


def checker_albedo(tex: CheckerTexture, xy: np.ndarray) -> np.ndarray:
    """Chessboard albedo at local plane points: the sign of sin(x) sin(y) over the
    squares, each factor softened with tanh over ``edge_mm``, so every inner corner is a
    point of exact symmetry. Squares are centred on the plane's origin."""
    cols, rows = tex.inner_corners
    sq = tex.square_mm
    half = np.array([(cols + 1) * sq / 2, (rows + 1) * sq / 2])
    k = sq / (np.pi * tex.edge_mm)  # slope of sin(pi x / sq) at a zero, per edge width
    # an inner corner sits at the origin when the number of squares is even
    fx = np.tanh(k * np.sin(np.pi * (xy[:, 0] + half[0]) / sq))
    fy = np.tanh(k * np.sin(np.pi * (xy[:, 1] + half[1]) / sq))
    sign = -fx * fy  # the first square, at (-half, -half), is dark
    inside = (np.abs(xy[:, 0]) <= half[0]) & (np.abs(xy[:, 1]) <= half[1])
    mid, amp = (tex.light + tex.dark) / 2, (tex.light - tex.dark) / 2
    return np.where(inside, mid + amp * sign, tex.light)


def texture_colors(tex: NoiseTexture | CheckerTexture, albedo: np.ndarray) -> np.ndarray:
    """(n, 3) RGB reflectance shares of a coloured texture at points of ``albedo``: its two
    colours blended by the albedo's place between the texture's two levels."""
    lo, hi = (tex.low, tex.high) if isinstance(tex, NoiseTexture) else (tex.dark, tex.light)
    phase = np.clip((albedo - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.full(len(albedo), 0.5)
    a, b = (np.asarray(c, np.float64) for c in tex.colors)
    return a + phase[:, None] * (b - a)


@dataclass(frozen=True)
class BodyMotion:
    """Linear velocity (mm/s) and angular velocity (rad/s, a rotation vector about the
    body's own origin), both in camera coordinates."""

    velocity: np.ndarray
    angular: np.ndarray

    def pose_at(self, world_from_local: np.ndarray, t: float) -> np.ndarray:
        """The pose ``world_from_local`` moved for ``t`` seconds."""
        rot = rotation_from_rotvec(self.angular * t) @ world_from_local[:3, :3]
        return make_transform(rot, world_from_local[:3, 3] + self.velocity * t)


@dataclass
class SceneBody:
    """A shape placed in the world, with albedo and whether it rides the turntable."""

    name: str
    shape: Shape
    world_from_local: np.ndarray
    albedo: float
    on_turntable: bool
    texture: NoiseTexture | CheckerTexture | CharucoTexture | None = None
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)  # RGB reflectance / albedo
    specular: tuple[float, float] | None = None  # Blinn-Phong (strength, shininess)
    motion: BodyMotion | None = None  # pose a function of the sim clock (None: still)
    pose: np.ndarray = field(default=None)  # current pose (changes with the turntable, motion)
    _texture_image: np.ndarray | None = field(default=None, repr=False)
    _texture_origin: tuple[float, float] = (0.0, 0.0)
    _texel_mm: float = TEXEL_MM

    def __post_init__(self) -> None:
        self.pose = self.world_from_local.copy()

    def to_local(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rot, t = self.pose[:3, :3], self.pose[:3, 3]
        return (o - t) @ rot, d @ rot

    def intersect(self, o: np.ndarray, d: np.ndarray, t_min: float = 1e-6):
        """World-frame distances and normals of rays (o, d) with this body."""
        ol, dl = self.to_local(o, d)
        t, n_local = self.shape.intersect(ol, dl, t_min)
        return t, n_local @ self.pose[:3, :3].T

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance of world points to this body's surface."""
        rot, t = self.pose[:3, :3], self.pose[:3, 3]
        return self.shape.distance((points - t) @ rot)

    def albedo_at(self, points: np.ndarray) -> np.ndarray:
        """Albedo at world points (n, 3) on this body."""
        if self.texture is None:
            return np.full(len(points), self.albedo)
        rot, t = self.pose[:3, :3], self.pose[:3, 3]
        return self.albedo_local((points - t) @ rot)

    @property
    def textured_color(self) -> bool:
        """Its colour varies over the surface (a texture with colours)."""
        return getattr(self.texture, "colors", None) is not None

    def color_at(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) RGB reflectance shares at world points (n, 3) on this body."""
        if not self.textured_color:
            return np.tile(np.asarray(self.color, np.float64), (len(points), 1))
        rot, t = self.pose[:3, :3], self.pose[:3, 3]
        return texture_colors(self.texture, self.albedo_local((points - t) @ rot))

    def albedo_local(self, local: np.ndarray) -> np.ndarray:
        """Albedo at local points (n, 2 or 3) on this body: textures vary over local x, y."""
        if self.texture is None:
            return np.full(len(local), self.albedo)
        if isinstance(self.texture, CheckerTexture):
            return checker_albedo(self.texture, local[:, :2])
        values = self._table_lookup(local[:, :2])
        if isinstance(self.texture, CharucoTexture):  # the plate beyond the print is light
            cols, rows = self.texture.board.squares
            sq = self.texture.board.square_mm
            inside = (np.abs(local[:, 0]) <= cols * sq / 2) & (np.abs(local[:, 1]) <= rows * sq / 2)
            values = np.where(inside, values, self.texture.light)
        return values

    def _table_lookup(self, xy: np.ndarray) -> np.ndarray:
        """The texture tabulated once, sampled bilinearly at local plane points."""
        if self._texture_image is None:
            self._texture_image, self._texture_origin, self._texel_mm = self._tabulated()
        (ox, oy), t = self._texture_origin, self._texel_mm
        values = sample_bilinear(self._texture_image, (xy[:, 0] - ox) / t, (xy[:, 1] - oy) / t)
        return values.astype(np.float64)

    def _tabulated(self) -> tuple[np.ndarray, tuple[float, float], float]:
        """``_tabulate``'s table, shared by every body with the same texture and shape (the
        table is a pure function of both, and costs a second or more to make)."""
        size = self.shape.size if isinstance(self.shape, Plane) else None
        key = (type(self.texture).__name__, self.texture.model_dump_json(), size)
        with _TABLE_LOCK:
            table = _TABLES.get(key)
            if table is None:
                table = self._tabulate()
                table[0].setflags(write=False)
                _TABLES[key] = table
                while len(_TABLES) > _TABLES_MAX:
                    _TABLES.pop(next(iter(_TABLES)))
            return table

    def _tabulate(self) -> tuple[np.ndarray, tuple[float, float], float]:
        """(table, plane position of its first sample, sample spacing in mm). ChArUco: the
        board as printed (OpenCV draws it) at its texel size, centred on the plane, image
        rows along +y. Noise: at TEXEL_MM over the plane (the texture varies over tens of
        mm, so the table is exact to 0.2 %)."""
        tex = self.texture
        if isinstance(tex, CharucoTexture):
            printed = tex.board.image(1.0 / tex.texel_mm).astype(np.float32) / 255.0
            cols, rows = tex.board.squares
            half = tex.texel_mm / 2  # texel i covers [i, i + 1) texels: its sample is its centre
            origin = (-cols * tex.board.square_mm / 2 + half, -rows * tex.board.square_mm / 2 + half)
            return tex.dark + (tex.light - tex.dark) * printed, origin, tex.texel_mm
        w, h = self.shape.size if isinstance(self.shape, Plane) else (1000.0, 1000.0)
        nx, ny = int(np.ceil(w / TEXEL_MM)) + 3, int(np.ceil(h / TEXEL_MM)) + 3
        gx, gy = np.meshgrid(np.arange(nx) * TEXEL_MM - w / 2 - TEXEL_MM,
                             np.arange(ny) * TEXEL_MM - h / 2 - TEXEL_MM)
        values = noise_albedo(tex, np.stack([gx.ravel(), gy.ravel()], axis=1))
        return values.reshape(ny, nx).astype(np.float32), (-w / 2 - TEXEL_MM, -h / 2 - TEXEL_MM), TEXEL_MM


def build_body(obj: SceneObject) -> SceneBody:
    """A SceneBody from its config."""
    if isinstance(obj, SphereObject):
        shape: Shape = Sphere(obj.radius_mm)
    elif isinstance(obj, PlaneObject):
        shape = Plane(tuple(obj.size_mm))
    elif isinstance(obj, BoxObject):
        shape = Box(tuple(obj.size_mm))
    elif isinstance(obj, MeshObject):
        shape = Mesh.load(obj.path, obj.scale, obj.shading == "smooth")
    else:  # pragma: no cover - the config union is closed
        raise ConfigError(f"unknown scene object kind {obj.kind!r}")
    texture = obj.texture if isinstance(obj, PlaneObject) else None
    spec = None if obj.specular is None else (obj.specular.strength, obj.specular.shininess)
    motion = None
    if obj.motion is not None and obj.motion.moves:
        motion = BodyMotion(np.asarray(obj.motion.velocity_mm_s, np.float64),
                            np.radians(np.asarray(obj.motion.angular_velocity_deg_s, np.float64)))
    return SceneBody(obj.name or obj.kind, shape, obj.pose.matrix(), obj.albedo,
                     obj.on_turntable, texture, tuple(obj.color), spec, motion)
