"""Mesh vertex colours from every view's albedo image: each vertex takes the views that
saw it (it projects onto a pixel of theirs with an albedo, at the depth their points
have there), weighted by how squarely the camera saw it and the projector lit it, after
each view's gain is matched to the others on their overlaps, so no seam shows where the
views' contributions change.

Gains, one per view and channel (one for a grey camera, three for a colour one): for
every pair of views, the median log ratio of their albedos at the vertices both saw, per
channel; one log gain per view and channel by least squares over the pairs, then each
channel's divided by their median, so the blend keeps the scale most views agree on. A
view whose albedo came out 10 % bright (a lamp switched on, a drifting projector), or
with a colour cast (a white balance that changed: red 15 % up, blue 10 % down), is
pulled back to the others, and the others stay as they were."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import invert_transform
from ..optics import Lens

MIN_COS = 0.1  # a view counts for a vertex when camera and projector see it at least this squarely
WEIGHT_POWER = 2.0  # a view's weight: (cos view x cos incidence) ** this (oblique views err most)
MIN_SHARED = 50  # vertices two views must share for their gain ratio to count
PRIOR = 1e-3  # weight of each view's log gain toward 0 (views with no overlap stay at 1)


@dataclass(frozen=True)
class ViewImage:
    """A view for blending: its albedo (H, W, C) float32 (NaN: none), the depth of its
    points (H, W) float32 (camera z, mm; NaN: none), its 4x4 scan_from_view and its
    projector centre in its camera frame (mm)."""

    albedo: np.ndarray
    depth: np.ndarray
    scan_from_view: np.ndarray
    projector_centre: np.ndarray


@dataclass(frozen=True)
class Blend:
    """Blended vertex albedo (V, C) float32 (NaN: no view saw the vertex), the views per
    vertex (V,), each view's gain per channel (views, C), and the overlap mismatch before
    and after the gains (RMS over view pairs and channels of their median log ratio)."""

    albedo: np.ndarray
    views_per_vertex: np.ndarray
    gains: np.ndarray
    seam_before: float
    seam_after: float

    def record(self) -> dict:
        seen = self.views_per_vertex > 0
        return {"vertices_seen": int(seen.sum()), "vertices": int(len(seen)),
                "mean_views": float(self.views_per_vertex[seen].mean()) if seen.any() else 0.0,
                "gains": [float(g[0]) if len(g) == 1 else [float(x) for x in g] for g in self.gains],
                "seam_log_rms_before": self.seam_before,
                "seam_log_rms_after": self.seam_after}


def depth_image(points: np.ndarray, lens: Lens) -> np.ndarray:
    """(H, W) float32 nearest camera depth of camera-frame points (N, 3) at the pixels they
    project to (NaN where none)."""
    w, h = lens.size_wh
    p = np.asarray(points, np.float64)
    p = p[np.isfinite(p).all(axis=1) & (p[:, 2] > 0)]
    depth = np.full(h * w, np.inf)
    if len(p):
        px = np.rint(lens.project(p)).astype(np.int64)
        ok = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        np.minimum.at(depth, px[ok, 1] * w + px[ok, 0], p[ok, 2])
    depth[~np.isfinite(depth)] = np.nan
    return depth.reshape(h, w).astype(np.float32)


def bilinear(image: np.ndarray, px: np.ndarray) -> np.ndarray:
    """(N, C) bilinear samples of an (H, W, C) image at pixel coordinates (N, 2) inside
    it; NaN where any of the four pixels is NaN."""
    h, w = image.shape[:2]
    x = np.clip(px[:, 0].astype(np.float64), 0, w - 1)
    y = np.clip(px[:, 1].astype(np.float64), 0, h - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 2 if w > 1 else 0)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2 if h > 1 else 0)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    return ((1 - fy) * ((1 - fx) * image[y0, x0] + fx * image[y0, x1])
            + fy * ((1 - fx) * image[y1, x0] + fx * image[y1, x1])).astype(np.float32)


def view_samples(vertices: np.ndarray, normals: np.ndarray, view: ViewImage, lens: Lens,
                 depth_tolerance_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """One view's albedo at each vertex (V, C) (bilinear; NaN where the view did not see
    it) and its weight (V,): cosine of the viewing angle times cosine of the projector's
    incidence, squared (``WEIGHT_POWER``), 0 where unseen."""
    cam_from_scan = invert_transform(np.asarray(view.scan_from_view, np.float64))
    rot, t = cam_from_scan[:3, :3], cam_from_scan[:3, 3]
    p = np.asarray(vertices, np.float64) @ rot.T + t
    n = np.asarray(normals, np.float64) @ rot.T
    c = view.albedo.shape[2]
    values = np.full((len(p), c), np.nan, np.float32)
    weight = np.zeros(len(p), np.float32)
    front = p[:, 2] > 1.0
    if not front.any():
        return values, weight
    idx = np.flatnonzero(front)
    q = p[idx]
    px = lens.project(q).astype(np.float32)
    h, w = view.depth.shape
    inside = (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
    idx, q, px = idx[inside], q[inside], px[inside]
    col, row = np.rint(px[:, 0]).astype(np.int64), np.rint(px[:, 1]).astype(np.int64)
    seen = np.abs(view.depth[row, col] - q[:, 2]) <= depth_tolerance_mm  # NaN depth: False
    to_cam = -q / np.linalg.norm(q, axis=1, keepdims=True)
    to_proj = view.projector_centre[None, :] - q
    to_proj /= np.linalg.norm(to_proj, axis=1, keepdims=True)
    cos_v = np.einsum("ij,ij->i", n[idx], to_cam)
    cos_p = np.einsum("ij,ij->i", n[idx], to_proj)
    seen &= (cos_v >= MIN_COS) & (cos_p >= MIN_COS)
    sample = bilinear(view.albedo, px)
    seen &= np.isfinite(sample).all(axis=1)
    values[idx[seen]] = sample[seen]
    weight[idx[seen]] = ((cos_v[seen] * cos_p[seen]) ** WEIGHT_POWER).astype(np.float32)
    return values, weight


Pair = tuple[int, int, np.ndarray, float]  # views a, b; median log ratio per channel (C,); count


def pair_log_ratios(values: np.ndarray, weights: np.ndarray) -> list[Pair]:
    """(a, b, median log(albedo_a / albedo_b) per channel (C,) over the vertices both saw
    in every channel, their count) for every pair of views sharing at least
    ``MIN_SHARED`` vertices. ``values`` (views, V, C), ``weights`` (views, V)."""
    if values.ndim == 2:
        values = values[:, :, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.log(np.where((weights > 0)[:, :, None], values, np.nan))  # NaN where unseen
    seen = np.isfinite(logs).all(axis=2)
    out = []
    for a in range(len(values)):
        for b in range(a + 1, len(values)):
            both = seen[a] & seen[b]
            if both.sum() >= MIN_SHARED:
                d = np.median(logs[a][both] - logs[b][both], axis=0)
                out.append((a, b, d.astype(np.float64), float(both.sum())))
    return out


def match_gains(pairs: list[Pair], views: int) -> np.ndarray:
    """One gain per view and channel (views, C), each channel's median 1, that best
    equalises the pairs' ratios: least squares of log g_a - log g_b = -log ratio_ab,
    weighted by sqrt(shared count), the channels solved alike and apart."""
    channels = len(pairs[0][2]) if pairs else 1
    rows, rhs = [], []
    for a, b, d, count in pairs:
        r = np.zeros(views)
        r[a], r[b] = 1.0, -1.0
        s = np.sqrt(count)
        rows.append(r * s)
        rhs.append(-np.asarray(d) * s)
    rows.append(np.ones(views) * np.sqrt(sum(c for *_, c in pairs) or 1.0))  # mean log gain 0
    rhs.append(np.zeros(channels))
    for v in range(views):  # a weak pull to 1 for views no pair reaches
        r = np.zeros(views)
        r[v] = PRIOR
        rows.append(r)
        rhs.append(np.zeros(channels))
    x, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)  # (views, C)
    return np.exp(x - np.median(x, axis=0))


def _seam(pairs: list[Pair], gains: np.ndarray) -> float:
    """RMS over pairs and channels of the median log ratio left after ``gains`` (views, C)."""
    if not pairs:
        return 0.0
    lg = np.log(gains)
    return float(np.sqrt(np.mean([(d + lg[a] - lg[b]) ** 2 for a, b, d, _ in pairs])))


def blend_vertex_albedo(vertices: np.ndarray, normals: np.ndarray, views: list[ViewImage],
                        lens: Lens, depth_tolerance_mm: float = 2.0,
                        match: bool = True) -> Blend:
    """Every vertex's albedo (scan frame vertices and unit outward normals, (V, 3)) as the
    weighted mean of the views that saw it, each view's albedo times its gain
    per channel (``match_gains``; all 1 unless ``match``)."""
    samples = [view_samples(vertices, normals, v, lens, depth_tolerance_mm) for v in views]
    values = np.stack([s[0] for s in samples])  # (views, V, C)
    weights = np.stack([s[1] for s in samples])  # (views, V)
    pairs = pair_log_ratios(values, weights)
    ones = np.ones((len(views), values.shape[2]))
    gains = match_gains(pairs, len(views)) if match and pairs else ones
    wsum = weights.sum(axis=0)
    acc = np.einsum("vn,vnc->nc", weights, gains[:, None, :] * np.nan_to_num(values))
    with np.errstate(divide="ignore", invalid="ignore"):
        albedo = np.where((wsum > 0)[:, None], acc / wsum[:, None], np.nan).astype(np.float32)
    return Blend(albedo, (weights > 0).sum(axis=0).astype(np.int32), gains,
                 _seam(pairs, ones), _seam(pairs, gains))
