"""The simulated world: casts camera rays once per view, then renders each pattern.

Physics per camera sub-sample: exact hit on the nearest body, projector shadow by a
visibility ray toward the projector centre, Lambertian irradiance (cosine and inverse
square), projector gamma and black level, projector and camera defocus, ambient light,
shot and read noise, saturation and 8-bit quantisation. Supersampling anti-aliases.
Everything is a pure function of state and seed.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import cv2
import numpy as np

from scanner.calibration.model import Calibration, LensParams, RigidTransform
from scanner.clock import SimClock
from scanner.config import RigConfig
from scanner.device_config import SimCameraConfig, SimProjectorConfig, SimTurntableConfig
from scanner.geometry import invert_transform, turntable_transform

from .scene import SceneBody, build_body

CHUNK_ROWS = 128  # sample rows cast at once: bounds memory at full resolution


@dataclass(frozen=True)
class GroundTruth:
    """The truth for every camera pixel of the current view (at pixel centres)."""

    u: np.ndarray  # (H, W) float64 true projector column, NaN where not seen
    v: np.ndarray
    points: np.ndarray  # (H, W, 3) camera-frame hit point (mm), NaN where not seen
    seen: np.ndarray  # the centre ray hits a body
    lit: np.ndarray  # the centre ray's hit is lit by the projector
    lit_fraction: np.ndarray  # fraction of the pixel's sub-samples that are lit
    object_id: np.ndarray  # index of the body hit at the centre, -1 where none
    pure: np.ndarray  # every sub-sample hits the same body as the centre


@dataclass(frozen=True)
class _Cast:
    """Per sample: where the projector lights it and how strongly (fixed within a view)."""

    map_u: np.ndarray  # float32 projector x, -1e4 where not lit
    map_v: np.ndarray
    gain: np.ndarray  # float32 DN per unit projector emission
    ambient: np.ndarray  # float32 DN from ambient light
    lit: np.ndarray
    hit_id: np.ndarray  # int16 body index, -1 where nothing is hit
    points: np.ndarray | None  # (n, 3) float64, kept only for the centre cast


class SimWorld:
    """Scene, sim camera optics, sim projector optics, the turntable's state and the sim
    clock. The sim devices of one rig share one world (their ``backend_class``), so
    what the sim projector shows is what the sim camera photographs, on one clock."""

    def __init__(self, rig: RigConfig, clock: SimClock | None = None) -> None:
        if not isinstance(rig.camera, SimCameraConfig) or not isinstance(rig.projector, SimProjectorConfig):
            raise ValueError("SimWorld needs a sim camera and a sim projector")
        self.rig = rig
        self.cam_cfg: SimCameraConfig = rig.camera
        self.proj_cfg: SimProjectorConfig = rig.projector
        self.tt_cfg = rig.turntable if isinstance(rig.turntable, SimTurntableConfig) else None
        self.camera_lens = self.cam_cfg.lens.lens()
        self.projector_lens = self.proj_cfg.lens.lens()
        self.world_from_projector = self.proj_cfg.world_from_projector.matrix()
        self.projector_from_world = invert_transform(self.world_from_projector)
        self.bodies: list[SceneBody] = [build_body(o) for o in rig.scene.objects]
        self.ambient = rig.scene.ambient
        self.turntable_angle = 0.0
        self.exposure_scale = 1.0  # current exposure / configured exposure
        self.analog_gain = 1.0  # amplifies signal and sensor noise alike
        self.lock = threading.RLock()
        self.clock = clock if clock is not None else SimClock()  # the sim devices' time base
        self._emission: np.ndarray | None = None
        self._previous: np.ndarray | None = None  # shown until _visible_at
        self._visible_at = -np.inf
        self._cast: _Cast | None = None
        self._truth: GroundTruth | None = None
        self._sample_rays: np.ndarray | None = None
        w, h = self.projector_lens.size_wh
        self._dark = np.zeros((h, w), np.float32)

    # ------------------------------------------------------------ state
    def set_turntable_angle(self, angle_rad: float) -> None:
        with self.lock:
            self.turntable_angle = float(angle_rad)
            for body in self.bodies:
                if body.on_turntable and self.tt_cfg is not None:
                    ax = self.tt_cfg.axis
                    m = turntable_transform(np.array(ax.point_mm), np.array(ax.direction), angle_rad)
                    body.pose = m @ body.world_from_local
            self._cast = None
            self._truth = None

    def set_body_pose(self, name: str, world_from_local: np.ndarray) -> None:
        """Move a body (the scripted board mover uses this); the next frame recasts."""
        with self.lock:
            for body in self.bodies:
                if body.name == name:
                    body.world_from_local = np.asarray(world_from_local, np.float64).copy()
                    body.pose = body.world_from_local.copy()
                    break
            else:
                raise KeyError(f"no scene body named {name!r}")
            self.set_turntable_angle(self.turntable_angle)  # re-applies the table, clears caches

    def set_pattern(self, pattern: np.ndarray | None, visible_at: float | None = None) -> None:
        """Show a uint8 pattern (None: projector dark) from time ``visible_at`` on (on
        ``self.clock``; None: at once); until then the camera still sees the previous one.
        Stores the blurred emission."""
        with self.lock:
            if visible_at is not None:
                self._previous = self._emission_at(visible_at)
            self._emission = None if pattern is None else self.emission(pattern)
            self._visible_at = -np.inf if visible_at is None else float(visible_at)

    def _emission_at(self, t: float) -> np.ndarray | None:
        """The emission on screen at time ``t`` (sim clock)."""
        return self._emission if t >= self._visible_at else self._previous

    def emission(self, pattern: np.ndarray) -> np.ndarray:
        """Linear light leaving the projector for a uint8 pattern, after its defocus."""
        cfg = self.proj_cfg
        lut = (cfg.black_level + (1 - cfg.black_level) * (np.arange(256) / 255.0) ** cfg.gamma)
        out = lut.astype(np.float32)[pattern]
        if cfg.blur_sigma_px > 0:
            out = cv2.GaussianBlur(out, (0, 0), cfg.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        return out

    # ------------------------------------------------------------ casting
    def _rays(self, offsets: np.ndarray) -> np.ndarray:
        s = len(offsets)
        w, h = self.camera_lens.size_wh
        xs = (np.arange(w)[:, None] + offsets[None, :]).ravel()
        ys = (np.arange(h)[:, None] + offsets[None, :]).ravel()
        gx, gy = np.meshgrid(xs, ys)
        pix = np.stack([gx.ravel(), gy.ravel()], axis=1)
        return self.camera_lens.rays(pix).reshape(h * s, w * s, 3)

    def _cast_rays(self, rays: np.ndarray, keep_points: bool) -> _Cast:
        hs, ws, _ = rays.shape
        map_u = np.empty((hs, ws), np.float32)
        map_v = np.empty_like(map_u)
        gain = np.empty_like(map_u)
        amb = np.empty_like(map_u)
        lit = np.empty((hs, ws), bool)
        hit_id = np.empty((hs, ws), np.int16)
        points = np.full((hs, ws, 3), np.nan) if keep_points else None
        for r0 in range(0, hs, CHUNK_ROWS):
            rows = slice(r0, min(hs, r0 + CHUNK_ROWS))
            d = rays[rows].reshape(-1, 3)
            res = self._shade(d)
            shp = rays[rows].shape[:2]
            map_u[rows], map_v[rows] = res[0].reshape(shp), res[1].reshape(shp)
            gain[rows], amb[rows] = res[2].reshape(shp), res[3].reshape(shp)
            lit[rows], hit_id[rows] = res[4].reshape(shp), res[5].reshape(shp)
            if keep_points:
                points[rows] = res[6].reshape(shp + (3,))
        return _Cast(map_u, map_v, gain, amb, lit, hit_id, points)

    def _nearest(self, o: np.ndarray, d: np.ndarray, t_min: float):
        n = len(d)
        t_best = np.full(n, np.inf)
        idx = np.full(n, -1, np.int16)
        normal = np.zeros((n, 3))
        for i, body in enumerate(self.bodies):
            t, nrm = body.intersect(o, d, t_min)
            closer = t < t_best
            t_best[closer] = t[closer]
            idx[closer] = i
            normal[closer] = nrm[closer]
        return t_best, idx, normal

    def _shade(self, d: np.ndarray):
        n = len(d)
        o = np.zeros_like(d)
        t, idx, normal = self._nearest(o, d, 1e-6)
        hit = idx >= 0
        p = d * np.where(hit, t, 0.0)[:, None]
        # normals face the camera (bodies are two-sided)
        flip = np.einsum("ij,ij->i", normal, d) > 0
        normal[flip] *= -1
        albedo = np.zeros(n)
        for i, body in enumerate(self.bodies):
            sel = idx == i
            if sel.any():
                albedo[sel] = body.albedo_at(p[sel])
        # projector: coordinates, frustum, facing, inverse square, shadow
        c_proj = self.world_from_projector[:3, 3]
        pp = p @ self.projector_from_world[:3, :3].T + self.projector_from_world[:3, 3]
        front = hit & (pp[:, 2] > 1.0)
        uv = np.full((n, 2), -1e4)
        if front.any():
            uv[front] = self.projector_lens.project(pp[front])
        pw, ph = self.projector_lens.size_wh
        inside = front & (uv[:, 0] >= -0.5) & (uv[:, 0] <= pw - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= ph - 0.5)
        to_proj = c_proj - p
        dist = np.linalg.norm(to_proj, axis=1)
        to_proj /= np.maximum(dist, 1e-9)[:, None]
        cos_p = np.einsum("ij,ij->i", normal, to_proj)
        lit = inside & (cos_p > 0)
        if lit.any():
            sel = np.flatnonzero(lit)
            origin = p[sel] + normal[sel] * 1e-4
            t_occ, _, _ = self._nearest(origin, to_proj[sel], 1e-4)
            lit[sel[t_occ < dist[sel] - 1e-3]] = False
        white = self.cam_cfg.white_level_dn
        ref = self.cam_cfg.reference_distance_mm
        gain = np.where(lit, albedo * white * cos_p * (ref / np.maximum(dist, 1e-9)) ** 2, 0.0)
        amb = albedo * white * self.ambient
        uv[~lit] = -1e4
        p[~hit] = np.nan
        return (uv[:, 0].astype(np.float32), uv[:, 1].astype(np.float32), gain.astype(np.float32),
                amb.astype(np.float32), lit, idx, p)

    def _view(self) -> _Cast:
        with self.lock:
            if self._cast is None:
                s = self.cam_cfg.supersampling
                if self._sample_rays is None:
                    self._sample_rays = self._rays((np.arange(s) + 0.5) / s - 0.5)
                self._cast = self._cast_rays(self._sample_rays, keep_points=False)
            return self._cast

    # ------------------------------------------------------------ rendering
    def render(self, rng: np.random.Generator, t: float | None = None) -> np.ndarray:
        """The camera image of the state at time ``t`` (default: the newest): uint8 (H, W)."""
        with self.lock:
            cast = self._view()
            emission = self._emission if t is None else self._emission_at(t)
            emission = self._dark if emission is None else emission
        light = cv2.remap(emission, cast.map_u, cast.map_v, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        signal = light * cast.gain + cast.ambient
        if self.exposure_scale != 1.0:
            signal *= np.float32(self.exposure_scale)
        w, h = self.camera_lens.size_wh
        if signal.shape != (h, w):
            signal = cv2.resize(signal, (w, h), interpolation=cv2.INTER_AREA)
        cfg = self.cam_cfg
        if cfg.blur_sigma_px > 0:
            signal = cv2.GaussianBlur(signal, (0, 0), cfg.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        np.maximum(signal, 0, out=signal)
        sigma = np.sqrt(cfg.read_noise_dn**2 + signal * (255.0 / cfg.full_well_e))
        noisy = signal + sigma * rng.standard_normal(signal.shape, dtype=np.float32)
        if self.analog_gain != 1.0:
            noisy *= np.float32(self.analog_gain)
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)

    # ------------------------------------------------------------ truth
    def ground_truth(self) -> GroundTruth:
        """Truth of the current view at pixel centres, plus sub-sample statistics."""
        with self.lock:
            if self._truth is None:
                self._truth = self._compute_truth()
            return self._truth

    def _compute_truth(self) -> GroundTruth:
        w, h = self.camera_lens.size_wh
        centre = self._cast_rays(self._rays(np.zeros(1)), keep_points=True)
        sub = self._view()
        s = self.cam_cfg.supersampling
        lit_frac = sub.lit.reshape(h, s, w, s).mean(axis=(1, 3))
        ids = sub.hit_id.reshape(h, s, w, s)
        pure = (ids == centre.hit_id[:, None, :, None]).all(axis=(1, 3))
        pts = centre.points
        seen = centre.hit_id >= 0
        pp = pts.reshape(-1, 3) @ self.projector_from_world[:3, :3].T + self.projector_from_world[:3, 3]
        uv = np.full((h * w, 2), np.nan)
        ok = seen.ravel() & (pp[:, 2] > 1.0)
        uv[ok] = self.projector_lens.project(pp[ok])
        return GroundTruth(uv[:, 0].reshape(h, w), uv[:, 1].reshape(h, w), pts, seen,
                           centre.lit, lit_frac, centre.hit_id, pure)

    def distance_to_surface(self, points: np.ndarray) -> np.ndarray:
        """Distance of camera-frame points (N, 3) to the nearest true surface (mm)."""
        p = np.asarray(points, np.float64)
        with self.lock:
            return np.min([b.distance(p) for b in self.bodies], axis=0)

    def true_calibration(self) -> Calibration:
        """The calibration a perfect wizard would find: the sim's true parameters."""
        cam: LensParams = self.cam_cfg.lens
        proj_from_cam = RigidTransform.from_matrix(self.projector_from_world)
        axis = self.tt_cfg.axis if self.tt_cfg is not None else None
        return Calibration(camera=cam, projector=self.proj_cfg.lens, proj_from_cam=proj_from_cam,
                           turntable=axis, source="sim-truth")
