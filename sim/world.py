"""The simulated world: casts camera rays once per view, then renders each pattern.

Physics per camera sub-sample: exact hit on the nearest body, projector shadow by a
visibility ray toward the projector centre, Lambertian irradiance (cosine and inverse
square), an optional Blinn-Phong specular lobe, projector gamma and black level, projector
and camera blur (fixed, or thin-lens defocus by depth: sim.defocus), lenses with terms the
calibration does not fit (sim.lens), ambient light, shot and read noise, saturation and
quantisation. Supersampling anti-aliases.
Colour: RGB patterns light the scene through the projector's colour mixing matrix (the
primaries as the camera's channels see them); a colour camera sees each body's (or
coloured texture's) RGB reflectance, under ambient light of a colour, optionally through
a Bayer mosaic that is then demosaiced; a grey camera sees the luminance (Rec. 601).
Bodies may move on the sim clock: a frame is rendered with the poses at its time.
Everything is a pure function of state and seed.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, replace

import cv2
import numpy as np

from scanner.calibration.model import Calibration, CameraCalibration, LensParams, RigidTransform
from scanner.clock import SimClock
from scanner.config import RigConfig
from scanner.device_config import SimCameraConfig, SimProjectorConfig, SimTurntableConfig
from scanner.geometry import invert_transform, turntable_transform

from . import defocus, emission_cache, sensor
from .lens import sim_lens
from .lit_samples import LitSamples, lit_samples
from .lit_samples import grey_signal as lit_grey_signal
from .lit_samples import rgb_signal as lit_rgb_signal
from .raycast import CastBlock, Optics, camera_rays, cast_block, pack
from .scene import SceneBody, build_body

CHUNK_ROWS = 256  # sample rows cast at once: bounds memory at full resolution
LUMA = np.array([0.299, 0.587, 0.114])  # Rec. 601: what a grey camera sees of R, G, B
# OpenCV's demosaicing of each mosaic (named by its top-left 2x2 block, rows first)
BAYER_TO_RGB = {"RGGB": cv2.COLOR_BayerRGGB2RGB, "BGGR": cv2.COLOR_BayerBGGR2RGB,
                "GRBG": cv2.COLOR_BayerGRBG2RGB, "GBRG": cv2.COLOR_BayerGBRG2RGB}


_NOISE_POOL: ThreadPoolExecutor | None = None


def _noise_pool() -> ThreadPoolExecutor:
    """One worker thread for noise draws, started on first use."""
    global _NOISE_POOL
    if _NOISE_POOL is None:
        _NOISE_POOL = ThreadPoolExecutor(1, thread_name_prefix="sim-noise")
    return _NOISE_POOL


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
class TableMove:
    """One move of the sim turntable: the angle asked for and reported, the angle the
    table really reached, the scan set, and every body's pose after the move (so a test
    knows each view's true pose)."""

    commanded_rad: float
    true_rad: float
    scan_set: str | None
    poses: dict[str, np.ndarray]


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
    inv_depth: np.ndarray | None = None  # float32 1 / camera z (0: nothing hit), for defocus
    inv_proj_depth: np.ndarray | None = None  # float32 1 / projector z of lit samples, else 0
    camera_bank: defocus.BlurBank | None = None  # per pixel (camera defocus)
    projector_bank: defocus.BlurBank | None = None  # per sample (projector defocus)
    lit_samples: LitSamples | None = None  # the lit ones listed (the fused path; s 1 or 2)


