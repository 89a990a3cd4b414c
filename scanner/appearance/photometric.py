"""The photometric check: the model, with its fitted materials, rendered under the light of
a view (projector full on), compared pixel by pixel with the white frame that view
captured.

A white frame is more than the projector's white: the projector's black level and the
ambient light add to it. Both are fitted from the black frames of the views the
reflectance was fitted on (never the held-out one): black = beta * D + albedo * A, D the
white-minus-black reading (beta = b / (1 - b) for a projector whose black is b of its
white; A the ambient light in grey levels per unit albedo), so the rendered white frame is

    (1 + beta) * K / d^2 * (albedo cos(incidence) + specular cos_half^shininess) + albedo A

(zero projector light in its shadows), clipped to the camera's range."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .brdf import Material
from .view_cast import ViewGeometry


@dataclass(frozen=True)
class Lighting:
    """What a white frame holds besides D: ``black_ratio`` beta and ``ambient_dn`` A."""

    black_ratio: float
    ambient_dn: float

    def record(self) -> dict:
        return {"black_ratio": self.black_ratio, "ambient_dn_per_albedo": self.ambient_dn}


def fit_lighting(black: np.ndarray, difference: np.ndarray, albedo: np.ndarray) -> Lighting:
    """beta and A by least squares from black-frame readings ``black``, their D and the
    fitted albedo of the surface there (1-D arrays of the fit's pixels)."""
    a = np.stack([difference, albedo], axis=1).astype(np.float64)
    (beta, amb), *_ = np.linalg.lstsq(a, black.astype(np.float64), rcond=None)
    return Lighting(float(max(beta, 0.0)), float(max(amb, 0.0)))


def render_white(geom: ViewGeometry, materials: list[Material], triangle_label: np.ndarray,
                 scale: float, lighting: Lighting, full_scale: float = 255.0) -> np.ndarray:
    """(h, w) float64 white frame predicted from the model (grey levels, 8-bit scale);
    NaN where the mesh is not seen."""
    out = np.full(geom.hit.shape, np.nan)
    hit = geom.hit
    label = triangle_label[geom.triangle[hit]]
    albedo = np.array([m.albedo for m in materials])[label]
    shade = np.zeros(len(label))
    for r, m in enumerate(materials):
        sel = label == r
        shade[sel] = m.shade(geom.cos_light[hit][sel], geom.cos_half[hit][sel])
    projector = np.where(geom.lit[hit], (1.0 + lighting.black_ratio) * scale / geom.light_mm[hit] ** 2
                         * shade, 0.0)
    out[hit] = np.clip(projector + albedo * lighting.ambient_dn, 0.0, full_scale)
    return out


@dataclass(frozen=True)
class Comparison:
    """The rendered and captured white frames compared on the pixels both cover."""

    rms_dn: float
    mean_dn: float  # captured - rendered, on average
    p95_abs_dn: float
    pixels: int
    error: np.ndarray  # (h, w) captured - rendered, NaN where not compared

    def record(self) -> dict:
        return {"rms_dn": self.rms_dn, "mean_dn": self.mean_dn, "p95_abs_dn": self.p95_abs_dn,
                "pixels": self.pixels}


def compare(rendered: np.ndarray, captured: np.ndarray, mask: np.ndarray) -> Comparison:
    """Captured minus rendered on ``mask`` (where the render is defined)."""
    use = mask & np.isfinite(rendered)
    err = np.full(rendered.shape, np.nan)
    err[use] = captured[use].astype(np.float64) - rendered[use]
    e = err[use]
    if not len(e):
        return Comparison(float("nan"), float("nan"), float("nan"), 0, err)
    return Comparison(float(np.sqrt(np.mean(e * e))), float(e.mean()),
                      float(np.percentile(np.abs(e), 95)), int(len(e)), err)


def error_image(error: np.ndarray, range_dn: float) -> np.ndarray:
    """(h, w, 3) uint8 RGB of a signed error image: white at 0, full red where the
    capture is ``range_dn`` or more brighter than the render, full blue where darker;
    black where nothing was compared."""
    t = np.clip(np.nan_to_num(error / range_dn), -1.0, 1.0)
    rgb = np.stack([1.0 + np.minimum(t, 0.0), 1.0 - np.abs(t), 1.0 - np.maximum(t, 0.0)], axis=2)
    rgb[~np.isfinite(error)] = 0.0
    return np.rint(rgb * 255).astype(np.uint8)
