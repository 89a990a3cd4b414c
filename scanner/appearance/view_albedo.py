"""One view's albedo image: its triangulated points projected into the projector give each
pixel's projector point, the frames give ambient and reflectance there
(scanner.appearance.albedo), smooth normals and the calibrated projector the irradiance
(scanner.appearance.surface_normals, .irradiance), and their ratio the albedo.

``albedo_settings`` resolves the scan plan's ``albedo`` section against the rig: the
reference level and distance (a sim camera's own where not given), and the projector
gamma the camera sees."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit, prange

from ..appearance_config import AlbedoConfig
from ..calibration.model import Calibration
from ..kernels import PARALLEL_LOCK
from ..types import CaptureStack, PatternSequence, PointCloud
from .albedo import PatternLevels, albedo_from_reflectance, fit_ambient_reflectance
from .irradiance import projector_centre, relative_irradiance
from .surface_normals import point_grid, window_normals

LUMA = np.array([0.299, 0.587, 0.114])  # Rec. 601: what a grey camera sees of R, G, B
DEFAULT_REFERENCE_DN = 255.0
DEFAULT_REFERENCE_MM = 650.0


@dataclass(frozen=True)
class AlbedoSettings:
    """What measuring a view's albedo needs beyond its frames and points."""

    config: AlbedoConfig
    reference_dn: tuple[float, ...]  # per channel (1 grey, 3 RGB)
    reference_mm: float
    gamma: float
    sources: dict[str, str] = field(default_factory=dict)  # where each value came from

    def record(self) -> dict:
        """What session.json keeps of the settings."""
        return {"reference_dn": list(self.reference_dn), "reference_distance_mm": self.reference_mm,
                "gamma": self.gamma, "sources": dict(self.sources)}


def _section(rig: dict, key: str) -> dict:
    if key == "camera":
        cams = rig.get("cameras") or {}
        return next(iter(cams.values()), {}) if isinstance(cams, dict) else {}
    value = rig.get(key)
    return value if isinstance(value, dict) else {}


def albedo_settings(config: AlbedoConfig, rig: dict, calibration: Calibration,
                    codec_params: dict) -> AlbedoSettings:
    """The settings for a rig (its sections as session.json stores them, ``rig``), its
    calibration and codec parameters."""
    cam, proj = _section(rig, "camera"), _section(rig, "projector")
    colour = bool(cam.get("color", False))
    sources = {}
    if config.reference_dn is not None:
        ref = config.reference_dn if isinstance(config.reference_dn, tuple) else (config.reference_dn,) * 3
        sources["reference_dn"] = "albedo.reference_dn"
    elif cam.get("kind") == "sim" and proj.get("kind") == "sim":
        white = float(cam.get("white_level_dn", 230.0)) * (1.0 - float(proj.get("black_level", 0.0)))
        configured = float(cam.get("exposure_us", 1.0))  # white_level_dn is at this exposure
        white *= (calibration.camera_exposure_us or configured) / configured * (calibration.camera_gain or 1.0)
        mixing = np.asarray(proj.get("color_mixing", np.eye(3)), np.float64)
        ref = tuple(white * mixing.sum(axis=1))  # a grey level on all three primaries
        sources["reference_dn"] = ("sim camera white_level_dn x (1 - projector black_level), "
                                   "at the calibration's exposure and gain")
    else:
        ref = (DEFAULT_REFERENCE_DN,) * 3
        sources["reference_dn"] = "default (full scale): albedo relative"
    ref = tuple(float(x) for x in ref)
    if not colour:  # a grey camera sees the luminance of the three
        ref = (ref[0],) if len(set(ref)) == 1 else (float(LUMA @ np.asarray(ref)),)
    if config.reference_distance_mm is not None:
        dist = float(config.reference_distance_mm)
        sources["reference_distance_mm"] = "albedo.reference_distance_mm"
    elif cam.get("kind") == "sim":
        dist = float(cam.get("reference_distance_mm", DEFAULT_REFERENCE_MM))
        sources["reference_distance_mm"] = "sim camera reference_distance_mm"
    else:
        dist = DEFAULT_REFERENCE_MM
        sources["reference_distance_mm"] = "default"
    gamma, sources["gamma"] = projector_gamma(config, proj, calibration, codec_params)
    return AlbedoSettings(config, ref, dist, gamma, sources)


