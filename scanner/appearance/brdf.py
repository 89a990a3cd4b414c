"""Diffuse plus specular reflectance (Lambert plus a Blinn-Phong lobe) fitted per material
region from observations of the surface under the projector's light.

The model is the sim's (sim/raycast.py ``specular_gain``): with the projector the only
light, a surface point at distance d from the projector centre reads, in the white frame
minus the black frame,

    D = K / d^2 * (albedo * cos(incidence) + specular * cos(normal, half vector)^shininess)

K the radiometric scale (the grey level of albedo-1 paper facing the projector at 1 mm;
``RadiometricReference``), the half vector halfway between the directions to the
projector and to the camera. Ambient light and the projector's black level cancel in D.
Given the shininess, D is linear in albedo and specular: the fit searches the shininess
(log-spaced grid, then Brent's method) and solves the two by non-negative least squares at
each (variable projection), so it needs no starting guess.

The material regions each fitted alone are found by scanner.appearance.material_regions
(by albedo and normal); ``diffuse_estimates`` gives it each vertex's diffuse albedo."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

GRID = 48  # shininess values of the coarse search
SPECULAR_F = 10.0  # the lobe is kept when it lowers the squared error this much over its noise (F statistic)
MIN_HIGHLIGHT = 10  # and when it is a tenth of the diffuse term or more at this many observations


@dataclass(frozen=True)
class Observations:
    """Samples of the surface: D (white - black, grey levels), the distance to the
    projector (mm), cos(incidence), cos(normal, half vector) and the mesh vertex seen."""

    value: np.ndarray
    light_mm: np.ndarray
    cos_light: np.ndarray
    cos_half: np.ndarray
    vertex: np.ndarray

    def __len__(self) -> int:
        return int(self.value.shape[0])

    def subset(self, keep: np.ndarray) -> "Observations":
        return Observations(self.value[keep], self.light_mm[keep], self.cos_light[keep],
                            self.cos_half[keep], self.vertex[keep])

    @classmethod
    def concatenate(cls, parts: list["Observations"]) -> "Observations":
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                     ("value", "light_mm", "cos_light", "cos_half", "vertex")))


@dataclass(frozen=True)
class Material:
    """One region's fitted reflectance (albedo and specular in units of white paper)."""

    albedo: float
    specular: float  # 0: no lobe found
    shininess: float | None  # None where no lobe was found
    observations: int
    highlight_observations: int  # where the lobe is at least a tenth of the diffuse term
    rms_dn: float  # of the fit's residual D

    def shade(self, cos_light: np.ndarray, cos_half: np.ndarray) -> np.ndarray:
        """albedo cos(incidence) + specular cos_half^shininess (per unit of K / d^2)."""
        out = self.albedo * np.maximum(cos_light, 0.0)
        if self.specular > 0 and self.shininess is not None:
            out = out + self.specular * np.clip(cos_half, 0.0, 1.0) ** self.shininess
        return out

    def record(self) -> dict:
        return {"albedo": self.albedo, "specular": self.specular, "shininess": self.shininess,
                "observations": self.observations,
                "highlight_observations": self.highlight_observations,
                "rms_dn": self.rms_dn if np.isfinite(self.rms_dn) else None,
                "gltf": gltf_material(self)}