class _Eye:
    """One sim camera of the world: its config, true lens and pose in the world (the
    reference camera's frame), its exposure and gain now, and the caches of the current
    view (cast, truth, tints, mosaic), which every change of the world's state clears."""

    def __init__(self, name: str, cfg: SimCameraConfig) -> None:
        self.name = name
        self.cfg = cfg
        self.lens = sim_lens(cfg.lens)
        pose = cfg.world_from_camera
        self.world_from_camera = np.eye(4) if pose is None else pose.matrix()
        self.camera_from_world = invert_transform(self.world_from_camera)
        self.moved = pose is not None and not np.allclose(self.world_from_camera, np.eye(4))
        self.exposure_scale = 1.0  # current exposure / configured exposure
        self.analog_gain = 1.0  # amplifies signal and sensor noise alike
        self.cast: "_Cast | None" = None
        self.truth: "GroundTruth | None" = None
        self.tint: np.ndarray | None = None
        self.tint_of: np.ndarray | None = None  # the body ids the tints were made from
        self.mosaic: np.ndarray | None = None  # channel index per pixel of a Bayer sensor

    def clear(self) -> None:
        self.cast = None
        self.truth = None


class SimWorld:
    """Scene, sim camera optics, sim projector optics, the turntable's state and the sim
    clock. The sim devices of one rig share one world (their ``backend_class``), so
    what the sim projector shows is what the sim camera photographs, on one clock."""

    def __init__(self, rig: RigConfig, clock: SimClock | None = None) -> None:
        if not isinstance(rig.camera, SimCameraConfig) or not isinstance(rig.projector, SimProjectorConfig):
            raise ValueError("SimWorld needs a sim camera and a sim projector")
        self.rig = rig
        # every sim camera of the rig, the reference first (its frame is the world's)
        self.eyes: dict[str, _Eye] = {n: _Eye(n, c) for n, c in rig.cameras.items()
                                      if isinstance(c, SimCameraConfig)}
        self._eye = self.eyes[rig.camera_name]
        if len({e.cfg.color for e in self.eyes.values()}) > 1:
            raise ValueError("the sim cameras of one rig are all colour or all grey")
        self.cam_cfg: SimCameraConfig = rig.camera
        self.proj_cfg: SimProjectorConfig = rig.projector
        self.tt_cfg = rig.turntable if isinstance(rig.turntable, SimTurntableConfig) else None
        self.camera_lens = self._eye.lens
        self.projector_lens = sim_lens(self.proj_cfg.lens)
        self.world_from_projector = self.proj_cfg.world_from_projector.matrix()
        self.projector_from_world = invert_transform(self.world_from_projector)
        self.bodies: list[SceneBody] = [build_body(o) for o in rig.scene.objects]
        self._configured = [b.world_from_local.copy() for b in self.bodies]
        self.set_poses = rig.scene.set_poses
        self.scan_set: str | None = None  # the set the sim's hand last placed the object for
        self.moves: list[TableMove] = []  # the sim turntable's log: the truth of each view
        self.ambient = rig.scene.ambient
        self.ambient_color = np.asarray(rig.scene.ambient_color, np.float32)
        white_ambient = tuple(rig.scene.ambient_color) == (1.0, 1.0, 1.0)
        if not white_ambient and not self.cam_cfg.color:  # a grey camera: its luminance
            self.ambient = self.ambient * float(LUMA @ self.ambient_color.astype(np.float64))
        self.mixing = np.asarray(self.proj_cfg.color_mixing, np.float64)
        # a colour camera needs RGB light (3 planes) for anything but grey light and white ambient
        self._rgb_light = self.cam_cfg.color and not (white_ambient and self.proj_cfg.mixing_is_identity)
        self.time = 0.0  # sim clock time of the bodies' poses
        self._moving = any(b.motion is not None for b in self.bodies)
        self.turntable_angle = 0.0
        self.lock = threading.RLock()
        self.clock = clock if clock is not None else SimClock()  # the sim devices' time base
        self._emission: np.ndarray | None = None
        self._previous: np.ndarray | None = None  # shown until _visible_at
        self._visible_at = -np.inf
        w, h = self.projector_lens.size_wh
        self._dark = np.zeros((h, w, 3) if self._rgb_light else (h, w), np.float32)

    # ------------------------------------------------------------ cameras
    def eye(self, name: str | None = None) -> _Eye:
        """The sim camera ``name`` (None: the reference camera)."""
        if name is None:
            return self._eye
        if name not in self.eyes:
            raise KeyError(f"no sim camera {name!r} (the world has {', '.join(self.eyes)})")
        return self.eyes[name]

    # the reference camera's exposure and gain, and its caches, under their old names
    @property
    def exposure_scale(self) -> float:
        return self._eye.exposure_scale

    @exposure_scale.setter
    def exposure_scale(self, value: float) -> None:
        self._eye.exposure_scale = float(value)

    @property
    def analog_gain(self) -> float:
        return self._eye.analog_gain

    @analog_gain.setter
    def analog_gain(self, value: float) -> None:
        self._eye.analog_gain = float(value)

    @property
    def _cast(self) -> "_Cast | None":
        return self._eye.cast

    @property
    def _truth(self) -> GroundTruth | None:
        return self._eye.truth

    def _clear_views(self) -> None:
        for e in self.eyes.values():
            e.clear()

    # ------------------------------------------------------------ state
    def set_turntable_angle(self, angle_rad: float) -> None:
        with self.lock:
            self.turntable_angle = float(angle_rad)
            self._place_bodies()

    def set_time(self, t: float) -> None:
        """Put moving bodies at their poses at sim time ``t`` (s); the next frame recasts
        when one moved. Nothing happens in a scene without motion."""
        with self.lock:
            if not self._moving or float(t) == self.time:
                return
            self.time = float(t)
            self._place_bodies()

    def _place_bodies(self) -> None:
        """Every body's pose from its configured one, its motion at ``time`` and the
        table's angle (motion first, then the table); clears the view's caches."""
        m = None
        if self.tt_cfg is not None:
            ax = self.tt_cfg.axis
            m = turntable_transform(np.array(ax.point_mm), np.array(ax.direction), self.turntable_angle)
        for body in self.bodies:
            pose = body.world_from_local
            if body.motion is not None:
                pose = body.motion.pose_at(pose, self.time)
            if body.on_turntable and m is not None:
                body.pose = m @ pose
            elif body.motion is not None:
                body.pose = pose
        self._clear_views()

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

    def place_set(self, name: str) -> None:
        """The sim's hand before scan set ``name``: bodies the scene's ``set_poses`` names
        for it go to those poses (at table angle 0), the others to their configured ones."""
        with self.lock:
            poses = self.set_poses.get(name, {})
            for body, configured in zip(self.bodies, self._configured):
                pose = poses[body.name].matrix() if body.name in poses else configured
                body.world_from_local = np.asarray(pose, np.float64).copy()
                body.pose = body.world_from_local.copy()
            self.scan_set = name
            self.set_turntable_angle(self.turntable_angle)

    def restore(self, move: "TableMove") -> None:
        """Put the world back as it was after a logged move (a view's state: its set's
        placement and the table's true angle), e.g. to compare a view with the truth."""
        with self.lock:
            if move.scan_set is not None:
                self.place_set(move.scan_set)
            self.set_turntable_angle(move.true_rad)

    def body_poses(self) -> dict[str, np.ndarray]:
        """Every body's current pose (world_from_local, table and motion applied)."""
        with self.lock:
            return {b.name: b.pose.copy() for b in self.bodies}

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
        """Linear light leaving the projector for a uint8 pattern ((Hp, Wp) grey or
        (Hp, Wp, 3) RGB), after its fixed blur (with ``defocus`` configured, the blur is
        applied per sample when rendering): (Hp, Wp), or for a colour camera seeing RGB
        light (Hp, Wp, 3) in the camera's channels, through the colour mixing matrix.
        Read-only, from sim.emission_cache when the same pattern was shown before."""
        cfg = self.proj_cfg
        settings = (cfg.black_level, cfg.gamma, cfg.blur_sigma_px, cfg.defocus is None,
                    self.mixing.tobytes(), self.cam_cfg.color, self._rgb_light, cfg.mixing_is_identity)
        return emission_cache.cached(emission_cache.pattern_key(settings, pattern),
                                     lambda: self._emission_of(pattern))

    def _emission_of(self, pattern: np.ndarray) -> np.ndarray:
        """``emission`` computed afresh."""
        cfg = self.proj_cfg
        lut = (cfg.black_level + (1 - cfg.black_level) * (np.arange(256) / 255.0) ** cfg.gamma)
        out = lut.astype(np.float32)[pattern]  # per primary for RGB patterns
        if out.ndim == 3 or self._rgb_light or not cfg.mixing_is_identity:
            out = self._mixed(out)
        if cfg.blur_sigma_px > 0 and cfg.defocus is None:
            out = cv2.GaussianBlur(out, (0, 0), cfg.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        return out

    def _mixed(self, primaries: np.ndarray) -> np.ndarray:
        """The linear emission of the primaries ((Hp, Wp, 3), or (Hp, Wp): the same level
        on all three) as the camera's channels see it, crosstalk included: (Hp, Wp, 3) for
        a colour camera, the luminance of the three channels (Hp, Wp) for a grey one."""
        mix = self.mixing if self.cam_cfg.color else (LUMA @ self.mixing)[None]  # (channels, 3)
        if primaries.ndim == 2:
            out = primaries[:, :, None] * mix.sum(axis=1).astype(np.float32)
        else:
            out = primaries @ mix.T.astype(np.float32)
        return np.ascontiguousarray(out if self.cam_cfg.color else out[:, :, 0])

    # ------------------------------------------------------------ casting
    def _rays(self, offsets: np.ndarray, eye: _Eye | None = None) -> np.ndarray:
        """Camera rays of the sub-samples at ``offsets``: computed once per lens, shared."""
        return camera_rays((eye or self._eye).lens, offsets)

    def _in_camera(self, eye: _Eye) -> tuple:
        """The bodies packed for the caster, projector_from_camera and camera_from_projector,
        all in camera ``eye``'s frame (the caster casts from the origin)."""
        scene = pack(self.bodies)
        if not eye.moved:
            return scene, self.projector_from_world, self.world_from_projector
        m = eye.camera_from_world
        rot = np.einsum("ij,njk->nik", m[:3, :3], scene.rot)
        trans = scene.trans @ m[:3, :3].T + m[:3, 3]
        scene = replace(scene, rot=np.ascontiguousarray(rot), trans=np.ascontiguousarray(trans))
        return scene, self.projector_from_world @ eye.world_from_camera, m @ self.world_from_projector

    def _cast_rays(self, rays: np.ndarray, keep_points: bool, depths: bool = False,
                   eye: _Eye | None = None) -> _Cast:
        """Cast rays (hs, ws, 3) of camera ``eye`` (default: the reference) into the bodies
        at their current poses, in row blocks (bounds memory at full resolution), with the
        compiled caster of sim.raycast; ``depths``: also the inverse depths the defocus
        needs. Points are in that camera's frame."""
        eye = eye or self._eye
        hs, ws, _ = rays.shape
        scene, pfc, cfp = self._in_camera(eye)
        optics = Optics(pfc, cfp, self.projector_lens,
                        eye.cfg.white_level_dn, eye.cfg.reference_distance_mm, self.ambient)
        map_u = np.empty((hs, ws), np.float32)
        map_v = np.empty_like(map_u)
        gain = np.empty_like(map_u)
        amb = np.empty_like(map_u)
        lit = np.empty((hs, ws), bool)
        hit_id = np.empty((hs, ws), np.int16)
        points = np.empty((hs, ws, 3)) if keep_points else None
        inv = np.empty((hs, ws), np.float32) if depths else None
        inv_p = np.empty((hs, ws), np.float32) if depths else None
        for r0 in range(0, hs, CHUNK_ROWS):
            rows = slice(r0, min(hs, r0 + CHUNK_ROWS))
            block = points[rows].reshape(-1, 3) if points is not None else (
                np.empty(((rows.stop - r0) * ws, 3)) if depths else None)
            out = CastBlock(*(a[rows].reshape(-1) for a in (map_u, map_v, gain, amb, lit, hit_id)),
                            block)
            cast_block(self.bodies, scene, optics, rays[rows].reshape(-1, 3), out)
            if depths:
                inv[rows], inv_p[rows] = self._inverse_depths(block, lit[rows].reshape(-1), ws, pfc)
        return _Cast(map_u, map_v, gain, amb, lit, hit_id, points, inv, inv_p)

    def _inverse_depths(self, points: np.ndarray, lit: np.ndarray, ws: int, pfw: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """(rows, ws) float32 1 / camera z of hit points (NaN: missed, 0) and 1 / projector
        z of lit ones (else 0)."""
        z = points[:, 2]
        inv = np.where(np.isfinite(z) & (z > 0), 1.0 / np.where(z > 0, z, 1.0), 0.0)
        zp = points @ pfw[2, :3] + pfw[2, 3]
        inv_p = np.where(lit & (zp > 0), 1.0 / np.where(zp > 0, zp, 1.0), 0.0)
        return inv.reshape(-1, ws).astype(np.float32), inv_p.reshape(-1, ws).astype(np.float32)

    def _with_banks(self, cast: _Cast, eye: _Eye) -> _Cast:
        """The cast with the blur banks of the configured defocus (camera per pixel,
        projector per sample)."""
        cam, proj = eye.cfg, self.proj_cfg
        cam_bank = proj_bank = None
        if cam.defocus is not None:
            w, h = eye.lens.size_wh
            s = cam.supersampling
            hit = (cast.hit_id >= 0).reshape(h, s, w, s)
            n = hit.sum(axis=(1, 3))
            inv = cast.inv_depth.reshape(h, s, w, s).sum(axis=(1, 3), dtype=np.float64) / np.maximum(n, 1)
            f_px = float(eye.lens.K[0, 0] + eye.lens.K[1, 1]) / 2
            sigma = defocus.sigma_px(inv, cam.defocus, f_px, cam.blur_sigma_px)
            cam_bank = defocus.bank(defocus.fill_from_nearest(sigma, n > 0))
        if proj.defocus is not None:
            f_px = float(self.projector_lens.K[0, 0] + self.projector_lens.K[1, 1]) / 2
            sigma = defocus.sigma_px(cast.inv_proj_depth, proj.defocus, f_px, proj.blur_sigma_px)
            proj_bank = defocus.bank(sigma, use=cast.lit)
        return replace(cast, camera_bank=cam_bank, projector_bank=proj_bank)

    def _view(self, eye: _Eye | None = None) -> _Cast:
        eye = eye or self._eye
        with self.lock:
            if eye.cast is None:
                s = eye.cfg.supersampling
                rays = self._rays((np.arange(s) + 0.5) / s - 0.5, eye)
                wanted = eye.cfg.defocus is not None or self.proj_cfg.defocus is not None
                cast = self._cast_rays(rays, keep_points=False, depths=wanted, eye=eye)
                cast = self._with_banks(cast, eye) if wanted else cast
                if s <= 2 and cast.projector_bank is None:
                    cast = replace(cast, lit_samples=lit_samples(cast.lit, cast.map_u, cast.map_v,
                                                                 cast.gain, s))
                eye.cast = cast
            return eye.cast

    # ------------------------------------------------------------ rendering
    def render(self, rng: np.random.Generator, t: float | None = None,
               camera: str | None = None) -> np.ndarray:
        """The image of camera ``camera`` (default: the reference) of the state at time
        ``t`` (default: the newest; moving bodies at their poses at ``t``): (H, W) grey or
        (H, W, 3) RGB, uint8 or uint16."""
        eye = self.eye(camera)
        with self.lock:
            if t is not None:
                self.set_time(t)
            cast = self._view(eye)
            emission = self._emission if t is None else self._emission_at(t)
            emission = self._dark if emission is None else emission
            tints = self._tints(eye) if eye.cfg.color else None
        return self._expose(cast, emission, rng, tints, eye)

    def _expose(self, cast: _Cast, emission: np.ndarray, rng: np.random.Generator,
                tints: np.ndarray | None = None, eye: _Eye | None = None,
                fused: bool = True) -> np.ndarray:
        """One frame of a view: the emission looked up and shaded per sub-sample, averaged
        over each pixel, blurred by the camera lens, with noise. The noise draws are made
        on another thread meanwhile (numpy fills them without the GIL; same stream).
        ``tints``: a colour camera's RGB reflectance shares per pixel. ``fused``: the lit
        samples' path where the cast has one (False: the full planes', the same frame)."""
        eye = eye or self._eye
        w, h = eye.lens.size_wh
        cfg = eye.cfg
        shape = (h, w, 3) if cfg.color and cfg.bayer is None else (h, w)
        draws = _noise_pool().submit(rng.standard_normal, shape, dtype=np.float32)
        try:
            if emission.ndim == 3:
                signal = self._rgb_signal(cast, emission, eye, fused)
            else:
                signal = self._grey_signal(cast, emission, eye, fused)
            tinted_8bit = fused and cfg.color and cfg.bayer is None and cfg.bit_depth == 8
            if cfg.color and not tinted_8bit:  # each body reflects its own share of R, G and B
                signal = (signal[:, :, None] if signal.ndim == 2 else signal) * tints
        finally:
            wait([draws])  # the caller's generator is its own again, also when this failed
        if tinted_8bit:  # the tints and the levels in one pass
            return sensor.tinted_levels(signal, tints, draws.result(), cfg.read_noise_dn,
                                        cfg.full_well_e, eye.analog_gain)
        if cfg.bayer is not None:
            return self._demosaiced(signal, draws.result(), eye)
        if cfg.color or cfg.bit_depth != 8:
            return sensor.sensor_levels(signal, draws.result(), cfg.read_noise_dn, cfg.full_well_e,
                                        eye.analog_gain, cfg.bit_depth)
        return sensor.grey_levels(signal, draws.result(), cfg.read_noise_dn, cfg.full_well_e,
                                  eye.analog_gain)

    def _grey_signal(self, cast: _Cast, emission: np.ndarray, eye: _Eye | None = None,
                     fused: bool = True) -> np.ndarray:
        """(H, W) float32 signal (DN) of a one-plane emission: looked up per sub-sample,
        shaded, averaged per pixel, blurred by the camera. ``fused`` (with the cast's lit
        samples listed): looked up at the lit samples only and shaded and averaged in one
        compiled pass (sim.sensor.lit_signal), bit-identical to the full planes' path."""
        eye = eye or self._eye
        w, h = eye.lens.size_wh
        cfg = eye.cfg
        ls = cast.lit_samples if fused else None
        if ls is not None:
            signal = lit_grey_signal(ls, emission, cast.lit, cast.ambient, eye.exposure_scale,
                                     cfg.supersampling)
        else:
            if cast.projector_bank is not None:
                light = defocus.remap_per_sample(emission, cast.map_u, cast.map_v, cast.projector_bank)
            else:
                light = cv2.remap(emission, cast.map_u, cast.map_v, cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            signal = sensor.signal(light, cast.gain, cast.ambient, eye.exposure_scale)
            if signal.shape != (h, w):
                signal = cv2.resize(signal, (w, h), interpolation=cv2.INTER_AREA)
        if cast.camera_bank is not None:
            signal = defocus.blur_per_pixel(signal, cast.camera_bank)
        elif cfg.blur_sigma_px > 0:
            signal = cv2.GaussianBlur(signal, (0, 0), cfg.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        return signal

    def _rgb_signal(self, cast: _Cast, emission: np.ndarray, eye: _Eye | None = None,
                    fused: bool = True) -> np.ndarray:
        """(H, W, 3) float32 signal (DN) of an emission in the camera's three channels,
        as ``_grey_signal`` per channel, with the ambient light's colour (before the
        bodies' tints)."""
        eye = eye or self._eye
        w, h = eye.lens.size_wh
        cfg = eye.cfg
        ls = cast.lit_samples if fused else None
        if ls is not None:
            signal = lit_rgb_signal(ls, emission, cast.lit, cast.ambient, self.ambient_color,
                                    eye.exposure_scale, cfg.supersampling)
        else:
            if cast.projector_bank is not None:  # the defocus kernels take one plane
                light = np.stack([defocus.remap_per_sample(np.ascontiguousarray(emission[:, :, c]),
                                                           cast.map_u, cast.map_v, cast.projector_bank)
                                  for c in range(3)], axis=2)
            else:
                light = cv2.remap(emission, cast.map_u, cast.map_v, cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            signal = sensor.signal_rgb(light, cast.gain, cast.ambient, self.ambient_color,
                                       eye.exposure_scale)
            if signal.shape[:2] != (h, w):
                signal = cv2.resize(signal, (w, h), interpolation=cv2.INTER_AREA)
        if cast.camera_bank is not None:
            signal = np.stack([defocus.blur_per_pixel(np.ascontiguousarray(signal[:, :, c]),
                                                      cast.camera_bank) for c in range(3)], axis=2)
        elif cfg.blur_sigma_px > 0:
            signal = cv2.GaussianBlur(signal, (0, 0), cfg.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
        return signal

    def _demosaiced(self, signal: np.ndarray, z: np.ndarray, eye: _Eye | None = None) -> np.ndarray:
        """A Bayer sensor's frame of an RGB signal (H, W, 3): each pixel samples its
        filter's channel, noise and quantisation on the mosaic (``z``: (H, W) draws), then
        OpenCV's demosaicing back to (H, W, 3)."""
        eye = eye or self._eye
        cfg = eye.cfg
        h, w = signal.shape[:2]
        if eye.mosaic is None or eye.mosaic.shape[:2] != (h, w):
            index = {"R": 0, "G": 1, "B": 2}
            block = np.array([[index[c] for c in cfg.bayer[:2]], [index[c] for c in cfg.bayer[2:]]])
            eye.mosaic = np.tile(block, ((h + 1) // 2, (w + 1) // 2))[:h, :w, None]
        raw = np.take_along_axis(signal, eye.mosaic, axis=2)[:, :, 0]
        levels = sensor.sensor_levels(raw, z, cfg.read_noise_dn, cfg.full_well_e, eye.analog_gain,
                                      cfg.bit_depth)
        return cv2.cvtColor(levels, BAYER_TO_RGB[cfg.bayer])

    def _tints(self, eye: _Eye | None = None) -> np.ndarray:
        """(H, W, 3) float32: the RGB reflectance share of the surface each pixel sees at
        its centre (1 where none), for the current view: the body's colour, or its
        coloured texture's at the pixel's hit point (from the ground truth)."""
        eye = eye or self._eye
        truth = self.ground_truth(camera=eye.name)
        ids = truth.object_id
        if eye.tint_of is not ids:  # a new view
            table = np.array([b.color for b in self.bodies] + [(1.0, 1.0, 1.0)], np.float32)
            tint = table[ids]  # id -1 (nothing hit): the last row
            for i, body in enumerate(self.bodies):
                if body.textured_color:
                    sel = ids == i
                    pts = truth.points[sel]
                    if eye.moved:  # the texture is looked up in the world frame
                        m = eye.world_from_camera
                        pts = pts @ m[:3, :3].T + m[:3, 3]
                    tint[sel] = body.color_at(pts)
            eye.tint, eye.tint_of = tint, ids
        return eye.tint

    # ------------------------------------------------------------ truth
    def ground_truth(self, t: float | None = None, camera: str | None = None) -> GroundTruth:
        """Truth of the current view at pixel centres of camera ``camera`` (default: the
        reference; points in that camera's frame), plus sub-sample statistics; at sim
        time ``t`` (moving bodies put there), else at the bodies' current poses."""
        eye = self.eye(camera)
        with self.lock:
            if t is not None:
                self.set_time(t)
            if eye.truth is None:
                eye.truth = self._compute_truth(eye)
            return eye.truth

    def centre_labels(self, t: float | None = None, camera: str | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) body index (-1: none) and projector-lit flag of each pixel centre of
        camera ``camera`` at sim time ``t``: the cheap part of ground_truth (one ray a
        pixel, no sub-samples), for following a moving body through a stack."""
        eye = self.eye(camera)
        with self.lock:
            if t is not None:
                self.set_time(t)
            if eye.truth is not None:
                return eye.truth.object_id, eye.truth.lit
            w, h = eye.lens.size_wh
            centre = self._cast_rays(self._rays(np.zeros(1), eye), keep_points=False, eye=eye)
            return centre.hit_id.reshape(h, w), centre.lit.reshape(h, w)

    def _compute_truth(self, eye: _Eye) -> GroundTruth:
        w, h = eye.lens.size_wh
        centre = self._cast_rays(self._rays(np.zeros(1), eye), keep_points=True, eye=eye)
        sub = self._view(eye)
        s = eye.cfg.supersampling
        lit_frac = sub.lit.reshape(h, s, w, s).mean(axis=(1, 3))
        ids = sub.hit_id.reshape(h, s, w, s)
        pure = (ids == centre.hit_id[:, None, :, None]).all(axis=(1, 3))
        pts = centre.points
        seen = centre.hit_id >= 0
        pfc = self.projector_from_world @ eye.world_from_camera
        pp = pts.reshape(-1, 3) @ pfc[:3, :3].T + pfc[:3, 3]
        uv = np.full((h * w, 2), np.nan)
        ok = seen.ravel() & (pp[:, 2] > 1.0)
        uv[ok] = self.projector_lens.project(pp[ok])
        return GroundTruth(uv[:, 0].reshape(h, w), uv[:, 1].reshape(h, w), pts, seen,
                           centre.lit, lit_frac, centre.hit_id, pure)

    def distance_to_surface(self, points: np.ndarray) -> np.ndarray:
        """Distance of world-frame (reference camera frame) points (N, 3) to the nearest
        true surface (mm)."""
        p = np.asarray(points, np.float64)
        with self.lock:
            return np.min([b.distance(p) for b in self.bodies], axis=0)

    def true_calibration(self) -> Calibration:
        """The calibration a perfect wizard would find: the sim's true parameters (lenses in
        the calibration model's five terms: any rational or thin-prism terms left out);
        every sim camera, a second one with its pose from the reference
        (``cam_from_reference``)."""
        cameras = {}
        for name, eye in self.eyes.items():
            lens: LensParams = eye.cfg.lens.calibration_params()  # the five-term model
            proj_from_cam = RigidTransform.from_matrix(self.projector_from_world @ eye.world_from_camera)
            pose = None if eye is self._eye else RigidTransform.from_matrix(eye.camera_from_world)
            cameras[name] = CameraCalibration(lens=lens, proj_from_cam=proj_from_cam,
                                              cam_from_reference=pose)
        axis = self.tt_cfg.axis if self.tt_cfg is not None else None
        return Calibration(cameras=cameras, projector=self.proj_cfg.lens.calibration_params(),
                           turntable=axis, source="sim-truth")