def projector_gamma(config: AlbedoConfig, projector: dict, calibration: Calibration,
                    codec_params: dict) -> tuple[float, str]:
    """The response exponent between pattern level and light, and where it came from."""
    if config.gamma is not None:
        return float(config.gamma), "albedo.gamma"
    measured = calibration.projector_gamma
    if measured is not None:
        if projector.get("gamma_compensation", False):
            return 1.0, "1: the projector pre-compensates the calibration's gamma"
        return float(measured), "calibration projector_gamma"
    if isinstance(codec_params.get("gamma"), (int, float)):
        return float(codec_params["gamma"]), "codec gamma"
    return 1.0, "default 1 (none measured)"


@dataclass(frozen=True)
class ViewAlbedo:
    """A view's albedo (H, W, C) float32 and per-pixel weight (H, W) float32 (the cosine
    of the projector's incidence times the decoder's confidence; 0 where no albedo), NaN
    where none was measured, and figures for the view's record."""

    image: np.ndarray
    weight: np.ndarray
    stats: dict

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.image[:, :, 0])


@njit(cache=True, parallel=True, error_model="numpy")
def _project(points, rot, t, lens, out):
    """Projector pixel (u, v) of camera-frame points (N, 3) through the five-term lens
    ``lens`` (fx, fy, cx, cy, k1, k2, p1, p2, k3); NaN behind the projector."""
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = (lens[0], lens[1], lens[2], lens[3], lens[4], lens[5],
                                          lens[6], lens[7], lens[8])
    for i in prange(points.shape[0]):
        q = np.empty(3)
        for r in range(3):
            q[r] = rot[r, 0] * points[i, 0] + rot[r, 1] * points[i, 1] + rot[r, 2] * points[i, 2] + t[r]
        if not q[2] > 1.0:
            out[i, 0] = out[i, 1] = np.nan
            continue
        x, y = q[0] / q[2], q[1] / q[2]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        out[i, 0] = fx * (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)) + cx
        out[i, 1] = fy * (y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y) + cy


def projector_points(points: np.ndarray, calibration: Calibration) -> np.ndarray:
    """Projector pixel coordinates (N, 2) of camera-frame points (N, 3); NaN behind it
    (``Lens.project``'s model, compiled: a million points in a few milliseconds)."""
    pfc = calibration.proj_from_cam.matrix()
    lens = calibration.projector.lens()
    vec = np.array([lens.K[0, 0], lens.K[1, 1], lens.K[0, 2], lens.K[1, 2], *lens.dist[:5]], np.float64)
    out = np.empty((len(points), 2))
    with PARALLEL_LOCK:
        _project(np.ascontiguousarray(points, np.float64), np.ascontiguousarray(pfc[:3, :3]),
                 np.ascontiguousarray(pfc[:3, 3]), vec, out)
    return out


def view_albedo(cloud: PointCloud, shape: tuple[int, int], stack: CaptureStack,
                patterns: PatternSequence | PatternLevels, calibration: Calibration,
                settings: AlbedoSettings) -> ViewAlbedo:
    """The albedo of every pixel of a view that has a point in ``cloud`` (camera frame,
    with pixels), from the view's frames ``stack`` under ``patterns`` (or their
    ``PatternLevels`` at the settings' margin)."""
    h, w = shape
    c = 1 if stack.frames.ndim == 3 else 3
    image = np.full((h * w, c), np.nan, np.float32)
    weight = np.zeros(h * w, np.float32)
    cfg = settings.config
    if len(cloud) == 0 or cloud.pixels is None:
        return ViewAlbedo(image.reshape(h, w, c), weight.reshape(h, w), {"albedo_pixels": 0})
    pixels = np.asarray(cloud.pixels, np.int64)
    points = cloud.points.astype(np.float64)
    lens = calibration.camera
    normals, _ = window_normals(point_grid(points, pixels, shape), (lens.fx + lens.fy) / 2,
                                cfg.normal_radius_mm)
    normals = normals.reshape(-1, 3)[pixels]
    if isinstance(patterns, PatternSequence):
        patterns = PatternLevels.of(patterns, cfg.margin_px)
    fit = fit_ambient_reflectance(stack, patterns, pixels, projector_points(points, calibration),
                                  settings.gamma, cfg.saturation)
    irr, cos = relative_irradiance(points, normals, projector_centre(calibration),
                                   settings.reference_mm)
    albedo = albedo_from_reflectance(fit.reflectance, irr, np.asarray(settings.reference_dn))
    good = np.isfinite(albedo).all(axis=1) & (cos >= cfg.min_cos)
    conf = np.ones(len(pixels)) if cloud.confidence is None else cloud.confidence.astype(np.float64)
    image[pixels[good]] = albedo[good]
    weight[pixels[good]] = (cos[good] * np.clip(conf[good], 0.05, 1.0)).astype(np.float32)
    stats = {"albedo_pixels": int(good.sum()),
             "albedo_frames_median": int(np.median(fit.frames_used)) if len(pixels) else 0,
             "albedo_median": [float(x) for x in np.median(albedo[good], axis=0)] if good.any() else None}
    return ViewAlbedo(image.reshape(h, w, c), weight.reshape(h, w), stats)