def _nonneg_pair(a: np.ndarray, b: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """min |y - x a - s b|^2 over x, s >= 0: (x, s, squared error), from the 2x2 normal
    equations (the constrained optimum lies on an edge when the free one is negative)."""
    aa, bb, ab = float(a @ a), float(b @ b), float(a @ b)
    ay, by, yy = float(a @ y), float(b @ y), float(y @ y)
    det = aa * bb - ab * ab
    best = None
    if det > 1e-12 * max(aa * bb, 1e-300):
        x = (bb * ay - ab * by) / det
        s = (aa * by - ab * ay) / det
        if x >= 0 and s >= 0:
            best = (x, s)
    if best is None:
        x_only = max(ay / aa, 0.0) if aa > 0 else 0.0
        s_only = max(by / bb, 0.0) if bb > 0 else 0.0
        e_x = yy - 2 * x_only * ay + x_only**2 * aa
        e_s = yy - 2 * s_only * by + s_only**2 * bb
        best = (x_only, 0.0) if e_x <= e_s else (0.0, s_only)
    x, s = best
    err = yy - 2 * (x * ay + s * by) + x * x * aa + s * s * bb + 2 * x * s * ab
    return x, s, max(err, 0.0)


def fit_material(obs: Observations, scale: float, min_shininess: float = 1.0,
                 max_shininess: float = 5000.0) -> Material:
    """Albedo, specular strength and shininess of one region's observations (``scale``:
    K, grey levels at 1 mm); the lobe is dropped when it does not explain the data
    significantly better than Lambert alone, or stays below a tenth of the diffuse term
    (a broad faint lobe is only a tilt of the diffuse one: no highlight)."""
    if len(obs) < 3:
        raise ValueError(f"{len(obs)} observations cannot fit a reflectance (at least 3)")
    k = scale / obs.light_mm**2
    a = k * obs.cos_light
    y = obs.value.astype(np.float64)
    log_c = np.log(np.clip(obs.cos_half, 1e-12, 1.0))

    def err(log_n: float) -> float:
        return _nonneg_pair(a, k * np.exp(np.exp(log_n) * log_c), y)[2]

    lo, hi = np.log(min_shininess), np.log(max_shininess)
    grid = np.linspace(lo, hi, GRID)
    errors = np.array([err(g) for g in grid])
    i = int(np.argmin(errors))
    step = grid[1] - grid[0]
    found = minimize_scalar(err, bounds=(max(lo, grid[i] - step), min(hi, grid[i] + step)),
                            method="bounded", options={"xatol": 1e-4})
    log_n = float(found.x) if found.fun <= errors[i] else float(grid[i])
    n = float(np.exp(log_n))
    lobe = k * np.exp(n * log_c)
    albedo, specular, sse = _nonneg_pair(a, lobe, y)
    albedo0 = max(float(a @ y) / float(a @ a), 0.0)
    sse0 = float(np.sum((y - albedo0 * a) ** 2))
    dof = max(len(obs) - 3, 1)
    f_stat = (sse0 - sse) / 2.0 / max(sse / dof, 1e-12)
    strong = specular * lobe >= 0.1 * albedo * a
    if specular <= 0 or f_stat < SPECULAR_F or strong.sum() < MIN_HIGHLIGHT:
        rms = float(np.sqrt(sse0 / len(obs)))
        return Material(albedo0, 0.0, None, len(obs), 0, rms)
    return Material(albedo, specular, n, len(obs), int(strong.sum()), float(np.sqrt(sse / len(obs))))


def diffuse_estimates(obs: Observations, scale: float, vertices: int,
                      lobe: Material | None = None) -> np.ndarray:
    """Per mesh vertex (V,) the median over its observations of the diffuse albedo they
    imply, (D - K / d^2 * lobe) d^2 / (K cos), ``lobe`` a first fit's specular term
    (one material for the whole surface) taken off so that highlights do not raise it;
    NaN for vertices never observed."""
    value = obs.value.astype(np.float64)
    if lobe is not None and lobe.shininess is not None:
        value = value - scale / obs.light_mm**2 * lobe.specular * np.clip(obs.cos_half, 0, 1) ** lobe.shininess
    est = value * obs.light_mm**2 / (scale * np.maximum(obs.cos_light, 1e-3))
    order = np.lexsort((est, obs.vertex))
    v, e = obs.vertex[order], est[order]
    starts = np.flatnonzero(np.r_[True, v[1:] != v[:-1]])
    counts = np.diff(np.r_[starts, len(v)])
    out = np.full(vertices, np.nan)
    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    out[v[starts]] = (e[lo] + e[hi]) / 2
    return out


# ------------------------------------------------------------------ glTF
def roughness_from_shininess(shininess: float | None) -> float:
    """glTF's perceptual roughness of a Blinn-Phong exponent: the Beckmann slope alpha
    with the same lobe width, alpha^2 = 2 / (n + 2) (Walter et al. 2007), and glTF's
    alpha = roughness^2, so roughness = (2 / (n + 2))^(1/4); no lobe: 1."""
    if shininess is None:
        return 1.0
    return float((2.0 / (shininess + 2.0)) ** 0.25)


def gltf_material(m: Material) -> dict:
    """glTF metallic-roughness parameters of a fitted material: baseColor the albedo
    (linear), metallic 0 (a dielectric), roughness from the shininess, and the lobe's
    peak as reflectance at normal incidence, F0 = specular * 4 alpha^2 (a microfacet
    lobe's peak is F0 / (4 pi alpha^2), the Blinn-Phong one's specular / pi), given as
    the index of refraction with that F0 (KHR_materials_ior); no lobe: no specular
    reflection (KHR_materials_specular's factor 0)."""
    rough = roughness_from_shininess(m.shininess)
    out = {"baseColorFactor": [float(min(m.albedo, 1.0))] * 3 + [1.0], "metallicFactor": 0.0,
           "roughnessFactor": rough}
    if m.shininess is None or m.specular <= 0:
        out["extensions"] = {"KHR_materials_specular": {"specularFactor": 0.0}}
        return out
    f0 = float(min(m.specular * 4.0 * rough**4, 0.99))
    sq = np.sqrt(f0)
    out["extensions"] = {"KHR_materials_ior": {"ior": float((1 + sq) / (1 - sq))}}
    return out