def _srgb_table(steps: int) -> np.ndarray:
    a = np.arange(steps) / (steps - 1)
    enc = np.where(a <= 0.0031308, 12.92 * a, 1.055 * a ** (1 / 2.4) - 0.055)
    return np.clip(np.rint(enc * 255.0), 0, 255).astype(np.uint8)


SRGB_STEPS = 1 << 14  # linear steps of the table (finer than 8-bit sRGB's near black)
_SRGB = _srgb_table(SRGB_STEPS)


def srgb8(albedo: np.ndarray) -> np.ndarray:
    """uint8 sRGB encoding of linear albedo (0-1, clipped; NaN as 0): the colour viewers
    and glTF expect of 8-bit colours, whose linear value is the albedo itself."""
    a = np.nan_to_num(np.asarray(albedo, np.float32), nan=0.0)
    return _SRGB[np.clip(np.rint(a * np.float32(SRGB_STEPS - 1)), 0, SRGB_STEPS - 1).astype(np.int32)]


def albedo_colours(albedo: ViewAlbedo, cloud: PointCloud) -> np.ndarray:
    """(N, 3) uint8 colours of the cloud's points from the view's albedo (``srgb8``).
    Points without an albedo (too oblique, a window without a fit) take their old colour
    scaled by the view's median ratio of albedo colour to it, so they stay in scale."""
    pixels = np.asarray(cloud.pixels, np.int64)
    image = albedo.image.reshape(-1, albedo.image.shape[2])[pixels]
    have = np.isfinite(image[:, 0])
    out = srgb8(image)
    if out.shape[1] == 1:
        out = np.repeat(out, 3, axis=1)
    missing = np.flatnonzero(~have)
    if cloud.colors is not None and len(missing):
        old = cloud.colors.astype(np.float64)
        ratio = np.ones(3)
        lit = np.flatnonzero(have & (old.min(axis=1) > 0))[::16]  # a sample is enough
        if len(lit):
            ratio = np.median(out[lit] / old[lit], axis=0)
        out[missing] = np.clip(np.rint(old[missing] * ratio), 0, 255).astype(np.uint8)
    return out


class AlbedoStep:
    """The albedo of each view after its points are in (``ScanPipeline.decode_view`` runs
    it): the view's ``ViewAlbedo``, and the points' colours from it."""

    name = "albedo"

    def __init__(self, calibration: Calibration, settings: AlbedoSettings) -> None:
        calibration.require_projector("colour: albedo")
        self.calibration = calibration
        self.settings = settings
        self._patterns: dict[tuple, PatternLevels] = {}

    def patterns(self, codec, projector_size_wh: tuple[int, int]) -> PatternLevels:
        """The levels of the codec's patterns for this projector (made once)."""
        key = (repr(codec), tuple(projector_size_wh))
        if key not in self._patterns:
            seq = codec.generate(tuple(projector_size_wh))
            self._patterns = {key: PatternLevels.of(seq, self.settings.config.margin_px)}
        return self._patterns[key]

    def __call__(self, cloud: PointCloud, shape: tuple[int, int], stack: CaptureStack, codec,
                 projector_size_wh: tuple[int, int]) -> tuple[ViewAlbedo, PointCloud]:
        """The view's albedo and its cloud with albedo colours."""
        albedo = view_albedo(cloud, shape, stack, self.patterns(codec, projector_size_wh),
                             self.calibration, self.settings)
        if len(cloud) == 0:
            return albedo, cloud
        return albedo, replace(cloud, colors=albedo_colours(albedo, cloud))
